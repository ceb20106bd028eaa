"""Fracture with the pair-level von Mises criterion (``laws.fracture.law = "pair_von_mises"``).

The law (plugins/mcaframe_plugins/laws/fracture.py; MCA formalism section 6.1, the equivalent-stress
criterion of Smolin's LIGGGHTS-MCA ``bond_mca.cpp``, after Psakhie et al. 2013 and Shilko et al.
2015) gives each half of a bonded pair ij the stress intensity

    sigma_eq,ij = sqrt(3 [(sigma_ij - sigma_mean,i)^2 + tau_ij^2]),

where the normal term counts only when sigma_ij > 0.  The bond breaks when the larger of its
two halves reaches sigma_b.  Here sigma_mean,i is the element's 3D mean stress,
(sigma_xx + sigma_yy + sigma_zz) / 3.

Independent expectation (plane strain, elastic, homogeneous uniaxial stress sigma along the
close-packed rows x).  With sigma_yy = 0 and eps_zz = 0, Hooke's law gives

    sigma_zz = nu sigma,  sigma_mean = (1 + nu) sigma / 3,
    eps_xx = (1 - nu^2) sigma / E,  eps_yy = -nu (1 + nu) sigma / E.

The pair law (formalism 3.1) is Hooke's law pair by pair.  A pair at angle phi to x has
n = (cos phi, sin phi), eps_nn = n.eps.n and eps_nt = (eps_yy - eps_xx) sin phi cos phi, so

    sigma_ij = 2G eps_nn + (1 - 2G/3K) sigma_mean = n.sigma.n,    tau_ij = 2G eps_nt.

In the hexagonal lattice the pair directions are phi = 0, 60 and 120 degrees:

    phi = 0:       sigma_ij = sigma, tau_ij = 0          -> sigma_eq,ij = (2 - nu) sigma / sqrt(3)
    phi = +-60:    sigma_ij = sigma / 4, |tau_ij| = sqrt(3) sigma / 4
                   -> sigma_eq,ij = sigma sqrt(3 [((1 + 4 nu) / 12)^2 + 3/16])

(nu = 0.28: 0.9930 sigma and 0.8100 sigma).  For nu < 1/2 the bonds along the load are the most
loaded, so the first bonds break, all of them axial, at

    sigma* = sqrt(3) sigma_b / (2 - nu),    eps* = sigma* (1 - nu^2) / E.

The element law ``von_mises`` breaks instead at sigma_eq = sigma sqrt(1 - nu + nu^2) = sigma_b,
i.e. at eps* (2 - nu) / (sqrt(3) sqrt(1 - nu + nu^2)) = 1.111 eps* for nu = 0.28.  It is run
as a control, to show that the test can tell the two criteria apart.

Two scenes:

* a fully periodic hexagonal box (no surface, every element has six bonds).  Every element is
  given the affine velocity of the uniaxial-stress strain path, and the periodic box is
  stretched with it.  Every pair then carries exactly the homogeneous state above.  The box is
  stretched by updating the integrator's control vector (C_LX, C_LY) before each step, since a
  box of changing size is not a feature of the code.  This isolates the fracture law.
* the shipped tension recipe (free-sided specimen, roller grips), elastic.  Here the first
  bonds break at the grip/specimen interface at 0.61 sigma*: see the xfail test.
"""
from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import pytest

from mcaframe import layout as L
from mcaframe.kernel import BONDED, C_LX, C_LY
from mcaframe.recipe import load_recipe
from mcaframe.runner import build

from conftest import STEEL, elastic

ROOT = Path(__file__).resolve().parents[1]
TENSION = ROOT / "recipes" / "uniaxial_tension.toml"
E_STEEL = STEEL["E"]


# --------------------------------------------------------------------------------------------
# independent expectation
# --------------------------------------------------------------------------------------------
def pair_intensity_per_stress(nu: float, phi_deg: float) -> float:
    """sigma_eq,ij / sigma for a pair at angle phi to a uniaxial plane-strain stress sigma,
    computed from Hooke's law (conftest.Elastic) and the law's formula as written in its
    docstring."""
    el = elastic(nu=nu)
    sigma = 1.0
    eps_xx = (1.0 - nu ** 2) * sigma / el.E
    eps_yy = -nu * (1.0 + nu) * sigma / el.E
    sm = (sigma + 0.0 + nu * sigma) / 3.0                  # sigma_zz = nu sigma (plane strain)
    c, s = math.cos(math.radians(phi_deg)), math.sin(math.radians(phi_deg))
    eps_nn = eps_xx * c * c + eps_yy * s * s
    eps_nt = (eps_yy - eps_xx) * s * c
    s_ij = 2.0 * el.G * eps_nn + (1.0 - 2.0 * el.G / (3.0 * el.K)) * sm
    t_ij = 2.0 * el.G * eps_nt
    n = s_ij - sm if s_ij > 0.0 else 0.0
    return math.sqrt(3.0 * (n * n + t_ij * t_ij))


