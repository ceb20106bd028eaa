"""Law descriptors: what a plugin hands the core.

A :class:`Law` is one small class of physics in one family (LAMMPS GRANULAR style): a name, the
jitted functions with the fixed signature of its family, its parameters (name, unit, allowed
range, default, docstring with the equation and its source) and the state it keeps.  Laws are
pure functions of scalars and a parameter array ``p`` (JAX-MD style); the core owns the loops,
the neighbour lists and the state arrays.

Family signatures (all ``@numba.njit``; ``p`` is the law's float64 parameter array in the order
of ``Law.params``; ``st, k``: the law's own state rows -- a 2D view ``(len(state), n)`` of
the state this law declares at that location -- and the element or pair index, for laws that
declare ``state``):

============  ==================================================================================
elasticity    ``normal(s, de, dsm, G, A, p) -> s_new``: a pair half's normal stress after its
              strain increment ``de`` and its element's mean-stress increment ``dsm`` (seed
              eq. 4 incremental: ``s + (2 G de + A dsm)``); ``shear(t, dg, G, p) -> t_new``
              (``t + 2 G dg``, tensorial gamma).  ``options={"mean_stress": True}`` asks the
              core to solve for ``dsm`` each step (pass 3); without it ``dsm`` is 0 and pass 3
              is not compiled.  The core splits a pair's length change between its halves by
              force equality with the half stiffness 2G: a law must be linear with that
              tangent (it may add terms that vanish on a homogeneous state).  A law that
              gives neither function gets the Hooke increments above
plasticity    ``return_map(seq, sm, eps_p, G, dt, st, i, p) -> (yielded, seq_new, d_eps_p)``:
              the element's trial von Mises and mean stress, its plastic strain; when
              ``yielded`` the core scales the deviators of the element's pair halves and
              sigma_zz by ``seq_new / seq`` and adds ``d_eps_p`` to eps_p;
              ``yield_stress(eps_p, p) -> sigma_y`` (at zero pressure),
              ``hardening(eps_p, p) -> d sigma_y / d eps_p`` (used by the conformance kit).
              A law that gives only these two gets the von Mises radial return (Wilkins)
fracture      ``breaks(s_a, s_b, t_a, t_b, sm_i, sm_j, seq_i, seq_j, p) -> bool``: the normal and
              shear stress of the pair's two halves, the mean and von Mises stress of its two
              elements (tension positive)
adhesion      ``traction(u, p) -> attractive normal stress at face separation u >= 0``;
              ``potential(u, p) -> integral_0^u traction`` (work per area); the core evaluates
              both at u = h 2/sqrt(3), h the pair's opening (a close-packed face then has the
              law's range, peak and work per area);
              ``Law.range(p)`` (plain Python) -> separation beyond which the traction is zero [m];
              ``Law.stiffness(p)`` (plain Python, optional) -> max |d traction / d u| [Pa/m] for
              the time-step check -- estimated numerically from ``traction`` when not given
              (laws with ``options={"secant": True}``, piecewise constant, have no check: the
              core applies the secant of the potential over each step)
friction      ``limit(sigma, tau, p) -> the largest |tau| a touching unbonded pair carries``
              (sigma tension positive).  A law with pair ``state`` gives instead
              ``update(v, dt, st, k, p)`` (called once a step for every touching unbonded
              pair, before its contact rules; ``v >= 0`` the tangential speed of its faces)
              and ``limit_state(sigma, tau, st, k, p)``, which the kernel calls in place of
              ``limit``; its ``limit(sigma, tau, p)`` is the limit at the initial state
============  ==================================================================================

Quiet steps (plasticity and fracture, optional): ``Law.quiet_below(p)`` (plain Python) ->
a stress level Q [Pa] such that, whenever every pair half's normal and shear stress and every
element's von Mises and mean stress have magnitudes below Q, the law does not act: ``breaks``
returns False, ``return_map`` does not yield, and the law's state does not change.  In a block
whose pairs are all bonded (the only pairs adhesion and friction laws touch are unbonded), the
kernel bounds those magnitudes from the pair stresses each step, and on a step where the bound
stays below the smallest Q of the scene's laws it skips the element-stress pass and the
scaling/breaking pass, whose results it knows: the trajectory is bit-identical to the step
that runs them (``tests/test_quiet_steps.py``).  A law that does not give ``quiet_below``
runs every step.  ``mcaframe.testing.check_law`` tests the claim on random stress states.

Law state: ``state=(StateVar(name, where, doc, initial, unit), ...)``, ``where`` = ``"element"``
or ``"pair"``.  The core allocates one float64 row per variable (``initial`` in every new
element or pair, also in pairs that a neighbour rebuild adds), hands the law its rows as
``st``, carries them through neighbour rebuilds, checkpoints (groups ``law_state_elements``
/ ``law_state_pairs``, by ``family.name``) and resume, and puts them in every snapshot
(``elements["family.name"]``, ``pairs["family.name"]``).  Two names are the core's own rows,
not allocated: ``eps_p`` (element, the plastic strain every plasticity law updates through
``d_eps_p``) and ``gap`` (pair, the opening of an unbonded pair).  A law without state costs
nothing: its kernel touches no state array.

A law's ``package`` is set by the registry: ``mcaframe`` for the bundled laws, the distribution
of an entry point, or the file name of a recipe-local law; ``package:name`` names a law when two
packages give the same name (:func:`mcaframe.registry.resolve`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

FAMILIES = ("elasticity", "plasticity", "fracture", "adhesion", "friction")
# the families whose laws may say below which stress they cannot act (Law.quiet_below)
QUIET_FAMILIES = ("plasticity", "fracture")
REQUIRED_FUNCTIONS = {
    # (elasticity: a law without normal/shear gets the many-body Hooke update of seed eq. 4;
    # plasticity: a law without return_map gets the von Mises radial return with its
    # yield_stress and hardening; kernel.compose)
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


#: state names that are rows of the core's own layout (not allocated as law state)
CORE_STATE = {"eps_p": "element", "gap": "pair"}
STATE_PLACES = ("element", "pair")
#: where each family's functions receive law state (``st, k`` arguments)
STATE_HOOKS = {"plasticity": ("element",), "friction": ("pair",)}


@dataclass(frozen=True)
class StateVar:
    """A state variable of a law: one float64 per element or per pair, allocated by the core
    with ``initial`` (unless it is one of the core's own rows, ``CORE_STATE``), handed to the
    law's functions, carried by rebuilds, checkpoints, resume and snapshots by name."""
    name: str
    where: str       # "element" or "pair"
    doc: str
    initial: float = 0.0
    unit: str = "1"

    @property
    def core(self) -> bool:
        return CORE_STATE.get(self.name) == self.where


class LawError(ValueError):
    """A law descriptor that cannot be used (raised where the plugin builds it)."""


BUNDLED_PACKAGE = "mcaframe"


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
    # plasticity and fracture, optional: p -> the stress level Q [Pa] below which the law
    # cannot act (see "Quiet steps" in the module docstring)
    quiet_below: Callable | None = None
    version: str = "1"
    package: str = ""                   # set by the registry (see the module docstring)

    def __post_init__(self):
        where = f"law {self.family}/{self.name}" if isinstance(self.name, str) else "law"
        if self.family not in FAMILIES:
            raise LawError(f"law {self.name!r}: unknown family {self.family!r}; allowed: "
                           + ", ".join(FAMILIES))
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise LawError(f"{where}: the name must be an identifier (letters, digits, _), "
                           f"got {self.name!r}")
        if not isinstance(self.params, tuple) or not all(isinstance(q, Parameter) for q in self.params):
            raise LawError(f"{where}: params must be a tuple of mcaframe.laws.Parameter")
        names = [q.name for q in self.params]
        if len(set(names)) != len(names) or "law" in names:
            raise LawError(f"{where}: parameter names must be unique and not 'law': {names}")
        self._check_state(where)
        missing = [f for f in self._required() if f not in self.functions]
        if missing:
            raise LawError(f"{where}: missing functions {missing} (the {self.family} family "
                           f"needs {list(self._required())})")
        for fname, fn in self.functions.items():
            if not hasattr(fn, "py_func"):
                raise LawError(f"{where}: function {fname!r} must be @numba.njit-compiled")
        if self.quiet_below is not None and (self.family not in QUIET_FAMILIES
                                             or not callable(self.quiet_below)):
            raise LawError(f"{where}: quiet_below= is a function p -> stress [Pa], given by "
                           f"a law of the families {', '.join(QUIET_FAMILIES)} only")
        self.stiffness_estimated = False
        if self.family == "adhesion":
            if self.range is None:
                raise LawError(f"{where}: an adhesion law must give range=, a function of the "
                               "parameter array p -> the separation [m] beyond which its "
                               "traction is zero")
            if self.stiffness is None and not self.options.get("secant"):
                # explicit integration needs the traction's slope: estimate it (the time-step
                # check in Integrator then always runs)
                self.stiffness = _estimated_stiffness(self)
                self.stiffness_estimated = True

    def _required(self) -> tuple[str, ...]:
        req = REQUIRED_FUNCTIONS[self.family]
        if self.family == "friction" and self.own_state("pair"):
            req = req + ("update", "limit_state")
        return req

    def _check_state(self, where: str) -> None:
        if not isinstance(self.state, tuple) or not all(isinstance(v, StateVar) for v in self.state):
            raise LawError(f"{where}: state must be a tuple of mcaframe.laws.StateVar")
        seen = set()
        for v in self.state:
            if v.where not in STATE_PLACES:
                raise LawError(f"{where}: state variable {v.name!r}: where={v.where!r}; allowed: "
                               + ", ".join(STATE_PLACES))
            if not isinstance(v.name, str) or not v.name.isidentifier() or v.name in seen:
                raise LawError(f"{where}: state variable names must be unique identifiers, got "
                               f"{v.name!r}")
            if v.name in CORE_STATE and not v.core:
                raise LawError(f"{where}: state variable {v.name!r} is the core's "
                               f"{CORE_STATE[v.name]} row; where={v.where!r} is not allowed")
            if not math.isfinite(float(v.initial)):
                raise LawError(f"{where}: state variable {v.name!r}: initial={v.initial!r}; "
                               "allowed: a finite number")
            seen.add(v.name)
        for v in self.own_state():
            if v.where not in STATE_HOOKS.get(self.family, ()):
                raise LawError(f"{where}: state variable {v.name!r}: the {self.family} family "
                               f"has no {v.where} state hook; allowed: "
                               + ", ".join(f"{f} ({w[0]})" for f, w in STATE_HOOKS.items()))

    def own_state(self, where: str | None = None) -> tuple[StateVar, ...]:
        """The state variables the core allocates for this law (not its own rows), at
        ``where`` (both places when None)."""
        return tuple(v for v in self.state if not v.core and (where is None or v.where == where))

    @property
    def qualified_name(self) -> str:
        """``package:name`` (just ``name`` before the registry has set the package)."""
        return f"{self.package}:{self.name}" if self.package else self.name

    @property
    def recorded_name(self) -> str:
        """The name a summary records: the plain name for a bundled law, else package:name."""
        return self.name if self.package in ("", BUNDLED_PACKAGE) else self.qualified_name

    def describe(self) -> str:
        # the docstring's first paragraph (its summary), not a line cut mid-sentence
        para = " ".join((self.doc or "").strip().split("\n\n")[0].split())
        pkg = "" if self.package in ("", BUNDLED_PACKAGE) else f" (package {self.package})"
        # the name a recipe uses (the registry sets it: package:name when two packages clash)
        listed = getattr(self, "listed_name", "") or self.recorded_name
        lines = [f"{self.family}/{listed}: {para}{pkg}"]
        if self.family == "elasticity" and not self.params:
            lines.append("    (reads density, youngs_modulus, poisson_ratio from [material])")
        for v in self.state:
            own = "the core's row" if v.core else f"initial {v.initial:g}"
            lines.append(f"    state {v.where}.{v.name} [{v.unit}] ({own}): {v.doc}")
        for p in self.params:
            d = "" if p.default is None else f", default {p.default:g}"
            src = f", from [material].{p.material_key}" if p.material_key else ""
            lines.append(f"    {p.name} [{p.unit}] in {p.allowed()}{d}{src}: {p.doc}")
        return "\n".join(lines)


STIFFNESS_SAMPLES = 4000


def estimate_stiffness(traction: Callable, rng: float, p) -> float:
    """max |d traction / d u| over 0 <= u < rng [Pa/m], from differences on a grid that is
    uniform over the range and geometric towards u = 0 (where smooth cohesive laws are
    stiffest).  A jump inside the range gives a huge value: such a law is infinitely stiff for
    an explicit step and needs the ``secant`` option."""
    import numpy as np
    rng = float(rng)
    if not (math.isfinite(rng) and rng > 0.0):
        return 0.0
    n = STIFFNESS_SAMPLES // 2
    u = np.unique(np.concatenate([np.linspace(0.0, rng, n, endpoint=False),
                                  rng * np.geomspace(1e-7, 1.0, n, endpoint=False), [0.0]]))
    u = u[np.concatenate([[True], np.diff(u) > 1e-6 * u[1:]])]   # no near-duplicate points
    t = np.array([float(traction(float(x), p)) for x in u])
    if not np.isfinite(t).all():
        return math.inf
    k = np.abs(np.diff(t) / np.diff(u))
    return float(k.max()) if k.size else 0.0


def _estimated_stiffness(law: Law) -> Callable:
    memo: dict = {}

    def stiffness(p):
        key = tuple(float(x) for x in p)
        if key not in memo:
            memo[key] = estimate_stiffness(law.functions["traction"], law.range(p), p)
        return memo[key]
    stiffness.estimated = True
    return stiffness
