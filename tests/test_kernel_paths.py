"""Conformance of the kernel's two coefficient paths (OpenMM-style: one expectation, every
implementation).

A system of one material and one element size runs the constant-coefficient path
(``Integrator.uniform``); the same system with its elements split between two *identical*
material entries runs the general path (per-pair material lookups and divisions).  The physics
is the same, so the trajectories must agree to round-off -- with yielding, bond breaking and
friction switched on, so that every branch of the step is exercised.
"""
from __future__ import annotations

import numpy as np
import pytest

from mcaframe import layout as L
from mcaframe.kernel import C_ALLB, C_LX
from mcaframe.system import Material

from conftest import D, STEEL

LAWS = {
    "plasticity": {"law": "wilkins", "yield_stress": 150e6, "hardening_modulus": 2e9},
    "fracture": {"law": "von_mises", "tensile_strength": 200e6},
    "friction": {"law": "coulomb", "coefficient": 0.3},
}


def _sheared_strip(make_periodic_strip, two_materials: bool):
    s = make_periodic_strip(16, 12, bottom_rows=2, bottom_mask=7)
    if two_materials:
        s.materials = [Material(STEEL["rho"], STEEL["E"], STEEL["nu"])] * 2
        s.MAT = np.vstack([s.MAT, s.MAT])
        s.EI[L.IMAT] = (s.E[L.EX] > s.E[L.EX].mean()).astype(s.EI.dtype)
    y = s.E[L.EY]
    s.E[L.EVX] = 60.0 * (y - y.min()) / np.ptp(y)        # strong shear: yields and breaks
    return s


def _pair(make_periodic_strip, make_integrator, laws):
    out = []
    for two in (False, True):
        s = _sheared_strip(make_periodic_strip, two)
        it = make_integrator(s, laws, damping=0.1)
        assert it.uniform is (not two)
        out.append((s, it))
    return out


# slow: compiles a kernel variant no default test uses (about 40-110 s cold on 2 cores)
@pytest.mark.slow
def test_general_path_equals_constant_coefficient_path(make_periodic_strip, make_integrator):
    laws = {k: LAWS[k] for k in ("plasticity", "friction")}
    (a, ia), (b, ib) = _pair(make_periodic_strip, make_integrator, laws)
    ia.advance(600)
    ib.advance(600)
    assert a.E[L.EEPS].max() > 1e-3                                # plasticity happened
    np.testing.assert_allclose(b.E[L.EX], a.E[L.EX], rtol=0, atol=1e-12 * a.d)
    np.testing.assert_allclose(b.E[L.EY], a.E[L.EY], rtol=0, atol=1e-12 * a.d)
    np.testing.assert_allclose(b.E[L.ESEQ], a.E[L.ESEQ], rtol=0, atol=1e-10 * a.E[L.ESEQ].max())
    np.testing.assert_allclose(b.PF[L.PTA], a.PF[L.PTA], rtol=0,
                               atol=1e-10 * np.abs(a.PF[L.PTA]).max())


def test_all_bonded_elastic_loop_equals_general_path(make_periodic_strip, make_integrator):
    """An elastic strip whose pairs are all bonded runs the kernel's branch-free loops (no
    contact states, constant coefficients, one copy of the halves); the two-material copy runs
    the general loops.  Same physics: same trajectory and stresses to round-off."""
    (a, ia), (b, ib) = _pair(make_periodic_strip, make_integrator, {})
    assert (a.PI[L.QSTATE] == 1).all(), "the strip must be all bonded to take that loop"
    for n in (1, 299, 300):
        ia.advance(n)
        ib.advance(n)
    assert ia.ctrl[C_ALLB] == 1.0                 # the integrator told the kernel so
    smax = np.abs(a.PF[L.PSA]).max()
    assert a.E[L.ESEQ].max() > 1e6                                 # the strip is loaded
    np.testing.assert_allclose(b.E[L.EX], a.E[L.EX], rtol=0, atol=1e-12 * a.d)
    np.testing.assert_allclose(b.E[L.ETH], a.E[L.ETH], rtol=0, atol=1e-12)
    for f in (L.PSA, L.PSB, L.PTA, L.PTB):
        np.testing.assert_allclose(b.PF[f], a.PF[f], rtol=0, atol=1e-10 * smax)
    np.testing.assert_allclose(b.E[L.ESEQ], a.E[L.ESEQ], rtol=0, atol=1e-10 * a.E[L.ESEQ].max())
    np.testing.assert_allclose(ib.acc[L.ADAMP], ia.acc[L.ADAMP], rtol=1e-9)


# slow: compiles a kernel variant no default test uses (about 40-110 s cold on 2 cores)
@pytest.mark.slow
def test_both_paths_break_the_same_bonds_at_the_same_step(make_periodic_strip, make_integrator):
    """Fracture is a threshold, so after the first breaks round-off differences may flip later
    ones; the first breaking step and its bonds must agree."""
    (a, ia), (b, ib) = _pair(make_periodic_strip, make_integrator, LAWS)
    for step in range(400):
        ia.advance(1)
        ib.advance(1)
        na, nb_ = ia.acc[L.ABROKEN], ib.acc[L.ABROKEN]
        if na or nb_:
            break
    assert na > 0, "no bond broke: the test does not exercise fracture"
    assert na == nb_
    np.testing.assert_array_equal(a.PI[L.QSTATE], b.PI[L.QSTATE])
    np.testing.assert_allclose(b.PF[L.PSA], a.PF[L.PSA], rtol=0,
                               atol=1e-10 * np.abs(a.PF[L.PSA]).max())


