"""Two different materials bonded along a horizontal interface: the strain split of the pair law.

Every other conformance test uses one material (or two identical entries), so the split of a
pair's length change between two *different* halves is tested nowhere else.  Formalism
(shared/reference/mca_formalism.md) section 2.1: a pair ij of length change dr is shared as

    dr = R_i de_ij + R_j de_ji,        sigma_ij^{n+1} = sigma_ji^{n+1}            (force equality)
    sigma_ij^{n+1} = sigma_ij^n + 2 G_i de_ij + A_i dsigma_m,i,    A_i = 1 - 2 G_i / (3 K_i)

    de_ij = (sigma_ji - sigma_ij + 2 G_j dr / R_j + A_j dsm_j - A_i dsm_i)
            / (2 G_i + 2 G_j R_i / R_j)

and the shear likewise (section 2.2, q_ij dg_ij + q_ji dg_ji = dl, tau_ij = tau_ji, tau = 2 G g).
So the two halves of a bimaterial pair carry *equal stresses and unequal strains*; the stiffer
half takes the smaller strain.

Independent expectation: a layered continuum (plane strain or plane stress), material 1 below
y = 0, material 2 above, in a strip periodic in x.  A displacement field that depends on y only,

    u_x = 2 e_xy,k y,   u_y = e_yy,k y        (k = 1 below, 2 above; continuous at y = 0),

is in equilibrium across the interface when the tractions on it are continuous:

    sigma_yy:  M_1 e_yy,1 = M_2 e_yy,2     (M = lambda + 2G plane strain, E/(1-nu^2) plane stress)
    sigma_xy:  G_1 e_xy,1 = G_2 e_xy,2

Each layer is then at Hooke's law of its own strain (conftest.Elastic.hooke),
sigma_xx,k = lambda_k e_yy,k (lambda -> E nu / (1 - nu^2) in plane stress), and sigma_xx is
continuous too when nu_1 = nu_2 (lambda / M depends on nu only).

Two tests of it:

1. Static patch, nu_1 = nu_2, E_2 = E_1 / 3 (so G and K differ by 3 and the general,
   per-pair-material kernel path runs).  The whole stress tensor is then uniform and the
   layered field is an *exact* state of the discrete law: the interface pairs' contact points
   lie on y = 0 (half a row spacing from either row), each half takes the strain of its own
   layer, n.e_k.n, and the two halves' stresses are equal by construction.  Imposed in one time
   step (as test_patch does), every element away from the free top and bottom rows -- the
   interface rows included -- must carry Hooke's stress of its own layer and zero net force,
   to round-off.  Negative control: the inverted strain ratio (M_1 e_1 = 9 M_2 e_2) leaves the
   interface rows out of equilibrium by O(sigma S).

2. Quasi-static relaxation: the same bilayer column between two held rows, started from the
   *wrong* state (one homogeneous strain in both layers, i.e. the traction jumps 3 : 1 across
   the interface) and relaxed with a background drag.  The column finds by itself the strain
   ratio e_yy,1 / e_yy,2 = M_2 / M_1 and a traction that is the same in every row (interface
   rows included) and equal to the reaction at the held rows divided by the section L_x h,
   also for nu_1 != nu_2, where the interface has a discretisation layer of a few rows (the
   inclined interface pairs cannot carry the sigma_xx jump) and only the far field is exact.
   Single-material limit: two identical entries give the ratio 1.
"""
from __future__ import annotations

import numpy as np
import pytest

from conftest import D, DY, STEEL, Elastic, strip_points
from mcaframe import layout as L
from mcaframe.system import Material, SceneData, System

NU1 = STEEL["nu"]
E1 = STEEL["E"]
E_RATIO = 3.0            # E_1 / E_2


def lam_plane(m: Elastic, plane: str) -> float:
    """sigma_xx / e_yy under uniaxial strain e_yy (e_xx = 0): lambda (plane strain),
    E nu / (1 - nu^2) (plane stress, sigma_zz = 0)."""
    return m.lam if plane == "strain" else m.E * m.nu / (1.0 - m.nu ** 2)


