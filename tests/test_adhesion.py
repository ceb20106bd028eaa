"""Adhesion laws in the ``pulloff`` scene: two flat steel blocks pulled apart at their interface.

What is measured (plugins/mcaframe_plugins/scenes/pulloff.py): the peak interface traction (driven
reaction / (Lx h) while the faces are attached) and the work of separation per unit area from
the energy balance, W_ext - (K + U_el) - D_damp at the end, divided by Lx h -- the energy that
went into the interface, independent of the adhesion law's own bookkeeping.

Expected values, written out here:

* peak traction: the law's peak pair traction.  The interface pairs are inclined at 60 degrees
  (a close-packed row face), two per column, each of face area S = d h / sqrt(3); a pair with
  normal traction sigma pushes the faces apart with S sigma sin 60 = sigma d h / 2, i.e. sigma
  per projected area d h / 2: the interface traction equals the pair traction;
* work of separation: a normal separation u of the faces opens each pair by u sin 60; the core
  evaluates the adhesion law at the face separation u = h 2/sqrt(3) (kernel, open branch), so the
  pairs leave the range at u = delta and the work per unit area of the interface is the law's w
  (Dugdale sigma_0 delta; Lennard-Jones w).

The release of a Dugdale pair: when the gap passes delta the traction drops to zero while the
halves' strains stay (massless half springs), so their elastic energy, of order
d sigma_0^2 / M per area, is lost -- like the energy of a breaking bond.  The core books it as
``adhesion_release``.  It is negligible against sigma_0 delta for weak adhesion or a long range
(1.3 % at 460 MPa, 1 um) and dominates for strong adhesion at 1 nm on 25 um elements
(12.6 x sigma_0 delta at 460 MPa): the interface is then strength-controlled, the regime in which
the paper finds sigma_0* independent of L/delta.  The tests check sigma_0 delta where the release
is small, and where it is not, that the excess scales with d and is booked.
"""
from __future__ import annotations

import functools
import math
import tempfile
from pathlib import Path

import pytest

from mcaframe.recipe import load_recipe
from mcaframe.runner import run_recipe

ROOT = Path(__file__).resolve().parents[1]
PULLOFF = ROOT / "recipes" / "pulloff.toml"
BASE = ("run.parallel=false", "run.damping=0.0", "run.mean_stress_iterations=10",
        'scene.element_size="25 um"', 'scene.thickness="25 um"', "scene.columns=8",
        "scene.rows=6", "scene.outer_rows=1", 'material.youngs_modulus="206 GPa"',
        "material.poisson_ratio=0.28", 'material.density="7800 kg/m^3"')
LATTICE = 1.0      # the law is evaluated at the face separation: a face's work is w

# steel, plane strain (independent of mcaframe): P-wave modulus lambda + 2 G
_E, _NU = 206e9, 0.28
M_PWAVE = _E * (1 - _NU) / ((1 + _NU) * (1 - 2 * _NU))
DY = 0.5 * math.sqrt(3.0) * 25e-6

SOFT_LJ = ('laws.adhesion={law="lennard_jones", work_of_adhesion=1.0, '
           'equilibrium_gap="50 nm", cutoff="500 nm"}')


@functools.lru_cache(maxsize=None)
def pulloff(*overrides: str) -> dict:
    """Run the pulloff recipe once per set of overrides (shared by the tests of this suite)."""
    out = tempfile.mkdtemp(prefix="pulloff_")
    return run_recipe(load_recipe(PULLOFF, list(BASE) + list(overrides)), out,
                      progress=False, quiet=True)


def dugdale(stress: str, rng: str, *extra: str) -> dict:
    return pulloff('laws.adhesion={law="dugdale", stress="%s", range="%s"}' % (stress, rng), *extra)


