"""Run a recipe: recipe -> scene -> model -> integrator -> recorders -> results.

:func:`run_recipe` is the data flow; each step of it has a module of its own:

* :func:`build` (here) -- the recipe resolved into the scene, the integrator and the run options
  (the mean-stress sweeps a material needs: :mod:`mcaframe.mean_stress`);
* :mod:`mcaframe.run_limits` -- the size and length checks before anything is allocated;
* :mod:`mcaframe.run_resume` -- what a checkpoint carries for a continued run;
* :mod:`mcaframe.outputs` -- the ``[outputs]`` table parsed once, the writers and their triggers;
* :mod:`mcaframe.run_folder` -- the output folder: confinement, lock, manifest;
* :mod:`mcaframe.run_loop` -- the loop: compile, step, rows, guards, frames, checkpoints;
* :mod:`mcaframe.run_guard` -- the statuses, exit codes, energy check and divergence guard;
* :mod:`mcaframe.run_summary` -- ``summary.json`` and the plots.

Writes into the output folder:

* ``summary.json``  -- the scene's results, the energy balance and the resolved recipe;
* ``load_curve.csv`` -- one row per output interval (forces, strains, energies);
* PNG plots made by the scene.

Results already computed are never lost: the CSV is appended row by row and flushed, and
``summary.json`` is written atomically (temporary file + rename), also after an interruption.

Run safety (issue 18): every output path is confined to the output folder; the folder is locked
for the run and marked running from its first moment (``summary.json`` says "running" until the
results replace it; ``.mcaframe-run.json`` names the run, its process and the files it made);
the results of an earlier run there are removed first, and a file no mcaframe run there made is
not replaced without ``force``.  A guard checks the energy balance, the speeds and the bond
strains at every output row and stops a run that leaves them ("diverged", exit code 3), and
every summary carries its energy residual (``energy_residual``) and a ``warnings`` list.
Ctrl-C and SIGTERM stop at the end of the row ("interrupted", 130).  The recipe's size and
length are estimated and refused up front beyond the free memory, ``run.max_memory`` or
``run.max_element_steps``.
"""
from __future__ import annotations

import json
import signal
import time
from pathlib import Path

import numba
import numpy as np

from . import __version__
from . import layout as L
from . import threads, validity
from .errors import UserError
from .integrator import Integrator
from .mean_stress import (SWEEP_TOL, _nu_for_sweeps, mean_stress_sweeps_needed,  # noqa: F401
                          mean_stress_iterations as _mean_stress_iterations)
from .model import build_model
from .outputs import check_outputs_keys, open_writers, parse_outputs  # noqa: F401
from .progress import Progress  # noqa: F401 (moved to progress.py)
from .recipe import Recipe
from .registry import plugin_versions, scenes as _scenes
from .run_folder import LOCK, MANIFEST, OutputFolder  # noqa: F401
from .run_guard import (DIVERGE_RESIDUAL, STATUS_EXIT, STRAIN_BOUNDS,  # noqa: F401
                        WARN_RESIDUAL, divergence, energy_check)
from .run_limits import (BYTES_PER_ELEMENT, RATE_ELEMENT_STEPS, check_size,  # noqa: F401
                         check_steps, estimate_elements)
from .run_loop import break_scalars, run_loop  # noqa: F401
from .run_resume import (frames_from_groups, resume_rows, rows_from_groups,  # noqa: F401
                         write_run_checkpoint)
from .run_summary import summarize
from .system import System

_rows_from_groups = rows_from_groups      # (the name mcaframe.api looks up)


# run.precision: the types of the element and the pair state (System)
PRECISIONS = {"float64": dict(dtype=np.float64), "float32": dict(dtype=np.float32),
              "mixed": dict(dtype=np.float64, pair_dtype=np.float32)}


