"""The law checks of :mod:`mcaframe.testing` (direct calls of the law's functions) and the
driver :func:`check_law`.  The scene checks are in :mod:`mcaframe.testing.pairs`."""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from ..errors import UserError
from ..laws import FAMILIES, Law, Parameter
from ..model import Model, resolve_params
from ..units import to_si
from .context import FACE, _Ctx, _Fail, _need  # noqa: F401 (FACE: part of the kit's API)

# the seed paper's rail steel: the [material] a law's material_key parameters read by default
DEFAULT_MATERIAL = {"density": 7800.0, "youngs_modulus": 206e9, "poisson_ratio": 0.28,
                    "yield_stress": 600e6, "hardening_modulus": 1200e6,
                    "tensile_strength": 920e6}

CHECKS = ("documented", "validated", "pure", "finite_at_extremes", "zero_at_rest", "symmetric",
          "conservative", "stiffness", "hardening_consistent", "monotone", "set_param",
          "quiet_level",
          # scene checks (mcaframe.testing.pairs)
          "scene_at_rest", "scene_swap", "scene_path", "scene_set_param", "scene_parallel")


@dataclass
class CheckResult:
    name: str
    ok: bool
    detail: str = ""
    skipped: bool = False

    def __str__(self):
        tag = "skip" if self.skipped else ("ok" if self.ok else "FAIL")
        return f"[{tag}] {self.name}: {self.detail}"


@dataclass
class Report:
    law: str
    results: list[CheckResult] = field(default_factory=list)

    @property
    def failed(self) -> list[CheckResult]:
        return [r for r in self.results if not r.ok and not r.skipped]

    def __str__(self):
        return f"conformance of {self.law}:\n" + "\n".join(f"  {r}" for r in self.results)

    def get(self, name: str) -> CheckResult:
        for r in self.results:
            if r.name == name:
                return r
        raise KeyError(name)


class LawCheckError(AssertionError):
    def __init__(self, report: Report):
        super().__init__(str(report))
        self.report = report


from .quiet import quiet_level  # noqa: E402  (the check of Law.quiet_below)


# --------------------------------------------------------------------------------------------
def check_law(law: Law, values: dict | None = None, *, material: dict | None = None,
              scenes: bool = True, parallel: bool = False, context: dict | None = None,
              only: tuple[str, ...] | None = None, raise_on_failure: bool = True) -> Report:
    """Run the conformance checks on ``law`` (see :mod:`mcaframe.testing`)."""
    if not isinstance(law, Law):
        raise TypeError(f"check_law needs a mcaframe.laws.Law, got {law!r}")
    material = dict(DEFAULT_MATERIAL if material is None else material)
    report = Report(f"{law.family}/{law.qualified_name}")
    try:
        p = resolve_params(law, {"law": law.name, **(values or {})}, material,
                           source="check_law(values=...)")
    except UserError as e:
        report.results.append(CheckResult("reference_parameters", False, str(e)))
        if raise_on_failure:
            raise LawCheckError(report) from None
        return report
    ctx = _Ctx(law, p, material, values or {})
    todo = [(n, f) for n, f in _LAW_CHECKS if only is None or n in only]
    if scenes:
        from . import pairs
        todo += [(n, f) for n, f in pairs.scene_checks(parallel, context)
                 if only is None or n in only]
    for name, fn in todo:
        try:
            detail = fn(ctx)
            if isinstance(detail, tuple) and detail and detail[0] == "skip":
                report.results.append(CheckResult(name, True, detail[1], skipped=True))
            else:
                report.results.append(CheckResult(name, True, detail or ""))
        except _Fail as e:
            report.results.append(CheckResult(name, False, str(e)))
        except Exception as e:  # noqa: BLE001 -- a crash in a check is a failed check
            report.results.append(CheckResult(name, False, f"raised {type(e).__name__}: {e}"))
    if raise_on_failure and report.failed:
        raise LawCheckError(report)
    return report


