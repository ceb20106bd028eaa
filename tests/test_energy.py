"""Energy conservation and the energy balance of ``Integrator.energies()``.

Undamped elastic motion (damping 0, drag 0) conserves kinetic + elastic energy: velocity Verlet
has no secular drift, only a bounded O(dt^2) wobble.  In an MCA lattice there is a second,
bounded error: the mean-stress increment is solved by 2 block-Jacobi sweeps (default), exact for
homogeneous deformation but not for a strain field that varies from element to element, so the
pair forces are then not exactly the gradient of the many-body energy
(``Integrator.elastic_energy``).  It is O((k d)^2) and shrinks with more sweeps (measured for
nu = 0.4, periodic box 20 d wide: 0.7 % at 2 sweeps, 0.25 % at 5, 0.1 % at 10; 40 d wide:
0.19 % at 2 sweeps).  The tests use fields of wavelength >= 20 d.
"""
from __future__ import annotations

import numpy as np
import pytest

from conftest import D, elastic, total_energy
from mcaframe import layout as L


def smooth_velocity(sysm, amp=1.0, periodic=False):
    """A smooth velocity field with components of wavelength = the block size (periodic in a
    periodic box), and no spin."""
    E = sysm.E
    x, y = E[L.EX], E[L.EY]
    if periodic:
        Lx, Ly = sysm.box
        x0 = y0 = 0.0
    else:
        Lx, Ly = np.ptp(x) + D, np.ptp(y) + D
        x0, y0 = x.min(), y.min()
    X = 2 * np.pi * (x - x0) / Lx
    Y = 2 * np.pi * (y - y0) / Ly
    E[L.EVX] = amp * (np.sin(Y) + 0.5 * np.cos(X))
    E[L.EVY] = amp * 0.7 * np.sin(X) * np.cos(Y)


