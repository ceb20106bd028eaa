"""One conformance suite over the kernel's variants (OpenMM style: one expectation, every
implementation).

The step is compiled per law combination and flag (serial or parallel, UNIFORM or general
coefficients, float64 or float32 storage), and takes the all-bonded rows (FASTB) or the loops
with the contact states at run time.  The physics is the same in every variant, so on one
small system the states must agree -- to the bit where the arithmetic is the same by
construction, to round-off where the order of operations differs, to float32 rounding for
float32 storage -- and each variant must close the energy balance (the work of the driven
rows equals the change of kinetic and elastic energy plus what the dashpot dissipated).

Tolerances (d the element size, s_max the largest pair stress):

* serial = parallel: the same per-element and per-pair arithmetic, only the energy sums are
  reduced in another order: element and pair states bit-equal; energies to 1e-10 relative
  (all laws on: states to 1e-12 relative, since the break decisions see the same values);
* all-bonded rows = contact-state loops = general coefficients: positions to 1e-12 d,
  stresses to 1e-10 s_max;
* a law that never acts (strength never reached, friction or adhesion without unbonded pairs)
  changes nothing beyond round-off (friction: nothing at all, its code is not reached);
* float32 storage: displacements to (steps + 1) ulp of the positions; energies and the
  driven rows' reaction to 2 %, the mean shear stress to 1e-3 of its largest value (the
  local pair stresses differ by up to ~20 % at these small strains, see the test);
* mixed precision (float32 pairs): the stored pair lengths and normals are the float32
  rounding of the float64 geometry, to the bit; the rest within the float32 storage bounds;
* energy balance: residual below 1e-3 (float32: 5e-3) of the work done (the work of the
  pair forces is booked by the trapezoidal rule; ~1e-4 here).

Compile cost is kept low: the serial kernels are those other tests compile too (elastic; one
law family each, as in test_kernel_paths, test_pair_fracture, test_friction, test_adhesion;
the asperity recipe's five families, as in test_asperity), the new ones are the elastic
parallel kernel (the path behind the 40k-element speed figure) and the float32 elastic one.
"""
from __future__ import annotations

import numba
import numpy as np
import pytest

from mcaframe import layout as L
from mcaframe.kernel import C_ALLB
from mcaframe.system import Material, System

from conftest import DY, STEEL, _make_integrator, scene_from_points, strip_points

NCOL, NROW = 16, 12
NEVER = 1e15                 # a strength or yield stress never reached
STEPS = (1, 99, 200)         # three calls (the state is handed over between them)


def strip(dtype=np.float64, two_materials=False, pair_dtype=None):
    """A strip periodic in x, its two lowest rows driven at (2, 0.5) m/s, the rest free."""
    pts, Lx = strip_points(NCOL, NROW)
    n = len(pts)
    low = pts[:, 1] < 1.5 * DY
    bcmask = np.where(low, L.BC_X | L.BC_Y | L.BC_ROT, 0)
    bcv = np.zeros((n, 2))
    bcv[low] = (2.0, 0.5)
    s = System(scene_from_points(pts, box=(Lx, 0.0), bcmask=bcmask, bcv=bcv,
                                 group=np.where(low, 2, 0)), plane="strain", dtype=dtype,
               pair_dtype=pair_dtype)
    if two_materials:
        # two identical materials: the general coefficients (per-pair lookups and divisions)
        s.scene.materials = [Material(STEEL["rho"], STEEL["E"], STEEL["nu"])] * 2
        s.MAT = np.vstack([s.MAT, s.MAT])
        s.EI[L.IMAT] = (s.E[L.EX] > s.E[L.EX].mean()).astype(s.EI.dtype)
    return s


def run(s, laws=None, parallel=False, contact_loops=False, steps=STEPS, **kw):
    it = _make_integrator(s, laws, damping=0.1, parallel=parallel, **kw)
    if contact_loops:
        # the loops with the contact states, on the same all-bonded system
        it._set_all_bonded = lambda: it.ctrl.__setitem__(C_ALLB, 0.0)
    nthreads = numba.get_num_threads()
    if parallel:
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
    try:
        for n in steps:
            it.advance(n)
    finally:
        numba.set_num_threads(nthreads)
    return it


def assert_balance(it, rel):
    e = it.energies()
    assert e["external_work"] > 0.0
    assert abs(e["balance_residual"]) < rel * e["external_work"], e


