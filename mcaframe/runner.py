"""Run a recipe: recipe -> scene -> model -> integrator -> recorders -> results.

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

import copy
import csv
import json
import math
import os
import shutil
import signal
import socket
import sys
import time
import uuid
from pathlib import Path

import numba
import numpy as np

from . import __version__
from . import layout as L
from . import threads, validity
from .errors import RunInterrupted, UserError
from .integrator import Integrator
from .progress import Progress, compile_kernel  # noqa: F401 (Progress: moved to progress.py)
from .model import build_model
from .recipe import Recipe
from .snapshot import Snapshot
from .registry import plugin_versions, recorders as _recorders, scenes as _scenes
from .system import System


def mean_stress_sweeps_needed(MAT) -> tuple[int, float]:
    """Sweeps of the mean-stress predictor-corrector (pass 3 of step.py) that a material table
    needs, and its stiffness ratio a = Km A / (2G).

    The corrector is a block-Jacobi sweep of dsm_i (1 + a) = kd b_i + (a/6) sum_j dsm_j (a full
    element, hexagonal packing).  For a mode whose neighbour sum is lambda dsm_i (lambda in
    [-3, 6]), u = 1 - lambda/6 in [0, 1.5], the predictor's relative error is a u and each sweep
    multiplies it by (1 - u) a / (1 + a).  As K/G grows (nu -> 1/2 in plane strain) a grows,
    the error of a fixed number of sweeps grows with it, and the unconverged mean stress makes
    the pair forces non-conservative: the energy balance of the tension recipe was -930 % at
    nu = 0.45 and -4e7 % at 0.49 with 2 sweeps (issue 18).  The sweeps needed are the fewest k
    + 1 with max_u a u |1 - u|^k (a / (1 + a))^k <= SWEEP_TOL (0.5; the default 2 sweeps give
    0.19 at nu = 0.28).  Plane stress has a <= 1 for every nu."""
    a = 0.0
    for row in np.atleast_2d(MAT):
        G = float(row[L.MG])
        if G > 0:
            ai = float(row[L.MKM]) * float(row[L.MA]) / (2.0 * G)
            if abs(ai) > abs(a):
                a = ai
    rho = abs(a / (1.0 + a))          # (a >= -1/3: K >= 0)
    for k in range(1, 100000):
        g = max((1.0 / (k + 1)) * (k / (k + 1.0)) ** k, 1.5 * 0.5 ** k)
        if abs(a) * g * rho ** k <= SWEEP_TOL:
            return k + 1, a
    return 100001, a


SWEEP_TOL = 0.5


def _nu_for_sweeps(n: int) -> float:
    """The largest plane-strain Poisson ratio that n sweeps converge for (bisection)."""
    lo, hi = 0.0, 0.5
    for _ in range(60):
        nu = 0.5 * (lo + hi)
        G, K = 1.0 / (2 * (1 + nu)), 1.0 / (3 * (1 - 2 * nu))
        row = np.zeros(len(L.M_FIELDS))
        row[L.MG], row[L.MKM], row[L.MA] = G, K, 1.0 - 2.0 * G / (3.0 * K)
        if mean_stress_sweeps_needed(row)[0] <= n:
            lo = nu
        else:
            hi = nu
    return lo


def _mean_stress_iterations(recipe: Recipe, system, opts: dict) -> int:
    """The sweeps a run uses: the recipe's, or (not given) at least what the material needs;
    refused where the material needs more than allowed, or the recipe asks for fewer."""
    from .recipe import RUN_KEYS
    p = RUN_KEYS["mean_stress_iterations"]
    need, a = mean_stress_sweeps_needed(system.MAT)
    n = int(opts["mean_stress_iterations"])
    given = "mean_stress_iterations" in recipe.section("run")
    nus = ", ".join(f"{float(r[L.MNU]):g}" for r in np.atleast_2d(system.MAT))
    kg = max(float(r[L.MKM]) / float(r[L.MG]) for r in np.atleast_2d(system.MAT) if r[L.MG] > 0)
    if need > p.hi:
        raise UserError(f"material too close to incompressible: K/G = {kg:.3g} (nu = {nus}) needs "
                        f"{need} mean-stress sweeps to converge, more than {int(p.hi)} (with too few "
                        "the energy balance diverges)", file=recipe.where("material.poisson_ratio"),
                        key="material.poisson_ratio", value=nus,
                        allowed=f"nu <= {_nu_for_sweeps(int(p.hi)):.4f} in plane strain, or "
                                "run.plane = \"stress\"")
    if not given:
        return max(n, need)
    if n < need and need > int(p.default):
        raise UserError(f"too few mean-stress sweeps for this material: K/G = {kg:.3g} (nu = {nus}) "
                        f"needs {need} for the predictor-corrector to converge; with fewer the "
                        "pair forces are not conservative and the run can blow up",
                        file=recipe.where("run.mean_stress_iterations"),
                        key="run.mean_stress_iterations", value=n,
                        allowed=f"an integer >= {need}, or leave the key out (chosen from K/G)")
    return n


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
    if stype not in available:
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
        system = System(sd, plane=opts["plane"],
                        dtype=np.float32 if opts["precision"] == "float32" else np.float64)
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
                 parallel=choice.parallel, source=recipe.source)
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
    serial = model.kernel(parallel=False, uniform=integ.uniform)
    work = float(integ.sys.n) * float(scene.total_steps(integ))
    return threads.earns_its_compile(choice, work, kernel_is_compiled(integ.kernel),
                                     _expected_compile_s("parallel"), _expected_compile_s("serial"),
                                     kernel_is_compiled(serial))


def _atomic_json(path: Path, data: dict):
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(data, f, indent=2, default=_jsonable)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _jsonable(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


# --- run statuses, exit codes and the guards ---------------------------------------------------
# the command line's exit code for each status a run can end with (docs: README "Commands")
STATUS_EXIT = {"completed": 0, "interrupted": 130, "diverged": 3}
# every summary carries its energy residual relative to the energy scale of the run (the larger
# of |W_ext| and the sum of the magnitudes of the stored, kinetic and dissipated energies); a
# summary whose residual exceeds WARN_RESIDUAL gets a warning, and a run whose residual exceeds
# DIVERGE_RESIDUAL at an output row is stopped as "diverged" (a sound run closes its balance to
# well under 1 %: 0.1-0.4 % in the shipped recipes; the blow-ups of issue 18 reached 1e5 %)
WARN_RESIDUAL = 0.02
DIVERGE_RESIDUAL = 0.5
# a bonded pair half whose strain leaves [-0.9, 2] (length below 10 % or above 300 % of its
# initial value) or an element faster than the P-wave speed is not a state of a solid
STRAIN_BOUNDS = (-0.9, 2.0)


def energy_check(en: dict) -> dict:
    """The energy residual of ``Integrator.energies()`` and its size relative to the run's
    energy scale."""
    res = float(en["balance_residual"])
    parts = ("kinetic", "elastic", "plastic_dissipation", "fracture_energy", "adhesion_work",
             "friction_dissipation", "contact_dissipation", "damping_dissipation",
             "adhesion_release")
    scale = max(abs(float(en["external_work"])), sum(abs(float(en[k])) for k in parts if k in en))
    rel = abs(res) / scale if scale > 0 and math.isfinite(scale) else (0.0 if res == 0 else math.inf)
    if not math.isfinite(res):
        rel = math.inf
    return {"residual_J": res, "scale_J": scale, "relative": rel,
            "warn_bound": WARN_RESIDUAL, "diverge_bound": DIVERGE_RESIDUAL}


def divergence(integ, en: dict | None = None) -> str | None:
    """Why the state has left the physical bounds, or None (checked at every output row)."""
    s = integ.sys
    E = s.E
    if not (np.isfinite(E[L.EX]).all() and np.isfinite(E[L.EY]).all()
            and np.isfinite(E[L.EVX]).all() and np.isfinite(E[L.EVY]).all()):
        return "the state became non-finite (NaN or inf positions or velocities)"
    en = integ.energies() if en is None else en
    chk = energy_check(en)
    if chk["relative"] > DIVERGE_RESIDUAL:
        return (f"the energy balance broke: residual {chk['residual_J']:.3e} J is "
                f"{100 * chk['relative']:.3g} % of the run's energy scale {chk['scale_J']:.3e} J "
                f"(bound {100 * DIVERGE_RESIDUAL:g} %)")
    free = s.EI[L.IBC] == 0
    if free.any():
        v2 = (E[L.EVX, free] ** 2 + E[L.EVY, free] ** 2).max()
        if v2 > integ.cp ** 2:
            return (f"an element moves at {math.sqrt(v2):.3e} m/s, faster than the P-wave speed "
                    f"{integ.cp:.3e} m/s")
    bonded = s.PI[L.QSTATE] == 1
    if bonded.any():
        lo = min(float(s.PF[L.PEA, bonded].min()), float(s.PF[L.PEB, bonded].min()))
        hi = max(float(s.PF[L.PEA, bonded].max()), float(s.PF[L.PEB, bonded].max()))
        if lo < STRAIN_BOUNDS[0] or hi > STRAIN_BOUNDS[1]:
            return (f"a bond's strain left [{STRAIN_BOUNDS[0]:g}, {STRAIN_BOUNDS[1]:g}] "
                    f"(min {lo:.3g}, max {hi:.3g})")
    return None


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
            _frames_from_groups(scene, ck_groups, ck_meta.get("scene_frames"))
            ck_rows = _rows_from_groups(ck_groups)
        # the [outputs] table is checked before the kernel compiles, so that a mistake there is
        # reported at once, not after a minute of compiling
        cad = Cadence(recipe, integ, every, out, nsteps)
        check_outputs_keys(recipe)
        folder = OutputFolder(out, force=force)
        folder.confine(_output_names(recipe), recipe.source)
    folder.open()                       # creates, locks, reads the previous run's manifest
    try:
        rows = _resume_rows(ck_rows, ck_meta, resume, out, integ.step, force) \
            if ck_groups is not None else []
        folder.claim_outputs(_output_names(recipe), recipe.source)
        folder.start(resume=resume is not None, recipe=recipe)
        recs = open_recorders(recipe, out, integ, append=resume is not None, folder=folder)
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
        return _run(recipe, scene, integ, opts, nsteps, every, cad, recs, rows, folder,
                    progress=progress, quiet=quiet, resume=resume, guard=guard, est=est,
                    t_start=t_start, done=done)
    finally:
        folder.close()


def _run(recipe, scene, integ, opts, nsteps, every, cad, recs, rows, folder, *, progress, quiet,
         resume, guard, est, t_start, done=False) -> dict:
    out = folder.path
    if not quiet:
        what = "continuing" if resume else "running"
        print(f"mcaframe {__version__}: {what} scene '{scene.name}', {integ.sys.n} elements, "
              f"{integ.sys.n_bonded()} bonds, dt = {integ.dt:.3e} s, {nsteps} steps"
              + (f" from step {integ.step}" if resume else "")
              + (f", about {est['bytes'] / 2 ** 20:.0f} MiB" if est else ""), file=sys.stderr)
    status = "completed"
    diverged = None
    phase = "compile"
    stop_sig = None

    def on_signal(signum, frame):
        # Ctrl-C or SIGTERM (what batch schedulers send before they kill): during the kernel
        # compile, stop at once; during the run, the first one stops it at the end of the
        # current output row (a few ms), so that the final checkpoint lies on the row grid and
        # a resumed run is the uninterrupted one; a second one interrupts at once
        nonlocal status, stop_sig
        name = "SIGTERM" if signum == signal.SIGTERM else "Ctrl-C"
        if phase == "compile" or stop_sig is not None:
            raise KeyboardInterrupt(name)
        stop_sig = name
        status = "interrupted"
        integ.request_stop = True
        print(f"interrupted ({name}): stopping at the end of this output row, then writing the "
              f"results ({name} again to stop at once)", file=sys.stderr)

    old_handlers = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            old_handlers[sig] = signal.signal(sig, on_signal)
        except ValueError:     # not the main thread: Ctrl-C stays KeyboardInterrupt
            pass

    def restore_signals():
        for sig, h in old_handlers.items():
            try:
                signal.signal(sig, h)
            except (ValueError, TypeError):
                pass
        old_handlers.clear()

    try:
        t_c = compile_kernel(integ, quiet)    # says so before a compile, and its time after
    except KeyboardInterrupt:
        restore_signals()
        _close_all(recs)
        folder.interrupted_before_start()
        raise RunInterrupted("interrupted during the kernel compile; nothing was computed"
                             + ("" if folder.created else f" (the folder {out} says so)")) from None
    except BaseException:
        restore_signals()
        _close_all(recs)
        folder.abandon()
        raise
    phase = "run"
    csv_path = out / "load_curve.csv"
    fcsv = open(csv_path, "w", newline="", encoding="utf-8")
    folder.add("load_curve.csv")
    writer = None
    prog = Progress(integ.sys.n, progress and not quiet, stops_early=scene.stops_early)
    t_run = time.perf_counter()
    step0 = integ.step

    def write_row(row):
        nonlocal writer
        if writer is None:
            writer = csv.DictWriter(fcsv, fieldnames=list(row))
            writer.writeheader()
        writer.writerow(row)

    for r in rows:
        write_row(r)
    fcsv.flush()

    def record(it, event, row):
        snap = it.snapshot(event=event, scalars=row)   # one copy of the state for all recorders
        for r in recs:
            r.write(snap)

    def observe(it):
        nonlocal status, diverged
        row = scene.observe(it)
        rows.append(row)
        write_row(row)
        fcsv.flush()
        if stop_sig is not None:
            it.request_stop = True      # (a signal between two kernel calls)
        if guard and diverged is None:
            # (the energies of the row when the scene wrote them all: not computed twice)
            en = {k[7:-2]: v for k, v in row.items() if k.startswith("energy_") and k.endswith("_J")}
            why = divergence(it, en if {"balance_residual", "external_work", "kinetic",
                                        "elastic"} <= set(en) else None)
            if why is not None:
                diverged = f"{why}, at step {it.step} (t = {it.t:.4e} s)"
                status = "diverged"
                it.request_stop = True
                print(f"diverged: {diverged}; stopping and writing the partial results",
                      file=sys.stderr)
                return
        scene.update_loading(it)
        if cad.frame_due(it):
            record(it, "cadence", row)
        if cad.checkpoint_due(it):
            write_run_checkpoint(cad.checkpoint_path, recipe, scene, integ, rows=rows,
                                 run_id=folder.run_id, status="running")
            folder.add(cad.checkpoint_rel)

    def on_break(it):
        if recs and cad.break_due(it):
            record(it, "bond_break", break_scalars(scene, it, rows[-1] if rows else {}))

    integ.on_break = on_break if (recs and cad.on_break) else None
    try:
        if not rows or resume is None:
            observe(integ)
        if status == "completed" and stop_sig is None and not done:
            integ.run(nsteps - integ.step, every=every, callback=observe,
                      progress=lambda d, t, e: prog(d, t, e))
        if stop_sig is not None:
            status = "interrupted"
    except KeyboardInterrupt:
        status = "interrupted"
        print("interrupted: writing the results computed so far", file=sys.stderr)
    except FloatingPointError as e:
        status = "diverged"
        diverged = f"{e}"
        print(f"diverged: {diverged}; writing the partial results", file=sys.stderr)
    finally:
        restore_signals()
        fcsv.close()
        if recs and rows:
            try:
                record(integ, "final", rows[-1])
            except Exception as e:
                print(f"warning: final frame: {e}", file=sys.stderr)
        _close_all(recs)        # a recorder failing to close must not lose the results
    if cad.checkpoint_path is not None and status != "diverged":
        # (a diverged state is not worth continuing: the last periodic checkpoint stays)
        write_run_checkpoint(cad.checkpoint_path, recipe, scene, integ, rows=rows,
                             run_id=folder.run_id, status=status)
        folder.add(cad.checkpoint_rel)
    wall = time.perf_counter() - t_run
    summary = {"scene": scene.name, "status": status}
    warnings: list[str] = []
    if diverged:
        summary["diverged"] = {"reason": diverged, "step": integ.step, "time_s": integ.t}
    if rows:
        try:
            summary.update(scene.summarize(integ, rows))
            sw = summary.pop("warnings", None)        # the scene's own notes come first
            if isinstance(sw, list):
                warnings[:0] = [str(w) for w in sw]
            elif sw:
                warnings.insert(0, str(sw))
        except Exception as e:
            if status == "completed":
                raise
            warnings.append(f"the scene's results could not be computed from the partial run ({e})")
        if status != "completed" and "regime" in summary:
            summary["regime_note"] = (f"from a run that ended '{status}' at step {integ.step} of "
                                      f"{nsteps}: the pass is not complete")
    summary["status"] = status
    summary["energy"] = integ.energies()
    chk = energy_check(summary["energy"])
    summary["energy_residual"] = chk
    if chk["relative"] > WARN_RESIDUAL:
        warnings.append(f"energy balance residual {chk['residual_J']:.3e} J is "
                        f"{100 * chk['relative']:.3g} % of the energy scale {chk['scale_J']:.3e} J, "
                        f"above the bound of {100 * WARN_RESIDUAL:g} %: the results are not reliable")
    done = integ.step - step0
    summary["run"] = {"steps": integ.step, "dt_s": integ.dt, "simulated_time_s": integ.t,
                      "elements": integ.sys.n, "bonds_initial": integ.sys.nbond0,
                      "wall_time_s": wall, "total_time_s": time.perf_counter() - t_start,
                      "element_steps_per_s": integ.sys.n * done / max(wall, 1e-9),
                      "threads": numba.get_num_threads() if opts["parallel"] else 1,
                      "parallel_reason": opts.get("parallel_reason"),
                      "compile_time_s": t_c,
                      "resumed_from": str(resume) if resume else None,
                      "run_id": folder.run_id,
                      "exit_code": STATUS_EXIT.get(status, 1)}
    summary["laws"] = integ.model.describe()
    summary["versions"] = {"mcaframe": __version__, "plugins": plugin_versions()}
    summary["recipe"] = recipe.resolved()
    # every value the run used, defaults included, in SI (the recipe above holds only what it
    # says; the laws' values are under "laws")
    summary["resolved"] = {"scene": {"type": scene.name, **scene.p}, "material": dict(scene.material),
                           "run": dict(opts)}
    summary["recipe_source"] = recipe.source
    summary["overrides"] = recipe.overrides
    summary["warnings"] = warnings
    if rows:
        try:
            summary["plots"] = folder.plots(lambda d: scene.plot(rows, summary, d), warnings)
        except Exception as e:
            summary["plots"] = []
            print(f"warning: plotting failed: {e}", file=sys.stderr)
    for w in warnings:
        if not quiet:
            print(f"warning: {w}", file=sys.stderr)
    folder.finish(summary)
    return summary


def break_scalars(scene, integ, last_row: dict) -> dict:
    """The scalars of a bond-break frame: the last output row's, with what changes between rows
    brought to the break's step (step, time, broken bonds, energies, and a scene's sliding
    distance or other time-like values when the scene can give them without side effects)."""
    row = dict(last_row)
    row["step"] = integ.step
    if "time_s" in row or not last_row:
        row["time_s"] = integ.t
    if "broken_bonds" in row or not last_row:
        row["broken_bonds"] = int(integ.acc[L.ABROKEN])
    if any(k.startswith("energy_") for k in row):
        for k, v in integ.energies().items():
            if f"energy_{k}_J" in row:
                row[f"energy_{k}_J"] = v
    sl = getattr(scene, "_sliding", None)
    if "sliding_m" in row and callable(sl):
        try:
            row["sliding_m"] = float(sl(integ))
        except Exception:
            pass
    if last_row:
        row["row_step"] = last_row.get("step")     # the step the scene's other values are of
    return row


# --- the output folder: confinement, lock, manifest ----------------------------------------
MANIFEST = ".mcaframe-run.json"   # who runs (ran) here, its status and the files it created
LOCK = ".mcaframe.lock"           # held (filelock) for the whole run


def _inside(root: Path, p: Path) -> bool:
    try:
        p.relative_to(root)
        return True
    except ValueError:
        return False


class OutputFolder:
    """The ``--out`` folder of one run.

    * every output path must resolve (symlinks followed) to a place inside it;
    * it is locked for the run: a second run into it is refused, naming the holder;
    * from its first moment the run marks it running (``summary.json`` with status "running",
      and the manifest ``.mcaframe-run.json``), and the results of an earlier run there (the
      files its manifest lists) are removed, so that no stale result reads as this run's;
    * a file at an output path that no mcaframe run there created is not replaced, unless
      ``force``.
    """

    def __init__(self, path, force: bool = False):
        self.path = Path(path)
        self.force = bool(force)
        self.created = False
        self.run_id = uuid.uuid4().hex[:16]
        self.files: list[str] = []
        self.prev: dict | None = None
        self.legacy: set[str] = set()
        self._lock = None
        self._started = False
        self._dirs: list[Path] = []

    # -- before anything is written ----------------------------------------------------------
    def confine(self, names: dict[str, str], source: str) -> None:
        root = self.path.resolve()
        seen: dict[Path, str] = {(root / MANIFEST): MANIFEST, (root / LOCK): LOCK}
        for key, rel in names.items():
            p = Path(rel)
            r = (root / p).resolve()
            if r in seen and key.startswith("outputs."):
                raise UserError(f"two outputs in one file: this path is also '{seen[r]}'",
                                file=source, key=key, value=rel,
                                allowed="a file name of its own for every output")
            seen[r] = key
            bad = p.is_absolute() or not _inside(root, (root / p).resolve())
            if bad or (root / p).resolve() == root:
                if key.startswith("outputs."):
                    raise UserError("output path outside the output folder", file=source, key=key,
                                    value=rel, allowed="a relative path inside --out (no '..', no "
                                    "absolute path, no symbolic link that leads out)")
                raise UserError(f"'{rel}' in the output folder is a link that leads outside it",
                                key="--out", value=str(self.path),
                                allowed="a folder whose output files are not links to elsewhere")

    def open(self) -> None:
        if self.path.exists() and not self.path.is_dir():
            raise UserError("cannot use the output folder (it is a file)", key="--out",
                            value=str(self.path), allowed="a folder that exists or can be created")
        created = not self.path.exists()
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise UserError(f"cannot use the output folder ({e.strerror})", key="--out",
                            value=str(self.path),
                            allowed="a folder that exists or can be created, not a file") from None
        self.created = created
        from filelock import FileLock, Timeout
        lk = FileLock(str(self.path / LOCK), timeout=0)
        try:
            lk.acquire()
        except Timeout:
            raise UserError(f"the output folder is in use by another run ({self._holder()})",
                            key="--out", value=str(self.path),
                            allowed="a folder no other run is writing to: wait for that run to "
                                    "end, or choose another --out") from None
        except OSError as e:
            self._rm_created()
            raise UserError(f"cannot lock the output folder ({e.strerror or e})", key="--out",
                            value=str(self.path), allowed="a writable folder") from None
        self._lock = lk
        self.prev = self._read_manifest()
        if self.prev is None:
            # a folder of a run from before the manifest: its summary names mcaframe
            try:
                old = json.loads((self.path / "summary.json").read_text(encoding="utf-8"))
                if isinstance(old, dict) and "mcaframe" in (old.get("versions") or {}):
                    self.legacy = {"summary.json", "load_curve.csv"}
                    self.legacy |= {Path(p).name for p in old.get("plots") or []}
                    rec = old.get("recipe", {}).get("outputs", {})
                    self.legacy |= {v for v in rec.values() if isinstance(v, str)}
            except (OSError, ValueError, AttributeError):
                pass

    def _holder(self) -> str:
        m = self._read_manifest()
        if not m or m.get("status") != "running":
            return "holder unknown: it has just started"
        return (f"pid {m.get('pid')} on {m.get('host')}, since {m.get('started')}: "
                f"{m.get('command')}")

    def _read_manifest(self) -> dict | None:
        try:
            m = json.loads((self.path / MANIFEST).read_text(encoding="utf-8"))
            return m if isinstance(m, dict) else None
        except (OSError, ValueError):
            return None

    def ours(self, rel: str) -> bool:
        rel = Path(rel).as_posix()
        prev = set(self.prev.get("files", [])) if self.prev else set()
        return rel in prev or rel in self.legacy or rel in self.files

    def claim_outputs(self, names: dict[str, str], source: str) -> None:
        for key, rel in names.items():
            p = self.path / rel
            if (p.exists() or p.is_symlink()) and not self.ours(rel) and not self.force:
                raise UserError(f"would overwrite '{rel}', which no mcaframe run in this folder "
                                "created", file=source if key.startswith("outputs.") else None,
                                key=key if key.startswith("outputs.") else "--out",
                                value=str(p), allowed="another --out, another file name, or "
                                "--force to replace it")

    # -- the run -------------------------------------------------------------------------------
    def start(self, *, resume: bool, recipe) -> None:
        prev = [f for f in (self.prev or {}).get("files", []) if isinstance(f, str)]
        prev += sorted(self.legacy)
        if resume:
            # a continued run takes over the files of the run it continues
            self.files = [f for f in dict.fromkeys(prev) if (self.path / f).exists()]
        self._started = True
        self._write_manifest("running")
        _atomic_json(self.path / "summary.json",
                     {"status": "running", "run_id": self.run_id, "pid": os.getpid(),
                      "host": socket.gethostname(), "started": _now(),
                      "note": "this run has not finished: the results are not written yet "
                              "(a run that ended without writing them crashed or was killed)"})
        self.add("summary.json")
        if not resume:
            for f in dict.fromkeys(prev):
                if f in ("summary.json",):
                    continue
                p = self.path / f
                if _inside(self.path.resolve(), p.resolve()) and (p.is_file() or p.is_symlink()):
                    try:
                        p.unlink()
                    except OSError:
                        pass
        self._remove_stray_tmp(recipe)

    def _remove_stray_tmp(self, recipe) -> None:
        # temporary files of an earlier run that was killed while writing (the checkpoint's
        # '.NAME.*.tmp', the summary's 'summary.json.tmp'); nothing else reads them
        try:
            ck = recipe.section("outputs").get("checkpoint") if recipe is not None else None
        except UserError:
            ck = None
        pats = [(self.path, "summary.json.tmp")]
        if isinstance(ck, str) and ck:
            cp = self.path / ck
            pats.append((cp.parent, f".{cp.name}.*.tmp"))
        for folder, pat in pats:
            try:
                for p in folder.glob(pat):
                    if p.is_file():
                        p.unlink()
            except OSError:
                pass

    def add(self, rel) -> None:
        if rel is None:
            return
        rel = Path(rel).as_posix()
        if rel not in self.files:
            self.files.append(rel)
            if self._started:
                self._write_manifest("running")

    def _write_manifest(self, status: str, **extra) -> None:
        m = {"run_id": self.run_id, "status": status, "pid": os.getpid(),
             "host": socket.gethostname(), "started": getattr(self, "_t0", None) or _now(),
             "command": " ".join(sys.argv) or "python", "files": list(self.files), **extra}
        self._t0 = m["started"]
        _atomic_json(self.path / MANIFEST, m)

    def plots(self, make, warnings: list) -> list[str]:
        """Let the scene write its plots into a private folder, then move them in, without
        replacing a file that no mcaframe run here created (unless ``force``)."""
        tmp = self.path / f".plots-{self.run_id}.tmp"
        tmp.mkdir(exist_ok=True)
        try:
            make(tmp)
            out = []
            for f in sorted(tmp.iterdir()):
                if not f.is_file():
                    continue
                dest = self.path / f.name
                if (dest.exists() or dest.is_symlink()) and not self.ours(f.name) and not self.force:
                    alt = self.path / f"{f.stem}.{self.run_id[:8]}{f.suffix}"
                    warnings.append(f"the plot '{f.name}' was written as '{alt.name}': a file "
                                    "of that name that no mcaframe run here created is in the "
                                    "folder (--force replaces it)")
                    dest = alt
                os.replace(f, dest)
                self.add(dest.name)
                out.append(str(dest))
            return out
        finally:
            shutil.rmtree(tmp, ignore_errors=True)

    def finish(self, summary: dict) -> None:
        _atomic_json(self.path / "summary.json", summary)
        self._write_manifest(summary.get("status", "?"), finished=_now())

    def interrupted_before_start(self) -> None:
        if self.created:
            self.abandon()
            return
        _atomic_json(self.path / "summary.json",
                     {"status": "interrupted", "run_id": self.run_id,
                      "note": "interrupted during the kernel compile, before the first step: "
                              "nothing was computed"})
        self._write_manifest("interrupted", finished=_now())

    def abandon(self) -> None:
        """The run failed before it started stepping: a folder this run created is removed
        again; a folder that existed says the run failed (no stale result is left)."""
        if self.created:
            for f in [*self.files, MANIFEST]:
                try:
                    (self.path / f).unlink()
                except OSError:
                    pass
            self._rm_created()
        elif self._started:
            try:
                _atomic_json(self.path / "summary.json",
                             {"status": "failed", "run_id": self.run_id,
                              "note": "the run stopped with an error before its first step"})
                self._write_manifest("failed", finished=_now())
            except OSError:
                pass

    def _rm_created(self) -> None:
        self.close()
        try:
            (self.path / LOCK).unlink()
        except OSError:
            pass
        # empty sub-folders the recorders made, then the folder itself
        for d in sorted((p for p in self.path.rglob("*") if p.is_dir()), key=lambda p: -len(p.parts)):
            try:
                d.rmdir()
            except OSError:
                pass
        try:
            self.path.rmdir()
        except OSError:
            pass

    def close(self) -> None:
        if self._lock is not None:
            try:
                self._lock.release()
            except Exception:
                pass
            self._lock = None


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


def _output_names(recipe: Recipe) -> dict[str, str]:
    """Every file a run writes, by the key that names it (the fixed ones by their name)."""
    names = {"summary.json": "summary.json", "load_curve.csv": "load_curve.csv"}
    tab = recipe.section("outputs")
    for k in list(_recorders()) + ["checkpoint"]:
        v = tab.get(k)
        if isinstance(v, str) and v:
            names[f"outputs.{k}"] = v
    return names


# --- size and length checks before anything is allocated -------------------------------------
# peak bytes per element of a run (state arrays, pair table, neighbour lists, build
# temporaries): 4661 measured with tracemalloc over the build, the compile call and 50 steps of
# the asperity scene at d = 10 um (18270 elements; 731 of them are the state arrays); the
# estimate doubles it for the allocator and what tracemalloc does not see
BYTES_PER_ELEMENT = 4700
# the rate the length check converts element-steps to a duration with (the main job's warm rate)
RATE_ELEMENT_STEPS = 1.6e7


def _free_memory() -> float | None:
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    return None


def estimate_elements(recipe: Recipe) -> int | None:
    """The element count of a recipe's scene, estimated from builds at coarser element sizes
    (2^m d, m = 6 down to 1; the finest two neighbouring sizes that build): scenes sized by a
    count, like
    the tension specimen, give the same count at every size, those sized by a geometry grow as
    d^-2.  Nothing of the real size is allocated.  None where no two coarse builds succeed."""
    from .scenes import ELEMENT_SIZE
    stype = recipe.section("scene").get("type")
    cls = _scenes().get(stype)
    if cls is None:
        return None
    try:
        d = recipe.quantity("scene", ELEMENT_SIZE)
        material = recipe.material()
        model = build_model(recipe.section("laws"), material, source=recipe.source)
    except Exception:
        return None
    got: dict[int, int] = {}
    for k in (64, 32, 16, 8, 4, 2):
        data = copy.deepcopy(recipe.data)
        data["scene"]["element_size"] = d * k
        try:
            n = len(cls(Recipe(data, recipe.source), material, model).build().x)
        except Exception:
            continue
        if n > 0:
            got[k] = n
        if n > 50000:           # fine enough (and the finer builds would cost)
            break
    pairs = [k for k in got if 2 * k in got]
    if not pairs:
        return None
    k = min(pairs)              # the finest pair: the coarse builds resolve the geometry worst
    expo = min(max(math.log2(got[k] / got[2 * k]), 0.0), 2.0)
    return int(math.ceil(got[k] * float(k) ** expo))


def check_size(recipe: Recipe) -> dict | None:
    """Refuse, before building it, a scene whose memory estimate exceeds the free memory or
    ``run.max_memory``.  Returns the estimate."""
    n = estimate_elements(recipe)
    if n is None:
        return None
    need = 2.0 * BYTES_PER_ELEMENT * n
    limit_mem = recipe.run_options().get("max_memory")
    free = _free_memory()
    est = {"elements": n, "bytes": need, "free_bytes": free}
    gib = 2.0 ** 30
    if limit_mem is not None and need > limit_mem:
        raise UserError(f"the scene needs about {need / gib:.3g} GiB (about {n:.3g} elements), more "
                        f"than run.max_memory = {limit_mem / gib:.3g} GiB",
                        file=recipe.where("run.max_memory"), key="run.max_memory", value=limit_mem,
                        allowed=f">= {need:.3g} bytes, or a larger scene.element_size")
    if free is not None and need > free:
        raise UserError(f"the scene needs about {need / gib:.3g} GiB (about {n:.3g} elements), more "
                        f"than the {free / gib:.3g} GiB of free memory",
                        file=recipe.where("scene.element_size"), key="scene.element_size",
                        value=recipe.section("scene").get("element_size"),
                        allowed="a larger element size or a smaller scene")
    return est


def check_steps(recipe: Recipe, scene, integ, nsteps: int, opts: dict) -> None:
    """Refuse a run whose length (element-steps) exceeds ``run.max_element_steps`` (default
    1e12, about 17 h at the main job's rate): a modulus of 1e30 Pa makes the time step so small
    that no output row, and no progress line, would ever come."""
    es = float(integ.sys.n) * float(max(nsteps - integ.step, 0))
    lim = opts.get("max_element_steps") or 1e12
    if es > lim:
        h = es / RATE_ELEMENT_STEPS / 3600.0
        raise UserError(f"the run is too long: {nsteps:.3g} steps of {integ.sys.n} elements = "
                        f"{es:.3g} element-steps, about {h:.3g} h at {RATE_ELEMENT_STEPS:.2g} "
                        f"element-steps/s (dt = {integ.dt:.3e} s from c_p = {integ.cp:.3e} m/s)",
                        file=recipe.where("run.max_element_steps"), key="run.max_element_steps",
                        value=lim, allowed=f">= {es:.3g} to run it anyway, or a material, scene "
                        "or time step that needs fewer steps")


def _frames_to_groups(scene) -> tuple[dict, list]:
    """The snapshots a scene keeps for its pictures (``scene.frames``: label -> Snapshot, e.g.
    the asperity scene's "start" and "mid-pass"), as checkpoint groups: a continued run draws
    them as the uninterrupted run does, not the resume state under both labels."""
    frames = getattr(scene, "frames", None)
    groups, meta = {}, []
    if not isinstance(frames, dict):
        return groups, meta
    for k, (label, snap) in enumerate(frames.items()):
        if not isinstance(snap, Snapshot) or label == "end":
            continue
        g = {}
        for part, d in (("e", snap.elements), ("p", snap.pairs)):
            for name, arr in d.items():
                a = np.asarray(arr)
                if a.dtype.kind in "biuf" and "/" not in name:
                    g[f"{part}.{name}"] = a.astype(np.int8) if a.dtype.kind == "b" else a
        gname = f"scene_frame_{k}"
        groups[gname] = g
        meta.append({"label": label, "group": gname, "step": int(snap.step), "time": float(snap.time),
                     "box": [float(b) for b in snap.box], "event": snap.event})
    return groups, meta


def _frames_from_groups(scene, groups: dict, meta) -> None:
    if not meta or not isinstance(getattr(scene, "frames", None), dict):
        return
    for m in meta:
        g = groups.get(m.get("group"))
        if not g:
            continue
        el = {k[2:]: v for k, v in g.items() if k.startswith("e.")}
        pr = {k[2:]: v for k, v in g.items() if k.startswith("p.")}
        scene.frames[m["label"]] = Snapshot(step=int(m["step"]), time=float(m["time"]), elements=el,
                                            pairs=pr, box=tuple(m.get("box", (0.0, 0.0))),
                                            event=m.get("event", "cadence"))


def _rows_from_groups(groups: dict) -> list[dict] | None:
    """The load-curve rows a checkpoint carries (None for a checkpoint written without them)."""
    g = groups.get("load_curve")
    if not g:
        return None
    cols = list(g)
    n = len(g[cols[0]])
    rows = []
    for k in range(n):
        rows.append({c: (int(g[c][k]) if g[c].dtype.kind in "iu" else float(g[c][k])) for c in cols})
    return rows


def _rows_to_group(rows: list[dict]) -> dict | None:
    if not rows:
        return None
    cols = list(rows[0])
    out = {}
    for c in cols:
        vals = [r.get(c) for r in rows]
        if "/" in c or not c or any(isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating))
                                    for v in vals):
            return None        # (rows that are not plain numbers: the CSV beside it is used)
        ints = all(isinstance(v, (int, np.integer)) for v in vals)
        out[c] = np.asarray(vals, np.int64 if ints else np.float64)
    return out


def _same(a, b) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        fa, fb = float(a), float(b)
        return fa == fb or (math.isnan(fa) and math.isnan(fb))
    return a == b


def _resume_rows(ck_rows, ck_meta, resume, out: Path, step: int, force: bool) -> list[dict]:
    """The load-curve rows up to the checkpoint's step, for a continued run.

    The checkpoint carries its own rows, so a run continued into any folder has the whole load
    curve.  A load curve already in ``--out`` must be the one the checkpoint belongs to (same
    rows up to its step): a checkpoint of another run is refused, since continuing it would mix
    the two runs' rows (unless ``force``)."""
    here = out / "load_curve.csv"
    csv_rows = _read_rows(here, step) if here.is_file() else []
    if ck_rows is not None:
        if csv_rows and not force:
            bad = None
            if len(csv_rows) != len(ck_rows):
                bad = f"{len(csv_rows)} rows up to step {step} there, {len(ck_rows)} in the checkpoint"
            else:
                for a, b in zip(csv_rows, ck_rows):
                    if set(a) != set(b) or not all(_same(a[k], b[k]) for k in a):
                        bad = f"the row of step {b.get('step')} differs"
                        break
            if bad:
                raise UserError(f"the checkpoint does not belong to the load curve in the output "
                                f"folder ({bad}): it is another run's", file=str(resume),
                                key="--out", value=str(out),
                                allowed="the checkpoint of the run in this folder, or a new --out "
                                        "(--force continues it here and rewrites the load curve)")
        return ck_rows
    # a checkpoint written without rows: the load curve in --out, else the one beside it
    src = here if here.is_file() else Path(resume).parent / "load_curve.csv"
    rows = _read_rows(src, step) if src.is_file() else []
    if rows and rows[-1].get("step") != step and not force:
        raise UserError(f"the checkpoint (step {step}) does not belong to the load curve "
                        f"{src} (its last row up to that step is step {rows[-1].get('step')})",
                        file=str(resume), allowed="the checkpoint of the run whose rows are beside it")
    return rows


def _read_rows(path: Path, upto_step: int) -> list[dict]:
    """Rows of an earlier load_curve.csv up to ``upto_step`` (for a resumed run)."""
    if not path.is_file():
        return []
    out = []
    with open(path, newline="", encoding="utf-8") as f:
        for r in csv.DictReader(f):
            try:
                # whole numbers (step, counts) stay integers, as the uninterrupted run wrote them
                row = {k: int(v) if v.lstrip("-").isdigit() else float(v) for k, v in r.items()}
            except (TypeError, ValueError, AttributeError):
                continue
            if row.get("step", 0) <= upto_step:
                out.append(row)
    return out


def write_run_checkpoint(path: Path, recipe: Recipe, scene, integ, *, rows: list | None = None,
                         run_id: str | None = None, status: str | None = None) -> None:
    """Write the run's checkpoint; with ``rows``, the load-curve rows so far go with it (group
    ``load_curve``), so that a run continued from it into any folder has its whole load curve,
    and a resume can check that the rows beside a checkpoint are its own."""
    from .recorders.checkpoint import write_checkpoint
    groups, meta = integ.state()
    g = _rows_to_group(rows) if rows else None
    if g is not None:
        groups["load_curve"] = g
    extra = {"run_id": run_id} if run_id else {}
    choice = getattr(integ, "thread_choice", None)
    if choice is not None:
        extra["threads"] = {"parallel": choice.parallel, "threads": choice.threads}
    if status:
        extra["run_status"] = status      # "running" (periodic), or how the run ended (final)
    fg, fmeta = _frames_to_groups(scene)
    if fmeta:
        groups.update(fg)
        extra["scene_frames"] = fmeta
    write_checkpoint(path, groups, {"integrator": meta, "recipe": recipe.resolved(),
                                    "scene": scene.state(), "mcaframe": __version__, **extra})


class Cadence:
    """When to write recording frames and checkpoints (``[outputs]`` keys).

    * ``every`` (steps) or ``every_time`` (simulated time): frames at that cadence, rounded to
      whole load-curve rows (default: every 2nd row, about 150 a run);
    * ``on_break`` (default true): an extra frame when bonds break, at most one per
      ``break_min_steps`` (default 200) steps;
    * ``checkpoint_every`` (steps, default: a tenth of the run): HDF5 checkpoints at row
      boundaries, plus one at the end.
    """

    def __init__(self, recipe: Recipe, integ, every_rows_steps: int, out: Path, nsteps: int):
        tab = recipe.section("outputs")
        self.row = every_rows_steps
        src = recipe.source
        ev = tab.get("every")
        et = tab.get("every_time")
        if ev is not None and et is not None:
            raise UserError("give either every or every_time", file=src, key="outputs.every_time",
                            value=et, allowed="one of outputs.every (steps), outputs.every_time")
        if et is not None:
            from .units import to_si
            ev = max(1, int(round(to_si(et, "s", source=src, key="outputs.every_time") / integ.dt)))
        if ev is not None and (isinstance(ev, bool) or not isinstance(ev, int) or ev < 1):
            raise UserError("must be a whole number of steps >= 1", file=src, key="outputs.every",
                            value=ev, allowed="an integer >= 1")
        # default: a frame every 2nd load-curve row (about 150 a run): < 10 % of the run time
        if et is not None and (isinstance(et, bool) or not isinstance(et, (int, float, str))):
            raise UserError("expected a time", file=src, key="outputs.every_time", value=et,
                            allowed="a number of seconds or a string like '1 us'")
        self.every_rows = max(1, int(round(ev / every_rows_steps))) if ev else 2
        ob = tab.get("on_break", True)
        if not isinstance(ob, bool):
            raise UserError("must be true or false", file=src, key="outputs.on_break", value=ob,
                            allowed="true, false")
        self.on_break = ob
        bm = tab.get("break_min_steps", 200)
        if isinstance(bm, bool) or not isinstance(bm, int) or bm < 0:
            raise UserError("must be a whole number of steps >= 0", file=src,
                            key="outputs.break_min_steps", value=bm, allowed="an integer >= 0")
        self.break_min = bm
        self.last_break = -10 ** 12
        self.nrow = 0
        ce = tab.get("checkpoint_every")
        if ce is not None and (isinstance(ce, bool) or not isinstance(ce, int) or ce < 1):
            raise UserError("must be a whole number of steps >= 1", file=src,
                            key="outputs.checkpoint_every", value=ce, allowed="an integer >= 1")
        ck = tab.get("checkpoint")
        self.checkpoint_path = None
        self.checkpoint_rel = None
        self.ck_row = None
        if ck is not None:
            if not isinstance(ck, str) or not ck:
                raise UserError("must be a file name", file=src, key="outputs.checkpoint", value=ck,
                                allowed="a path relative to --out, e.g. 'checkpoint.h5'")
            self.checkpoint_path = out / ck
            self.checkpoint_rel = ck
            steps = ce or max(self.row, nsteps // 10)
            self.ck_row = max(1, int(round(steps / self.row)))

    def frame_due(self, integ) -> bool:
        due = self.nrow % self.every_rows == 0
        self.nrow += 1
        return due

    def checkpoint_due(self, integ) -> bool:
        return self.ck_row is not None and self.nrow > 1 and (self.nrow - 1) % self.ck_row == 0

    def break_due(self, integ) -> bool:
        if integ.step - self.last_break >= self.break_min:
            self.last_break = integ.step
            return True
        return False


CADENCE_KEYS = ("every", "every_time", "on_break", "break_min_steps", "checkpoint",
                "checkpoint_every")


def _close_all(recs) -> None:
    for r in recs:
        try:
            r.close()
        except Exception as e:  # closing must not hide the results or the error that got us here
            print(f"warning: closing recorder {type(r).__name__}: {e}", file=sys.stderr)


def check_outputs_keys(recipe: Recipe) -> None:
    """An unknown ``[outputs]`` key is refused (recorders declare their options)."""
    tab = dict(recipe.section("outputs"))
    avail = _recorders()
    declared = [cls.options for cls in avail.values()]
    if tab and all(o is not None for o in declared):
        known = set(avail) | set(CADENCE_KEYS) | {k for o in declared for k in o}
        unknown = sorted(set(tab) - known)
        if unknown:
            raise UserError("unknown outputs key", file=recipe.where(f"outputs.{unknown[0]}"),
                            key=f"outputs.{unknown[0]}", value=tab[unknown[0]],
                            allowed=", ".join(sorted(known)))


def open_recorders(recipe: Recipe, out: Path, integ, append: bool = False,
                   folder: "OutputFolder | None" = None) -> list:
    tab = dict(recipe.section("outputs"))
    if not tab:
        return []
    avail = _recorders()
    check_outputs_keys(recipe)
    recs = []
    opts = {k: v for k, v in tab.items() if k not in avail}
    run_info = {"recipe": recipe.resolved(), "versions": {"mcaframe": __version__,
                                                          "plugins": plugin_versions()},
                "thickness": integ.sys.h, "density": float(integ.sys.MAT[0, L.MRHO]), "dt": integ.dt}
    for name, cls in avail.items():
        if name in tab:
            path = tab[name]
            if not isinstance(path, str) or not path:
                raise UserError("must be a file name", file=recipe.source, key=f"outputs.{name}",
                                value=path, allowed="a path relative to --out, e.g. 'run.mcap'")
            target = out / path
            if append and target.exists():
                # a resumed run writes a new recording beside the first one
                target = target.with_name(target.stem + f"_from{integ.step}" + target.suffix)
                rel = Path(path).parent / target.name
                if folder is not None:
                    folder.confine({f"outputs.{name}": str(rel)}, recipe.source)
                    folder.claim_outputs({f"outputs.{name}": str(rel)}, recipe.source)
            try:
                target.parent.mkdir(parents=True, exist_ok=True)
                recs.append(cls(target, opts, run_info))
                if folder is not None:
                    folder.add(target.relative_to(out))
            except BaseException as e:
                # a wrong option of this recorder: the ones already opened are closed and their
                # (still empty) files removed, so that no half-made recording is left behind
                _close_all(recs)
                for r in recs:
                    p = getattr(r, "path", None)
                    if p is not None and not append:
                        Path(p).unlink(missing_ok=True)
                if isinstance(e, OSError):
                    raise UserError(f"cannot write the recording ({e.strerror})", file=recipe.source,
                                    key=f"outputs.{name}", value=path,
                                    allowed="a writable path relative to --out") from None
                raise
    return recs
