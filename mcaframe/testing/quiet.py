"""The conformance check of a law's quiet level (``Law.quiet_below``, see :mod:`mcaframe.laws`).

The kernel skips a plasticity or fracture law on the steps where it can prove the law idle: every
pair half's |sigma|, |tau| and every element's von Mises and mean stress below the law's level
Q.  A Q that is too high would silently switch a law off, so the kit tries to refute it: random
stress states inside that box, its corners and faces (just below Q), through the law's own
jitted functions.  ``breaks`` must return False; ``return_map`` must not yield and must leave
the law's state rows as they were.
"""
from __future__ import annotations

import math

import numpy as np

from ..laws import QUIET_FAMILIES
from .context import _Ctx, _need

_N_RANDOM = 4000
_EDGE = 1.0 - 1e-12          # "just below Q"


def _states(rng, n: int, width: int, q: float) -> np.ndarray:
    """n states of ``width`` stresses in (-q, q): uniform, and on the box's corners and faces."""
    u = rng.uniform(-1.0, 1.0, (n, width))
    corners = rng.choice([-_EDGE, _EDGE], (n, width))
    face = u.copy()
    k = rng.integers(0, width, n)
    face[np.arange(n), k] = corners[np.arange(n), k]
    return q * np.concatenate([u, corners, face])


def quiet_level(c: _Ctx):
    law = c.law
    if law.family not in QUIET_FAMILIES:
        return ("skip", f"only {' and '.join(QUIET_FAMILIES)} laws have quiet steps")
    if law.quiet_below is None:
        return ("skip", "no quiet_below: the kernel runs this law on every step")
    q = float(law.quiet_below(c.p.copy()))
    _need(not math.isnan(q) and q > 0.0,
          f"quiet_below gives {q!r}: a level > 0 [Pa] (leave it out if the law is never idle)")
    qq = min(q, 1e30)
    rng = np.random.default_rng(20261217)
    if law.family == "fracture":
        f = c.fn("breaks")
        x = _states(rng, _N_RANDOM, 8, qq)
        x[:, 6:] = np.abs(x[:, 6:])         # von Mises stresses are >= 0
        for s in x:
            _need(not f(*s, c.p), f"breaks() is True at stresses below its quiet level "
                                  f"{q:.4g} Pa: (s_a, s_b, t_a, t_b, sm_i, sm_j, seq_i, seq_j) = "
                                  f"{tuple(float(v) for v in s)}")
        return f"no break in {len(x)} states below Q = {q:.4g} Pa"
    ret = c.fn("return_map") if "return_map" in law.functions else None
    if ret is None:
        return ("skip", "no return_map of its own: the core's radial return with yield_stress "
                        "(check hardening_consistent)")
    from .pairs import _material
    G = _material(c).G
    own = law.own_state("element")
    st0 = np.array([[float(v.initial)] for v in own]).reshape(len(own), 1)
    x = _states(rng, _N_RANDOM, 2, qq)
    for s in x:
        for ep in (0.0, 0.05, 1.0):
            st = st0.copy()
            y, snew, dep = ret(abs(s[0]), s[1], ep, G, 1e-9, st, 0, c.p)
            _need(not y and dep == 0.0,
                  f"return_map yields at seq = {abs(s[0]):.6g}, sm = {s[1]:.6g} Pa, eps_p = {ep}, "
                  f"below its quiet level {q:.4g} Pa")
            _need(np.array_equal(st, st0), "return_map changed the law's state below its quiet "
                                           f"level {q:.4g} Pa")
    return f"no yield in {3 * len(x)} states below Q = {q:.4g} Pa"
