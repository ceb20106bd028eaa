"""Scenes: the geometry, loading, observables and results of one kind of job.

A scene is one small class, registered through the ``mcaframe_scenes`` hook.  It declares its
``[scene]`` keys as :class:`~mcaframe.laws.Parameter` objects (unit, range, default, meaning),
builds a :class:`~mcaframe.system.SceneData`, says how many steps to run, records one load-curve
row per output interval and turns the rows into the results of ``summary.json``.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from . import layout as L
from .errors import UserError
from .laws import Parameter
from .system import Material, SceneData

ELEMENT_SIZE = Parameter("element_size", "m", "element diameter d", default=25e-6, lo=0.0, lo_open=True)
THICKNESS = Parameter("thickness", "m", "out-of-plane thickness h (default: d)", lo=0.0, lo_open=True)


class Scene:
    name = "scene"
    doc = ""
    params: tuple[Parameter, ...] = ()
    needs: tuple[str, ...] = ()          # law families the scene cannot do without
    # when the run may end before total_steps (e.g. "when the specimen separates"): the
    # progress line then gives its ETA as an upper bound
    stops_early = ""
    # whether the scene reads an [analysis] section (its wear-regime rule); a scene that does
    # not refuses one, so that no key is silently ignored
    reads_analysis = False

    def __init__(self, recipe, material: dict[str, float], model=None):
        self.recipe = recipe
        self.material = material
        self.model = model
        tab = dict(recipe.section("scene"))
        tab.pop("type", None)
        known = {p.name for p in self.all_params()}
        unknown = sorted(set(tab) - known)
        if unknown:
            raise UserError(f"unknown key for scene '{self.name}'", file=recipe.source,
                            key=f"scene.{unknown[0]}", value=tab[unknown[0]],
                            allowed=", ".join(sorted(known)))
        an = recipe.section("analysis")
        if an and not self.reads_analysis:
            k = sorted(an)[0]
            raise UserError(f"scene '{self.name}' has no [analysis] keys", file=recipe.source,
                            key=f"analysis.{k}", value=an[k],
                            allowed="no [analysis] section (its keys belong to the "
                                    "asperity_contact scene)")
        self.p: dict[str, Any] = {}
        for prm in self.all_params():
            self.p[prm.name] = recipe.quantity("scene", prm)
        if self.p.get("thickness") is None:
            self.p["thickness"] = self.p["element_size"]
        for fam in self.needs:
            if model is not None and model.law(fam) is None:
                raise UserError(f"scene '{self.name}' needs a {fam} law", file=recipe.source,
                                key=f"laws.{fam}.law", value="none",
                                allowed=", ".join(sorted(_law_names(fam))))

    @classmethod
    def all_params(cls) -> tuple[Parameter, ...]:
        return (ELEMENT_SIZE, THICKNESS) + tuple(cls.params)

    # --- to override -----------------------------------------------------------------------
    def build(self) -> SceneData:  # pragma: no cover
        raise NotImplementedError

    def integrator_options(self) -> dict:
        return {}

    def total_steps(self, integ) -> int:  # pragma: no cover
        raise NotImplementedError

    def output_every(self, integ, nsteps: int) -> int:
        """Steps between load-curve rows (``[run] output_every`` overrides it)."""
        return max(1, nsteps // 400)

    def state(self) -> dict:
        """JSON-serialisable scene state a checkpoint must carry (beyond the arrays)."""
        return {}

    def load_state(self, state: dict, integ) -> None:
        """Restore :meth:`state` when a run is resumed."""

    def update_loading(self, integ) -> None:
        """Called after every output row; a scene may change its prescribed velocities here."""

    def observe(self, integ) -> dict[str, float]:
        return {"step": integ.step, "time_s": integ.t}

    def summarize(self, integ, rows: list[dict]) -> dict:
        """The scene's results for ``summary.json``.  Reserved keys: ``warnings`` (a list of
        notes, shown first), and ``unverified_reason`` (a string): the scene cannot vouch for
        its headline result (the tension scene: an elastic fit that fails its checks).  A run
        that reached its end then ends ``"unverified"`` (exit 4) with this reason, in the CLI
        and in the API (:mod:`mcaframe.run_summary`, :meth:`mcaframe.api.Simulation.summary`)."""
        return {}

    def plot(self, rows: list[dict], summary: dict, out_dir) -> list[str]:
        return []

    # --- helpers ---------------------------------------------------------------------------
    def mat(self) -> Material:
        m = self.material
        return Material(m["density"], m["youngs_modulus"], m["poisson_ratio"])

    def scene_data(self, bodies: list[tuple[np.ndarray, np.ndarray]], box=(0.0, 0.0),
                   info: dict | None = None) -> SceneData:
        """Assemble bodies given as (points (n,2), group (n,) int8) into a SceneData.  Boundary
        conditions are set afterwards on the returned object (bcmask, bcv)."""
        xs, bs, gs = [], [], []
        for k, (pts, grp) in enumerate(bodies):
            xs.append(pts)
            bs.append(np.full(len(pts), k, np.int32))
            gs.append(np.asarray(grp, np.int8))
        x = np.concatenate(xs)
        n = len(x)
        return SceneData(x=x, d=self.p["element_size"], thickness=self.p["thickness"],
                         body=np.concatenate(bs), group=np.concatenate(gs),
                         bcmask=np.zeros(n, np.int32), bcv=np.zeros((n, 2)),
                         materials=[self.mat()], material=np.zeros(n, np.int32), box=box,
                         info=info or {})


def _law_names(fam):
    from .registry import laws
    return laws(fam).keys()




def linear_fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Least-squares slope and intercept."""
    A = np.stack([x, np.ones_like(x)], axis=1)
    (a, b), *_ = np.linalg.lstsq(A, y, rcond=None)
    return float(a), float(b)


def columns(rows: list[dict]) -> dict[str, np.ndarray]:
    """Load-curve rows (one dict per output row) as one array per column."""
    return {k: np.array([r[k] for r in rows]) for k in rows[0]}






__all__ = ["Scene", "columns", "linear_fit"]
