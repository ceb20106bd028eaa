"""Threshold search on a regime label, as a state machine that asks for runs in rounds.

A :class:`Search` brackets the value at which a scene's regime label switches from ``"low"``
to ``"high"`` (the seed paper's sigma_0*).  It never runs anything itself: :meth:`Search.next_values`
says which values it wants evaluated next (all of them may run at once), and
:meth:`Search.record` takes each result as it arrives.  The sweep engine
(:mod:`mcaframe.sweep.engine`) runs the values of many searches concurrently on Dask.

Rounds:

1. the two ends ``lo`` and ``hi``, together;
2. if both give the same label the result is **open-ended** -- ``"below"`` (high already at
   ``lo``: sigma_0* < lo) or ``"above"`` (low still at ``hi``: sigma_0* > hi) -- which is data,
   not an error (seed Fig. 5b: at mu = 0.2 the tips wear at sigma_0 = 0);
3. otherwise ``k`` interior points equally spaced in the bracket (``k = 1`` is bisection, ``k =
   2, 3`` a k-section that cuts the bracket by ``k + 1`` per round, using idle workers), until
   the bracket is at most ``tol`` wide.

The label is assumed to switch once.  If a round finds a ``"low"`` above a ``"high"`` the search
goes on with the lowest ``"high"`` and records ``non_monotonic = True``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["Search", "rounds_needed"]


def rounds_needed(width: float, tol: float, k: int) -> int:
    """Interior rounds a ``k``-section needs to cut ``width`` to ``tol`` (each round / (k + 1))."""
    if width <= tol:
        return 0
    return int(math.ceil(math.log(width / tol) / math.log(k + 1) - 1e-12))


@dataclass
class Search:
    lo: float
    hi: float
    tol: float
    max_runs: int = 40
    seen: dict = field(default_factory=dict)        # value -> regime label
    pending: set = field(default_factory=set)
    non_monotonic: bool = False
    failed: str | None = None                       # message of a failed evaluation

    def __post_init__(self):
        if not (math.isfinite(self.lo) and math.isfinite(self.hi) and self.lo < self.hi):
            raise ValueError(f"the bracket must satisfy lo < hi (got {self.lo}, {self.hi})")
        if not self.tol > 0:
            raise ValueError(f"the tolerance must be positive (got {self.tol})")

    # --- state ---------------------------------------------------------------------------
    def bracket(self) -> tuple[float, float] | None:
        """(largest low below the lowest high, lowest high), or None before both ends are in."""
        if self.lo not in self.seen or self.hi not in self.seen:
            return None
        highs = [v for v, r in self.seen.items() if r == "high"]
        if not highs:
            return None
        b = min(highs)
        lows = [v for v, r in self.seen.items() if r == "low" and v < b]
        if not lows:
            return None
        return max(lows), b

    @property
    def status(self) -> str:
        """``running``, ``converged``, ``open_below``, ``open_above``, ``not_converged``,
        ``inverted`` (low at hi and high at lo) or ``failed``."""
        if self.failed is not None:
            return "failed"
        r_lo, r_hi = self.seen.get(self.lo), self.seen.get(self.hi)
        if r_lo is None or r_hi is None:
            return "running"
        if r_lo == "high" and r_hi == "high":
            return "open_below"
        if r_lo == "low" and r_hi == "low":
            return "open_above"
        if r_lo == "high" and r_hi == "low":
            return "inverted"
        a, b = self.bracket()
        if b - a <= self.tol:
            return "converged" if not self.pending else "running"
        if len(self.seen) + len(self.pending) >= self.max_runs:
            return "not_converged" if not self.pending else "running"
        return "running"

    @property
    def done(self) -> bool:
        return self.status != "running"

    # --- rounds --------------------------------------------------------------------------
    def next_values(self, k: int = 1) -> list[float]:
        """Values to evaluate now (empty while a round is out, or when done)."""
        if self.pending or self.failed is not None:
            return []
        if self.lo not in self.seen or self.hi not in self.seen:
            vals = [v for v in (self.lo, self.hi) if v not in self.seen]
        else:
            br = self.bracket()
            if br is None or self.status != "running":
                return []
            a, b = br
            k = max(1, min(int(k), self.max_runs - len(self.seen)))
            # no more points than needed to reach tol in this round
            k = min(k, max(1, int(math.ceil((b - a) / self.tol)) - 1))
            vals = [a + (b - a) * i / (k + 1) for i in range(1, k + 1)]
            vals = [v for v in vals if v not in self.seen]
        self.pending.update(vals)
        return vals

    def record(self, value: float, regime: str | None, error: str | None = None) -> None:
        self.pending.discard(value)
        if error is not None or regime not in ("low", "high"):
            self.failed = error or f"the scene reported the regime {regime!r} (needs 'low' or 'high')"
            return
        self.seen[value] = regime
        highs = [v for v, r in self.seen.items() if r == "high"]
        if highs and any(r == "low" and v > min(highs) for v, r in self.seen.items()):
            self.non_monotonic = True

    def remaining_runs(self, k: int = 1) -> int:
        """An estimate of the runs still to come (for the ETA)."""
        if self.done:
            return 0
        br = self.bracket()
        if br is None:
            return 2 - sum(v in self.seen for v in (self.lo, self.hi)) + \
                k * rounds_needed(self.hi - self.lo, self.tol, k)
        return k * rounds_needed(br[1] - br[0], self.tol, k)

    def result(self) -> dict:
        st = self.status
        br = self.bracket()
        out = {"status": st, "lo": self.lo, "hi": self.hi, "tol": self.tol,
               "runs": len(self.seen), "non_monotonic": self.non_monotonic,
               "evaluations": sorted(self.seen.items()), "bracket_low": None,
               "bracket_high": None, "threshold": None, "bound": None, "error": self.failed}
        if br is not None:
            out["bracket_low"], out["bracket_high"] = br
            out["threshold"] = 0.5 * (br[0] + br[1])
        if st == "open_below":
            out["bound"] = f"< {self.lo:.6g}"
            out["bracket_high"] = self.lo
        elif st == "open_above":
            out["bound"] = f"> {self.hi:.6g}"
            out["bracket_low"] = self.hi
        return out
