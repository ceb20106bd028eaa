"""The scene checks of :mod:`mcaframe.testing`: two- and three-element systems run through the
core with the law under test (one serial kernel per combination of laws; the parallel one only
for ``parallel=True``).

Every system has, besides the elements under test, one free spectator element far away (it
never interacts).  It kept the cell grid of the neighbour search that came before the k-d tree
of :func:`mcaframe.neighbours.find_pairs` at least three cells wide, and stays so that the
scenes, and their results, are the ones the kit has always run.

Elements: d = 25 um, thickness d, the [material] of the check (rail steel by default); element
0 at the origin, element 1 at (d, 0).  "Fixed" and "driven" elements have all three velocity
components prescribed, so a two-element path is purely kinematic: the pair's forces are the
law's and the core's response to a known history, with no dynamics.
"""
from __future__ import annotations

import math

import numpy as np

from .. import layout as L
from ..errors import UnstableTimeStep
from ..integrator import Integrator
from ..model import Model, resolve_params
from ..system import Material, SceneData, System
from .context import FACE, _Ctx, _Fail, _need

D = 25e-6
ALL = L.BC_X | L.BC_Y | L.BC_ROT
S_FACE = D * D / math.sqrt(3.0)           # seed eq. 1: S0 = 2 R h / sqrt(3), R = d/2, h = d
CELL = math.sqrt(3.0) / 2.0 * D * D      # area of a hexagonal cell of width d


def _material(c: _Ctx) -> Material:
    m = c.material
    return Material(m["density"], m["youngs_modulus"], m["poisson_ratio"])


def _system(c: _Ctx, x, body, group, bcmask, bcv) -> System:
    x = list(x) + [(8 * D, 8 * D)]                # the spectator
    n = len(x)
    body = list(body) + [max(body) + 1]
    group = list(group) + [0]
    bcmask = list(bcmask) + [0]
    bcv = list(bcv) + [(0.0, 0.0)]
    sd = SceneData(x=np.asarray(x, float), d=D, thickness=D, body=np.asarray(body, np.int32),
                   group=np.asarray(group, np.int8), bcmask=np.asarray(bcmask, np.int32),
                   bcv=np.asarray(bcv, float), materials=[_material(c)],
                   material=np.zeros(n, np.int32))
    return System(sd)


def _pair(c: _Ctx, bonded: bool, swap: bool, v=(0.0, 0.0)) -> tuple[System, int]:
    """Two elements at (0, 0) (fixed) and (d, 0) (driven at ``v``); ``swap`` lists the driven
    one first (so it is the pair's i).  Returns the system and the driven element's index."""
    xs = [(0.0, 0.0), (D, 0.0)]
    grp = [1, 2]
    bcv = [(0.0, 0.0), v]
    body = [0, 0] if bonded else [0, 1]
    if swap:
        xs, grp, bcv = xs[::-1], grp[::-1], bcv[::-1]
    s = _system(c, xs, body, grp, [ALL, ALL], bcv)
    return s, (0 if swap else 1)


def _model(c: _Ctx, context: dict | None, p: np.ndarray | None = None) -> Model:
    laws = {c.law.family: c.law}
    params = {c.law.family: (c.p if p is None else p).copy()} if c.law.family != "elasticity" else {}
    for fam, (law, values) in (context or {}).items():
        if fam == c.law.family:
            continue
        laws[fam] = law
        if fam != "elasticity":
            params[fam] = resolve_params(law, {"law": law.name, **(values or {})}, c.material,
                                         source="check_law(context=...)")
    return Model(laws, params)


def _dt(c: _Ctx, system: System, model: Model) -> float | None:
    """A time step under half the adhesion stiffness limit (None: the default)."""
    law = model.law("adhesion")
    if law is None or law.stiffness is None:
        return None
    k = float(law.stiffness(model.params["adhesion"]))
    if k <= 0:
        return None
    m = float(system.E[L.EMASS].min())
    lim = 2.0 / math.sqrt(2.0 * k * FACE * system.face_area / m)
    integ_dt = 0.25 * D / _material(c).p_wave_speed()
    return min(integ_dt, 0.4 * lim)


