"""Patch tests of the MCA many-body pair law (formalism sections 2-4, 3.4, 12.1).

A homogeneous displacement-gradient increment H = eps + W (symmetric strain plus a rotation w)
applied in one time step must give, in every element far enough from the free surface, the
element stress tensor of isotropic Hooke's law:

    plane strain:  sigma = 2 G eps + lambda tr(eps) I,    sigma_zz = lambda tr(eps)
    plane stress:  sigma = E/(1-nu^2) [(1-nu) eps + nu tr(eps) I],   sigma_zz = 0

with G, lambda written out from (E, nu) in conftest.Elastic.  The step is imposed by giving each
element the velocity H X / dt (and the spin w / dt), so after the drift x = X + H X exactly (up
to rounding).

"Far enough": the free-surface correction changes the mean-stress increment of the surface
elements, and each of the (mean_stress_iterations - 1) block-Jacobi sweeps carries that one row
further in (row spacing sqrt(3)/2 d); with the default 2 sweeps every element at >= 2.6 d from
the bounding box is exact.  We test >= 3 d.

A rigid-body motion (rotation by any angle plus translation) must produce no stress at all.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import D, distance_to_surface, elastic
from mcaframe import layout as L

# a generic strain (all components, non-zero trace) and a rotation of the same order
EPS_SHAPE = np.array([[1.0, 0.3], [0.3, -0.5]])
ROT_SHAPE = 2.0


def apply_gradient(sysm, integ, scale):
    """Impose x -> x + (eps + W) x in one step; return the strain eps."""
    E = sysm.E
    X = np.stack([E[L.EX], E[L.EY]], axis=1)
    eps = EPS_SHAPE * scale
    w = ROT_SHAPE * scale
    H = eps + np.array([[0.0, -w], [w, 0.0]])
    u = X @ H.T
    E[L.EVX] = u[:, 0] / integ.dt
    E[L.EVY] = u[:, 1] / integ.dt
    E[L.EOM] = w / integ.dt
    integ.advance(1)
    return eps


def stress_error(sysm, eps, nu, plane):
    """Per-element max |sigma_mca - sigma_hooke| over xx, yy, xy, zz, relative to max |sigma|."""
    E = sysm.E
    sig, szz = elastic(nu).hooke(eps, plane)
    dev = np.stack([E[L.ESXX] - sig[0, 0], E[L.ESYY] - sig[1, 1], E[L.ESXY] - sig[0, 1],
                    E[L.ESZZ] - szz])
    return np.abs(dev).max(axis=0) / np.abs(sig).max()


# Round-off bound of the tolerance at strain 1e-9.  The block is centred on the origin, so
# |x| <= 10 d; a position carries an absolute rounding error of ~ulp(10 d) = 2.2e-16 * 10 d, and
# the pair length change dr = |x_j - x_i|_new - r_prev, of size eps d, is computed from a few
# such numbers: relative error of dr (hence of the stress) ~ few * 2.2e-15 / 1e-9 ~ 1e-5 at the
# worst.  (Measured: 3.6e-7.)  A larger error is physics, not rounding.
ROUNDOFF_TOL = 1e-5


@pytest.mark.parametrize("plane", ["strain", "stress"])
@pytest.mark.parametrize("nu", [0.1, 0.28, 0.4])
def test_homogeneous_increment_gives_hooke(make_block, make_integrator, nu, plane):
    sysm = make_block(20, 20, nu=nu, plane=plane)
    integ = make_integrator(sysm)
    interior = distance_to_surface(sysm) >= 3.0 * D
    assert interior.sum() >= 150
    # every interior element has its six bonds (the patch is a full close packing)
    assert (sysm.EI[L.INB0][interior] == 6).all()
    eps = apply_gradient(sysm, integ, 1e-9)
    err = stress_error(sysm, eps, nu, plane)
    assert err[interior].max() < ROUNDOFF_TOL, err[interior].max()
    # the test can fail: surface elements are *not* at Hooke's homogeneous state (the free
    # surface correction), so the same comparison over all elements fails by far
    assert err.max() > 0.1


@pytest.mark.parametrize("nu", [0.1, 0.28, 0.4])
def test_interior_is_exact_beyond_the_jacobi_reach(make_block, make_integrator, nu):
    """With n corrector sweeps the surface disturbance reaches ~ (n + 1) rows; beyond it the
    patch is exact.  n = 1 (predictor only): exact from the third row (1.73 d)."""
    sysm = make_block(20, 20, nu=nu)
    integ = make_integrator(sysm, mean_stress_iterations=1)
    eps = apply_gradient(sysm, integ, 1e-9)
    err = stress_error(sysm, eps, nu, "strain")
    ds = distance_to_surface(sysm)
    assert err[ds >= 1.7 * D].max() < ROUNDOFF_TOL
    assert err[ds < 1.6 * D].max() > 1e-3


@pytest.mark.parametrize("nu", [0.1, 0.28, 0.4])
def test_error_is_linear_in_strain(make_block, make_integrator, nu):
    """Beyond round-off the deviation from (linear) Hooke's law is geometric nonlinearity of a
    finite step: O(eps) relative to the stress, i.e. O(eps^2) absolute."""
    rel = []
    scales = (1e-5, 1e-4, 1e-3)
    for s in scales:
        sysm = make_block(20, 20, nu=nu)
        integ = make_integrator(sysm)
        eps = apply_gradient(sysm, integ, s)
        interior = distance_to_surface(sysm) >= 3.0 * D
        rel.append(stress_error(sysm, eps, nu, "strain")[interior].max())
    rel = np.array(rel)
    # relative error / strain is a constant of order 1 (measured 2.9 - 5.6)...
    c = rel / np.array(scales)
    assert (c > 0.3).all() and (c < 20.0).all(), c
    # ...and the same constant at every strain: linear scaling
    assert np.ptp(c) / c.mean() < 0.05, c


def _rigid_rotation_setup(make_block, make_integrator, nu, nsteps, angle):
    sysm = make_block(20, 20, nu=nu)
    integ = make_integrator(sysm)
    omega = angle / (nsteps * integ.dt)
    return sysm, integ, omega


def pair_stress_max(sysm):
    PF = sysm.PF
    bonded = sysm.PI[L.QSTATE] == 1
    return max(np.abs(PF[L.PSA, bonded]).max(), np.abs(PF[L.PSB, bonded]).max(),
               np.abs(PF[L.PTA, bonded]).max(), np.abs(PF[L.PTB, bonded]).max())


@pytest.mark.parametrize("nsteps, angle", [(1000, 0.1), (10, 0.5)])
@pytest.mark.parametrize("nu", [0.28, 0.4])
def test_prescribed_rigid_rotation_is_stress_free(make_block, make_integrator, nu, nsteps, angle):
    """Every element centre is moved along the exact rigid rotation (plus a translation) by its
    prescribed velocity, step by step, by 0.1 rad in 1000 steps; the spins are free (they start
    at the body's rate and are driven only by torques).

    Bound: nothing but rounding changes the pair lengths.  Per step the length error is
    ~ ulp(|x| ~ 10 d) ~ 5e-20 m, i.e. a strain noise of ~ 2e-15; summed without cancellation
    over 1000 steps < 2e-12, a stress < 2e-12 * 2 G ~ 3e-13 E.  We allow 1e-10 E.  A rotation
    handled wrongly in the shear kinematics gives tau ~ G * angle ~ 0.04 E (e.g. the implicit-
    factor inconsistency of formalism section 2.4).  The second case turns by 0.05 rad per step,
    beyond the small-angle series of the axis rotation (0.014 rad): pass 2 takes atan2 there."""
    sysm, integ, omega = _rigid_rotation_setup(make_block, make_integrator, nu, nsteps, angle)
    E = sysm.E
    X0 = np.stack([E[L.EX], E[L.EY]], axis=1).copy()
    vt = np.array([3.0, -2.0])              # translation velocity [m/s]
    sysm.EI[L.IBC] = L.BC_X | L.BC_Y         # centres prescribed, spins free
    E[L.EOM] = omega
    dt = integ.dt
    for k in range(nsteps):
        a = omega * dt * (k + 1)
        c, s = math.cos(a), math.sin(a)
        target = X0 @ np.array([[c, s], [-s, c]]) + vt * dt * (k + 1)
        E[L.EBCVX] = (target[:, 0] - E[L.EX]) / dt
        E[L.EBCVY] = (target[:, 1] - E[L.EY]) / dt
        integ.advance(1)
    Emod = elastic(nu).E
    smax = pair_stress_max(sysm)
    assert smax < 1e-10 * Emod, smax / Emod
    # the free spins followed the body: every element turned by the body's angle
    assert np.abs(E[L.ETH] - angle).max() < 1e-9 * angle
    # and the element tensors are stress free too
    for f in (L.ESXX, L.ESYY, L.ESXY, L.ESZZ):
        assert np.abs(E[f]).max() < 1e-10 * Emod


@pytest.mark.parametrize("nu", [0.1, 0.28, 0.4])
def test_free_rigid_rotation_and_translation(make_block, make_integrator, nu):
    """A free bonded block given a rigid velocity field v = V + Omega x (x - c) and spin Omega
    rotates by 0.1 rad in 4000 steps.  The only physical stress is centrifugal: for a body of
    half-size b, sigma ~ rho Omega^2 b^2 (a rotating disk: (3 + nu)/8 rho Omega^2 b^2 at the
    centre), at most doubled by the sudden start.  Bound: 2 rho Omega^2 b_max^2 with b_max the
    corner distance (~5e-6 E here; measured peak 0.3 of it).  A rotation error in the shear kinematics would give
    tau ~ G * 0.1 ~ 4e-2 E, four orders larger."""
    nsteps, angle = 4000, 0.1
    sysm, integ, omega = _rigid_rotation_setup(make_block, make_integrator, nu, nsteps, angle)
    E = sysm.E
    c = np.array([E[L.EX].mean(), E[L.EY].mean()])
    rx, ry = E[L.EX] - c[0], E[L.EY] - c[1]
    V = np.array([2.0, 1.0])
    E[L.EVX] = V[0] - omega * ry
    E[L.EVY] = V[1] + omega * rx
    E[L.EOM] = omega
    rho = elastic(nu).rho
    bmax2 = (rx ** 2 + ry ** 2).max()
    bound = 2.0 * rho * omega ** 2 * bmax2
    peak = 0.0
    for _ in range(20):
        integ.advance(nsteps // 20)
        peak = max(peak, pair_stress_max(sysm))
    assert peak < bound, (peak, bound)
    assert peak < 1e-5 * elastic(nu).E
    # the block turned by 0.1 rad (angle of the centre-to-element vectors) and so did every
    # element's spin, to within the elastic wobble (strain ~ 1e-6)
    c1 = np.array([E[L.EX].mean(), E[L.EY].mean()])
    ang = np.arctan2(E[L.EY] - c1[1], E[L.EX] - c1[0]) - np.arctan2(ry, rx)
    ang = (ang + np.pi) % (2 * np.pi) - np.pi
    far = np.hypot(rx, ry) > 3 * D
    assert np.abs(ang[far] - angle).max() < 1e-3 * angle
    assert np.abs(E[L.ETH] - angle).max() < 1e-3 * angle
    # centre of mass moved with V
    np.testing.assert_allclose(c1 - c, V * integ.t, rtol=1e-9)


def test_uniform_translation_is_stress_free(make_block, make_integrator):
    sysm = make_block(20, 20)
    integ = make_integrator(sysm)
    sysm.E[L.EVX] = 7.0
    sysm.E[L.EVY] = -3.0
    integ.advance(2000)
    # round-off only: a rigid shift changes no length except by rounding of positions
    assert pair_stress_max(sysm) < 1e-10 * elastic().E
    np.testing.assert_allclose(sysm.E[L.EVX], 7.0, rtol=1e-9)
