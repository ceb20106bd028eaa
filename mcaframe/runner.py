"""Run a recipe: recipe -> scene -> model -> integrator -> recorders -> results.

Writes into the output folder:

* ``summary.json``  -- the scene's results, the energy balance and the resolved recipe;
* ``load_curve.csv`` -- one row per output interval (forces, strains, energies);
* PNG plots made by the scene.

Results already computed are never lost: the CSV is appended row by row and flushed, and
``summary.json`` is written atomically (temporary file + rename), also after an interruption.
"""
from __future__ import annotations

import csv
import json
import math
import os
import signal
import sys
import time
from pathlib import Path

import numba
import numpy as np

from . import __version__
from . import layout as L
from .errors import UserError
from .integrator import Integrator
from .progress import Progress, compile_kernel  # noqa: F401 (Progress: moved to progress.py)
from .model import build_model
from .recipe import Recipe
from .registry import plugin_versions, recorders as _recorders, scenes as _scenes
from .system import System


def build(recipe: Recipe):
    """Resolve a recipe into (scene, integrator, run options) without running anything."""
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
    sd = scene.build()
    system = System(sd, plane=opts["plane"],
                    dtype=np.float32 if opts["precision"] == "float32" else np.float64)
    if opts["threads"]:
        numba.set_num_threads(max(1, min(int(opts["threads"]), numba.config.NUMBA_NUM_THREADS)))
    iopts = dict(dt=opts["dt"], dt_factor=opts["dt_factor"], damping=opts["damping"],
                 drag=opts["drag"], mean_stress_iterations=int(opts["mean_stress_iterations"]),
                 parallel=bool(opts["parallel"]), source=recipe.source)
    iopts.update(scene.integrator_options())
    integ = Integrator(system, model, **iopts)
    return scene, integ, opts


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