def _integrator(c: _Ctx, s: System, model: Model, parallel: bool = False) -> Integrator:
    # the general (per-material) path of the kernel: the checks test the law through the core,
    # and this kernel compiles about a quarter faster than the constant-coefficient one (the
    # plugin author's edit loop); the core's own suite checks that the two paths agree.  No
    # quiet steps either (one variant less to compile): the check quiet_level tests the law's
    # quiet_below itself, and tests/test_quiet_steps.py the kernel's use of it
    return Integrator(s, model, dt=_dt(c, s, model), parallel=parallel, uniform=False,
                      quiet_steps=False)


def stiffness_limit_honoured(c: _Ctx, k: float) -> str:
    """The Integrator refuses a step above the explicit limit of the law's stiffness and takes
    one well below it.  Expectation written out here: two elements of mass m = rho (sqrt 3/2)
    d^2 h joined by a spring dF/dh = k (2/sqrt 3) S (the core evaluates the law at
    u = h 2/sqrt 3), S = d h / sqrt 3; velocity Verlet is stable for dt < 2 / omega,
    omega = sqrt(2 k_s / m)."""
    mat = _material(c)
    m = mat.density * CELL * D
    ks = k * FACE * S_FACE
    lim = 2.0 / math.sqrt(2.0 * ks / m)
    s, _ = _pair(c, bonded=False, swap=False)
    model = Model({"adhesion": c.law}, {"adhesion": c.p.copy()})
    lattice = 0.5 * D / mat.p_wave_speed()           # the lattice's own limit (integrator)
    if 1.02 * lim < lattice:
        try:
            Integrator(s, model, dt=1.02 * lim, uniform=False)
        except UnstableTimeStep:
            pass
        else:
            raise _Fail(f"a time step 1.02 x the stability limit {lim:.3e} s of the law's "
                        f"stiffness was accepted")
        ok = min(0.5 * lim, 0.9 * lattice)
        try:
            Integrator(_pair(c, bonded=False, swap=False)[0], model, dt=ok, uniform=False)
        except UnstableTimeStep as e:
            raise _Fail(f"a time step {ok:.3e} s, half the stability limit {lim:.3e} s, was "
                        f"refused: {e}")
        return f"dt above 2/omega = {lim:.3e} s refused, {ok:.3e} s taken"
    return f"2/omega = {lim:.3e} s is above the lattice's limit {lattice:.3e} s: not binding"


# --------------------------------------------------------------------------------------------
# paths: one loading history per family, returning what the checks compare
# --------------------------------------------------------------------------------------------
def _path(c: _Ctx, context, *, swap=False, parallel=False, p=None, model=None) -> dict:
    model = model or _model(c, context, p)
    fam = c.law.family
    return {"adhesion": _adhesion_path, "fracture": _fracture_path,
            "plasticity": _plasticity_path, "friction": _friction_path,
            "elasticity": _elastic_path}[fam](c, model, swap, parallel)


def _run(integ, n, each=None):
    hist = []
    for _ in range(n):
        integ.advance(1)
        r = integ.reactions()
        hist.append((r["driven_fx"], r["driven_fy"]))
        if each is not None and each(integ) is False:
            break
    return np.array(hist)