def breaking_stress(nu: float, sigma_b: float) -> float:
    """sigma*: the axial stress at which the most loaded pair direction reaches sigma_b."""
    return sigma_b / max(pair_intensity_per_stress(nu, phi) for phi in (0.0, 60.0, 120.0))


def breaking_strain(nu: float, sigma_b: float, E: float = E_STEEL) -> float:
    return breaking_stress(nu, sigma_b) * (1.0 - nu ** 2) / E


def test_expectation_closed_forms():
    """The numerical expectation above agrees with the closed forms of the docstring."""
    for nu in (0.1, 0.28, 0.4):
        assert pair_intensity_per_stress(nu, 0.0) == pytest.approx((2 - nu) / math.sqrt(3), rel=1e-12)
        for phi in (60.0, 120.0):
            assert pair_intensity_per_stress(nu, phi) == pytest.approx(
                math.sqrt(3 * (((1 + 4 * nu) / 12) ** 2 + 3 / 16)), rel=1e-12)
    assert breaking_stress(0.28, 920e6) == pytest.approx(926.4e6, rel=1e-4)


# --------------------------------------------------------------------------------------------
# homogeneous periodic box
# --------------------------------------------------------------------------------------------
def stretch_until_break(sysm, integ, nu, e_stop, per_step):
    """Drive every element of the periodic box along the uniaxial-stress strain path (axial
    strain ``per_step`` per step, lateral -nu/(1-nu) times that) and stretch the box with it.
    Returns (axial strain at the end of the step in which the first bond broke, or None;
    number of bonds broken in that step)."""
    Em, EI = sysm.E, sysm.EI
    rate = per_step / integ.dt
    lat = -nu / (1.0 - nu)              # eps_yy / eps_xx in plane-strain uniaxial stress
    Em[L.EBCVX] = rate * Em[L.EX]
    Em[L.EBCVY] = lat * rate * Em[L.EY]
    EI[L.IBC] = L.BC_X | L.BC_Y | L.BC_ROT
    Lx0, Ly0 = sysm.box
    while rate * integ.step * integ.dt < e_stop:
        # the step's pair kinematics use the positions after its drift, x0 (1 + e(step + 1))
        e = rate * (integ.step + 1) * integ.dt
        integ.ctrl[C_LX] = Lx0 * (1.0 + e)
        integ.ctrl[C_LY] = Ly0 * (1.0 + lat * e)
        sysm.box = (integ.ctrl[C_LX], integ.ctrl[C_LY])
        if integ.advance(1) > 0:
            return rate * integ.step * integ.dt, int(integ.acc[L.ABROKEN])
    return None, 0


CASES = [  # (law, nu, sigma_b)
    ("pair_von_mises", 0.28, 920e6),
    ("pair_von_mises", 0.28, 500e6),
    ("pair_von_mises", 0.1, 920e6),
    ("pair_von_mises", 0.4, 920e6),
    ("von_mises", 0.28, 920e6),     # control: the element criterion, 1.111 eps* at nu = 0.28
]


@pytest.mark.parametrize("law,nu,sigma_b", CASES)
def test_homogeneous_uniaxial_breaking_strain(make_periodic_box, make_integrator, law, nu, sigma_b):
    """The first bonds break at the predicted strain, and only along the expected
    directions.  This covers both halves of the threshold: no bond is broken at 0.99 eps*
    (so none at 0.9 eps*), and the axial bonds are broken by 1.01 eps*.

    Steps of 0.1 % of eps*.  Measured first break / expectation: 1.0010 for every
    pair_von_mises case (nu = 0.1, 0.28, 0.4; sigma_b = 500 and 920 MPa), i.e. the first step
    past the threshold.  The control gives 1.1090 eps* against its expected 1.1114 eps*.
    At 0.9 eps* the measured axial pair intensity is 0.9927 sigma (0.9930 expected) and the
    60-degree one 0.8100 sigma (0.8100).  The residue is the 0.2 % finite-strain excess of the
    element sigma_xx over E' eps.  The 1 % tolerance is ten times the largest deviation; the
    two criteria differ by 6-15 % here."""
    sysm = make_periodic_box(8, 8, nu=nu)                      # 64 elements, 192 bonds
    integ = make_integrator(sysm, {"elasticity": "many_body", "fracture": law},
                            {"tensile_strength": sigma_b})
    e_star = breaking_strain(nu, sigma_b)
    if law == "pair_von_mises":
        e_expect = e_star
    else:
        e_expect = e_star * pair_intensity_per_stress(nu, 0.0) / math.sqrt(1 - nu + nu * nu)
    e_break, nbroken = stretch_until_break(sysm, integ, nu, 1.2 * e_expect, 1e-3 * e_star)
    assert e_break is not None, "no bond broke up to 1.2 x the predicted strain"
    assert e_break == pytest.approx(e_expect, rel=0.01)
    axial = np.abs(sysm.PF[L.PNY]) < 0.01                     # pairs along the load (phi = 0)
    broken = sysm.PI[L.QSTATE] != BONDED
    if law == "pair_von_mises":
        # homogeneous: every axial bond (one per element) reaches sigma_b in the same step,
        # the +-60 degree bonds (0.81 sigma_b there) stay bonded
        assert nbroken == sysm.n
        assert broken[axial].all() and not broken[~axial].any()
    else:
        # the element criterion is the same for every pair of a homogeneous state
        assert nbroken == sysm.nbond0


