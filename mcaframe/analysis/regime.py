"""Wear-regime label from a :class:`~mcaframe.analysis.wear.WearReport`.

Two rules (``docs/wear.md`` gives the argument for each and for the defaults):

``"wear_depth"`` (the default of the asperity scene's ``[analysis]`` section)
    The material removed in the pass, spread over the contact, as a depth:
    ``h_w = A_worn / w_c`` [m], with ``A_worn`` the worn area of all bodies (free and
    transferred fragments; m^2 per unit thickness) and ``w_c`` the contact width (the tip width
    of the asperities).  **high** when ``h_w >= h_min``.  The floor ``h_min`` is given in metres
    (``min_wear_depth``) or, by default, as a single-pass wear coefficient
    ``k_min = A_worn / A_j`` with ``A_j = pi w_c^2 / 8`` the half-disk whose chord is the
    contact (the 2D form of Archard's junction-sized particle): ``h_min = k_min pi w_c / 8``,
    ``k_min = 0.1``.  Every quantity is a length or an area: refining the mesh at fixed geometry
    does not change the rule, and the floor scales with the contact, so the rule is scale
    invariant like the paper's results.
``"element_count"`` (the rule before 2026-12-17)
    **high** when some fragment has at least ``min_fragment_elements`` elements (default 1:
    the first loose element).  Its meaning changes with the element size.

Sub-labels (both rules):

* high, largest fragment area ``>= breakaway_fraction * min(A_asp)`` -> **"breakaway"**
  (a piece comparable to an asperity: the paper's "separation from the base"); this is high
  wear under either rule;
* high otherwise -> **"grinding"**;
* low, no damage -> **"slipping"**; low with damage -> **"damaged-slipping"** (the paper's
  Fig. 2: damage without separation).  Damage under ``"wear_depth"``: the new crack length of
  some body, (broken bonds) x (cell face d/sqrt 3), reaches ``slip_crack_fraction * w_c``, or
  any material has come loose (below the floor).  Under ``"element_count"``: broken bonds per
  asperity element above ``slip_broken_per_element``.

:func:`regime_quantities` turns a report into plain numbers (JSON-ready, str keys);
:func:`classify_quantities` labels those numbers under any rule and parameters, so a sweep can
re-classify a stored ``summary["regime_quantities"]`` without rerunning.
:func:`classify_regime` does both.
"""
from __future__ import annotations

import math
from typing import Mapping

from mcaframe.analysis.wear import WearReport

__all__ = ["classify_regime", "classify_quantities", "regime_quantities", "rule_floor",
           "REGIMES", "SUBLABELS", "RULES", "DEFAULTS"]

REGIMES = ("low", "high")
SUBLABELS = ("slipping", "damaged-slipping", "grinding", "breakaway")
RULES = ("wear_depth", "element_count")
# the rule parameters and their defaults (the asperity scene's [analysis] keys)
DEFAULTS = {
    "min_wear_depth": None,          # [m]; None: min_wear_coefficient * pi w_c / 8
    "min_wear_coefficient": 0.1,     # [1] single-pass wear coefficient A_worn / (pi w_c^2 / 8)
    "min_fragment_elements": 1,      # element_count rule
    "breakaway_fraction": 0.5,       # [1] of the smaller asperity's area
    "slip_broken_per_element": 0.01,  # element_count rule, low sub-label
    "slip_crack_fraction": 0.1,      # wear_depth rule, low sub-label: crack length / w_c
}


def _cell_face(omega: float) -> float:
    """Face length of the hexagonal cell of area omega: d / sqrt 3, with omega = (sqrt 3 / 2) d^2."""
    d = math.sqrt(2.0 * omega / math.sqrt(3.0))
    return d / math.sqrt(3.0)


def regime_quantities(report: WearReport, asperity_area_by_body: Mapping[int, float],
                      contact_width: float | None = None) -> dict:
    """The numbers the rules use, as plain JSON values (str body keys).

    ``asperity_area_by_body``: {body: initial area of its asperity [m^2 per unit thickness]}
    (the trapezoid only).  ``contact_width``: the width w_c of the contact [m] (the tip width);
    required by the ``"wear_depth"`` rule only.
    """
    if not asperity_area_by_body:
        raise ValueError("asperity_area_by_body must name at least one body")
    areas = {int(b): float(a) for b, a in asperity_area_by_body.items()}
    if any(not a > 0.0 for a in areas.values()):
        raise ValueError(f"asperity areas must be positive (got {areas})")
    if contact_width is not None and not contact_width > 0.0:
        raise ValueError(f"contact_width must be positive (got {contact_width})")
    omega = float(report.element_area)
    face = _cell_face(omega) if omega > 0 else 0.0
    broken = {}
    for b in areas:
        bw = report.bodies.get(b)
        if bw is not None:
            broken[str(b)] = None if bw.broken_bonds is None else int(bw.broken_bonds)
    q = {
        "element_area_m2_per_m": omega,
        "cell_face_m": face,
        "asperity_area_m2_per_m": {str(b): a for b, a in areas.items()},
        "contact_width_m": None if contact_width is None else float(contact_width),
        "worn_area_m2_per_m": float(report.worn_area),
        "transferred_area_m2_per_m": float(report.transferred_area),
        "free_debris_area_m2_per_m": float(report.free_debris_area),
        "fragments": [[int(f.n_elements), float(f.area)] for f in report.fragments],
        "largest_fragment_area_m2_per_m": float(max((f.area for f in report.fragments), default=0.0)),
        "broken_bonds_by_body": broken,
        "crack_length_by_body_m": {b: (None if n is None else n * face) for b, n in broken.items()},
    }
    if contact_width is not None:
        w = float(contact_width)
        aj = math.pi * w * w / 8.0
        q["wear_depth_m"] = q["worn_area_m2_per_m"] / w
        q["junction_particle_area_m2_per_m"] = aj
        q["junction_wear_coefficient"] = q["worn_area_m2_per_m"] / aj
        q["element_wear_depth_m"] = omega / w     # the depth of one element: the resolution
    return q