def lj_peak(w, z0, hc):
    """Peak of the truncated 9-3 traction rescaled to the work w (law doc): the untruncated
    peak 16 w / (9 sqrt 3 z0) times w / W(hc), W(hc) the untruncated work up to the cutoff."""
    a = z0 / (z0 + hc)
    W = 8.0 * w / 3.0 * (0.5 * (1 - a * a) - 0.125 * (1 - a ** 8))
    return 16.0 * w / (9.0 * math.sqrt(3.0) * z0) * w / W


# --- Dugdale ------------------------------------------------------------------------------------
def test_dugdale_1um_peak_and_work_of_separation():
    """sigma_0 = 460 MPa (0.5 sigma_b of rail steel), delta = 1 um, with a small compressive
    excursion (press 0.1 um) before pulling."""
    s = dugdale("460 MPa", "1 um", 'scene.press="0.1 um"')
    assert s["status"] == "completed" and s["separated"]
    A_w = 460e6 * 1e-6
    assert s["peak_traction_Pa"] == pytest.approx(460e6, rel=0.02)
    assert s["work_of_separation_J_m2"] == pytest.approx(LATTICE * A_w, rel=0.02)
    # the core's adhesion bookkeeping agrees with the potential
    assert s["adhesion_work_J_m2"] == pytest.approx(LATTICE * A_w, rel=1e-6)
    # the press went through the contact's elastic branch: at most the uniaxial-strain bulk
    # stress M u / H (H between the held and driven rows: 11 rows); the frictionless
    # interface is a little softer than the bulk
    bulk = M_PWAVE * 0.1e-6 / (11 * DY)
    assert 0.8 * bulk < s["peak_compression_Pa"] < 1.02 * bulk


def test_dugdale_1nm_peak_traction():
    """delta = 1 nm: the interface lets go within a few steps once at sigma_0; the peak is still
    quasi-static (the driven rows move at 0.005 sigma_0 / (rho c_p))."""
    s = dugdale("460 MPa", "1 nm")
    assert s["status"] == "completed" and s["separated"]
    assert s["peak_traction_Pa"] == pytest.approx(460e6, rel=0.02)
    assert s["adhesion_work_J_m2"] == pytest.approx(LATTICE * 460e6 * 1e-9, rel=1e-6)


def test_dugdale_1nm_work_of_separation_weak_adhesion():
    """delta = 1 nm at sigma_0 = 0.2 MPa, where the release loss (quadratic in sigma_0: the
    strong case's 5.8 J/m^2 at 460 MPa scales to 1e-6 J/m^2) is 0.5 % of the work: the energy
    balance gives the law's work."""
    s = dugdale("0.2 MPa", "1 nm")
    assert s["separated"]
    assert s["peak_traction_Pa"] == pytest.approx(0.2e6, rel=0.02)
    assert s["work_of_separation_J_m2"] == pytest.approx(LATTICE * 0.2e6 * 1e-9, rel=0.02)


def strong_1nm(d="25 um"):
    base = [o for o in BASE if not o.startswith("scene.element_size")]
    return pulloff(*base, f'scene.element_size="{d}"',
                   'laws.adhesion={law="dugdale", stress="460 MPa", range="1 nm"}')


def test_dugdale_1nm_release_booking_leaves_a_small_residual():
    """Strong adhesion at 1 nm: the release of the halves' elastic energy is booked
    (``adhesion_release``, ~95 % of the work of separation here), so the balance residual is a
    small part of it.  Measured: residual +0.19 % of W_ext at d = 25 um, -0.11 % at 12.5 um, i.e.
    3.2 % and 1.8 % of the booked release.  Before the cross term of two halves of one element
    released in the same step was booked (pass 5), it was 0.92 % and 1.15 % of W_ext, 15-20 % of
    the release; see the strict xfail below for what is left."""
    for d in ("25 um", "12.5 um"):
        s = strong_1nm(d)
        e = s["energy"]
        assert abs(e["balance_residual"]) < 0.06 * e["adhesion_release"], d