# --------------------------------------------------------------------------------------------
# the tension recipe
# --------------------------------------------------------------------------------------------
NU_T, SB_T = 0.28, 920e6
ELASTIC_TENSION = (
    'material.youngs_modulus="206 GPa"', f"material.poisson_ratio={NU_T}",
    'material.density="7800 kg/m^3"', f'material.tensile_strength="{SB_T / 1e6:g} MPa"',
    'laws.elasticity.law="many_body"', 'laws.plasticity.law="none"',
    'laws.fracture.law="pair_von_mises"', 'run.plane="strain"', "run.parallel=false",
    "scene.columns=32", "scene.rows=16", 'scene.strain_rate="500 1/s"',
    'scene.plastic_strain_rate="500 1/s"',
    f"scene.strain={1.1 * breaking_strain(NU_T, SB_T):.6f}",
)


@functools.lru_cache(maxsize=None)
def tension_rows() -> tuple:
    """The elastic tension recipe with the pair law, observed every 2e-5 of strain (0.5 % of
    eps*), up to the first row in which a bond has broken or up to 1.1 eps*."""
    scene, integ, _ = build(load_recipe(TENSION, list(ELASTIC_TENSION)))
    nsteps = scene.total_steps(integ)
    every = scene.output_every(integ, nsteps)
    rows = [scene.observe(integ)]
    while integ.step < nsteps and rows[-1]["broken_bonds"] == 0:
        integ.advance(every)
        rows.append(scene.observe(integ))
    return tuple(rows)


def test_tension_specimen_fractures_by_the_predicted_strain():
    """Bonds do break in the specimen by 1.1 eps*, and the grip stress never exceeds sigma*
    by more than the 5 % tolerance.  Measured: the first bonds break at 0.61 eps*."""
    rows = tension_rows()
    assert rows[-1]["broken_bonds"] > 0
    assert rows[-1]["strain_yy"] <= 1.1 * breaking_strain(NU_T, SB_T)
    assert max(r["stress_yy_Pa"] for r in rows) < 1.05 * breaking_stress(NU_T, SB_T)


@pytest.mark.xfail(strict=True, reason=(
    "pair_von_mises in the tension recipe: the first bonds break at the grip/specimen "
    "interface at 568 MPa grip stress (strain 2.53e-3), 0.61 of the homogeneous prediction "
    "sigma* = 926 MPa (eps* = 4.14e-3).  Just before, the largest pair intensity is 1.61 sigma, "
    "on the in-row bond between the last grip element and the first free one on the free face; "
    "across the grip interface it is 1.44 sigma mid-width.  The criterion takes the larger half, "
    "each with its own element's mean stress, and the grip element's mean stress is low.  "
    "Interior: 1.00 sigma, 0.99 expected; free faces 1.045 sigma.  The element law von_mises "
    "breaks at 0.96 of its own prediction in the same recipe."))
def test_tension_first_break_at_predicted_stress():
    """The first bond breaks at sigma* (5 %: free-face axial pairs carry 1.045 x the interior
    intensity, measured, so a homogeneous specimen would break at >= 0.957 sigma*; the rows
    are 0.5 % of eps* apart), and no bond is broken at 0.9 eps*."""
    rows = tension_rows()
    e_star, s_star = breaking_strain(NU_T, SB_T), breaking_stress(NU_T, SB_T)
    intact = [r for r in rows if r["broken_bonds"] == 0]
    first = next(r for r in rows if r["broken_bonds"] > 0)
    assert intact[-1]["stress_yy_Pa"] == pytest.approx(s_star, rel=0.05), \
        f"first break after {intact[-1]['stress_yy_Pa'] / 1e6:.0f} MPa, strain {first['strain_yy']:.3e}"
    assert all(r["broken_bonds"] == 0 for r in rows if r["strain_yy"] <= 0.9 * e_star)