def assert_same_state(a, b, pos=1e-12, stress=1e-10):
    sa, sb = a.sys, b.sys
    smax = float(np.abs(sa.PF[L.PSA]).max())
    assert sa.E[L.ESEQ].max() > 1e6                        # the strip is loaded
    for f in (L.EX, L.EY):
        np.testing.assert_allclose(sb.E[f], sa.E[f], rtol=0, atol=pos * sa.d)
    np.testing.assert_allclose(sb.E[L.ETH], sa.E[L.ETH], rtol=0, atol=pos)
    for f in (L.PSA, L.PSB, L.PTA, L.PTB):
        np.testing.assert_allclose(sb.PF[f], sa.PF[f], rtol=0, atol=stress * smax)
    np.testing.assert_allclose(sb.E[L.ESEQ], sa.E[L.ESEQ], rtol=0, atol=stress * smax)


@pytest.fixture(scope="module")
def reference():
    """The elastic strip on the serial all-bonded rows (UNIFORM, FASTB)."""
    it = run(strip())
    assert (it.sys.PI[L.QSTATE] == 1).all() and it.uniform and it.ctrl[C_ALLB] == 1.0
    assert_balance(it, 1e-3)
    return it


@pytest.mark.parametrize("variant", ["contact_loops", "general"])
def test_elastic_paths_agree(reference, variant):
    it = run(strip(two_materials=variant == "general"), contact_loops=variant == "contact_loops")
    assert it.uniform is (variant != "general")
    assert_same_state(reference, it)
    assert_balance(it, 1e-3)


# slow: compiles a kernel variant no default test uses (about 40-110 s cold on 2 cores)
@pytest.mark.slow
@pytest.mark.parametrize("contact_loops", [False, True], ids=["all_bonded", "contact_loops"])
def test_parallel_elastic_equals_serial(reference, contact_loops):
    """The parallel elastic kernel (2 threads; the all-bonded rows and the contact-state
    loops) gives the serial state to the bit."""
    ser = reference if not contact_loops else run(strip(), contact_loops=True)
    par = run(strip(), parallel=True, contact_loops=contact_loops)
    np.testing.assert_array_equal(par.sys.E, ser.sys.E)
    np.testing.assert_array_equal(par.sys.PF, ser.sys.PF)
    e0, e1 = ser.energies(), par.energies()
    for k in ("kinetic", "elastic", "external_work", "damping_dissipation"):
        assert e1[k] == pytest.approx(e0[k], rel=1e-10, abs=1e-30)
    assert par.reactions()["driven_fy"] == pytest.approx(ser.reactions()["driven_fy"], rel=1e-10)


def test_float32_storage_follows_float64(reference):
    """float32 storage rounds every position once per drift, by up to half an ulp of |x|
    (3e-11 m at 0.4 mm, against a step's displacement of 5e-9 m): the displacements follow
    float64's to (steps + 1) ulp.  The pair stresses, from the differences of neighbours'
    positions at these small strains, differ locally by up to ~20 % of s_max (measured), so
    the stress state is checked through what averages that out: the energies, the driven
    rows' reaction, the mean shear stress."""
    it = run(strip(np.float32))
    a, b = reference.sys, it.sys
    assert b.E.dtype == np.float32 and b.PF.dtype == np.float32
    for f, col in ((L.EX, 0), (L.EY, 1)):
        ua = a.E[f] - a.scene.x[:, col]
        ub = b.E[f].astype(np.float64) - b.scene.x[:, col]
        ulp = float(np.spacing(np.float32(np.abs(a.E[f]).max())))
        np.testing.assert_allclose(ub, ua, rtol=0, atol=(sum(STEPS) + 1) * ulp)
    ea, eb = reference.energies(), it.energies()
    for k in ("kinetic", "elastic", "external_work", "damping_dissipation"):
        assert eb[k] == pytest.approx(ea[k], rel=2e-2), k
    assert it.reactions()["driven_fx"] == pytest.approx(reference.reactions()["driven_fx"], rel=2e-2)
    sxy = a.E[L.ESXY]
    assert b.E[L.ESXY].astype(np.float64).mean() == pytest.approx(sxy.mean(),
                                                                   abs=1e-3 * np.abs(sxy).max())
    assert_balance(it, 5e-3)


def _pair_geometry(s):
    """Each pair's length and unit normal from the element positions, in float64, as the
    kinematics pass forms them (the x period's image taken with d * (1 / L))."""
    i, j = s.PI[L.QI], s.PI[L.QJ]
    dx = s.E[L.EX, j].astype(np.float64) - s.E[L.EX, i]
    dy = s.E[L.EY, j].astype(np.float64) - s.E[L.EY, i]
    Lx = s.box[0]
    dx = np.where(np.abs(dx) > 0.5 * Lx, dx - Lx * np.floor(dx * (1.0 / Lx) + 0.5), dx)
    r = np.sqrt(dx * dx + dy * dy)
    ir = 1.0 / r
    return r, dx * ir, dy * ir