# --------------------------------------------------------------------------------------------
# law checks
# --------------------------------------------------------------------------------------------
_SOURCE = re.compile(r"\b(1[5-9]|20)\d\d\b|\bseed\b|source|et al", re.I)


def _documented(c: _Ctx):
    law = c.law
    _need(law.doc and law.doc.strip(), "the law has no doc")
    _need("=" in law.doc or law.family == "elasticity" and law.options,
          "the doc gives no equation (no '=')")
    _need(_SOURCE.search(law.doc), "the doc names no source (a reference with its year, "
                                   "'seed', 'Source: ...')")
    for q in law.params:
        _need(q.doc and q.doc.strip(), f"parameter {q.name!r} has no doc")
        _need(q.unit, f"parameter {q.name!r} has no unit ('1' for a number)")
        try:
            one = to_si(f"1 {q.unit}" if q.unit != "1" else 1.0, q.unit, source="unit", key=q.name)
        except UserError as e:
            raise _Fail(f"parameter {q.name!r}: its unit {q.unit!r} is not understood ({e})")
        _need(abs(one - 1.0) < 1e-12, f"parameter {q.name!r}: unit {q.unit!r} is not SI")
        _need(q.lo <= q.hi, f"parameter {q.name!r}: empty range {q.allowed()}")
        if q.default is not None:
            _need(q.in_range(q.default), f"parameter {q.name!r}: default {q.default} outside "
                                         f"{q.allowed()}")
    text = law.describe()
    _need(all(q.name in text for q in law.params), "describe() does not list every parameter")
    return f"{len(law.params)} parameters with unit, range and doc"


def _outside(q: Parameter) -> list[float]:
    """Values just outside the allowed range (and a non-integer for a count)."""
    out = [math.nan, math.inf]
    if math.isfinite(q.lo):
        out.append(q.lo if q.lo_open else q.lo - max(abs(q.lo), 1.0) * 1e-3)
    if math.isfinite(q.hi):
        out.append(q.hi if q.hi_open else q.hi + max(abs(q.hi), 1.0) * 1e-3)
    if q.integer:
        out.append(_ref_value(q, 1.0) + 0.5)
    return out


def _validated(c: _Ctx):
    law = c.law
    n = 0
    for k, q in enumerate(law.params):
        for bad in _outside(q):
            tab = {"law": law.name, **c.values, q.name: bad}
            try:
                resolve_params(law, tab, c.material, source="recipe.toml")
            except UserError as e:
                msg = str(e)
                _need(f"laws.{law.family}.{q.name}" in msg and "allowed" in msg,
                      f"the error for {q.name} = {bad} does not name the key and what is "
                      f"allowed: {msg}")
                n += 1
                continue
            raise _Fail(f"{q.name} = {bad} accepted; allowed {q.allowed()}")
        # a value with its unit gives the SI number
        if q.unit != "1":
            v = float(c.p[k])
            got = resolve_params(law, {"law": law.name, **c.values, q.name: f"{v!r} {q.unit}"},
                                 c.material, source="recipe.toml")[k]
            _need(math.isclose(got, v, rel_tol=1e-12, abs_tol=0.0) or got == v,
                  f"{q.name} = '{v} {q.unit}' read as {got}")
            wrong = "1 s" if q.unit != "s" else "1 m"
            try:
                resolve_params(law, {"law": law.name, **c.values, q.name: wrong}, c.material,
                               source="recipe.toml")
            except UserError:
                n += 1
            else:
                raise _Fail(f"{q.name} = {wrong!r} (a wrong dimension) accepted")
        m = Model({law.family: law}, {law.family: c.p.copy()})
        for bad in _outside(q):
            try:
                m.set_param(law.family, q.name, bad)
            except UserError:
                continue
            raise _Fail(f"Model.set_param accepted {q.name} = {bad}")
    try:
        resolve_params(law, {"law": law.name, **c.values, "no_such_key": 1.0}, c.material,
                       source="recipe.toml")
    except UserError:
        n += 1
    else:
        raise _Fail("an unknown parameter key was accepted")
    return f"{n} bad values refused with the key and the allowed range"