def bilayer_strip(ncols, nrows, r0, mats, plane="strain", hold_ends=False) -> System:
    """``nrows`` close-packed rows of ``ncols`` elements, periodic in x; rows < r0 material 0,
    rows >= r0 material 1.  Shifted so that the interface (half-way between rows r0-1 and r0,
    where the interface pairs' contact points lie) is y = 0 (small |y|: less round-off).
    ``hold_ends``: the bottom row is fixed (group 1) and the top row driven (group 2), both with
    x and y prescribed (velocity 0), spins free."""
    pts, Lx = strip_points(ncols, nrows)
    row = np.rint(pts[:, 1] / DY).astype(int)
    pts = pts.copy()
    pts[:, 1] -= (r0 - 0.5) * DY
    n = len(pts)
    group = np.zeros(n, np.int8)
    if hold_ends:
        group[row == 0] = 1
        group[row == nrows - 1] = 2
    bcmask = np.where(group > 0, L.BC_X | L.BC_Y, 0).astype(np.int32)
    scene = SceneData(x=pts, d=D, thickness=D, body=np.zeros(n, np.int32), group=group,
                      bcmask=bcmask, bcv=np.zeros((n, 2)),
                      materials=[Material(m.rho, m.E, m.nu) for m in mats],
                      material=(row >= r0).astype(np.int32), box=(Lx, 0.0))
    s = System(scene, plane=plane)
    s.row, s.Lx = row, Lx
    return s


# ----------------------------------------------------------------------------------------------
# 1. static patch: the layered state is exact
# ----------------------------------------------------------------------------------------------
NROWS, R0 = 20, 10
# rows >= 3 from the free top/bottom rows: the free-surface correction of the mean stress
# reaches (mean_stress_iterations + 1) = 3 rows in one step (test_patch: exact from 2.6 d).
# Measured (nu 0.28): row 2 is off by 8e-3, rows 3..16 by < 2e-7.
INTERIOR_ROWS = range(3, NROWS - 3)


def layered_strains(m1, m2, plane, scale, inverted=False):
    """(e_yy, e_xy) of the two layers with continuous traction (or, ``inverted``, the reciprocal
    ratios: traction jumps by (M_1 / M_2)^2 = 9)."""
    p = (m1.p_modulus(plane) / m2.p_modulus(plane)) ** (-1 if inverted else 1)
    g = (m1.G / m2.G) ** (-1 if inverted else 1)
    eyy = scale * np.array([1.0, p])
    exy = 0.4 * scale * np.array([1.0, g])
    return eyy, exy


def impose(sysm, integ, eyy, exy):
    """One step that moves every element along u = (2 e_xy,k y, e_yy,k y) of its own layer k,
    with the spin of that layer's continuum rotation w_k = -e_xy,k."""
    E = sysm.E
    k = sysm.EI[L.IMAT]
    y = E[L.EY]
    E[L.EVX] = 2.0 * exy[k] * y / integ.dt
    E[L.EVY] = eyy[k] * y / integ.dt
    E[L.EOM] = -exy[k] / integ.dt
    integ.advance(1)


def layer_stress(m, plane, eyy, exy):
    eps = np.array([[0.0, exy], [exy, eyy]])
    return m.hooke(eps, plane)


# Round-off: at strain 1e-9 and |y| <= 9 d the same bound as test_patch (pair length changes of
# ~1e-9 d computed from positions of ~10 d: relative error ~1e-6 at worst): 1e-5 for the
# stresses and half strains.  Measured: < 2.1e-7 (stresses), < 1.2e-7 (half strains), over
# nu = 0.1, 0.28, 0.4 and both planes.
ROUNDOFF_TOL = 1e-5
# Net force on an element, relative to sigma_yy S (torque: to sigma_yy S d): six pair forces of
# size sigma S, each with the relative round-off above, nearly cancelling.  Measured: force
# < 2.3e-6, torque < 3.1e-7 (both 15 x smaller at strain 1e-8: round-off).  Bound 1e-4.  The
# negative control (inverted strain ratio) gives 0.35 - 1.05 on the interface rows.
FORCE_TOL = 1e-4
SCALE = 1e-9


def _static(make_integrator, nu, plane, inverted=False):
    m1 = Elastic(E1, nu, STEEL["rho"])
    m2 = Elastic(E1 / E_RATIO, nu, STEEL["rho"])
    s = bilayer_strip(4, NROWS, R0, [m1, m2], plane)
    integ = make_integrator(s)
    assert not integ.uniform          # two material entries: the kernel's general path
    eyy, exy = layered_strains(m1, m2, plane, SCALE, inverted)
    impose(s, integ, eyy, exy)
    return s, (m1, m2), eyy, exy


