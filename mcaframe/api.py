"""The Python API: a simulation you can step, look into and save from a script or a notebook.

::

    import mcaframe

    sim = mcaframe.load("recipes/asperity_contact_small.toml",
                        overrides={"run.parallel": False, "laws.adhesion.stress": "874 MPa"})
    sim.run(steps=2000)                  # or sim.run() to the scene's end, sim.run(until="5 us")
    x = sim.state.elements["x"]          # (N, 2) positions [m]; every Snapshot field, SI units
    sim.load_curve                       # the load-curve rows (pandas DataFrame, or a record array)
    sim.summary()                        # the scene's results and the energy balance
    sim.checkpoint("ck.h5")              # resumable with ``mcaframe run --resume ck.h5``
    frames = mcaframe.open_recording("out/run.mcap").frames()

The loading is the scene's: a load-curve row is taken every ``output_every`` steps, and after
each row the scene updates its prescribed velocities (``scene.update_loading``), exactly as
``mcaframe run`` does (:func:`mcaframe.runner.run_recipe`), so a script and the command line
give the same trajectory.  The arrays of :attr:`Simulation.state` are copies: changing them does
not change the simulation.
"""
from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from .errors import UserError
from .recipe import Recipe, _check_sections, load_recipe
from .snapshot import Snapshot
from .run_guard import WARN_RESIDUAL, energy_check

__all__ = ["Simulation", "load", "open_recording"]

log = logging.getLogger("mcaframe")


def _set_dotted(data: dict, key: str, value: Any, source: str) -> None:
    keys = [k for k in str(key).split(".") if k]
    if len(keys) < 2:
        raise UserError("an override needs a dotted path", file=source, key=key, value=value,
                        allowed="section.key, e.g. 'laws.adhesion.stress'")
    node = data
    for k in keys[:-1]:
        node = node.setdefault(k, {})
        if not isinstance(node, dict):
            raise UserError("cannot set a key inside a value", file=source, key=key, value=value)
    node[keys[-1]] = value


def _recipe(recipe: str | Path | Mapping | Recipe, overrides: Mapping[str, Any] | None) -> Recipe:
    if isinstance(recipe, Recipe):
        data, source, given = recipe.resolved(), recipe.source, list(recipe.overrides)
    elif isinstance(recipe, Mapping):
        import copy
        data, source, given = copy.deepcopy(dict(recipe)), "<dict>", []
    else:
        r = load_recipe(recipe)
        data, source, given = r.data, r.source, []
    for k, v in (overrides or {}).items():
        _set_dotted(data, k, v, "overrides")
        given.append(f"{k}={v!r}")
    _check_sections(data, source)
    return Recipe(data, source, given)