def _ref_value(q: Parameter, ref: float) -> float:
    return ref


def _extremes(q: Parameter, ref: float) -> list[float]:
    """The ends of the allowed range (just inside an open end), or far out for an open one."""
    scale = max(abs(ref), 1e-300) if ref != 0 else 1.0
    vals = []
    if math.isfinite(q.lo):
        vals.append(q.lo + (max(abs(q.lo), scale) * 1e-9 if q.lo_open else 0.0))
    else:
        vals.append(-1e6 * scale)
    if math.isfinite(q.hi):
        vals.append(q.hi - (max(abs(q.hi), scale) * 1e-9 if q.hi_open else 0.0))
    else:
        vals.append(1e6 * scale)
    if q.integer:
        vals = [float(math.ceil(v)) if i == 0 else float(math.floor(v)) for i, v in enumerate(vals)]
    return [v for v in vals if q.in_range(v)]


def _outputs(c: _Ctx, p: np.ndarray) -> list:
    """The law's outputs over a grid of its arguments at parameters ``p``."""
    law, fam = c.law, c.law.family
    out = []
    if fam == "plasticity":
        for ep in (0.0, 1e-6, 1e-3, 0.1, 1.0, 10.0):
            out += [c.fn("yield_stress")(ep, p), c.fn("hardening")(ep, p)]
    elif fam == "fracture":
        f = c.fn("breaks")
        for s in (-1e10, -1e8, 0.0, 1e8, 1e10):
            for t in (0.0, 1e8):
                out.append(float(bool(f(s, s, t, -t, s / 3, s / 3, abs(s) + t, abs(s) + t, p))))
        for v in _PATHS.values():
            out.append(_break_load(f, v, p))
    elif fam == "adhesion":
        r = float(law.range(p))
        out.append(r)
        for u in np.concatenate([[0.0], r * np.array([1e-6, 0.01, 0.3, 0.999, 1.0, 2.0])]):
            out += [c.fn("traction")(float(u), p), c.fn("potential")(float(u), p)]
        if law.stiffness is not None:
            out.append(float(law.stiffness(p)))
    elif fam == "friction":
        for s in (-1e10, -1e8, 0.0, 1e8):
            for t in (-1e9, 0.0, 1e9):
                out.append(c.fn("limit")(s, t, p))
    return out


def _pure(c: _Ctx):
    if not c.law.functions:
        return ("skip", "no hot-path functions (options only)")
    p0 = c.p.copy()
    a = _outputs(c, c.p)
    b = _outputs(c, c.p)
    _need(np.array_equal(np.asarray(a, float), np.asarray(b, float), equal_nan=True),
          "two calls with the same arguments gave different results (hidden state?)")
    _need(np.array_equal(p0, c.p), "a law function changed its parameter array p")
    return f"{len(a)} outputs reproducible, p unchanged"


def _finite(c: _Ctx):
    if not c.law.functions:
        return ("skip", "no hot-path functions (options only)")
    n = 0
    for k, q in enumerate(c.law.params):
        for v in _extremes(q, float(c.p[k])):
            try:
                out = np.asarray(_outputs(c, c.with_param(k, v)), float)
            except Exception as e:  # noqa: BLE001 (ZeroDivisionError and the like)
                raise _Fail(f"{type(e).__name__} ({e}) at {q.name} = {v:g} (allowed "
                            f"{q.allowed()})") from None
            _need(np.isfinite(out).all(),
                  f"non-finite output at {q.name} = {v:g} (allowed {q.allowed()})")
            n += 1
    out = np.asarray(_outputs(c, c.p), float)
    _need(np.isfinite(out).all(), "non-finite output at the reference parameters")
    return f"finite at {n} range ends"