def _static_errors(s, mats, plane, eyy, exy):
    """Per element: max |sigma - Hooke(own layer)| / max |sigma|, and |net force| / (sigma_yy S)."""
    E = s.E
    k = s.EI[L.IMAT]
    err = np.zeros(s.n)
    fscale = 0.0
    for layer in (0, 1):
        sel = k == layer
        sig, szz = layer_stress(mats[layer], plane, eyy[layer], exy[layer])
        dev = np.stack([E[L.ESXX, sel] - sig[0, 0], E[L.ESYY, sel] - sig[1, 1],
                        E[L.ESXY, sel] - sig[0, 1], E[L.ESZZ, sel] - szz])
        err[sel] = np.abs(dev).max(axis=0) / np.abs(sig).max()
        fscale = max(fscale, abs(sig[1, 1]))
    force = np.hypot(E[L.EFX], E[L.EFY]) / (fscale * s.face_area)
    torque = np.abs(E[L.EMZ]) / (fscale * s.face_area * D)
    return err, force, torque


@pytest.mark.parametrize("plane", ["strain", "stress"])
@pytest.mark.parametrize("nu", [0.1, 0.28, 0.4])
def test_layered_patch_is_exact_across_the_interface(make_integrator, nu, plane):
    s, mats, eyy, exy = _static(make_integrator, nu, plane)
    m1, m2 = mats
    # the loading is the continuous-traction one, and the strains really jump by 3
    assert m1.p_modulus(plane) * eyy[0] == pytest.approx(m2.p_modulus(plane) * eyy[1], rel=1e-12)
    assert eyy[1] / eyy[0] == pytest.approx(E_RATIO, rel=1e-12)
    interior = np.isin(s.row, INTERIOR_ROWS)
    assert interior.sum() == 4 * len(INTERIOR_ROWS)
    assert (s.EI[L.INB0][interior] == 6).all()
    err, force, torque = _static_errors(s, mats, plane, eyy, exy)
    # (a) every interior element, the two interface rows R0-1 and R0 included, is at Hooke's
    # law of its own layer's strain
    for r in (R0 - 1, R0):
        assert err[s.row == r].max() < ROUNDOFF_TOL, (r, err[s.row == r].max())
    assert err[interior].max() < ROUNDOFF_TOL, err[interior].max()
    # ... so sigma_yy (and sigma_xy) are the same in both layers: the common traction
    E = s.E
    k = s.EI[L.IMAT]
    sig1, _ = layer_stress(m1, plane, eyy[0], exy[0])
    for f, ref in ((L.ESYY, sig1[1, 1]), (L.ESXY, sig1[0, 1])):
        for layer in (0, 1):
            v = E[f, interior & (k == layer)]
            np.testing.assert_allclose(v, ref, rtol=ROUNDOFF_TOL)
    # (b) static equilibrium: no net pair force or torque on any interior element
    assert force[interior].max() < FORCE_TOL, force[interior].max()
    assert torque[interior].max() < FORCE_TOL, torque[interior].max()
    # (c) the interface pairs themselves (the split of section 2.1): each half took the normal
    # strain n.e_k.n of its own layer, and the two halves carry the same stresses n.sigma.n and
    # tau = t.sigma.n (t = (-n_y, n_x)) of the common stress tensor
    PF, PI = s.PF, s.PI
    ki, kj = k[PI[L.QI]], k[PI[L.QJ]]
    cross = ki != kj
    assert cross.sum() == 2 * 4           # two inclined pairs per interface element
    nx, ny = PF[L.PNX, cross], PF[L.PNY, cross]
    en = lambda lay: eyy[lay] * ny ** 2 + 2.0 * exy[lay] * nx * ny    # noqa: E731
    ea_exp, eb_exp = en(ki[cross]), en(kj[cross])
    emax = np.abs(np.concatenate([ea_exp, eb_exp])).max()
    assert np.abs(PF[L.PEA, cross] - ea_exp).max() < ROUNDOFF_TOL * emax
    assert np.abs(PF[L.PEB, cross] - eb_exp).max() < ROUNDOFF_TOL * emax
    # unequal halves: the soft half (material 2) took E_1 / E_2 = 3 times the stiff half's strain
    # (both e_yy and e_xy scale by G_1 / G_2 = M_1 / M_2 = 3 at equal nu)
    e_soft = np.where(ki[cross] == 1, PF[L.PEA, cross], PF[L.PEB, cross])
    e_stiff = np.where(ki[cross] == 1, PF[L.PEB, cross], PF[L.PEA, cross])
    np.testing.assert_allclose(e_soft / e_stiff, E_RATIO, rtol=ROUNDOFF_TOL)
    sn = sig1[0, 0] * nx ** 2 + 2.0 * sig1[0, 1] * nx * ny + sig1[1, 1] * ny ** 2
    tn = (sig1[1, 1] - sig1[0, 0]) * nx * ny + sig1[0, 1] * (nx ** 2 - ny ** 2)
    smax = np.abs(sig1).max()
    for f in (L.PSA, L.PSB):
        assert np.abs(PF[f, cross] - sn).max() < ROUNDOFF_TOL * smax
    for f in (L.PTA, L.PTB):
        assert np.abs(PF[f, cross] - tn).max() < ROUNDOFF_TOL * smax


