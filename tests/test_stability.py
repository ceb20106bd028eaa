"""Time-step stability of the undamped MCA lattice (velocity Verlet, with rotations).

Two independent measurements of the stability limit:

* linear analysis: the one-step force response of a periodic lattice to a unit displacement of
  each degree of freedom (x, y, theta) gives the stiffness matrix K; velocity Verlet is stable
  iff dt < 2 / omega_max, omega_max^2 = max eig(M^-1/2 K M^-1/2);
* dynamics: random velocities and spins in a periodic box, 5000 undamped steps; the energy
  stays bounded below the limit and explodes above it.

Expected omega_max (derivation, independent of the code): the highest mode is the uniform spin
(all elements rotate by theta, no translation; for nu <= 0.45).  Each bond's contact points slip
by dl = -(q_i + q_j) theta = -d theta, the halves share it equally, tau = 2 G dl / d = -2 G theta;
the torque on an element is 6 q S tau = 6 (d/2) (d h / sqrt 3)(-2 G theta) = -2 sqrt(3) G d^2 h
theta, its inertia J = m d^2 / 8 (disk of radius d/2), m = rho (sqrt 3 / 2) d^2 h:

    omega_spin^2 = 32 G / (rho d^2),   dt_max = 2 / omega_spin = d / (2 sqrt 2 c_s)
                 = (c_p / (2 sqrt 2 c_s)) d / c_p

In units of d/c_p (plane strain) that is 0.5 sqrt((1 - nu) / (1 - 2 nu)): 0.53 at nu = 0.1,
0.64 at 0.28, 0.87 at 0.4, exactly 0.5 at nu = 0 -- and *below* 0.5 for nu < 0 (0.433 at
nu = -0.5).  Plane stress: 0.5 / sqrt(1 - nu).  A limit of 0.5 d/c_p alone is therefore safe for
nu > 0 only; the integrator now takes the smaller of 0.5 d/c_p and the spin-mode limit, both
lowered by the pair dashpot (tested below against dynamic runs).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import D, elastic, total_energy
from mcaframe import layout as L
from mcaframe.errors import UnstableTimeStep, UserError
from mcaframe.integrator import DT_LIMIT


def spin_limit(nu, plane="strain"):
    """dt_max / (d / c_p) from the uniform-spin mode (module docstring)."""
    el = elastic(nu)
    return el.c_p(plane) / (2.0 * math.sqrt(2.0) * el.c_s())


# --------------------------------------------------------------------------------------------
# the refusal of a too large time step
# --------------------------------------------------------------------------------------------
def test_dt_limit_is_half_d_over_cp(make_block, make_integrator):
    sysm = make_block(8, 8)
    integ = make_integrator(sysm)
    c_p = elastic().c_p("strain")            # sqrt((K + 4G/3) / rho), written out in conftest
    assert integ.dt_crit == pytest.approx(0.5 * D / c_p, rel=1e-12)
    assert integ.dt == pytest.approx(0.25 * D / c_p, rel=1e-12)     # the default factor
    make_integrator(make_block(8, 8), dt=integ.dt_crit)             # the limit itself is allowed


@pytest.mark.parametrize("factor", [1.0000001, 1.2, 20.0])
def test_dt_above_limit_is_refused(make_block, make_integrator, factor):
    sysm = make_block(8, 8)
    crit = 0.5 * D / elastic().c_p("strain")
    with pytest.raises(UnstableTimeStep) as ei:
        make_integrator(sysm, dt=factor * crit, source="my.toml")
    msg = str(ei.value)
    assert isinstance(ei.value, UserError)
    assert "my.toml" in msg
    assert "run.dt" in msg
    assert f"{crit:.3e}" in msg                       # names the limit, in seconds
    assert ei.value.key == "run.dt"


# (was a strict xfail until the fix: @pytest.mark.xfail(strict=True, reason=integrator.py: the refusal of an explicit run.dt always  says '(= 0.5 d/c_p ...)', also when the limit is the s...)
@pytest.mark.parametrize("nu,damping", [(-0.5, 0.0), (0.28, 0.7)])
def test_refusal_message_states_the_limit_it_applies(make_block, make_integrator, nu, damping):
    import re
    integ = make_integrator(make_block(8, 8, nu=nu), damping=damping, dt_factor=0.01)
    with pytest.raises(UnstableTimeStep) as ei:
        make_integrator(make_block(8, 8, nu=nu), damping=damping, dt=1.01 * integ.dt_crit)
    m = re.search(r"= ([0-9.]+) d/c_p", str(ei.value))
    assert m, str(ei.value)
    assert float(m.group(1)) * D / integ.cp == pytest.approx(integ.dt_crit, rel=2e-3)


@pytest.mark.parametrize("dt", [0.0, -1e-9])
def test_non_positive_dt_is_refused(make_block, make_integrator, dt):
    with pytest.raises(UnstableTimeStep):
        make_integrator(make_block(8, 8), dt=dt)


def test_dt_factor_above_limit_is_refused(make_block, make_integrator):
    with pytest.raises(UnstableTimeStep) as ei:
        make_integrator(make_block(8, 8), dt_factor=0.6)
    assert "run.dt_factor" in str(ei.value)
    assert str(DT_LIMIT) in str(ei.value)


# --------------------------------------------------------------------------------------------
# linear stability analysis
# --------------------------------------------------------------------------------------------
def omega_max(make_periodic_box, make_integrator, nu, plane="strain", n=12):
    """Largest angular frequency of the lattice from its one-step stiffness matrix.  n = 12
    columns and rows: the box contains the Gamma, M and K points of the hexagonal zone."""
    sysm = make_periodic_box(n, n, nu=nu, plane=plane)
    integ = make_integrator(sysm)
    E, PF, PI = sysm.E, sysm.PF, sysm.PI
    E0, PF0, PI0 = E.copy(), PF.copy(), PI.copy()
    R = 0.5 * D
    delta = 1e-12                                 # [m]; linear response (strain 4e-8)
    nd = 3 * sysm.n
    K = np.zeros((nd, nd))
    for dof in range(nd):
        E[:] = E0
        PF[:] = PF0
        PI[:] = PI0
        i, c = divmod(dof, 3)
        q = delta if c < 2 else delta / R         # a rotation by delta / R
        E[(L.EVX, L.EVY, L.EOM)[c], i] = q / integ.dt
        integ.advance(1)
        F = np.stack([E[L.EFX], E[L.EFY], E[L.EMZ]], axis=1).ravel()
        K[:, dof] = -F / q
    m = np.stack([E[L.EMASS], E[L.EMASS], E[L.EJ]], axis=1).ravel()
    A = K / np.sqrt(np.outer(m, m))
    # a conservative lattice: symmetric (to the finite-difference rounding), positive
    # semi-definite
    assert np.abs(A - A.T).max() < 1e-6 * np.abs(A).max()
    ev = np.linalg.eigvalsh(0.5 * (A + A.T))
    assert ev.real.min() > -1e-9 * np.abs(ev).max()
    return math.sqrt(ev.max()), integ.cp


@pytest.mark.parametrize("nu,plane", [(-0.5, "strain"), (0.0, "strain"), (0.1, "strain"),
                                      (0.28, "strain"), (0.4, "strain"), (-0.5, "stress"),
                                      (0.28, "stress")])
def test_linear_stability_limit_is_the_spin_mode(make_periodic_box, make_integrator, nu, plane):
    w, c_p = omega_max(make_periodic_box, make_integrator, nu, plane)
    el = elastic(nu)
    assert w == pytest.approx(math.sqrt(32.0 * el.G / el.rho) / D, rel=1e-3)
    assert 2.0 / w / (D / c_p) == pytest.approx(spin_limit(nu, plane), rel=1e-3)


# --------------------------------------------------------------------------------------------
# dynamics: bounded below the limit, divergent above
# --------------------------------------------------------------------------------------------
def random_run(make_periodic_box, make_integrator, nu, factor, nsteps=5000, plane="strain",
               damping=0.0, force_dt=True):
    """Periodic 12 x 12 box, random velocities and spins (every mode excited), ``nsteps``
    steps at dt = factor d/c_p.  Returns E(t)/E0 at the end, or inf once it exceeds 1e6."""
    sysm = make_periodic_box(12, 12, nu=nu, plane=plane)
    rng = np.random.default_rng(7)
    E = sysm.E
    E[L.EVX] = 1e-2 * rng.normal(size=sysm.n)
    E[L.EVY] = 1e-2 * rng.normal(size=sysm.n)
    E[L.EOM] = 1e-2 * rng.normal(size=sysm.n) / (0.5 * D)
    if force_dt:
        integ = make_integrator(sysm, damping=damping, dt_factor=0.01)
        integ.dt = factor * D / integ.cp           # bypass the refusal to probe beyond it
    else:
        integ = make_integrator(sysm, damping=damping, dt_factor=factor)
    e0 = total_energy(integ)
    chunk = 50
    for _ in range(nsteps // chunk):
        try:
            integ.advance(chunk)
        except (ZeroDivisionError, FloatingPointError):
            return math.inf                        # elements met (r = 0) or non-finite state
        e = total_energy(integ)
        if not e < 1e6 * e0:
            return math.inf
    return e / e0


@pytest.mark.parametrize("nu", [0.1, 0.28, 0.4])
def test_bounded_at_045(make_periodic_box, make_integrator, nu):
    """0.45 d/c_p, 5000 undamped steps: bounded.  (The ratio is not 1: with every mode excited
    at omega dt up to 1.7 the Verlet energy of the high modes wobbles by ~10-20 %; measured
    1.05-1.2.)"""
    r = random_run(make_periodic_box, make_integrator, nu, 0.45)
    assert 0.7 < r < 1.5, r


def test_nu028_stable_at_06_divergent_at_07(make_periodic_box, make_integrator):
    """nu = 0.28: linear limit 0.640 d/c_p; 0.6 stays bounded, 0.7 explodes."""
    assert spin_limit(0.28) == pytest.approx(0.6396, abs=1e-3)
    assert random_run(make_periodic_box, make_integrator, 0.28, 0.60) < 2.0
    assert random_run(make_periodic_box, make_integrator, 0.28, 0.70) == math.inf


@pytest.mark.parametrize("nu", [0.1, 0.4])
def test_dynamic_limit_brackets_the_linear_one(make_periodic_box, make_integrator, nu):
    lim = spin_limit(nu)
    assert random_run(make_periodic_box, make_integrator, nu, 0.95 * lim) < 2.0
    assert random_run(make_periodic_box, make_integrator, nu, 1.05 * lim) == math.inf


@pytest.mark.parametrize("nu,zeta", [(0.1, 0.2), (0.1, 0.5), (0.28, 0.7), (-0.5, 0.3)])
def test_dashpot_limit_brackets_the_dynamics(make_periodic_box, make_integrator, nu, zeta):
    """With the pair dashpot the accepted limit (Integrator.dt_crit) is the real one where the
    spin mode binds: bounded at 0.97 of it, divergent at 1.1 (measured: divergent already at
    1.03).  Where the P-mode term binds (nu = 0.4, zeta = 1) it is conservative."""
    sysm = make_periodic_box(12, 12, nu=nu)
    integ = make_integrator(sysm, damping=zeta, dt_factor=0.01)
    lim = integ.dt_crit * integ.cp / D
    assert random_run(make_periodic_box, make_integrator, nu, 0.97 * lim, nsteps=3000,
                      damping=zeta) < 1.0
    assert random_run(make_periodic_box, make_integrator, nu, 1.1 * lim, nsteps=3000,
                      damping=zeta) == math.inf


# --------------------------------------------------------------------------------------------
# defects found by this suite (now fixed in the core): regression tests
# --------------------------------------------------------------------------------------------
def test_every_accepted_dt_is_stable_negative_nu(make_periodic_box, make_integrator):
    """nu = -0.5 is accepted by the recipe (poisson_ratio in (-1, 0.5)); the integrator's limit
    includes the spin mode d/(2 sqrt2 c_s) (0.433 d/c_p here), and a run at that limit is
    stable.  (Failed while the limit was 0.5 d/c_p for every nu.)"""
    sysm = make_periodic_box(12, 12, nu=-0.5)
    integ = make_integrator(sysm)
    assert integ.dt_crit * integ.cp / D == pytest.approx(spin_limit(-0.5), rel=1e-9)
    r = random_run(make_periodic_box, make_integrator, -0.5, 0.999 * spin_limit(-0.5), force_dt=False)
    assert r < 2.0


def test_largest_allowed_damping_is_refused_or_stable(make_periodic_box, make_integrator):
    """A pair dashpot zeta = 1 lowers the limit by sqrt(2) - 1: the default dt = 0.25 d/c_p is
    then refused with a clear error, and a run at an accepted dt stays stable.  (It used to be
    accepted and blow up.)"""
    with pytest.raises(UnstableTimeStep):
        random_run(make_periodic_box, make_integrator, 0.1, 0.25, nsteps=10, damping=1.0,
                   force_dt=False)
    sysm = make_periodic_box(12, 12, nu=0.1)
    ok = 0.95 * make_integrator(sysm, damping=1.0, dt_factor=0.05).dt_crit \
        * make_integrator(sysm).cp / D
    r = random_run(make_periodic_box, make_integrator, 0.1, ok, nsteps=2000, damping=1.0,
                   force_dt=False)
    assert r < 1.0


def test_divergence_is_reported_as_floating_point_error(make_periodic_box, make_integrator):
    """A run that blows up ends in the FloatingPointError that the runner/CLI report as
    'unstable' (exit 3), not in an arbitrary exception from inside the kernel.  (In an open box
    an exploding lattice still ends in a MemoryError from the neighbour search: see the
    report.)"""
    sysm = make_periodic_box(12, 12, nu=0.28)
    sysm.E[L.EVX] = 1e-2 * np.random.default_rng(0).normal(size=sysm.n)
    integ = make_integrator(sysm)
    integ.dt = 0.8 * D / integ.cp
    with pytest.raises(FloatingPointError):
        integ.advance(5000)