def run_recipe(recipe: Recipe | None, out_dir: str | Path, *, progress: bool = True,
               quiet: bool = False, resume: str | Path | None = None) -> dict:
    """Run a recipe (or continue the run saved in the checkpoint ``resume``)."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"cannot use the output folder ({e.strerror})", key="--out", value=str(out),
                        allowed="a folder that exists or can be created, not a file") from None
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
    scene, integ, opts = build(recipe)
    nsteps = scene.total_steps(integ)
    every = int(opts["output_every"]) or scene.output_every(integ, nsteps)
    rows: list[dict] = []
    if ck_groups is not None:
        integ.load_state(ck_groups, ck_meta["integrator"], source=str(resume))
        scene.load_state(ck_meta.get("scene", {}), integ)
        rows = _read_rows(out / "load_curve.csv", integ.step)
    # the [outputs] table is checked (and the recordings opened) before the kernel compiles,
    # so that a mistake there is reported at once, not after a minute of compiling
    cad = Cadence(recipe, integ, every, out, nsteps)
    recs = open_recorders(recipe, out, integ, append=resume is not None)
    if not quiet:
        what = "continuing" if resume else "running"
        print(f"mcaframe {__version__}: {what} scene '{scene.name}', {integ.sys.n} elements, "
              f"{integ.sys.n_bonded()} bonds, dt = {integ.dt:.3e} s, {nsteps} steps"
              + (f" from step {integ.step}" if resume else ""), file=sys.stderr)
    try:
        t_c = compile_kernel(integ, quiet)    # says so before a compile, and its time after
    except BaseException:
        _close_all(recs)
        raise
    csv_path = out / "load_curve.csv"
    fcsv = open(csv_path, "w", newline="", encoding="utf-8")
    writer = None
    prog = Progress(integ.sys.n, progress and not quiet, stops_early=scene.stops_early)
    status = "completed"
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

    def record(it, event, row):
        snap = it.snapshot(event=event, scalars=row)   # one copy of the state for all recorders
        for r in recs:
            r.write(snap)

    def observe(it):
        row = scene.observe(it)
        rows.append(row)
        write_row(row)
        fcsv.flush()
        scene.update_loading(it)
        if cad.frame_due(it):
            record(it, "cadence", row)
        if cad.checkpoint_due(it):
            write_run_checkpoint(cad.checkpoint_path, recipe, scene, integ)

    def on_break(it):
        if recs and cad.break_due(it):
            record(it, "bond_break", rows[-1] if rows else {})

    integ.on_break = on_break if (recs and cad.on_break) else None

    def stop_at_row(signum, frame):
        # the first Ctrl-C stops the run at the end of the current output row (a few ms), so
        # that the final checkpoint lies on the row grid and a resumed run is the
        # uninterrupted one; a second Ctrl-C interrupts at once
        nonlocal status
        status = "interrupted"
        integ.request_stop = True
        signal.signal(signal.SIGINT, old_sigint)
        print("interrupted: stopping at the end of this output row, then writing the results "
              "(Ctrl-C again to stop at once)", file=sys.stderr)

    try:
        old_sigint = signal.signal(signal.SIGINT, stop_at_row)
    except ValueError:             # not the main thread: Ctrl-C stays KeyboardInterrupt
        old_sigint = None
    try:
        if ck_groups is None:
            observe(integ)
        integ.run(nsteps - integ.step, every=every, callback=observe,
                  progress=lambda d, t, e: prog(d, t, e))
    except KeyboardInterrupt:
        status = "interrupted"
        print("interrupted: writing the results computed so far", file=sys.stderr)
    finally:
        if old_sigint is not None:
            signal.signal(signal.SIGINT, old_sigint)
        fcsv.close()
        if recs and rows:
            try:
                record(integ, "final", rows[-1])
            except Exception as e:
                print(f"warning: final frame: {e}", file=sys.stderr)
        _close_all(recs)        # a recorder failing to close must not lose the results
    if cad.checkpoint_path is not None:
        write_run_checkpoint(cad.checkpoint_path, recipe, scene, integ)
    wall = time.perf_counter() - t_run
    summary = {"scene": scene.name, "status": status}
    if rows:
        summary.update(scene.summarize(integ, rows))
        if status != "completed" and "regime" in summary:
            summary["regime_note"] = (f"from a run that ended '{status}' at step {integ.step} of "
                                      f"{nsteps}: the pass is not complete")
    summary["energy"] = integ.energies()
    done = integ.step - step0
    summary["run"] = {"steps": integ.step, "dt_s": integ.dt, "simulated_time_s": integ.t,
                      "elements": integ.sys.n, "bonds_initial": integ.sys.nbond0,
                      "wall_time_s": wall, "total_time_s": time.perf_counter() - t_start,
                      "element_steps_per_s": integ.sys.n * done / max(wall, 1e-9),
                      "threads": numba.get_num_threads() if opts["parallel"] else 1,
                      "compile_time_s": t_c,
                      "resumed_from": str(resume) if resume else None}
    summary["laws"] = integ.model.describe()
    summary["versions"] = {"mcaframe": __version__, "plugins": plugin_versions()}
    summary["recipe"] = recipe.resolved()
    # every value the run used, defaults included, in SI (the recipe above holds only what it
    # says; the laws' values are under "laws")
    summary["resolved"] = {"scene": {"type": scene.name, **scene.p}, "material": dict(scene.material),
                           "run": dict(opts)}
    summary["recipe_source"] = recipe.source
    summary["overrides"] = recipe.overrides
    if rows:
        try:
            summary["plots"] = scene.plot(rows, summary, out)
        except Exception as e:
            summary["plots"] = []
            print(f"warning: plotting failed: {e}", file=sys.stderr)
    _atomic_json(out / "summary.json", summary)
    return summary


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


def write_run_checkpoint(path: Path, recipe: Recipe, scene, integ) -> None:
    from .recorders.checkpoint import write_checkpoint
    groups, meta = integ.state()
    write_checkpoint(path, groups, {"integrator": meta, "recipe": recipe.resolved(),
                                    "scene": scene.state(), "mcaframe": __version__})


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
        if ev is not None and (not isinstance(ev, int) or ev < 1):
            raise UserError("must be a whole number of steps >= 1", file=src, key="outputs.every",
                            value=ev, allowed="an integer >= 1")
        # default: a frame every 2nd load-curve row (about 150 a run): < 10 % of the run time
        self.every_rows = max(1, int(round(ev / every_rows_steps))) if ev else 2
        self.on_break = bool(tab.get("on_break", True))
        self.break_min = int(tab.get("break_min_steps", 200))
        self.last_break = -10 ** 12
        self.nrow = 0
        ck = tab.get("checkpoint")
        self.checkpoint_path = None
        self.ck_row = None
        if ck is not None:
            if not isinstance(ck, str) or not ck:
                raise UserError("must be a file name", file=src, key="outputs.checkpoint", value=ck,
                                allowed="a path relative to --out, e.g. 'checkpoint.h5'")
            self.checkpoint_path = out / ck
            ce = tab.get("checkpoint_every")
            if ce is not None and (isinstance(ce, bool) or not isinstance(ce, int) or ce < 1):
                raise UserError("must be a whole number of steps >= 1", file=src,
                                key="outputs.checkpoint_every", value=ce, allowed="an integer >= 1")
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


def open_recorders(recipe: Recipe, out: Path, integ, append: bool = False) -> list:
    tab = dict(recipe.section("outputs"))
    if not tab:
        return []
    avail = _recorders()
    declared = [cls.options for cls in avail.values()]
    if all(o is not None for o in declared):
        known = set(avail) | set(CADENCE_KEYS) | {k for o in declared for k in o}
        unknown = sorted(set(tab) - known)
        if unknown:
            raise UserError("unknown outputs key", file=recipe.source, key=f"outputs.{unknown[0]}",
                            value=tab[unknown[0]], allowed=", ".join(sorted(known)))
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
            try:
                target.parent.mkdir(parents=True, exist_ok=True)
                recs.append(cls(target, opts, run_info))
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