def test_chunking_of_a_run_does_not_change_it(make_periodic_strip, make_integrator):
    """One call of 600 steps and 600 calls of one step give the same bits, also while the
    boundary velocity ramps up (the fused drift evaluates the next step's ramp exactly as that
    step would)."""
    out = []
    for chunk in (600, 1):
        s = make_periodic_strip(12, 8, bottom_rows=2, bottom_mask=7, bottom_v=(3.0, 0.5))
        it = make_integrator(s, LAWS, damping=0.1, ramp_time=4e-7)   # ~400 steps of ramp
        assert 300 * it.dt < 4e-7 < 600 * it.dt
        for _ in range(600 // chunk):
            it.advance(chunk)
        out.append(np.concatenate([s.E[L.EX], s.E[L.EY], s.E[L.EVX], s.PF[L.PSA]]))
    np.testing.assert_array_equal(out[0], out[1])


def test_a_law_that_never_acts_changes_nothing(make_periodic_strip, make_integrator):
    """Conformance of the elastic kernel's shortcuts against the kernel with every pass on.

    The elastic kernel computes the element stresses on the last step of a call only, and keeps
    one copy of the two halves' stresses (force equality makes them equal).  A plasticity law
    whose yield stress is never reached runs the element-stress pass every step and both halves
    separately; the physics is the same, so the state after several calls must agree to
    round-off -- and in the full kernel the halves must be equal to round-off (force equality,
    the independent expectation behind the shortcut)."""
    never = {"plasticity": {"law": "wilkins", "yield_stress": 1e15, "hardening_modulus": 0.0}}
    runs = []
    for laws in ({}, never):
        s = make_periodic_strip(16, 12, bottom_rows=2, bottom_mask=7, bottom_v=(2.0, 0.5))
        it = make_integrator(s, laws, damping=0.1)
        # all bonded: the elastic kernel takes its branch-free loops (FASTB in mcaframe/kernel/template/)
        assert (s.PI[L.QSTATE] == 1).all()
        for n in (1, 37, 200):
            it.advance(n)
        runs.append(s)
    a, b = runs
    assert a.E[L.ESEQ].max() > 1e6                        # the strip is loaded
    smax = np.abs(b.PF[L.PSA]).max()
    np.testing.assert_allclose(b.PF[L.PSB], b.PF[L.PSA], rtol=0, atol=1e-9 * smax)
    np.testing.assert_allclose(b.PF[L.PTB], b.PF[L.PTA], rtol=0, atol=1e-9 * smax)
    np.testing.assert_allclose(a.E[L.EX], b.E[L.EX], rtol=0, atol=1e-12 * a.d)
    for f in (L.ESXX, L.ESYY, L.ESXY, L.ESZZ, L.ESM, L.ESEQ):
        np.testing.assert_allclose(a.E[f], b.E[f], rtol=0, atol=1e-9 * a.E[L.ESEQ].max())
    for f in (L.PSA, L.PSB, L.PTA, L.PTB):
        np.testing.assert_allclose(a.PF[f], b.PF[f], rtol=0, atol=1e-9 * smax)


def _wide_period_run(make_integrator, laws, box, calls, pair_dtype=np.float64):
    """A free block (in [0, W) x [0, H), so that a wide period wraps nothing) in a small
    velocity field plus a rigid translation that carries it 0.3 d in 98 steps, so that the
    skin test of pass 7 fires and the neighbour list is rebuilt; run in ``calls``.  Returns the system, the integrator and the number of rebuilds."""
    from mcaframe.lattice import Rectangle, hex_points
    from mcaframe.system import System

    from conftest import scene_from_points
    pts = hex_points(Rectangle(0.0, 14 * D, 0.0, 12 * D), D) + 0.5 * D
    s = System(scene_from_points(pts, box=box), plane="strain", pair_dtype=pair_dtype)
    it = make_integrator(s, laws, damping=0.05)
    x, y = s.E[L.EX], s.E[L.EY]
    s.E[L.EVX] = 3.0 * np.sin(2 * np.pi * y / (12 * D)) + 0.3 * D / (98 * it.dt)
    s.E[L.EVY] = 3.0 * np.sin(2 * np.pi * x / (14 * D))
    rebuilds = []
    rebuild = s.rebuild
    s.rebuild = lambda: (rebuilds.append(it.step), rebuild())[1]
    x_start = s.E[L.EX].copy()
    for n in calls:
        it.advance(n)
    # it moved and is stressed: the comparisons are not of resting states
    assert np.abs(s.E[L.EX] - x_start).max() > 0.2 * D
    assert np.abs(s.PF[L.PSA]).max() > 1e5
    return s, it, len(rebuilds)


def _same_state(a, ia, b, ib, what):
    for name in ("E", "PF", "PI"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), (what, name)
    # the energy terms, which pass 7's rows compute (work, drag) and pass 4's sum
    assert np.array_equal(ia.acc, ib.acc), what


def test_a_period_far_wider_than_the_body_changes_nothing(make_integrator):
    """Passes 2 and 7 run their row loops compiled apart for a block with a period and one
    without (``_kinematics_rows_periodic`` / ``_kinematics_rows``, and ``_element_row_loop``
    for a call's last step, a step without a period, a step with one; kernel/template/rows.py).
    A period a thousand times wider than the block images no pair vector and no displacement,
    so the runs are the same physics and must agree bit for bit, state and energy terms, with
    the elastic laws (the all-bonded rows) and with plasticity, fracture and friction (the
    general pair loops), through neighbour rebuilds.  The same run in one call, whose steps
    take the drift variant where the split run's take the last-step one, must agree too (float64
    runs are independent of how they are split into calls)."""
    wide = (15000 * D, 15000 * D)
    for laws in ({}, LAWS):
        a, ia, na = _wide_period_run(make_integrator, laws, (0.0, 0.0), (37, 1, 60))
        b, ib, nb_ = _wide_period_run(make_integrator, laws, wide, (37, 1, 60))
        c, ic, _ = _wide_period_run(make_integrator, laws, (0.0, 0.0), (98,))
        # the variants the test is about are the ones that ran
        assert ia.ctrl[C_LX] == 0.0 < ib.ctrl[C_LX] and ia.uniform and ib.uniform
        if not laws:
            assert ia.ctrl[C_ALLB] == 1.0 == ib.ctrl[C_ALLB]
        assert na == nb_ >= 1, (na, nb_)
        _same_state(a, ia, b, ib, ("period", laws))
        _same_state(a, ia, c, ic, ("calls", laws))


def test_a_wide_period_changes_nothing_with_float32_pairs(make_integrator):
    """The same with float32 pair state (``run.precision = "mixed"``, PAIR32 rows)."""
    a, ia, na = _wide_period_run(make_integrator, {}, (0.0, 0.0), (37, 1, 60), np.float32)
    b, ib, nb_ = _wide_period_run(make_integrator, {}, (15000 * D, 15000 * D), (37, 1, 60),
                                  np.float32)
    assert a.PF.dtype == np.float32 and ia.ctrl[C_LX] == 0.0 < ib.ctrl[C_LX]
    assert na == nb_ >= 1
    _same_state(a, ia, b, ib, "float32 pairs")


def test_fixed_width_rows_hold_the_csr_of_every_interior_element(make_block):
    """neighbours.build_ell: an element with NC CSR entries has its pairs (sign dropped) and
    neighbours in CSR order; any other element has pair 0 and itself."""
    s = make_block(9, 7)
    deg = np.diff(s.off)
    assert (deg == L.NC).any() and (deg != L.NC).any()      # interior and surface
    for i in range(s.n):
        k0, k1 = s.off[i], s.off[i + 1]
        if k1 - k0 == L.NC:
            p = s.adj[0, k0:k1]
            np.testing.assert_array_equal(s.ell[0, i], np.where(p >= 0, p, -p - 1))
            np.testing.assert_array_equal(s.ell[1, i], s.adj[1, k0:k1])
            # the pair joins i and that neighbour
            ends = np.sort(s.PI[[L.QI, L.QJ]][:, s.ell[0, i]], axis=0)
            np.testing.assert_array_equal(ends, np.sort(np.vstack([np.full(L.NC, i),
                                                                   s.ell[1, i]]), axis=0))
        else:
            assert (s.ell[0, i] == 0).all() and (s.ell[1, i] == i).all()


def test_mean_stress_from_fixed_width_rows_equals_the_csr_loop(make_block, make_integrator):
    """The all-bonded mean-stress pass reads interior elements from ``ell``; told the pairs are
    not all bonded, it takes every element from the CSR with a contact check per pair.  On an
    all-bonded, deformed block (interior and surface elements) the two give the same bits."""
    s = make_block(14, 11)
    rng = np.random.default_rng(3)
    s.E[L.EVX] = 0.5 * rng.standard_normal(s.n)
    s.E[L.EVY] = 0.5 * rng.standard_normal(s.n)
    it = make_integrator(s, {})
    it.advance(40)
    g = it.kernel.py_func.__globals__
    it._set_all_bonded()
    it._set_quiet()
    assert it.ctrl[C_ALLB] == 1.0 and g["FASTP"] and g["UNIFORM"]
    out = []
    for allb in (True, False):
        E = s.E.copy()
        g["mean_stress"](E, s.EI, s.PF, s.PI, s.MAT, s.off, s.adj, s.ell, it.ctrl, it.dt, 1,
                         allb)
        out.append(E[[L.EDSM, L.ESZZ]])
    assert np.abs(out[0][0]).max() > 0.0                       # the pass did something
    np.testing.assert_array_equal(out[0], out[1])