def rule_floor(q: Mapping, min_wear_depth: float | None = None,
               min_wear_coefficient: float = DEFAULTS["min_wear_coefficient"]) -> float:
    """The wear-depth floor h_min [m] of the ``"wear_depth"`` rule for the quantities ``q``."""
    if min_wear_depth is not None:
        if not min_wear_depth > 0:
            raise ValueError(f"min_wear_depth must be positive (got {min_wear_depth})")
        return float(min_wear_depth)
    w = q.get("contact_width_m")
    if w is None:
        raise ValueError("the 'wear_depth' rule needs the contact width (contact_width)")
    if not min_wear_coefficient > 0:
        raise ValueError(f"min_wear_coefficient must be positive (got {min_wear_coefficient})")
    return float(min_wear_coefficient) * math.pi * float(w) / 8.0


def classify_quantities(q: Mapping, rule: str = "wear_depth", *,
                        min_wear_depth: float | None = DEFAULTS["min_wear_depth"],
                        min_wear_coefficient: float = DEFAULTS["min_wear_coefficient"],
                        min_fragment_elements: int = DEFAULTS["min_fragment_elements"],
                        breakaway_fraction: float = DEFAULTS["breakaway_fraction"],
                        slip_broken_per_element: float = DEFAULTS["slip_broken_per_element"],
                        slip_crack_fraction: float = DEFAULTS["slip_crack_fraction"]
                        ) -> tuple[str, str]:
    """``(regime, sublabel)`` of the quantities ``q`` (from :func:`regime_quantities`, or the
    ``regime_quantities`` of a summary) under ``rule``.  Raises ValueError on a bad rule or
    parameter, or when a needed quantity is missing."""
    if rule not in RULES:
        raise ValueError(f"unknown regime rule {rule!r}; allowed: {', '.join(RULES)}")
    if min_fragment_elements < 1:
        raise ValueError(f"min_fragment_elements must be >= 1 (got {min_fragment_elements})")
    areas = [float(a) for a in q["asperity_area_m2_per_m"].values()]
    frags = [(int(n), float(a)) for n, a in q["fragments"]]
    a_min = min(areas)
    worn = float(q["worn_area_m2_per_m"])

    if rule == "element_count":
        particles = [a for n, a in frags if n >= min_fragment_elements]
        if particles:
            return "high", ("breakaway" if max(particles) >= breakaway_fraction * a_min
                            else "grinding")
        omega = float(q["element_area_m2_per_m"])
        damaged = False
        for b, a_asp in q["asperity_area_m2_per_m"].items():
            if b not in q["broken_bonds_by_body"]:
                continue
            nb = q["broken_bonds_by_body"][b]
            if nb is None:
                raise ValueError("the wear report has no broken-bond counts; pass "
                                 "initial_bonds_per_body to analyze_wear")
            if nb > slip_broken_per_element * float(a_asp) / omega:
                damaged = True
        return "low", "damaged-slipping" if damaged else "slipping"

    # wear_depth
    h_min = rule_floor(q, min_wear_depth, min_wear_coefficient)
    largest = max((a for _, a in frags), default=0.0)
    if largest >= breakaway_fraction * a_min:
        return "high", "breakaway"
    w = q.get("contact_width_m")
    if w is None:
        raise ValueError("the 'wear_depth' rule needs the contact width (contact_width)")
    if worn / float(w) >= h_min:
        return "high", "grinding"
    damaged = worn > 0.0
    for b, c in q["crack_length_by_body_m"].items():
        if c is None:
            raise ValueError("the wear report has no broken-bond counts; pass "
                             "initial_bonds_per_body to analyze_wear")
        if c >= slip_crack_fraction * float(w) and c > 0.0:
            damaged = True
    return "low", "damaged-slipping" if damaged else "slipping"


def classify_regime(report: WearReport, asperity_area_by_body: Mapping[int, float], *,
                    rule: str = "wear_depth", contact_width: float | None = None,
                    **params) -> tuple[str, str]:
    """Return ``(regime, sublabel)``: regime in ``REGIMES``, sublabel in ``SUBLABELS``.

    ``rule="wear_depth"`` needs ``contact_width`` [m]; ``rule="element_count"`` is the rule
    before 2026-12-17 (a fragment of ``min_fragment_elements`` elements makes high wear).
    ``params``: the keys of ``DEFAULTS``.  See the module docstring and docs/wear.md.
    """
    unknown = sorted(set(params) - set(DEFAULTS))
    if unknown:
        raise TypeError(f"unknown regime parameter {unknown[0]!r}; allowed: {', '.join(DEFAULTS)}")
    q = regime_quantities(report, asperity_area_by_body, contact_width)
    return classify_quantities(q, rule, **params)