def build(recipe: Recipe, threads_of: dict | None = None):
    """Resolve a recipe into (scene, integrator, run options) without running anything.
    ``threads_of``: the thread choice of the run being continued (a checkpoint's ``threads``),
    kept so that a resumed run steps like the run it continues."""
    with _blame_overrides(recipe):
        return _build(recipe, threads_of)


class _blame_overrides:
    """A mistake in a value given by ``--set`` names ``--set``, not the recipe file."""

    def __init__(self, recipe):
        self.recipe = recipe

    def __enter__(self):
        return self

    def __exit__(self, et, e, tb):
        if et is None or not issubclass(et, UserError) or not e.key:
            return False
        where = self.recipe.where(e.key) if hasattr(self.recipe, "where") else e.file
        if where == e.file or not where:
            return False
        text = str(e)
        if e.file and text.startswith(f"{e.file}: "):
            text = text[len(f"{e.file}: "):]
        new = type(e).__new__(type(e))
        Exception.__init__(new, f"{where}: {text}")
        new.file, new.key, new.value, new.allowed = where, e.key, e.value, e.allowed
        raise new from None


def _build(recipe: Recipe, threads_of: dict | None = None):
    material = recipe.material()
    scene_tab = recipe.section("scene")
    stype = scene_tab.get("type")
    available = _scenes()
    if stype is None:
        raise UserError("missing key", file=recipe.source, key="scene.type",
                        allowed=", ".join(sorted(available)))
    if not isinstance(stype, str) or stype not in available:
        raise UserError("unknown scene", file=recipe.source, key="scene.type", value=stype,
                        allowed=", ".join(sorted(available)))
    opts = recipe.run_options()
    model = build_model(recipe.section("laws"), material, source=recipe.source)
    if opts["plane"] == "stress" and model.law("plasticity") is not None:
        raise UserError("plasticity needs plane strain (the radial return scales sigma_zz)",
                        file=recipe.source, key="run.plane", value="stress", allowed="strain")
    scene = available[stype](recipe, material, model)
    try:
        sd = scene.build()
        system = System(sd, plane=opts["plane"], **PRECISIONS[opts["precision"]])
    except MemoryError:
        raise UserError("not enough memory to build the scene", file=recipe.where("scene.element_size"),
                        key="scene.element_size", value=scene_tab.get("element_size"),
                        allowed="a larger element size or a smaller scene") from None
    validity.check(recipe, system, model)
    opts["mean_stress_iterations"] = _mean_stress_iterations(recipe, system, opts)
    asked = opts["parallel"]
    choice = threads.resumed(threads_of) or threads.choose(opts["parallel"],
                                                           int(opts["threads"]), system.n)
    opts["parallel"], opts["parallel_reason"] = choice.parallel, choice.reason
    if choice.parallel:
        numba.set_num_threads(choice.threads)
    iopts = dict(dt=opts["dt"], dt_factor=opts["dt_factor"], damping=opts["damping"],
                 drag=opts["drag"], mean_stress_iterations=int(opts["mean_stress_iterations"]),
                 parallel=choice.parallel, source=recipe.source,
                 quiet_steps=bool(opts["quiet_steps"]))
    iopts.update(scene.integrator_options())
    integ = Integrator(system, model, **iopts)
    if choice.parallel and asked == "auto" and threads.resumed(threads_of) is None:
        choice = _earns_its_compile(choice, scene, integ, model)
        if not choice.parallel:
            opts["parallel"], opts["parallel_reason"] = False, choice.reason
            integ = Integrator(system, model, **{**iopts, "parallel": False})
    integ.thread_choice = choice
    return scene, integ, opts


def _earns_its_compile(choice, scene, integ, model):
    """threads.earns_its_compile for this run: its element-steps, and whether the parallel and
    serial kernels of its laws are in the disk cache."""
    from .progress import _expected_compile_s, kernel_is_compiled
    serial = model.kernel(parallel=False, **integ.kernel_options)
    work = float(integ.sys.n) * float(scene.total_steps(integ))
    return threads.earns_its_compile(choice, work, kernel_is_compiled(integ.kernel),
                                     _expected_compile_s("parallel"), _expected_compile_s("serial"),
                                     kernel_is_compiled(serial))