def _adhesion_path(c, model, swap, parallel):
    """Pull a touching unbonded pair apart along its axis: fast (strain 1e-5 per step) while
    it is stretched elastically towards the traction at contact, then slowly (400 steps for
    the range) from just before it opens until the opening is 1.25 x the range."""
    law, pa = model.law("adhesion"), model.params["adhesion"]
    r = float(law.range(pa))
    cap = float(law.functions["traction"](0.0, pa))
    s, k = _pair(c, bonded=False, swap=swap)
    integ = _integrator(c, s, model, parallel)
    v_slow = r / FACE / (400 * integ.dt)
    v_fast = max(1e-5 * D / integ.dt, v_slow)
    slow = cap <= 0.0
    s.E[L.EBCVX, k] = v_slow if slow else v_fast
    compile_s = integ.compile()
    hist, gaps, opened = [], [], []
    for _ in range(100000):
        integ.advance(1)
        sy = integ.sys
        q = int(np.argmax(sy.PI[L.QSTATE] == 2))
        rr = integ.reactions()
        hist.append((rr["driven_fx"], rr["driven_fy"]))
        is_open = sy.PI[L.QSUB, q] == L.OPEN
        gaps.append(float(sy.PF[L.PGAP, q]) if is_open else 0.0)
        opened.append(bool(is_open))
        if not slow and (is_open or sy.PF[L.PSA, q] >= 0.98 * cap):
            slow = True
            s.E[L.EBCVX, k] = v_slow
        if is_open and gaps[-1] * FACE > 1.25 * r:
            break
    hist = np.array(hist)
    g = np.array(gaps)
    op = np.array(opened)
    dg = np.diff(np.concatenate([[0.0], g]))
    work_open = float(np.sum(np.abs(hist[:, 0])[op] * dg[op]))
    return {"integ": integ, "hist": hist, "range": r, "compile_s": compile_s,
            "energies": integ.energies(), "work_open": work_open,
            "peak_open": float(np.abs(hist[op, 0]).max()) if op.any() else 0.0,
            "opened": bool(op.any())}


def _pulled_bond(c, model, swap, parallel):
    """A bonded pair whose driven element ``k`` moves apart at a strain of 1e-5 per step (speed
    ``v``): (system, k, integrator, compile time, v)."""
    s, k = _pair(c, bonded=True, swap=swap)
    integ = _integrator(c, s, model, parallel)
    compile_s = integ.compile()
    v = 1e-5 * D / integ.dt
    s.E[L.EBCVX, k] = v
    return s, k, integ, compile_s, v


def _fracture_path(c, model, swap, parallel):
    law, pf = model.law("fracture"), model.params["fracture"]
    f = law.functions["breaks"]
    _, _, integ, compile_s, _ = _pulled_bond(c, model, swap, parallel)
    states = []

    def each(it):
        sy = it.sys
        live = sy.PI[L.QSTATE] == 1
        if not live.any():
            return False
        q = int(np.argmax(live))
        i, j = sy.PI[L.QI, q], sy.PI[L.QJ, q]
        st = (sy.PF[L.PSA, q], sy.PF[L.PSB, q], sy.PF[L.PTA, q], sy.PF[L.PTB, q],
              sy.E[L.ESM, i], sy.E[L.ESM, j], sy.E[L.ESEQ, i], sy.E[L.ESEQ, j])
        states.append(tuple(float(x) for x in st))
        return True
    hist = _run(integ, 20000, each)
    broken = int(integ.acc[L.ABROKEN])
    return {"integ": integ, "hist": hist, "states": states, "broken": broken, "fn": f, "p": pf,
            "compile_s": compile_s}


