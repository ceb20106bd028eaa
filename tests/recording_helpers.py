"""Synthetic snapshots for the recording tests (the solver is not needed).

``make_run`` builds a short sequence of :class:`Snapshot` objects with random float64 element
fields (values that are *not* float32-representable, plus NaN / inf / -0.0 in places), a pair
list whose bonded set changes at known frames, and scalars.  The expected recorded values are
computed here from the inputs alone: ``np.float32(value)`` per field, the bonded pairs per frame.
"""
from __future__ import annotations

import pathlib
import sys

import numpy as np

_ROOT = pathlib.Path(__file__).resolve().parents[1]
for _p in (_ROOT, _ROOT / "plugins"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

from mcaframe.snapshot import BONDED, UNBONDED, Snapshot  # noqa: E402

FIELDS = ("x", "y", "vx", "vy", "theta", "omega", "radius", "eps_p", "seq", "sm", "body", "fragment")
RUN_INFO = {
    "recipe": {"scene": {"name": "synthetic", "n": 200}, "material": {"E": 206e9, "nu": 0.3},
               "outputs": {"bonds_every": 2}},
    "versions": {"mcaframe": "0.1.0", "plugins": {"mcaframe_plugins": "0.1.0"}},
    "thickness": 1e-3, "density": 7800.0, "dt": 2.5e-10,
}


def make_run(n: int = 200, frames: int = 6, seed: int = 0, with_fragment: bool = True,
             break_at: tuple[int, ...] = (2, 4)) -> list[Snapshot]:
    """``frames`` snapshots; at each frame in ``break_at`` three bonds break."""
    rng = np.random.default_rng(seed)
    p = 3 * n
    pi = rng.integers(0, n, p).astype(np.int32)
    pj = rng.integers(0, n, p).astype(np.int32)
    state = np.where(rng.random(p) < 0.6, BONDED, UNBONDED).astype(np.int8)
    out = []
    for k in range(frames):
        if k in break_at:
            idx = np.flatnonzero(state == BONDED)[:3]
            state = state.copy()
            state[idx] = UNBONDED
        el = {
            "x": rng.normal(0.0, 1e-4, (n, 2)),
            "v": rng.normal(0.0, 3.0, (n, 2)),
            "theta": rng.normal(0.0, 1e-2, n),
            "omega": rng.normal(0.0, 1e5, n),
            "radius": rng.uniform(10e-6, 15e-6, n),
            "body": rng.integers(0, 3, n).astype(np.int32),
            "group": np.zeros(n, np.int8),
            "material": np.zeros(n, np.int32),
            "stress": rng.normal(0.0, 1e8, (n, 3)),
            "szz": rng.normal(0.0, 1e8, n),
            "sm": rng.normal(0.0, 1e8, n),
            "seq": rng.uniform(0.0, 1e9, n),
            "eps_p": rng.exponential(1e-3, n),
        }
        el["eps_p"][:3] = [np.nan, np.inf, -0.0][:n]   # odd values must survive too
        if with_fragment:
            el["fragment"] = (rng.random(n) < 0.1).astype(np.int8)
        scalars = {"wear_volume": float(k) * 1.2345678901234567e-15, "fragments": float(k // 2),
                   "broken_bonds": float(3 * sum(1 for b in break_at if b <= k)),
                   "kinetic_energy": rng.random() * 1e-9, "bad": float("nan")}
        event = "final" if k == frames - 1 else ("bond_break" if k in break_at else "cadence")
        out.append(Snapshot(step=37 * k, time=k * 2.5e-10 * 37 + 1e-12, elements=el,
                            pairs={"pi": pi, "pj": pj, "state": state}, scalars=scalars, event=event))
    return out


def expected_fields(s: Snapshot) -> dict[str, np.ndarray]:
    """The float32 values a recording must return for ``s`` (computed from the inputs alone)."""
    el = s.elements
    n = el["x"].shape[0]
    raw = {"x": el["x"][:, 0], "y": el["x"][:, 1], "vx": el["v"][:, 0], "vy": el["v"][:, 1],
           "theta": el["theta"], "omega": el["omega"], "radius": el["radius"], "eps_p": el["eps_p"],
           "seq": el["seq"], "sm": el["sm"], "body": el["body"],
           "fragment": el.get("fragment", np.zeros(n))}
    return {k: np.float32(np.asarray(v, np.float64)) if np.ndim(v) == 0 else
            np.asarray(v).astype(np.float32) for k, v in raw.items()}


def expected_bonds(s: Snapshot) -> set[tuple[int, int]]:
    m = s.pairs["state"] == BONDED
    return set(zip(s.pairs["pi"][m].tolist(), s.pairs["pj"][m].tolist()))


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def record(recorder_cls, path, snaps, options=None):
    rec = recorder_cls(pathlib.Path(path), dict(options or {}), RUN_INFO)
    try:
        for s in snaps:
            rec.write(s)
    finally:
        rec.close()
    return path


def expected_bond_array(s: Snapshot) -> np.ndarray:
    """(B, 2) int32 bonded pairs in pair-list order."""
    m = s.pairs["state"] == BONDED
    return np.stack([s.pairs["pi"][m], s.pairs["pj"][m]], axis=1).astype(np.int32)
