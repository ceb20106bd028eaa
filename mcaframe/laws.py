"""Law descriptors: what a plugin hands the core.

A :class:`Law` is one small class of physics in one family (LAMMPS GRANULAR style): a name, the
jitted functions with the fixed signature of its family, its parameters (name, unit, allowed
range, default, docstring with the equation and its source) and the state it keeps.  Laws are
pure functions of scalars and a parameter array ``p`` (JAX-MD style); the core owns the loops,
the neighbour lists and the state arrays.

Family signatures (all ``@numba.njit``; ``p`` is the law's float64 parameter array in the order
of ``Law.params``):

============  ==================================================================================
elasticity    no hot-path function: ``options["many_body"]`` selects the many-body mean-stress
              term of seed eq. 4 (True) or a bare pair law (False)
plasticity    ``yield_stress(eps_p, p) -> sigma_y``; ``hardening(eps_p, p) -> d sigma_y / d eps_p``
fracture      ``breaks(s_a, s_b, t_a, t_b, sm_i, sm_j, seq_i, seq_j, p) -> bool``
adhesion      ``traction(h, p) -> attractive normal stress at opening h >= 0``;
              ``potential(h, p) -> integral_0^h traction`` (work per area);
              ``range(p)`` (plain Python) -> opening beyond which the traction is zero [m]
friction      ``limit(sigma, tau, p) -> the largest |tau| a touching unbonded pair carries``
============  ==================================================================================
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

FAMILIES = ("elasticity", "plasticity", "fracture", "adhesion", "friction")
REQUIRED_FUNCTIONS = {
    "elasticity": (),
    "plasticity": ("yield_stress", "hardening"),
    "fracture": ("breaks",),
    "adhesion": ("traction", "potential"),
    "friction": ("limit",),
}


@dataclass(frozen=True)
class Parameter:
    """One law parameter.

    ``material_key``: if set, the value is read from ``[material]`` under that key when the law
    table does not give it (e.g. Wilkins reads ``yield_stress``)."""
    name: str
    unit: str
    doc: str
    default: float | None = None
    lo: float = float("-inf")
    hi: float = float("inf")
    lo_open: bool = False
    hi_open: bool = False
    material_key: str | None = None
    integer: bool = False          # a count: whole numbers only

    def allowed(self) -> str:
        # an infinite bound is never reached: values are finite numbers (checked in in_range)
        lo = "(" if self.lo_open or math.isinf(self.lo) else "["
        hi = ")" if self.hi_open or math.isinf(self.hi) else "]"
        u = f" {self.unit}" if self.unit and self.unit != "1" else ""
        whole = "a whole number in " if self.integer else ""
        return f"{whole}{lo}{self.lo:g}, {self.hi:g}{hi}{u}"

    def in_range(self, v: float) -> bool:
        if not math.isfinite(v) or (self.integer and v != int(v)):
            return False
        if self.lo_open and not v > self.lo:
            return False
        if not self.lo_open and not v >= self.lo:
            return False
        if self.hi_open and not v < self.hi:
            return False
        if not self.hi_open and not v <= self.hi:
            return False
        return True


@dataclass(frozen=True)
class StateVar:
    """A state variable a law relies on (recorded and checkpointed by name)."""
    name: str
    where: str       # "element" or "pair"
    doc: str


@dataclass
class Law:
    family: str
    name: str
    doc: str
    params: tuple[Parameter, ...] = ()
    functions: dict[str, Callable] = field(default_factory=dict)
    state: tuple[StateVar, ...] = ()
    options: dict[str, Any] = field(default_factory=dict)
    range: Callable | None = None       # adhesion only: p -> interaction range [m]
    stiffness: Callable | None = None   # adhesion, optional: p -> max |d traction / d u| [Pa/m]
    version: str = "1"

    def __post_init__(self):
        if self.family not in FAMILIES:
            raise ValueError(f"law {self.name!r}: unknown family {self.family!r}")
        missing = [f for f in REQUIRED_FUNCTIONS[self.family] if f not in self.functions]
        if missing:
            raise ValueError(f"law {self.family}/{self.name}: missing functions {missing}")
        if self.family == "adhesion" and self.range is None:
            raise ValueError(f"adhesion law {self.name!r} must give range(p)")

    def describe(self) -> str:
        # the docstring's first paragraph (its summary), not a line cut mid-sentence
        para = " ".join((self.doc or "").strip().split("\n\n")[0].split())
        lines = [f"{self.family}/{self.name}: {para}"]
        if self.family == "elasticity" and not self.params:
            lines.append("    (reads density, youngs_modulus, poisson_ratio from [material])")
        for p in self.params:
            d = "" if p.default is None else f", default {p.default:g}"
            src = f", from [material].{p.material_key}" if p.material_key else ""
            lines.append(f"    {p.name} [{p.unit}] in {p.allowed()}{d}{src}: {p.doc}")
        return "\n".join(lines)