def energy_history(integ, nsteps=10_000, every=100):
    e0 = total_energy(integ)
    integ.k_start = integ.energies()["kinetic"] - verlet_offset(integ)
    hist, el = [], []
    for _ in range(nsteps // every):
        integ.advance(every)
        hist.append(total_energy(integ))
        el.append(integ.energies()["elastic"])
    return e0, (np.array(hist) - e0) / e0, np.array(el) / e0


def verlet_offset(integ):
    """dt^2/8 sum(|F|^2/m + M^2/J): the work-energy theorem of velocity Verlet.

    The step books the internal forces' work over each drift with the half-step velocity,
    W = sum_n dt/2 (F_n + F_n+1) v_n+1/2, while the kinetic energy changes by
    dt/2 (F_n + F_n+1) (v_n + v_n+1)/2 and (v_n + v_n+1)/2 = v_n+1/2 + dt/4 (F_n+1 - F_n)/m; the
    difference telescopes, so K_end - K_0 = W + offset_end - offset_0 exactly (no damping, drag
    or prescribed motion)."""
    E = integ.sys.E
    return integ.dt ** 2 / 8.0 * float(((E[L.EFX] ** 2 + E[L.EFY] ** 2) / E[L.EMASS]
                                         + E[L.EMZ] ** 2 / E[L.EJ]).sum())


def check_conserved(e0, rel, el, integ, tol=5e-3):
    # energy really flowed between kinetic and elastic (the test is not trivial)
    assert el.max() > 0.2
    # bounded: the total never leaves +-tol of the start
    assert np.abs(rel).max() < tol, np.abs(rel).max()
    # no secular drift: the last quarter averages like the first
    q = len(rel) // 4
    assert abs(rel[-q:].mean() - rel[:q].mean()) < 1e-3
    # the balance bookkeeping agrees: no external work, no dissipation
    e = integ.energies()
    assert e["external_work"] == 0.0
    assert e["damping_dissipation"] == 0.0
    # the work-energy theorem checks a separate accumulator: the internal forces' work (booked
    # as internal_work = -W) is the kinetic energy gained, to round-off (see verlet_offset)
    dk = e["kinetic"] - verlet_offset(integ) - integ.k_start
    assert -e["internal_work"] == pytest.approx(dk, abs=1e-11 * e0)   # measured <= 4e-15


@pytest.mark.parametrize("nu,plane", [(0.1, "strain"), (0.28, "strain"), (0.4, "strain"),
                                      (0.28, "stress"), (0.4, "stress")])
def test_free_block_conserves_energy(make_block, make_integrator, nu, plane):
    """Free block (20 d x 20 d): the free-surface correction is exercised too.
    Measured max |dE|/E0: 0.08 - 0.22 %."""
    sysm = make_block(20, 20, nu=nu, plane=plane)
    smooth_velocity(sysm)
    integ = make_integrator(sysm)          # after the velocities: E0 includes them
    e0, rel, el = energy_history(integ)
    check_conserved(e0, rel, el, integ)


@pytest.mark.slow
def test_no_drift_over_1e5_steps(make_block, make_integrator):
    """Ten times longer than the default-suite runs: still bounded, still no drift."""
    sysm = make_block(20, 20, nu=0.4)
    smooth_velocity(sysm)
    integ = make_integrator(sysm)
    e0, rel, el = energy_history(integ, nsteps=100_000, every=1000)
    check_conserved(e0, rel, el, integ)


@pytest.mark.parametrize("nu", [0.28, 0.4])
def test_periodic_box_conserves_energy(make_periodic_box, make_integrator, nu):
    """No surface at all (32 d x 32.9 d periodic box)."""
    sysm = make_periodic_box(32, 38, nu=nu)
    smooth_velocity(sysm, periodic=True)
    integ = make_integrator(sysm)
    e0, rel, el = energy_history(integ)
    check_conserved(e0, rel, el, integ)


def test_energy_error_is_the_mean_stress_iteration(make_periodic_box, make_integrator):
    """The remaining error is the unconverged mean-stress iteration, not the time integrator:
    more sweeps reduce it (halving dt does not, see the module docstring)."""
    errs = []
    for n_iter in (2, 10):
        sysm = make_periodic_box(20, 24, nu=0.4)
        smooth_velocity(sysm, periodic=True)
        integ = make_integrator(sysm, mean_stress_iterations=n_iter)
        _, rel, _ = energy_history(integ, nsteps=2000)
        errs.append(np.abs(rel).max())
    assert errs[1] < 0.5 * errs[0], errs


def test_damping_dissipation_is_accounted(make_periodic_box, make_integrator):
    """With the pair dashpot on, the total energy falls, and by what is booked as damping
    dissipation (measured: booked / lost = 1.004 for this smooth field)."""
    sysm = make_periodic_box(20, 24)
    smooth_velocity(sysm, periodic=True)
    integ = make_integrator(sysm, damping=0.2)
    e0 = total_energy(integ)
    integ.advance(2000)
    e = integ.energies()
    lost = e0 - total_energy(integ)
    assert lost > 0.5 * e0
    assert e["damping_dissipation"] == pytest.approx(lost, rel=0.01)
    assert abs(e["balance_residual"]) < 0.01 * lost


def test_damping_dissipation_is_accounted_rough_field(make_periodic_box, make_integrator):
    """Same with every mode excited (random velocities): the high modes, damped first, are
    those at omega dt ~ 0.8.  (Failed, +14 %, while the dashpot work was booked as F_n . dx_n
    instead of the trapezoid the internal work uses.)"""
    sysm = make_periodic_box(20, 24)
    rng = np.random.default_rng(3)
    sysm.E[L.EVX] = rng.normal(size=sysm.n)
    sysm.E[L.EVY] = rng.normal(size=sysm.n)
    integ = make_integrator(sysm, damping=0.2)
    e0 = total_energy(integ)
    integ.advance(2000)
    lost = e0 - total_energy(integ)
    assert lost > 0.9 * e0
    # the undamped run of the same field conserves energy to ~2 %, so 3 % is the bar here
    assert integ.energies()["damping_dissipation"] == pytest.approx(lost, rel=0.03)


def test_drag_dissipation_is_accounted(make_block, make_integrator):
    sysm = make_block(20, 20)
    smooth_velocity(sysm)
    integ = make_integrator(sysm, drag=1e5)       # rate 1e5 /s: e-fold of v in 10 us
    e0 = total_energy(integ)
    integ.advance(3000)
    e = integ.energies()
    lost = e0 - total_energy(integ)
    assert lost > 0.3 * e0
    assert e["damping_dissipation"] == pytest.approx(lost, rel=0.02)


@pytest.mark.parametrize("damping", [0.0, 0.1])
def test_driven_block_balance(make_block, make_integrator, damping):
    """Block with its bottom rows held and its top rows pulled up at v (smooth ramp), elastic.

    The external work is checked against an independent integral of the grip reaction,
    W = int F_driven . v dt (trapezoid over steps), and the balance
    W = dU + dK + dissipation is closed to a small residual."""
    sysm = make_block(20, 20, nu=0.28)
    E, EI = sysm.E, sysm.EI
    y = E[L.EY]
    bot = y < y.min() + 0.5 * D
    top = y > y.max() - 0.5 * D
    EI[L.IBC, bot | top] = L.BC_X | L.BC_Y
    EI[L.IGROUP, bot] = 1
    EI[L.IGROUP, top] = 2
    v = 1.0
    E[L.EBCVY, top] = v
    el = elastic(0.28)
    integ = make_integrator(sysm, damping=damping, ramp_time=40 * D / el.c_p())
    w_ref = 0.0
    f_prev, v_prev = 0.0, 0.0
    for _ in range(3000):
        integ.advance(1)
        f = integ.reactions()["driven_fy"]
        vt = float(E[L.EVY, top].mean())
        w_ref += 0.5 * (f * vt + f_prev * v_prev) * integ.dt
        f_prev, v_prev = f, vt
    e = integ.energies()
    assert e["external_work"] > 0
    assert e["external_work"] == pytest.approx(w_ref, rel=0.01)
    assert abs(e["balance_residual"]) < 5e-3 * e["external_work"]


@pytest.mark.slow
def test_parallel_kernel_matches_serial(make_block, make_integrator):
    """The prange kernel (2 threads) gives the serial kernel's state: every element and pair
    loop is independent, only the scalar accumulators (energies, reactions) are reductions
    whose order may differ.  It also proves the parallel kernel compiles (run.parallel = true
    is the recipes' default).  Slow: compiling it takes 20-60 s on 2 cores (the default suite
    has test_asperity's all-laws parallel test)."""
    import numba

    states = []
    for parallel in (False, True):
        sysm = make_block(20, 20, nu=0.4)
        smooth_velocity(sysm)
        E = sysm.E
        top = E[L.EY] > E[L.EY].max() - 0.5 * D
        sysm.EI[L.IBC, top] = L.BC_X | L.BC_Y
        sysm.EI[L.IGROUP, top] = 2
        E[L.EBCVY, top] = 2.0
        nthreads = numba.get_num_threads()
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        try:
            integ = make_integrator(sysm, parallel=parallel, damping=0.1)
            integ.advance(300)
        finally:
            numba.set_num_threads(nthreads)
        states.append((sysm.E.copy(), sysm.PF.copy(), integ.energies(), integ.reactions()))
    (E0, P0, e0, r0), (E1, P1, e1, r1) = states
    np.testing.assert_array_equal(E0, E1)
    np.testing.assert_array_equal(P0, P1)
    for k in ("kinetic", "elastic", "external_work", "damping_dissipation"):
        assert e1[k] == pytest.approx(e0[k], rel=1e-10, abs=1e-30)
    assert r1["driven_fy"] == pytest.approx(r0["driven_fy"], rel=1e-10)