class Simulation:
    """One run of a recipe, advanced on request.  Made by :func:`load`."""

    def __init__(self, recipe: Recipe):
        from .runner import build

        self.recipe = recipe
        self.scene, self.integrator, self.options = build(recipe)
        integ = self.integrator
        #: the steps of the scene's whole job (one pass, the tension to its strain, ...)
        self.total_steps = int(self.scene.total_steps(integ))
        #: steps between load-curve rows (``[run] output_every``, else the scene's choice)
        self.output_every = int(self.options["output_every"]) or \
            int(self.scene.output_every(integ, self.total_steps))
        self.rows: list[dict] = []
        self.compile_time_s: float | None = None
        self._finished = False            # the scene ended its job early (specimen separated)
        self._resumed = False             # continued from a checkpoint: no row at the start

    @classmethod
    def from_checkpoint(cls, path: str | Path) -> "Simulation":
        """Continue the run saved in a checkpoint (``outputs.checkpoint`` of ``mcaframe run``, or
        :meth:`checkpoint`): its recipe, state, scene state and, when stored, load curve."""
        from .recorders.checkpoint import read_checkpoint
        groups, meta = read_checkpoint(path)
        if "recipe" not in meta:
            raise UserError("checkpoint holds no recipe", file=str(path),
                            allowed="a checkpoint written by 'mcaframe run' or Simulation.checkpoint")
        sim = cls(Recipe(meta["recipe"], source=f"{path} (recipe)"))
        sim.integrator.load_state(groups, meta["integrator"], source=str(path))
        sim.scene.load_state(meta.get("scene", {}), sim.integrator)
        from . import runner
        read_rows = getattr(runner, "_rows_from_groups", None)
        sim.rows = list((read_rows(groups) if read_rows else None) or [])
        sim._resumed = True
        return sim

    # --- running -------------------------------------------------------------------------------
    @property
    def step(self) -> int:
        return int(self.integrator.step)

    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return float(self.integrator.t)

    @property
    def done(self) -> bool:
        """True once the scene's job is complete: its total steps are run, or the scene ended
        it (e.g. a tension specimen that has separated)."""
        return self._finished or self.step >= self.total_steps

    def _observe(self, integ) -> None:
        # the loading of ``mcaframe run``: a row, then the scene's update of its boundary
        self.rows.append(self.scene.observe(integ))
        self.scene.update_loading(integ)

    def compile(self) -> float:
        """Compile the kernel now (otherwise the first :meth:`run` does); returns seconds."""
        if self.compile_time_s is None:
            from .progress import compile_kernel
            self.compile_time_s = compile_kernel(self.integrator)
        return self.compile_time_s

    def run(self, steps: int | None = None, *, until: float | str | Callable | None = None,
            progress: bool = False) -> "Simulation":
        """Advance the simulation with the scene's loading applied.

        * ``run()``: to the end of the scene's job (:attr:`total_steps`);
        * ``run(steps=N)``: N more steps;
        * ``run(until=t)``: to the simulated time t (seconds, or a string with a unit,
          ``"5 us"``);
        * ``run(until=fn)``: until ``fn(sim)`` is true, checked at every load-curve row (at most
          to the end of the job, or N steps with ``steps``).

        A load-curve row is taken every :attr:`output_every` steps, counted from step 0, as on
        the command line.  Returns the simulation, so ``sim.run().summary()`` works.
        """
        integ = self.integrator
        stop: Callable | None = None
        if until is not None and callable(until):
            stop = until
            n = self.total_steps - self.step if steps is None else int(steps)
        elif until is not None:
            if steps is not None:
                raise UserError("give steps or until, not both", key="run", value=(steps, until))
            from .units import to_si
            t = to_si(until, "s", source="Simulation.run", key="until")
            n = max(0, int(math.ceil(t / integ.dt - 1e-9)) - self.step)
        else:
            n = self.total_steps - self.step if steps is None else int(steps)
        if n < 0:
            raise UserError("steps must be >= 0", key="steps", value=steps)
        self.compile()
        if not self.rows and not self._resumed:
            self._observe(integ)          # the row at step 0, before any step (as mcaframe run)
        if n == 0 or self.done:
            return self

        def callback(it):
            # rows (and the loading updates after them) only on the row grid and at the end
            # of the job, where ``mcaframe run`` takes them, whatever ``steps`` says
            if it.step % self.output_every and it.step < self.total_steps:
                return
            self._observe(it)
            if it.request_stop:
                self._finished = True     # the scene's own stop
            elif stop is not None and stop(self):
                it.request_stop = True

        prog = None
        if progress:
            from .progress import Progress
            p = Progress(integ.sys.n, True, stops_early=self.scene.stops_early)
            prog = lambda d, tot, e: p(d, tot, e)  # noqa: E731
        integ.run(n, every=self.output_every, callback=callback, progress=prog)
        return self

    # --- looking in ----------------------------------------------------------------------------
    @property
    def state(self) -> Snapshot:
        """The current state as a :class:`~mcaframe.snapshot.Snapshot` (copies; SI units):
        ``state.elements["x"]`` (N, 2) positions, ``"v"``, ``"theta"``, ``"omega"``,
        ``"radius"``, ``"body"``, ``"group"``, ``"material"``, ``"stress"``, ``"szz"``, ``"sm"``,
        ``"seq"``, ``"eps_p"``; ``state.pairs`` (``pi``, ``pj``, ``state``); ``state.bonds()``;
        ``state.box``; ``state.scalars``: the last load-curve row."""
        return self.integrator.snapshot(event="api", scalars=self.rows[-1] if self.rows else {})

    @property
    def load_curve(self):
        """The load-curve rows so far: a pandas DataFrame when pandas is installed, else a numpy
        record array (one field per column of ``load_curve.csv``)."""
        rows = self.rows
        cols = list(rows[0]) if rows else []
        try:
            import pandas as pd
        except ImportError:
            if not rows:
                return np.rec.fromarrays([np.zeros(0)], names="step")[:0]
            return np.rec.fromarrays([np.array([r.get(k, np.nan) for r in rows]) for k in cols],
                                     names=cols)
        return pd.DataFrame(rows, columns=cols)

    def energies(self) -> dict[str, float]:
        return self.integrator.energies()

    def summary(self) -> dict:
        """The scene's results (as under ``summary.json``: wear, regime, forces, fitted moduli),
        the energy balance (``energy``) and the run's size and progress (``run``)."""
        integ = self.integrator
        out: dict[str, Any] = {"scene": self.scene.name,
                               "status": "completed" if self.done else "partial"}
        if self.rows:
            out.update(self.scene.summarize(integ, self.rows))
        scene_why = out.pop("unverified_reason", None)
        if self.done and scene_why:
            # as a command-line run: a scene that cannot vouch for its headline result
            out["status"] = "unverified"
            out["unverified"] = {"reason": str(scene_why), "source": "scene"}
        out["energy"] = integ.energies()
        out["energy_residual"] = chk = energy_check(out["energy"])
        if self.done and chk["relative"] > WARN_RESIDUAL:
            # as a command-line run: a balance that does not close is not vouched for
            out["status"] = "unverified"
            also = out.get("unverified", {}).get("reason")
            out["unverified"] = {"reason": f"energy balance residual {100 * chk['relative']:.3g} "
                                           f"% above the bound of {100 * WARN_RESIDUAL:g} %",
                                 "bound": WARN_RESIDUAL,
                                 **({"scene_reason": also} if also else {})}
        out["run"] = {"steps": self.step, "total_steps": self.total_steps, "dt_s": integ.dt,
                      "simulated_time_s": integ.t, "elements": integ.sys.n,
                      "bonds_initial": integ.sys.nbond0, "compile_time_s": self.compile_time_s}
        out["laws"] = integ.model.describe()
        out["resolved"] = {"scene": {"type": self.scene.name, **self.scene.p},
                           "material": dict(self.scene.material), "run": dict(self.options)}
        return out

    # --- saving --------------------------------------------------------------------------------
    def checkpoint(self, path: str | Path) -> Path:
        """Write the complete state (HDF5, atomic) to ``path``; ``mcaframe run --resume path
        --out DIR`` continues it.  Take it at a load-curve row (after :meth:`run` returns) to
        continue bit for bit."""
        import inspect

        from .runner import write_run_checkpoint
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        kw = {"rows": self.rows} if "rows" in inspect.signature(write_run_checkpoint).parameters else {}
        write_run_checkpoint(path, self.recipe, self.scene, self.integrator, **kw)
        return path

    def __repr__(self) -> str:
        return (f"<Simulation {self.scene.name}: {self.integrator.sys.n} elements, step "
                f"{self.step}/{self.total_steps}, t = {self.time:.4g} s>")