def _plasticity_path(c, model, swap, parallel):
    law, pp = model.law("plasticity"), model.params["plasticity"]
    Y = law.functions["yield_stress"]
    s, k, integ, compile_s, v = _pulled_bond(c, model, swap, parallel)
    rec = []

    def each(it):
        E = it.sys.E
        rec.append((float(E[L.ESEQ, 0]), float(E[L.EEPS, 0]), float(E[L.ESEQ, 1]),
                    float(E[L.EEPS, 1]), float(E[L.ESM, 0]), float(E[L.ESM, 1])))
        return True
    # load until the plastic strain reaches 2e-3 (at most strain 0.2), then unload half way
    n = 0
    while n < 20000 and max(integ.sys.E[L.EEPS, :2]) < 2e-3:
        _run(integ, 50, each)
        n += 50
    n_load = len(rec)
    s.E[L.EBCVX, k] = -v
    _run(integ, max(50, n_load // 4), each)
    if "yield_at" in law.functions:           # a pressure-dependent yield stress
        Ym = law.functions["yield_at"]
    else:
        def Ym(ep, sm, p):
            return Y(ep, p)
    return {"integ": integ, "rec": np.array(rec), "n_load": n_load, "Y": Y, "Ym": Ym, "p": pp,
            "compile_s": compile_s, "hist": np.array([[r[0], r[1]] for r in rec])}


def _friction_path(c, model, swap, parallel):
    law, pq = model.law("friction"), model.params["friction"]
    s, k = _pair(c, bonded=False, swap=swap)
    integ = _integrator(c, s, model, parallel)
    compile_s = integ.compile()
    v = 1e-5 * D / integ.dt
    s.E[L.EBCVX, k] = -v                           # compress to strain 1e-3
    h1 = _run(integ, 100)
    s.E[L.EBCVX, k] = 0.0
    s.E[L.EBCVY, k] = v                            # then shear
    rec = []

    def each(it):
        sy = it.sys
        q = int(np.argmax(sy.PI[L.QSTATE] == 2))
        rec.append(tuple(float(sy.PF[f, q]) for f in (L.PSA, L.PSB, L.PTA, L.PTB)))
        states.append(sy.PS[:, q:q + 1].copy())
        return True
    states: list = []
    h2 = _run(integ, 400, each)
    f = law.functions["limit"]
    ls = law.functions.get("limit_state")

    def fn(k, s, t, p):        # the limit at record k (a law with pair state: of its state)
        return f(s, t, p) if ls is None else ls(s, t, states[k], 0, p)
    return {"integ": integ, "hist": np.concatenate([h1, h2]), "rec": np.array(rec),
            "fn": fn, "p": pq, "compile_s": compile_s}


def _elastic_path(c, model, swap, parallel):
    s, k = _pair(c, bonded=True, swap=swap)
    integ = _integrator(c, s, model, parallel)
    compile_s = integ.compile()
    v = 1e-5 * D / integ.dt
    s.E[L.EBCVX, k] = v
    h1 = _run(integ, 100)
    s.E[L.EBCVX, k] = -v
    h2 = _run(integ, 100)
    return {"integ": integ, "hist": np.concatenate([h1, h2]), "load": h1, "unload": h2,
            "compile_s": compile_s}


# --------------------------------------------------------------------------------------------
# the scene checks
# --------------------------------------------------------------------------------------------
def scene_checks(parallel: bool, context: dict | None):
    cache: dict = {}

    def base(c):
        if "base" not in cache:
            cache["base"] = _path(c, context)
        return cache["base"]

    def at_rest(c):
        # a bonded pair and a touching unbonded pair, all free and at rest
        s = _system(c, [(0.0, 0.0), (D, 0.0), (2 * D, 0.0)], [0, 0, 1], [0, 0, 0],
                    [0, 0, 0], [(0.0, 0.0)] * 3)
        model = _model(c, context)
        integ = _integrator(c, s, model)
        integ.advance(50)
        E = s.E
        vmax = float(np.abs(E[[L.EVX, L.EVY, L.EOM]]).max())
        fmax = float(np.abs(E[[L.EFX, L.EFY]]).max())
        _need(vmax == 0.0 and fmax == 0.0, f"elements at rest moved: |v| up to {vmax:.3g}, "
                                           f"|F| up to {fmax:.3g} after 50 steps")
        _need(integ.acc[L.ABROKEN] == 0, "a bond at rest broke")
        _need(float(E[L.EEPS].max()) == 0.0, "an element at rest yielded")
        return "no force, no motion, no break, no yield in 50 steps"

    def swap(c):
        a = base(c)["hist"]
        b = _path(c, context, swap=True)["hist"]
        n = min(len(a), len(b))
        _need(abs(len(a) - len(b)) <= 1, f"the swapped run took {len(b)} steps, not {len(a)}")
        scale = max(float(np.abs(a).max()), 1e-300)
        err = float(np.abs(a[:n] - b[:n]).max()) / scale
        _need(err <= 1e-9, f"the driven element's history changes when i and j swap: "
                           f"{err:.2e} of its peak")
        return f"swap changes the history by {err:.1e} of its peak"

    def path(c):
        r = base(c)
        return _PATH_CHECK[c.law.family](c, r) + f" (kernel compile {r['compile_s']:.1f} s)"

    def set_param(c):
        r0 = base(c)
        if not c.law.params:
            return ("skip", "no parameters")
        model = _model(c, context)
        kern = r0["integ"].kernel
        n_over = len(getattr(kern, "overloads", {}))
        k, q = _main_param(c)
        new = _changed(q, float(c.p[k]))
        model.set_param(c.law.family, q.name, new)
        r1 = _path(c, context, model=model)
        _need(r1["integ"].kernel is kern, "a new kernel was composed after set_param")
        _need(len(getattr(kern, "overloads", {})) == n_over, "the kernel was recompiled")
        _need(r1["compile_s"] < 0.5 * max(r0["compile_s"], 1.0) or r0["compile_s"] < 1.0,
              f"the second run took {r1['compile_s']:.1f} s to start")
        sub = _Ctx(c.law, model.params[c.law.family], c.material, c.values)
        detail = _PATH_CHECK[c.law.family](sub, r1)
        return f"{q.name} {float(c.p[k]):.4g} -> {new:.4g}, same kernel; {detail}"

    def par(c):
        import numba
        a = base(c)
        threads = numba.get_num_threads()
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        try:
            b = _path(c, context, parallel=True)
        finally:
            numba.set_num_threads(threads)
        ia, ib = a["integ"], b["integ"]
        _need(np.array_equal(ia.sys.E, ib.sys.E), "element state differs, serial vs parallel")
        _need(np.array_equal(ia.sys.PF, ib.sys.PF), "pair state differs, serial vs parallel")
        _need(np.array_equal(a["hist"], b["hist"]), "reactions differ, serial vs parallel")
        return f"identical (parallel kernel compile {b['compile_s']:.1f} s)"

    out = [("scene_at_rest", at_rest), ("scene_path", path), ("scene_swap", swap),
           ("scene_set_param", set_param)]
    if parallel:
        out.append(("scene_parallel", par))
    return out


def _main_param(c: _Ctx):
    """The parameter a set_param check changes: the first one that scales the law."""
    for k, q in enumerate(c.law.params):
        if float(c.p[k]) > 0 and not q.integer:
            return k, q
    return 0, c.law.params[0]


def _changed(q, v: float) -> float:
    for cand in (0.7 * v, 1.3 * v, v + 1.0):
        if q.in_range(cand) and cand != v:
            return cand
    raise _Fail(f"no other value of {q.name} in {q.allowed()}")


def _check_adhesion(c, r):
    law, p = c.law, c.p
    W = float(law.functions["potential"](r["range"], p))
    expect = S_FACE * W / FACE                    # the pair's work: S int T(2h/sqrt3) dh
    e = r["energies"]
    _need(r["opened"], "the pair never opened")
    _need(math.isclose(e["adhesion_work"], expect, rel_tol=1e-6, abs_tol=1e-30),
          f"adhesion work booked {e['adhesion_work']:.6g} J, expected S W sqrt(3)/2 = "
          f"{expect:.6g} J")
    wo = r["work_open"]
    _need(abs(wo - expect) <= 0.02 * expect + 1e-30,
          f"work of the pair force over the opening {wo:.6g} J, expected S W sqrt(3)/2 = "
          f"{expect:.6g} J (the traction the core applies is not the potential's derivative)")
    T = law.functions["traction"]
    tmax = max(T(float(u), p) for u in np.linspace(0.0, r["range"], 4001))
    fpk = r["peak_open"]
    _need(abs(fpk - S_FACE * tmax) <= 0.02 * S_FACE * tmax + 1e-30,
          f"peak pair force while open {fpk:.6g} N, expected S max T = {S_FACE * tmax:.6g} N")
    _need(abs(r["hist"][-1, 0]) <= 1e-9 * max(fpk, 1e-300), "a force remains beyond the range")
    return (f"work over the opening {wo:.5g} J vs S W sqrt3/2 = {expect:.5g} J; peak force "
            f"{fpk:.5g} N vs S max T = {S_FACE * tmax:.5g} N")


def _check_fracture(c, r):
    f, p, st = r["fn"], r["p"], r["states"]
    _need(r["broken"] == 1, "the bond did not break by strain 0.2 in tension")
    for k, x in enumerate(st):
        _need(not f(*x, p), f"a bond whose stored state meets the criterion was kept (step {k})")
    # the step that broke it: the state one step on (linear extrapolation) meets the criterion
    a, b = np.array(st[-1]), np.array(st[-2]) if len(st) > 1 else np.array(st[-1])
    nxt = 2.0 * a - b
    _need(any(f(*(nxt * (1.0 + e)), p) for e in (0.0, 1e-3, 1e-2)),
          "the bond broke before its criterion was met (one step early or more)")
    return f"broke at strain {len(st) * 1e-5:.4g}, within one step of its equation"


def _check_plasticity(c, r):
    Y, Ym, p, rec, n = r["Y"], r["Ym"], r["p"], r["rec"], r["n_load"]
    _need(n < 20000 or rec[-1, 1] > 0, "no yielding by strain 0.2")
    for k in range(len(rec)):
        for e in (0, 2):
            seq, ep = rec[k, e], rec[k, e + 1]
            sy = Ym(ep, rec[k, 4 + e // 2], p)
            _need(seq <= sy * (1.0 + 1e-9) + 1e-6, f"step {k}: sigma_eq {seq:.6g} Pa above "
                                                   f"sigma_y(eps_p) = {sy:.6g} Pa")
            if k and ep > rec[k - 1, e + 1]:
                _need(abs(seq - sy) <= 1e-9 * sy + 1e-6, f"step {k}: yielding at {seq:.6g} Pa, "
                                                         f"not at sigma_y = {sy:.6g} Pa")
    first = int(np.argmax(rec[:, 1] > 0))
    _need(first > 0, "yielded on the first step")
    _need(rec[first - 1, 0] <= Ym(0.0, rec[first - 1, 4], p) * (1.0 + 1e-9),
          "yielded below sigma_y(0)")
    un = rec[n:]
    grew = (np.diff(un[:, 1]) > 0).any() if len(un) > 1 else False
    _need(not grew or un[:, 0].max() >= Ym(un[0, 1], un[0, 4], p) * (1 - 1e-9),
          "the plastic strain grew during elastic unloading")
    _need(un[-1, 0] < un[0, 0], "sigma_eq did not drop on unloading")
    return (f"first yield at {rec[first, 0]:.5g} Pa (sigma_y(0) = {Y(0.0, p):.5g} Pa), on "
            f"sigma_y(eps_p) to 1e-9 while loading, elastic unloading")


def _check_friction(c, r):
    f, p, rec = r["fn"], r["p"], r["rec"]
    slid = False
    for k, (sa, sb, ta, tb) in enumerate(rec):
        la, lb = f(k, sa, ta, p), f(k, sb, tb, p)
        _need(abs(ta) <= la * (1 + 1e-9) + 1e-3 and abs(tb) <= lb * (1 + 1e-9) + 1e-3,
              f"step {k}: shear {ta:.5g}, {tb:.5g} Pa above the limit {la:.5g}, {lb:.5g} Pa")
        if la > 0 and abs(abs(ta) - la) <= 1e-9 * la:
            slid = True
    lim_end = f(len(rec) - 1, rec[-1, 0], rec[-1, 2], p)
    _need(lim_end == 0.0 or slid, "the pair never slid at its limit (trial shear above it)")
    return f"shear within the limit at every step; sliding at {lim_end:.5g} Pa"


def _check_elastic(c, r):
    ld, un = r["load"][:, 0], r["unload"][:, 0]
    k = np.arange(1, len(ld) + 1)
    slope = ld / k
    _need(np.abs(ld).max() > 0, "no force from a stretched bond")
    dev = float(np.abs(slope / slope[-1] - 1.0).max())
    _need(dev < 1e-2, f"force not linear in the stretch: {dev:.2e}")
    _need(abs(un[-1]) <= 1e-6 * np.abs(ld).max(), f"force {un[-1]:.3g} N left after unloading")
    return f"linear to {dev:.1e}, reversible"


_PATH_CHECK = {"adhesion": _check_adhesion, "fracture": _check_fracture,
               "plasticity": _check_plasticity, "friction": _check_friction,
               "elasticity": _check_elastic}