def run_recipe(recipe: Recipe | None, out_dir: str | Path, *, progress: bool = True,
               quiet: bool = False, resume: str | Path | None = None, force: bool = False,
               guard: bool = True) -> dict:
    """Run a recipe (or continue the run saved in the checkpoint ``resume``) into ``out_dir``.

    Returns the summary (also written to ``summary.json``); its ``status`` is "completed",
    "interrupted" (Ctrl-C or SIGTERM: stopped at the end of an output row) or "diverged" (the
    guard stopped a run whose state left the physical bounds, see :func:`divergence`; not
    raised, so that callers can record it).  ``force`` lets the run replace files in
    ``out_dir`` that no mcaframe run there created; ``guard=False`` turns the divergence guard
    off.  The folder is locked for the run (a second run into it is refused), marked running
    from the first moment, and every output path must lie inside it."""
    # SIGTERM before the run steps (reading, building, compiling) stops like Ctrl-C does then
    try:
        old_term = signal.signal(signal.SIGTERM, _term_as_interrupt)
    except ValueError:          # not the main thread
        old_term = None
    try:
        return _run_recipe(recipe, out_dir, progress=progress, quiet=quiet, resume=resume,
                           force=force, guard=guard)
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)


def _term_as_interrupt(signum, frame):
    raise KeyboardInterrupt("SIGTERM")



def _run_recipe(recipe, out_dir, *, progress, quiet, resume, force, guard) -> dict:
    out = Path(out_dir)
    t_start = time.perf_counter()
    ck_groups = ck_meta = None
    if resume is not None:
        from .recorders.checkpoint import read_checkpoint
        ck_groups, ck_meta = read_checkpoint(resume)
        if recipe is None:
            if "recipe" not in ck_meta:
                raise UserError("checkpoint holds no recipe", file=str(resume),
                                allowed="a checkpoint written by 'mcaframe run'")
            recipe = Recipe(ck_meta["recipe"], source=f"{resume} (recipe)")
        elif isinstance(ck_meta.get("recipe"), dict) and not force:
            _same_run(recipe, ck_meta["recipe"], resume)
    # everything that can be checked is checked before the output folder is touched: a
    # mistake leaves nothing behind (no empty --out)
    with _blame_overrides(recipe):
        est = check_size(recipe)
        scene, integ, opts = build(recipe, (ck_meta or {}).get("threads"))
        nsteps = scene.total_steps(integ)
        check_steps(recipe, scene, integ, nsteps, opts)
        every = int(opts["output_every"]) or scene.output_every(integ, nsteps)
        ck_rows = None
        if ck_groups is not None:
            integ.load_state(ck_groups, ck_meta["integrator"], source=str(resume))
            scene.load_state(ck_meta.get("scene", {}), integ)
            frames_from_groups(scene, ck_groups, ck_meta.get("scene_frames"))
            ck_rows = rows_from_groups(ck_groups)
        # the [outputs] table, parsed once and checked before the kernel compiles, so that a
        # mistake there is reported at once, not after a minute of compiling
        outputs = parse_outputs(recipe, dt=integ.dt, row_steps=every, nsteps=nsteps)
        folder = OutputFolder(out, force=force)
        folder.confine(outputs.names(), recipe.source)
    folder.open()                       # creates, locks, reads the previous run's manifest
    try:
        rows = resume_rows(ck_rows, ck_meta, resume, out, integ.step, force) \
            if ck_groups is not None else []
        folder.claim_outputs(outputs.names(), recipe.source)
        folder.start(resume=resume is not None,
                     checkpoint=outputs.checkpoint.path if outputs.checkpoint else None,
                     outputs=list(outputs.names().values()))
        writers = open_writers(outputs, out, recorder_run_info(recipe, integ), step=integ.step,
                               append=resume is not None, folder=folder, source=recipe.source)
    except BaseException:
        folder.abandon()
        raise
    try:
        # the final checkpoint of a run that completed (also one the scene ended early, e.g. a
        # separated specimen) has nothing left to step
        # (with a different recipe, e.g. a longer pass, the run is extended: it steps on)
        done = (bool(ck_meta) and ck_meta.get("run_status") == "completed"
                and json.dumps(ck_meta.get("recipe"), sort_keys=True, default=str)
                == json.dumps(recipe.resolved(), sort_keys=True, default=str))
        result = run_loop(recipe, scene, integ, nsteps, every, outputs, writers, rows, folder,
                          progress=progress, quiet=quiet, resume=resume, guard=guard, est=est,
                          done=done)
        summary = summarize(recipe, scene, integ, opts, nsteps, result, folder, resume=resume,
                            t_start=t_start, quiet=quiet, plots=outputs.plots)
        folder.finish(summary)
        return summary
    finally:
        folder.close()