def test_mixed_precision_rounds_the_pair_geometry_before_differencing(reference):
    """run.precision = "mixed": float64 elements, float32 pairs, whose all-bonded rows compute
    in float32 (PAIR32).  The kinematics stores fl32(r) of the float64 geometry and takes a
    step's length change as the difference of the stored values, which float32 holds exactly
    (Sterbenz), so the length changes the pair update integrates add up to
    fl32(r_now) - fl32(r_0) exactly, however many steps (checked over 40 more steps, summed in
    float64: a change rounded after the difference, fl32(r - fl32(r_old)), misses this by the
    roundings of the stored lengths).  The stored normal is fl32 of the geometry's too.  The
    state then follows float64's within the float32 storage test's bounds (energies, reaction,
    mean shear stress): a stored length resolves a strain of ulp(d) / d = 7e-8, i.e.
    2G x 7e-8 = 12 kPa of pair stress in steel."""
    it = run(strip(pair_dtype=np.float32))
    a, b = reference.sys, it.sys
    assert b.E.dtype == np.float64 and b.PF.dtype == np.float32
    assert it.uniform and it.kernel.py_func.__globals__["FP"] is np.float32
    r, nx, ny = _pair_geometry(b)
    np.testing.assert_array_equal(b.PF[L.PRP], r.astype(np.float32))
    np.testing.assert_array_equal(b.PF[L.PNX], nx.astype(np.float32))
    np.testing.assert_array_equal(b.PF[L.PNY], ny.astype(np.float32))
    ea, eb = reference.energies(), it.energies()
    for k in ("kinetic", "elastic", "external_work", "damping_dissipation"):
        assert eb[k] == pytest.approx(ea[k], rel=2e-2), k
    assert it.reactions()["driven_fx"] == pytest.approx(reference.reactions()["driven_fx"], rel=2e-2)
    sxy = a.E[L.ESXY]
    assert b.E[L.ESXY].mean() == pytest.approx(sxy.mean(), abs=1e-3 * np.abs(sxy).max())
    assert_balance(it, 5e-3)
    # the telescoping sum of the length changes
    top, r0 = b.topology, b.PF[L.PRP].astype(np.float64)
    total = np.zeros_like(r0)
    for _ in range(40):
        it.advance(1)
        total += b.PF[L.PDR]
    assert b.topology == top                      # (no neighbour rebuild: the same pairs)
    moved = b.PF[L.PRP].astype(np.float64) - r0
    assert np.abs(moved).max() > 100 * float(np.spacing(np.float32(b.d)))  # the strip deforms
    np.testing.assert_array_equal(total, moved)


@pytest.mark.parametrize("family, law", [
    ("fracture", {"law": "pair_von_mises", "tensile_strength": NEVER}),
    ("friction", {"law": "coulomb", "coefficient": 0.5}),
    ("adhesion", {"law": "dugdale", "stress": 460e6, "range": 1e-9}),
])
def test_a_law_family_that_never_acts_changes_nothing(reference, family, law):
    """With the family on but never acting (the plasticity family: test_kernel_paths), the
    state is the elastic one: friction and adhesion act on unbonded pairs only, and the strip
    has none; the strength is never reached.  The kernels differ (fracture: the stresses and
    pass 6 every step, no all-bonded rows; adhesion: the stresses every step)."""
    it = run(strip(), {family: law})
    assert (it.sys.PI[L.QSTATE] == 1).all()
    if family == "friction":
        np.testing.assert_array_equal(it.sys.E[L.EX], reference.sys.E[L.EX])
        np.testing.assert_array_equal(it.sys.PF[L.PSA], reference.sys.PF[L.PSA])
    assert_same_state(reference, it, stress=1e-9)
    assert_balance(it, 1e-3)


ALL_LAWS = {   # the asperity recipe's five families (its kernels, serial and parallel)
    "plasticity": {"law": "wilkins", "yield_stress": 150e6, "hardening_modulus": 2e9},
    "fracture": {"law": "von_mises", "tensile_strength": 200e6},
    "friction": {"law": "coulomb", "coefficient": 0.3},
    "adhesion": {"law": "dugdale", "stress": 100e6, "range": 1e-9},
}