def load(recipe: str | Path | Mapping | Recipe, overrides: Mapping[str, Any] | None = None) -> Simulation:
    """Build a :class:`Simulation` from a recipe file, a recipe dict (the TOML tables as nested
    dicts) or a :class:`~mcaframe.recipe.Recipe`.  ``overrides`` maps dotted paths to values,
    like ``--set``: ``{"run.parallel": False, "laws.adhesion.stress": "874 MPa"}``.  Input
    mistakes raise :class:`mcaframe.errors.UserError` naming the key, the value and what is
    allowed.  Nothing is compiled or run yet.  A checkpoint file (``.h5``) is continued
    (:meth:`Simulation.from_checkpoint`; no overrides)."""
    if isinstance(recipe, (str, Path)) and Path(recipe).suffix in (".h5", ".hdf5"):
        if overrides:
            raise UserError("a checkpoint continues its own recipe: no overrides", file=str(recipe),
                            value=dict(overrides))
        return Simulation.from_checkpoint(recipe)
    return Simulation(_recipe(recipe, overrides))


def open_recording(path: str | Path):
    """Open a recording (.mcap or .rrd) for reading: ``rec.frames()`` yields each frame as a
    dict (``index``, ``step``, ``time``, ``event``, ``fields`` of float32 arrays, ``scalars``,
    ``bonds``).  See :mod:`mcaframe.recording`; ``mcaframe.snapshot.snapshot_from_frame`` turns a
    frame into a Snapshot."""
    from .recording import open_recording as _open
    return _open(path)
