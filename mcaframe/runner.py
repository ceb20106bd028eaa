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
import sys
import time
from pathlib import Path

import numba
import numpy as np

from . import __version__
from . import layout as L
from .errors import UserError
from .integrator import Integrator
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
    system = System(sd, plane=opts["plane"])
    if opts["threads"]:
        numba.set_num_threads(max(1, min(int(opts["threads"]), numba.config.NUMBA_NUM_THREADS)))
    iopts = dict(dt=opts["dt"], dt_factor=opts["dt_factor"], damping=opts["damping"],
                 drag=opts["drag"], mean_stress_iterations=int(opts["mean_stress_iterations"]),
                 parallel=bool(opts["parallel"]), source=recipe.source)
    iopts.update(scene.integrator_options())
    integ = Integrator(system, model, **iopts)
    return scene, integ, opts


class Progress:
    """One line on stderr every few seconds: step, percent, element-steps/s, ETA."""

    def __init__(self, n_elements: int, enabled: bool = True, every_s: float = 2.0):
        self.n = n_elements
        self.enabled = enabled
        self.every = every_s
        self.last = -1e9

    def __call__(self, done: int, total: int, elapsed: float, force: bool = False):
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self.last < self.every and done < total:
            return
        self.last = now
        rate = done / elapsed if elapsed > 0 else 0.0
        eta = (total - done) / rate if rate > 0 else float("nan")
        eta_s = "--:--" if not math.isfinite(eta) else f"{int(eta) // 60:02d}:{int(eta) % 60:02d}"
        print(f"  step {done:>9d}/{total} ({100.0 * done / max(total, 1):5.1f} %)  "
              f"{rate * self.n:9.3e} element-steps/s  ETA {eta_s}", file=sys.stderr, flush=True)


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


def run_recipe(recipe: Recipe, out_dir: str | Path, *, progress: bool = True,
               quiet: bool = False) -> dict:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    scene, integ, opts = build(recipe)
    nsteps = scene.total_steps(integ)
    every = int(opts["output_every"]) or scene.output_every(integ, nsteps)
    if not quiet:
        print(f"mcaframe {__version__}: scene '{scene.name}', {integ.sys.n} elements, "
              f"{integ.sys.n_bonded()} bonds, dt = {integ.dt:.3e} s, {nsteps} steps", file=sys.stderr)
    recs = open_recorders(recipe, out, integ)
    rows: list[dict] = []
    csv_path = out / "load_curve.csv"
    fcsv = open(csv_path, "w", newline="", encoding="utf-8")
    writer = None
    prog = Progress(integ.sys.n, progress and not quiet)
    status = "completed"
    t_run = time.perf_counter()

    def observe(it):
        nonlocal writer
        row = scene.observe(it)
        rows.append(row)
        scene.update_loading(it)
        if writer is None:
            writer = csv.DictWriter(fcsv, fieldnames=list(row))
            writer.writeheader()
        writer.writerow(row)
        fcsv.flush()
        for r in recs:
            r.write(it.snapshot(scalars=row))

    try:
        observe(integ)
        integ.run(nsteps, every=every, callback=observe,
                  progress=lambda d, t, e: prog(d, t, e))
    except KeyboardInterrupt:
        status = "interrupted"
        print("interrupted: writing the results computed so far", file=sys.stderr)
    finally:
        fcsv.close()
        for r in recs:
            try:
                r.close()
            except Exception as e:  # a recorder failing must not lose the results
                print(f"warning: closing recorder {type(r).__name__}: {e}", file=sys.stderr)
    wall = time.perf_counter() - t_run
    summary = {"scene": scene.name, "status": status}
    if rows:
        summary.update(scene.summarize(integ, rows))
    summary["energy"] = integ.energies()
    summary["run"] = {"steps": integ.step, "dt_s": integ.dt, "simulated_time_s": integ.t,
                      "elements": integ.sys.n, "bonds_initial": integ.sys.nbond0,
                      "wall_time_s": wall, "total_time_s": time.perf_counter() - t_start,
                      "element_steps_per_s": integ.sys.n * integ.step / max(wall, 1e-9),
                      "threads": numba.get_num_threads() if opts["parallel"] else 1}
    summary["laws"] = integ.model.describe()
    summary["versions"] = {"mcaframe": __version__, "plugins": plugin_versions()}
    summary["recipe"] = recipe.resolved()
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


def open_recorders(recipe: Recipe, out: Path, integ) -> list:
    tab = dict(recipe.section("outputs"))
    if not tab:
        return []
    avail = _recorders()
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
            recs.append(cls(out / path, opts, run_info))
    return recs