# what a continued run may change besides its outputs and threads: how long it goes on
RESUME_MAY_CHANGE = ("strain", "sliding_distance", "max_opening", "settle_time")
# the [run] keys that make it another integration of the model
RESUME_RUN_KEYS = ("dt", "dt_factor", "damping", "drag", "mean_stress_iterations", "plane",
                   "precision")


def _same_run(recipe: Recipe, ck_recipe: dict, resume) -> None:
    """Refuse to continue a checkpoint with a recipe that makes it another run: another
    material, law, law parameter, time step or scene (its length may change: a longer pass
    extends the run).  Continued, it would report as one "completed" run a result whose first
    part was another material's.  (``--force`` continues it anyway.)"""
    def what(r):
        material = r.material()
        model = build_model(r.section("laws"), material, source=r.source)
        opts = r.run_options()
        stype = r.section("scene").get("type")
        cls = _scenes().get(stype) if isinstance(stype, str) else None
        scene = cls(r, material, model).p if cls is not None else {}
        out = {"scene.type": stype}
        out.update({f"material.{k}": v for k, v in material.items()})
        out.update({f"laws.{f}.{k}": v for f, d in model.describe().items() for k, v in d.items()})
        out.update({f"run.{k}": opts[k] for k in RESUME_RUN_KEYS})
        out.update({f"scene.{k}": v for k, v in scene.items() if k not in RESUME_MAY_CHANGE})
        return out
    try:
        old = what(Recipe(ck_recipe, source=f"{resume} (recipe)"))
    except Exception:            # noqa: BLE001 -- an old or foreign stored recipe: not compared
        return
    with _blame_overrides(recipe):
        new = what(recipe)
    for key in sorted(set(old) | set(new)):
        if old.get(key) != new.get(key):
            raise UserError("the recipe makes this another run than the checkpoint's (its "
                            f"value there: {old.get(key)!r}); a continued run keeps its scene, "
                            "material, laws and time step and may change only its length ("
                            + ", ".join(f"scene.{k}" for k in RESUME_MAY_CHANGE)
                            + "), outputs and threads", file=recipe.where(key), key=key,
                            value=new.get(key), allowed=f"{old.get(key)!r} as in {resume}, the "
                            "recipe of that run (or --resume alone), or --force to continue it "
                            "with this value")


def recorder_run_info(recipe: Recipe, integ) -> dict:
    """What every recording stores as its run metadata: the resolved recipe, the versions, the
    thickness, the density and the time step."""
    return {"recipe": recipe.resolved(),
            "versions": {"mcaframe": __version__, "plugins": plugin_versions()},
            "thickness": integ.sys.h, "density": float(integ.sys.MAT[0, L.MRHO]), "dt": integ.dt}
