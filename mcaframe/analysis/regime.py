"""Wear-regime label from a :class:`~mcaframe.analysis.wear.WearReport`.

The rule (also in ``docs/wear.md``) uses only counts and ratios to the asperity size, never a
scene-specific length, area or force:

1. A fragment is a **wear particle** when it has at least ``min_fragment_elements`` elements.
   The default is 1: in MCA a single element is the smallest piece of material the model can
   represent, and an element that has lost all its bonds to the base is material that has left
   the surface -- exactly the "separated fragment" of the seed paper.  Raise it (e.g. to 2 or 3)
   only to ignore single elements knocked loose by lattice-scale noise; the label then stays
   comparable between resolutions only if the threshold is scaled with (asperity/Omega).
2. **regime = "low"** when there is no wear particle, **"high"** otherwise (seed paper: low wear =
   no separated fragment; high wear = grinding fragments or a separated asperity).
3. Sub-labels:

   * low, ``broken/(A_asp/Omega) <= slip_broken_per_element`` for every body -> **"slipping"**
     (no, or only a few, broken bonds; ``A_asp/Omega`` is the number of elements of that body's
     asperity, so the tolerance is a ratio to the asperity size);
   * low otherwise -> **"damaged-slipping"** (surface damage, seed Fig. 2, but nothing separated);
   * high, largest particle area ``< breakaway_fraction * min(A_asp)`` -> **"grinding"**;
   * high, largest particle area ``>= breakaway_fraction * min(A_asp)`` -> **"breakaway"**
     (a fragment comparable to an asperity: fracture or separation of the asperity).
"""
from __future__ import annotations

from typing import Mapping

from mcaframe.analysis.wear import WearReport

__all__ = ["classify_regime", "REGIMES", "SUBLABELS"]

REGIMES = ("low", "high")
SUBLABELS = ("slipping", "damaged-slipping", "grinding", "breakaway")


def classify_regime(report: WearReport, asperity_area_by_body: Mapping[int, float], *,
                    min_fragment_elements: int = 1, breakaway_fraction: float = 0.5,
                    slip_broken_per_element: float = 0.01) -> tuple[str, str]:
    """Return ``(regime, sublabel)``: regime in ``REGIMES``, sublabel in ``SUBLABELS``.

    Parameters
    ----------
    report : WearReport from :func:`~mcaframe.analysis.wear.analyze_wear`.
    asperity_area_by_body : {body id: initial area of that body's asperity [m^2 per unit
        thickness]} (the trapezoid only, not the substrate layers).  At least one entry.
    min_fragment_elements : a fragment with at least this many elements is a wear particle
        (default 1: one detached element is already a wear particle in MCA).
    breakaway_fraction : a particle of at least this fraction of the smaller asperity's area
        makes the regime "breakaway" (default 0.5); below it, "grinding".
    slip_broken_per_element : in the low regime, broken bonds per asperity element above which
        the sub-label is "damaged-slipping" instead of "slipping" (default 0.01, i.e. one broken
        bond per 100 asperity elements; 0 makes any broken bond count as damage).

    Rules: see the module docstring and docs/wear.md.  Raises ValueError in the low regime
    when the report has no broken-bond counts (``initial_bonds_per_body`` not given).
    """
    if not asperity_area_by_body:
        raise ValueError("asperity_area_by_body must name at least one body")
    if min_fragment_elements < 1:
        raise ValueError(f"min_fragment_elements must be >= 1 (got {min_fragment_elements})")
    areas = {int(b): float(a) for b, a in asperity_area_by_body.items()}
    if any(a <= 0.0 for a in areas.values()):
        raise ValueError(f"asperity areas must be positive (got {areas})")

    particles = [f for f in report.fragments if f.n_elements >= min_fragment_elements]
    if particles:
        largest = max(f.area for f in particles)
        if largest >= breakaway_fraction * min(areas.values()):
            return "high", "breakaway"
        return "high", "grinding"

    omega = report.element_area
    damaged = False
    for b, a_asp in areas.items():
        bw = report.bodies.get(b)
        if bw is None:
            continue
        if bw.broken_bonds is None:
            raise ValueError("the wear report has no broken-bond counts; pass "
                             "initial_bonds_per_body to analyze_wear")
        n_asp = a_asp / omega
        if bw.broken_bonds > slip_broken_per_element * n_asp:
            damaged = True
    return "low", "damaged-slipping" if damaged else "slipping"