def _zero_at_rest(c: _Ctx):
    law, p, fam = c.law, c.p, c.law.family
    if fam == "fracture":
        _need(not c.fn("breaks")(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, p),
              "an unloaded bond breaks")
        return "an unloaded bond holds"
    if fam == "plasticity":
        sy = c.fn("yield_stress")(0.0, p)
        _need(sy > 0.0, f"yield stress at eps_p = 0 is {sy:g} <= 0: an unloaded element yields")
        return f"sigma_y(0) = {sy:g} Pa"
    if fam == "adhesion":
        for u in (0.0, -1e-12, -1e-6):
            _need(c.fn("potential")(u, p) == 0.0, f"potential({u:g}) != 0 (it must be 0 at and "
                                                  "below contact)")
        for u in (-1e-12, -1e-6):
            _need(c.fn("traction")(u, p) == 0.0, f"traction({u:g}) != 0 in overlap")
        return "potential 0 at contact, no traction in overlap"
    if fam == "friction":
        lim = c.fn("limit")(0.0, 0.0, p)
        _need(lim >= 0.0, f"limit(0, 0) = {lim:g} < 0")
        return f"limit(0, 0) = {lim:g}"
    return ("skip", "no hot-path function; see scene_at_rest")


def _symmetric(c: _Ctx):
    fam, p = c.law.family, c.p
    rng = np.random.default_rng(1)
    if fam == "fracture":
        f = c.fn("breaks")
        for _ in range(400):
            sa, sb, ta, tb, smi, smj = rng.normal(0.0, 1e9, 6)
            seqi, seqj = abs(rng.normal(0.0, 1e9, 2))
            _need(bool(f(sa, sb, ta, tb, smi, smj, seqi, seqj, p))
                  == bool(f(sb, sa, tb, ta, smj, smi, seqj, seqi, p)),
                  f"breaks() changes when i and j swap (s = {sa:.3g}, {sb:.3g}, t = {ta:.3g}, "
                  f"{tb:.3g}, sm = {smi:.3g}, {smj:.3g}, seq = {seqi:.3g}, {seqj:.3g})")
        return "breaks() unchanged under i <-> j on 400 random states"
    if fam == "friction":
        f = c.fn("limit")
        for _ in range(400):
            s, t = rng.normal(0.0, 1e9, 2)
            a, b = f(s, t, p), f(s, -t, p)
            _need(a == b, f"limit(sigma, tau) != limit(sigma, -tau) at {s:.3g}, {t:.3g}: "
                          "the limit must not depend on the sign of tau (i <-> j flips it)")
        return "limit even in tau on 400 random states"
    if fam == "adhesion":
        return ("skip", "a function of the opening only; see scene_swap")
    return ("skip", "element-level law; see scene_swap")


def _grid(r: float, n: int = 20001) -> np.ndarray:
    return np.linspace(0.0, r, n)