def test_inverted_strain_ratio_is_not_in_equilibrium(make_integrator):
    """Negative control: the strain ratio inverted (e_1 / e_2 = M_1 / M_2, traction jump 9 : 1).
    Each layer is still homogeneous, so its interior is at Hooke's law of its own strain, but the
    interface rows carry a net force of order sigma S (measured 0.35 - 1.05 sigma_yy,1 S, and
    their stresses are off Hooke's by 0.37 - 1.1): the equilibrium assertion above does
    discriminate the correct ratio."""
    plane = "strain"
    s, mats, eyy, exy = _static(make_integrator, NU1, plane, inverted=True)
    err, force, _ = _static_errors(s, mats, plane, eyy, exy)
    # >= 3 rows from the interface rows 9, 10 and from the free rows 0, 19
    far = np.isin(s.row, [3, 4, 5, 6, 13, 14, 15, 16])
    assert err[far].max() < ROUNDOFF_TOL
    assert force[far].max() < FORCE_TOL
    iface = np.isin(s.row, [R0 - 1, R0])
    assert force[iface].min() > 0.1, force[iface].min()
    assert err[iface].min() > 0.1, err[iface].min()


# ----------------------------------------------------------------------------------------------
# 2. quasi-static relaxation of a bilayer column
# ----------------------------------------------------------------------------------------------
COL_ROWS, COL_R0 = 32, 16
EBAR = 1e-7              # imposed mean strain (small: the geometric nonlinearity is O(strain))
# far field: row spacings (between rows q, q+1) and rows at >= 4 rows from the interface
# (y = 15.5 rows) and >= 6 rows from the held rows 0 and 31, mirror images of each other
FAR1 = slice(6, 12)
FAR2 = slice(19, 25)
FAR_ROWS = (range(6, 12), range(20, 26))
# Drag 4e7 1/s ~ 2 x the column's fundamental angular frequency (pi c / height ~ 2e7 1/s):
# about critically damped; the kinetic energy falls from 4e-26 J to its round-off floor 5e-31 J
# within 500 steps (measured); 3000 steps are run.
DRAG = 4e7
NSTEPS = 3000

# (E_1 / E_2, nu_2) -> (tolerance of the strain ratio, tolerance of every other far-field
# quantity: spread of the spacings' strain, M_k e_k and sigma_yy of every row vs the reaction
# traction, sigma_xx and sigma_zz vs lambda_k e_k).  Measured (ratio; worst other):
#   nu_2 = nu_1:   1.9e-9; 2.2e-6 (sigma_zz 6 rows from a held row; the held rows have a
#                  free-surface boundary layer whose tail is 7e-7 in the strain there).  The
#                  layered state is exact (static test), and with equal nu the two layers'
#                  boundary layers are the same stress field, so the ratio is exact too.
#   nu_2 = 0.1:    2.9e-6; 2.0e-5 (strain spread in layer 1, the tail of the interface layer)
#   nu_2 = 0.4:    2.0e-5; 2.5e-4 (strain spread in layer 2: with nu_2 != nu_1 the inclined
#                  interface pairs cannot carry the sigma_xx jump, which leaves a
#                  discretisation layer at the interface; at nu = 0.4 it and the held-row
#                  layer oscillate along the column and decay slowly, 1e-4 still 4 rows away)
#   identical:     1.1e-9; 2.2e-6 (as nu_2 = nu_1)
# Tolerances 4 - 50 x these.
CASES = {
    (E_RATIO, NU1): (1e-7, 2e-5),
    (E_RATIO, 0.1): (2e-5, 1e-4),
    (E_RATIO, 0.4): (2e-4, 1e-3),
    (1.0, NU1): (1e-7, 2e-5),          # single-material limit (two identical entries)
}