@pytest.mark.xfail(strict=True, reason="known gap: 2-3 % of a Dugdale pair's release energy at "
                   "1 nm is not booked (residual 0.19 % of W_ext at 460 MPa, d = 25 um)")
def test_dugdale_1nm_strong_adhesion_balance_closes():
    """Where every energy is booked, 10 mean-stress sweeps close the balance to ~1e-4 of W_ext
    (elastic tension, weak adhesion): the strong 1 nm case should too."""
    e = strong_1nm()["energy"]
    assert abs(e["balance_residual"]) < 1e-3 * e["external_work"]


def test_dugdale_1nm_strong_adhesion_is_strength_controlled():
    """Strong adhesion at 1 nm: the law's own work is sigma_0 delta, but the measured work of
    separation (external work minus the mechanical energy left) exceeds it by the elastic
    energy of the halves that hold sigma_0 when the interface lets go (massless half springs:
    like a breaking bond's).  That energy is per interface area sigma_0^2 / (2 M') times a
    length of the order of the element, so the excess scales with d: halving d halves it
    (measured excess 11.5, 5.79, 2.75 J/m^2 at d = 50, 25, 12.5 um against sigma_0 delta =
    0.46 J/m^2), while the law's own work stays sigma_0 delta."""
    wl = 460e6 * 1e-9
    s25, s12 = strong_1nm("25 um"), strong_1nm("12.5 um")
    for s in (s25, s12):
        assert s["separated"]
        assert s["adhesion_work_J_m2"] == pytest.approx(wl, rel=0.02)
        # the halves' energy dominates: the interface is strength-, not energy-controlled
        assert s["work_of_separation_J_m2"] > 4 * wl
    x25 = s25["work_of_separation_J_m2"] - wl
    x12 = s12["work_of_separation_J_m2"] - wl
    assert x25 / x12 == pytest.approx(2.0, rel=0.1)
    # and the core books it as the release: the booked release and the measured excess are two
    # estimates of the same energy, equal to within the balance residual (2-3 % of the release,
    # either sign; measured 96.9 % and 101.8 % of the excess; 80-85 % before the cross term of
    # two halves released together was booked)
    for s, x in ((s25, x25), (s12, x12)):
        assert s["energy"]["adhesion_release"] / s["interface_area_m2"] == pytest.approx(x, rel=0.05)


# --- Lennard-Jones ------------------------------------------------------------------------------
def test_lennard_jones_work_of_separation():
    """w = 1 J/m^2, z0 = 50 nm, cutoff 500 nm (a soft law: 16 w / z0^2 = 6.4e15 Pa/m, about the
    lattice's 2 G / d), run damping 0.1 (the dashpot acts on bonded pairs, not on the open
    interface pairs).  Work within 3 % of w, peak traction within 2 % of the law's
    peak."""
    s = pulloff(SOFT_LJ, "run.damping=0.1")
    assert s["status"] == "completed" and s["separated"]
    assert s["work_of_separation_J_m2"] == pytest.approx(LATTICE * 1.0, rel=0.03)
    assert s["peak_traction_Pa"] == pytest.approx(lj_peak(1.0, 50e-9, 500e-9), rel=0.02)
    assert s["laws"]["adhesion"]["law"] == "lennard_jones"


def test_lennard_jones_stiffer_law_is_stable():
    """z0 = 10 nm: 16 w / z0^2 = 25 x the lattice stiffness, omega dt ~ 0.8, within the
    stability of velocity Verlet; no damping.  (Failed while open pairs carried the secant
    traction of their last step, a half-step lag that pumped energy into the adhesive spring.)"""
    s = pulloff('laws.adhesion={law="lennard_jones", work_of_adhesion=1.0, '
                'equilibrium_gap="10 nm", cutoff="100 nm"}')
    assert s["work_of_separation_J_m2"] == pytest.approx(LATTICE * 1.0, rel=0.03)
    assert s["peak_traction_Pa"] == pytest.approx(lj_peak(1.0, 10e-9, 100e-9), rel=0.05)