def _conservative(c: _Ctx):
    law, p = c.law, c.p
    if law.family != "adhesion":
        return ("skip", "not an adhesion law")
    r = float(law.range(p))
    _need(math.isfinite(r) and r > 0.0, f"range(p) = {r!r}: it must be a finite length > 0")
    T, P = c.fn("traction"), c.fn("potential")
    u = _grid(r)
    t = np.array([T(float(x), p) for x in u])
    pot = np.array([P(float(x), p) for x in u])
    W = float(P(r, p))
    _need(W >= 0.0, f"work of separation potential(range) = {W:g} < 0")
    _need((t >= -1e-12 * max(t.max(), 1e-300)).all(), "a negative (repulsive) traction: contact "
          "repulsion is the core's; an adhesion law gives attraction only")
    # work of separation = potential(range) = integral of the traction (trapezoid)
    integ = np.concatenate([[0.0], np.cumsum(0.5 * (t[1:] + t[:-1]) * np.diff(u))])
    scale = max(W, t.max() * r, 1e-300)
    err = float(np.abs(integ - pot).max())
    _need(err <= 2e-3 * scale, f"potential differs from the integral of the traction by "
                               f"{err / scale:.2e} of the work (tolerance 2e-3)")
    # traction = d potential / d u (central differences, away from the ends)
    if not law.options.get("secant"):
        du = 1e-5 * r
        xs = r * np.linspace(0.02, 0.98, 97)
        d = np.array([(P(float(x + du), p) - P(float(x - du), p)) / (2 * du) for x in xs])
        tt = np.array([T(float(x), p) for x in xs])
        e2 = float(np.abs(d - tt).max())
        _need(e2 <= 1e-3 * max(t.max(), 1e-300), f"traction != d potential / d u: "
                                                 f"{e2 / t.max():.2e} of the peak")
    for x in (1.0001 * r, 1.5 * r, 10.0 * r):
        _need(T(x, p) == 0.0, f"traction({x:g}) != 0 beyond the range {r:g} m")
        _need(P(x, p) == W, f"potential({x:g}) != potential(range): not flat beyond the range")
    return f"work of separation {W:.4g} J/m^2, integral matches to {err / scale:.1e}"


def _stiffness(c: _Ctx):
    law, p = c.law, c.p
    if law.family != "adhesion":
        return ("skip", "not an adhesion law")
    if law.options.get("secant"):
        return ("skip", "secant law (piecewise constant): no traction slope limits the step")
    _need(law.stiffness is not None, "no stiffness (neither given nor estimated)")
    r = float(law.range(p))
    T = c.fn("traction")
    u = np.unique(np.concatenate([_grid(r, 40001)[:-1], r * np.geomspace(1e-8, 1.0, 4000, endpoint=False)]))
    u = u[np.concatenate([[True], np.diff(u) > 1e-6 * u[1:]])]   # no near-duplicate points
    t = np.array([T(float(x), p) for x in u])
    kmax = float(np.abs(np.diff(t) / np.diff(u)).max())
    k = float(law.stiffness(p))
    _need(math.isfinite(k) and k > 0.0, f"stiffness(p) = {k!r}")
    _need(k >= 0.99 * kmax, f"stiffness {k:.4g} Pa/m is below the traction's measured slope "
                            f"{kmax:.4g} Pa/m: the time-step check would pass unstable steps")
    _need(k <= 10.0 * kmax, f"stiffness {k:.4g} Pa/m is over 10 x the measured slope "
                            f"{kmax:.4g} Pa/m: it refuses stable steps")
    from .pairs import stiffness_limit_honoured
    msg = stiffness_limit_honoured(c, k)
    how = "estimated" if getattr(law, "stiffness_estimated", False) else "given"
    return f"stiffness {k:.4g} Pa/m ({how}) vs measured slope {kmax:.4g}; {msg}"


def _hardening(c: _Ctx):
    if c.law.family != "plasticity":
        return ("skip", "not a plasticity law")
    Y, H, p = c.fn("yield_stress"), c.fn("hardening"), c.p
    worst = 0.0
    for ep in np.concatenate([[1e-4], np.geomspace(1e-3, 2.0, 30)]):
        h = 1e-6 * max(ep, 1e-4)
        d = (Y(ep + h, p) - Y(ep - h, p)) / (2 * h)
        a = H(ep, p)
        scale = max(abs(d), abs(Y(ep, p)) * 1e-3, 1.0)
        worst = max(worst, abs(a - d) / scale)
    _need(worst < 1e-4, f"hardening() differs from d yield_stress / d eps_p by {worst:.2e} "
                        "(relative): the radial return's Newton step uses it")
    return f"hardening = d sigma_y / d eps_p to {worst:.1e}"