# slow: compiles a kernel variant no default test uses (about 40-110 s cold on 2 cores)
@pytest.mark.slow
def test_parallel_all_laws_equals_serial():
    """All five families on, a strong shear that yields and breaks bonds: the parallel state
    equals the serial one (same arithmetic per element and pair), the same bonds break."""
    out = []
    for parallel in (False, True):
        s = strip()
        y = s.E[L.EY]
        s.E[L.EVX] = 60.0 * (y - y.min()) / np.ptp(y)
        out.append(run(s, ALL_LAWS, parallel=parallel, steps=(150, 150)))
    a, b = out
    assert a.sys.E[L.EEPS].max() > 1e-3 and a.acc[L.ABROKEN] > 0
    assert b.acc[L.ABROKEN] == a.acc[L.ABROKEN]
    np.testing.assert_array_equal(b.sys.PI, a.sys.PI)
    for f in (L.EX, L.EY, L.EVX, L.ESEQ, L.EEPS):
        np.testing.assert_allclose(b.sys.E[f], a.sys.E[f], rtol=1e-12,
                                   atol=1e-12 * np.abs(a.sys.E[f]).max())
    for k in ("plastic_dissipation", "fracture_energy", "external_work"):
        assert b.energies()[k] == pytest.approx(a.energies()[k], rel=1e-10)


@pytest.mark.parametrize("precision, e_type, p_type", [
    ("float64", np.float64, np.float64), ("mixed", np.float64, np.float32),
    ("float32", np.float32, np.float32)])
def test_recipe_key_precision(precision, e_type, p_type, tmp_path):
    """``run.precision``: the element and pair state types it names; a resumed run loads a
    checkpoint's state into those types (the state round-trips bit for bit); anything else is
    one clear error naming the key and the allowed values."""
    from mcaframe.errors import UserError
    from mcaframe.recipe import load_recipe
    from mcaframe.recorders.checkpoint import read_checkpoint, write_checkpoint
    from mcaframe.runner import build
    recipe = "recipes/uniaxial_tension.toml"
    it = build(load_recipe(recipe, [f'run.precision="{precision}"']))[1]
    s = it.sys
    assert s.E.dtype == e_type and s.PF.dtype == p_type
    assert it.kernel_options["pair32"] is (p_type == np.float32)
    # a state that a fresh build does not have, through the checkpoint file and back
    rng = np.random.default_rng(7)
    s.PF[L.PSA] = rng.normal(0.0, 1e8, s.PF.shape[1])
    s.E[L.EVX] = rng.normal(0.0, 1.0, s.n)
    groups, meta = it.state()
    path = write_checkpoint(tmp_path / "state.h5", groups, meta)
    groups, meta = read_checkpoint(path)
    again = build(load_recipe(recipe, [f'run.precision="{precision}"']))[1]
    assert not np.array_equal(again.sys.PF[L.PSA], s.PF[L.PSA])
    again.load_state(groups, meta)
    assert again.sys.E.dtype == e_type and again.sys.PF.dtype == p_type
    np.testing.assert_array_equal(again.sys.PF, s.PF)
    np.testing.assert_array_equal(again.sys.E, s.E)
    with pytest.raises(UserError, match="run.precision.*float64.*mixed.*float32"):
        load_recipe(recipe, ['run.precision="float16"']).run_options()


# slow: compiles a kernel variant no default test uses (about 40-110 s cold on 2 cores)
@pytest.mark.slow
def test_float32_pair_runs_state_their_length_resolution(tmp_path):
    """A run with float32 pair state says in summary.json what its energy balance cannot see:
    the spacing of float32 numbers at *its* element size (here 40 um, not the default 25 um),
    computed here independently with numpy; a float64 run says nothing of it."""
    import json
    from pathlib import Path

    from mcaframe.cli import main
    tension = str(Path(__file__).resolve().parents[1] / "recipes" / "uniaxial_tension.toml")
    short = ["--set", "scene.strain=0.001", "--set", "run.parallel=false", "--set",
             "scene.columns=16", "--set", "scene.rows=8", "--set", 'scene.element_size="40 um"',
             "-q"]
    out = {}
    for prec in ("mixed", "float64"):
        assert main(["run", tension, "--out", str(tmp_path / prec), *short, "--set",
                     f'run.precision="{prec}"']) == 0
        out[prec] = json.loads((tmp_path / prec / "summary.json").read_text())
    d = 40e-6
    res = float(np.spacing(np.float32(d)))
    said = [w for w in out["mixed"]["warnings"] if "run.precision" in w]
    assert len(said) == 1, out["mixed"]["warnings"]
    assert f"{res:.2g} m" in said[0] and f"{res / d:.1e}" in said[0], said[0]
    assert not any("run.precision" in w for w in out["float64"].get("warnings", []))