def _relax(make_integrator, e_ratio, nu2, plane="strain"):
    m1 = Elastic(E1, NU1, STEEL["rho"])
    m2 = Elastic(E1 / e_ratio, nu2, STEEL["rho"])
    s = bilayer_strip(4, COL_ROWS, COL_R0, [m1, m2], plane, hold_ends=True)
    integ = make_integrator(s, drag=DRAG)
    assert not integ.uniform
    E = s.E
    y0 = E[L.EY].copy()
    # the wrong start: one homogeneous strain in both layers (positions set directly; the first
    # step's pair kinematics takes it as that step's length change), held rows included
    E[L.EY] += EBAR * (y0 - y0.min())
    integ.advance(NSTEPS)
    u = np.array([(E[L.EY, s.row == r] - y0[s.row == r]).mean() for r in range(COL_ROWS)])
    eps = np.diff(u) / DY             # e_yy of each row spacing
    return s, integ, (m1, m2), eps


@pytest.mark.parametrize("e_ratio,nu2", list(CASES))
def test_relaxed_bilayer_column_strain_ratio_and_traction(make_integrator, e_ratio, nu2):
    rtol, tol = CASES[(e_ratio, nu2)]
    plane = "strain"
    s, integ, (m1, m2), eps = _relax(make_integrator, e_ratio, nu2, plane)
    E = s.E
    # at rest (measured kinetic / elastic energy 2e-16 - 5e-16: round-off)
    assert integ._ke() < 1e-10 * integ.elastic_energy()
    e1, e2 = eps[FAR1].mean(), eps[FAR2].mean()
    # the far field of each layer is homogeneous
    assert np.ptp(eps[FAR1]) < tol * abs(e1), np.ptp(eps[FAR1]) / e1
    assert np.ptp(eps[FAR2]) < tol * abs(e2), np.ptp(eps[FAR2]) / e2
    # the strain ratio of the two layers: M_2 / M_1 (1/3 with equal nu; 0.559 at nu_2 = 0.4,
    # 0.267 at nu_2 = 0.1)
    ratio = e1 / e2
    expected = m2.p_modulus(plane) / m1.p_modulus(plane)
    assert ratio == pytest.approx(expected, rel=rtol), (ratio, expected)
    if e_ratio != 1.0:
        # negative controls: the inverted ratio, and equal strains (the start), are far off
        # (measured |ratio - 1/expected| >= 1.2, |ratio - 1| >= 0.44)
        assert abs(ratio - 1.0 / expected) > 1.0
        assert abs(ratio - 1.0) > 0.3
    # the traction, measured independently of the element stresses: the reactions of the held
    # rows (the pair forces on them) over the section L_x h
    sec = s.Lx * s.h
    r = integ.reactions()
    t_fix, t_drv = -r["fixed_fy"] / sec, r["driven_fy"] / sec
    assert t_fix > 0
    assert t_drv == pytest.approx(t_fix, rel=1e-6)      # measured < 3.1e-8: static column
    # ... equals M_k e_k in both layers' far fields (continuity of sigma_yy)
    assert m1.p_modulus(plane) * e1 == pytest.approx(t_fix, rel=tol)
    assert m2.p_modulus(plane) * e2 == pytest.approx(t_fix, rel=tol)
    # ... and every free row's mean element sigma_yy, the interface rows included (equilibrium
    # of an x-uniform column: the vertical force through every row is the same; measured
    # < 6.7e-8)
    syy = np.array([E[L.ESYY, s.row == q].mean() for q in range(1, COL_ROWS - 1)])
    assert np.abs(syy / t_fix - 1.0).max() < tol, np.abs(syy / t_fix - 1.0).max()
    # the far-field lateral stresses of each layer: sigma_xx = sigma_zz = lambda_k e_k
    k = s.EI[L.IMAT]
    for lay, m, e, rows in ((0, m1, e1, FAR_ROWS[0]), (1, m2, e2, FAR_ROWS[1])):
        sel = np.isin(s.row, rows) & (k == lay)
        assert sel.sum() == 4 * len(rows)
        for f in (L.ESXX, L.ESZZ):
            np.testing.assert_allclose(E[f, sel], lam_plane(m, plane) * e, rtol=tol)
    # no shear (x-uniform, mirror-symmetric column; measured < 9e-9 of the traction)
    assert np.abs(E[L.ESXY]).max() < 1e-6 * t_fix