# proportional loading paths of a bond (s_a, s_b, t_a, t_b, sm_i, sm_j, seq_i, seq_j) per Pa
_PATHS = {"tension": (1.0, 1.0, 0.0, 0.0, 1 / 3, 1 / 3, 1.0, 1.0),
          "shear": (0.0, 0.0, 1.0, 1.0, 0.0, 0.0, math.sqrt(3), math.sqrt(3)),
          "tension+shear": (1.0, 0.8, 0.5, 0.5, 0.5, 0.4, 1.2, 1.1)}


def _break_load(f, v, p) -> float:
    """The load factor at which the bond first breaks along path ``v`` (bisection on a log
    scale between 1 Pa and 1e15 Pa; inf if it never does)."""
    lo, hi = 0.0, 15.0
    if not f(*(x * 10.0 ** hi for x in v), p):
        return math.inf
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if f(*(x * 10.0 ** mid for x in v), p):
            hi = mid
        else:
            lo = mid
    return 10.0 ** hi


def _monotone(c: _Ctx):
    if c.law.family != "fracture":
        return ("skip", "not a fracture law")
    f, p = c.fn("breaks"), c.p
    # proportional loading along three paths: uniaxial tension of a bond, shear, both
    paths = _PATHS
    found = {}
    for name, v in paths.items():
        lam = np.geomspace(1e3, 1e13, 400)
        b = np.array([bool(f(*(x * l for x in v), p)) for l in lam])
        if b.any():
            k = int(np.argmax(b))
            _need(b[k:].all(), f"along {name} the bond breaks at {lam[k]:.3g} Pa but holds "
                               "at a higher load")
            found[name] = lam[k]
    _need(found, "the bond never breaks along tension, shear or tension+shear up to 1e13 Pa")
    return "monotone; breaks at " + ", ".join(f"{k} {v:.3g} Pa" for k, v in found.items())


def _set_param(c: _Ctx):
    law = c.law
    if not law.params:
        return ("skip", "no parameters")
    m = Model({law.family: law}, {law.family: c.p.copy()})
    arr = m.params[law.family]
    changed = []
    for k, q in enumerate(law.params):
        new = _other_value(q, float(c.p[k]))
        if new is None:
            continue
        before = np.asarray(_outputs(c, arr), float) if law.functions else None
        m.set_param(law.family, q.name, new)
        _need(m.params[law.family] is arr, "set_param replaced the parameter array: the "
                                           "kernel holds the old one")
        _need(arr[k] == new and m.param(law.family, q.name) == new, f"{q.name} not set")
        if law.functions:
            after = np.asarray(_outputs(c, arr), float)
            if not np.array_equal(before, after, equal_nan=True):
                changed.append(q.name)
        m.set_param(law.family, q.name, float(c.p[k]))
    if law.functions:
        _need(changed, "no parameter changes any output of the law's functions: they ignore p "
                       "(constants baked in at compile time?)")
    return "in place; outputs follow " + (", ".join(changed) if changed else "(no functions)")


def _other_value(q: Parameter, v: float) -> float | None:
    for cand in (v * 1.5, v * 0.5, v + 1.0, v - 1.0, q.lo if math.isfinite(q.lo) else None,
                 q.hi if math.isfinite(q.hi) else None):
        if cand is not None and cand != v and q.in_range(cand):
            return float(math.floor(cand)) if q.integer and q.in_range(math.floor(cand)) and \
                math.floor(cand) != v else (None if q.integer and cand != int(cand) else cand)
    return None


_LAW_CHECKS = (
    ("documented", _documented), ("validated", _validated), ("pure", _pure),
    ("finite_at_extremes", _finite), ("zero_at_rest", _zero_at_rest),
    ("symmetric", _symmetric), ("conservative", _conservative), ("stiffness", _stiffness),
    ("hardening_consistent", _hardening), ("monotone", _monotone), ("set_param", _set_param),
    ("quiet_level", quiet_level),
)

assert all(n in CHECKS for n, _ in _LAW_CHECKS) and set(FAMILIES)
