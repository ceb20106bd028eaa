"""The contact model of unbonded pairs (``mcaframe/kernel/template/contact.py``), two elements
at a time: every transition -- sticking, sliding, opening, released, just broken -- checked
against a hand calculation, then with other parameters and checked again (OpenMM style).

The functions are taken from the kernel module that ``compose`` generates for the asperity
recipe's five law families (Wilkins plasticity, von Mises fracture, Coulomb friction, Dugdale
adhesion, many-body elasticity), so they run with the flags and law functions of a real
scene; each is compiled on its own (about a second), not the whole step.  Law parameters are
runtime arrays: the tests change sigma_0 and mu without a new kernel.

Hand calculations use the pair's geometry written out here: element radius R = d/2, face
area S = 2 R h / sqrt(3) (seed eq. 1), shear modulus G = E / (2 (1 + nu)), the elastic
energy of a half S R (sigma^2 + tau^2) / (4 G), Coulomb's limit mu max(0, -sigma), and the
Dugdale traction sigma_0 for an opening u <= delta, where u = 2/sqrt(3) times the pair gap.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from mcaframe import layout as L
from mcaframe.kernel import BONDED, C_ADH_INTER, N_CTRL, UNBONDED
from mcaframe.model import build_model
from mcaframe.system import System

from conftest import D, STEEL, elastic, scene_from_points

SIG0 = 460e6          # Dugdale stress sigma_0 (the asperity recipe)
DELTA = 1e-9          # its range delta
MU = 0.5
G = elastic().G
R = 0.5 * D
S = 2.0 * R * D / math.sqrt(3.0)      # face area, thickness h = d
FACE = 2.0 / math.sqrt(3.0)           # opening u per pair gap h (close-packed face)
LAWS = {
    "plasticity": {"law": "wilkins", "yield_stress": 600e6, "hardening_modulus": 1200e6},
    "fracture": {"law": "von_mises", "tensile_strength": 920e6},
    "friction": {"law": "coulomb", "coefficient": MU},
    "adhesion": {"law": "dugdale", "stress": SIG0, "range": DELTA},
}


# the friction law's pair-state rows (Coulomb keeps none) and the pair they belong to
NOSTATE = np.zeros((0, 1))


def half_energy(s, t=0.0):
    return S * R * (s * s + t * t) / (4.0 * G)


@pytest.fixture(scope="module")
def ns():
    """The generated kernel module's namespace for the asperity recipe's laws."""
    model = build_model(LAWS, {})
    return model.kernel(parallel=False, uniform=True).py_func.__globals__


def params(mu=MU, sig0=SIG0, delta=DELTA):
    """(fracture, adhesion, friction) parameter arrays."""
    return (np.array([920e6]), np.array([sig0, delta]), np.array([mu]))


class Pair:
    """Two elements one diameter apart along x, bonded, at rest and unstressed (and a third,
    far away and without pairs: the cell-list search that came before the k-d tree found no
    pair in a scene that fitted in one cell of its grid)."""

    def __init__(self):
        self.sys = System(scene_from_points([(0.0, 0.0), (D, 0.0), (10 * D, 10 * D)]),
                          plane="strain")
        s = self.sys
        assert s.PF.shape[1] == 1 and s.PI[L.QSTATE, 0] == BONDED
        assert s.PF[L.PAREA, 0] == pytest.approx(S, rel=1e-12)
        assert s.E[L.ERAD, 0] == pytest.approx(R, rel=1e-12)
        assert s.MAT[0, L.MG] == pytest.approx(G, rel=1e-12)
        s.E[L.EMSC] = 1.0
        self.ctrl = np.zeros(N_CTRL)
        self.KR = np.zeros((2, 1))

    def set(self, sa, sb=None, ta=0.0, tb=None, state=UNBONDED, sub=L.TOUCHING, gap=0.0):
        s = self.sys
        s.PI[L.QSTATE, 0] = state
        s.PI[L.QSUB, 0] = sub
        s.PF[L.PGAP, 0] = gap
        s.PF[L.PSA, 0] = sa
        s.PF[L.PSB, 0] = sa if sb is None else sb
        s.PF[L.PTA, 0] = ta
        s.PF[L.PTB, 0] = ta if tb is None else tb
        return self

    def scale_break(self, ns, mu=MU, sig0=SIG0):
        s = self.sys
        fr, ad, fc = params(mu, sig0)
        return ns["scale_break"](s.E, s.EI, s.PF, s.PI, s.MAT, self.ctrl, fr, ad, fc,
                                 np.zeros((0, 1)), 1e-9, 1)

    def open_update(self, ns, dr, sig0=SIG0, delta=DELTA):
        s = self.sys
        return ns["open_update"](s.E, s.EI, s.PF, s.PI, s.MAT, self.KR, self.ctrl,
                                 params(sig0=sig0, delta=delta)[1], 0, 0, 1, S, dr, 1e-9, 0.0)


# ---- sticking and sliding --------------------------------------------------------------------
@pytest.mark.parametrize("mu", [MU, 0.2])
def test_sticking_keeps_the_trial_stresses(ns, mu):
    """|tau| below mu |sigma|: the pair keeps its stresses and books nothing."""
    sa, ta = -100e6, 0.9 * mu * 100e6
    out = ns["touching_rules"](sa, sa, ta, -ta, SIG0, G, G, R, R, S, R, params(mu)[2], NOSTATE, 0)
    assert out == (sa, sa, ta, -ta, False, 0.0, 0.0)


@pytest.mark.parametrize("mu, ta", [(MU, 80e6), (MU, -80e6), (0.2, 30e6)])
def test_sliding_sets_the_shear_to_the_limit_and_books_the_slip(ns, mu, ta):
    """|tau| above the limit mu |sigma|: tau = sign(tau) mu |sigma|; the dissipation is the
    limit stress times the slip (the excess stress's shear displacement q (|tau| - limit) / (2G)
    of each half, lever arm q = R) times the area."""
    sa = -100e6
    lim = mu * 100e6
    sa2, sb2, ta2, tb2, opened, e_cont, e_fric = ns["touching_rules"](
        sa, sa, ta, ta, SIG0, G, G, R, R, S, R, params(mu)[2], NOSTATE, 0)
    assert (sa2, sb2, opened, e_cont) == (sa, sa, False, 0.0)
    assert ta2 == tb2 == pytest.approx(math.copysign(lim, ta), rel=1e-15)
    slip = 2.0 * (abs(ta) - lim) * R / (2.0 * G)
    assert e_fric == pytest.approx(S * lim * slip, rel=1e-12)


def test_without_friction_a_touching_pair_carries_no_shear(ns):
    """mu = 0: all the shear slips; the energy booked is zero (limit 0)."""
    _, _, ta2, tb2, _, _, e_fric = ns["touching_rules"](-100e6, -100e6, 5e6, -5e6, SIG0, G, G, R, R,
                                                         S, R, params(0.0)[2], NOSTATE, 0)
    assert (ta2, tb2, e_fric) == (0.0, -0.0, 0.0)


# ---- opening ----------------------------------------------------------------------------------
@pytest.mark.parametrize("sig0", [SIG0, 0.0])
def test_opening_beyond_the_sticking_limit_books_the_lost_energy(ns, sig0):
    """Tension above the sticking limit sigma_0: both halves take sigma_0, no shear; the
    elastic energy they lose is booked as contact energy."""
    sa, sb, ta = 500e6, 480e6, 30e6
    out = ns["touching_rules"](sa, sb, ta, ta, sig0, G, G, R, R, S, R, params()[2], NOSTATE, 0)
    assert out[:5] == (sig0, sig0, 0.0, 0.0, True)
    want = half_energy(sa, ta) + half_energy(sb, ta) - 2.0 * half_energy(sig0)
    assert out[5] == pytest.approx(want, rel=1e-12)
    assert out[6] == 0.0


def test_tension_below_the_sticking_limit_sticks(ns):
    """Below sigma_0 a touching unbonded pair carries tension (adhesion at zero opening); with
    tension Coulomb's limit is zero, so its shear slips."""
    out = ns["touching_rules"](400e6, 400e6, 0.0, 0.0, SIG0, G, G, R, R, S, R, params()[2], NOSTATE, 0)
    assert out == (400e6, 400e6, 0.0, 0.0, False, 0.0, 0.0)


def test_sticking_limit_is_sigma0_between_bodies_where_adhesion_acts(ns):
    p = Pair()
    ad = params()[1]
    EI = p.sys.EI
    assert ns["sticking_limit"](EI, 0, 1, p.ctrl, ad) == SIG0
    p.ctrl[C_ADH_INTER] = 1.0               # adhesion between bodies only: same body, no sticking
    assert ns["sticking_limit"](EI, 0, 1, p.ctrl, ad) == 0.0
    EI[L.IBODY, 1] = 1
    assert ns["sticking_limit"](EI, 0, 1, p.ctrl, ad) == SIG0


# ---- open pairs: the opening traction, released ------------------------------------------------
@pytest.mark.parametrize("h0, dr, want", [
    (0.2e-9, 0.1e-9, SIG0),                                     # inside the range
    (0.7e-9, 0.2e-9, None),                                     # across its end: the secant
    (1.0e-9, 0.1e-9, 0.0),                                      # beyond it
])
def test_open_pair_holds_the_adhesion_traction_of_its_opening(ns, h0, dr, want):
    """An open pair's halves take the Dugdale traction of the opening u = 2/sqrt(3) h; a step
    across the end of the range takes the secant of the potential, sigma_0 (delta - u0) /
    (u1 - u0); the law's work S/FACE (phi(u1) - phi(u0)) is booked."""
    p = Pair().set(SIG0, sub=L.OPEN, gap=h0)
    e_adh, _, e_damp = p.open_update(ns, dr)
    u0, u1 = h0 * FACE, (h0 + dr) * FACE
    if want is None:
        want = SIG0 * (DELTA - u0) / (u1 - u0) if u0 < DELTA else 0.0
    s = p.sys
    assert s.PI[L.QSUB, 0] == L.OPEN and s.PF[L.PGAP, 0] == h0 + dr
    assert s.PF[L.PSA, 0] == pytest.approx(want, rel=1e-12, abs=1e-6)
    assert s.PF[L.PTA, 0] == 0.0
    phi = lambda u: SIG0 * min(max(u, 0.0), DELTA)              # noqa: E731
    assert e_adh == pytest.approx(S / FACE * (phi(u1) - phi(u0)), rel=1e-12)
    assert e_damp == 0.0


def test_released_pair_touches_again_from_zero_stress_and_the_energy_returns(ns):
    """The gap closes: the pair touches again with zero stress; the adhesion work done while
    it opened comes back (negative work), and the halves' elastic energy at sigma_0 (with the
    mean-stress term, k = A / w_p) is booked as released."""
    h0 = 0.3e-9
    p = Pair().set(SIG0, sub=L.OPEN, gap=h0)
    s = p.sys
    s.E[L.ESM] = 0.0
    e_adh, e_rel, _ = p.open_update(ns, -0.5e-9)
    assert s.PI[L.QSUB, 0] == L.TOUCHING and s.PF[L.PGAP, 0] == 0.0
    assert s.PF[L.PSA, 0] == 0.0 and s.PF[L.PSB, 0] == 0.0
    assert e_adh == pytest.approx(-S / FACE * SIG0 * h0 * FACE, rel=1e-12)
    A, wp = s.MAT[0, L.MA], s.MAT[0, L.MWP]
    sm2 = -wp * SIG0                        # each element's mean stress after its half's drop
    want = 2.0 * S * R / (4.0 * G) * (SIG0 ** 2 + A / wp * sm2 ** 2)
    assert e_rel == pytest.approx(want, rel=1e-12)
    assert p.KR[0, 0] == pytest.approx(sm2, rel=1e-12)


# ---- just broken -------------------------------------------------------------------------------
@pytest.mark.parametrize("sig0", [SIG0, 300e6])
@pytest.mark.parametrize("sa", [250e6, 400e6, 600e6])
def test_bond_breaking_in_tension_opens_only_above_sigma0(ns, sa, sig0):
    """A bond broken by the fracture law (element von Mises stress above sigma_b) in tension:
    below sigma_0 it stays in contact with its normal stress, its shear slipping (Coulomb's
    limit is zero in tension); above sigma_0 it opens at sigma_0.  The fracture energy is the
    elastic energy lost, never negative."""
    ta = 40e6
    p = Pair().set(sa, ta=ta, state=BONDED)
    s = p.sys
    s.E[L.ESEQ] = 1e9                       # above sigma_b = 920 MPa
    s.E[L.ESM] = 0.0
    broke, e_frac = p.scale_break(ns, sig0=sig0)[:2]
    assert broke == 1 and s.PI[L.QSTATE, 0] == UNBONDED
    after = sig0 if sa > sig0 else sa
    assert s.PI[L.QSUB, 0] == (L.OPEN if sa > sig0 else L.TOUCHING)
    assert s.PF[L.PSA, 0] == after and s.PF[L.PTA, 0] == 0.0
    want = 2.0 * (half_energy(sa, ta) - half_energy(after))
    assert e_frac == pytest.approx(want, rel=1e-12) and e_frac > 0.0


def test_bond_breaking_in_compression_keeps_the_friction_limit(ns):
    """The von Mises law does not break a compressed bond (sigma_a + sigma_b < 0); a bond
    broken with one half in tension (below sigma_0) and the other compressed stays in contact
    and keeps the shear up to Coulomb's limit of each half."""
    p = Pair().set(-300e6, ta=150e6, state=BONDED)
    s = p.sys
    s.E[L.ESEQ] = 1e9
    assert p.scale_break(ns)[0] == 0 and s.PI[L.QSTATE, 0] == BONDED
    p.set(300e6, -200e6, ta=150e6, state=BONDED)
    broke, e_frac = p.scale_break(ns)[:2]
    assert broke == 1 and s.PI[L.QSUB, 0] == L.TOUCHING
    # limits: 0 on the half in tension, mu 200 MPa = 100 MPa on the compressed one
    want = half_energy(300e6, 150e6) + half_energy(-200e6, 150e6) - (
        half_energy(300e6, 0.0) + half_energy(-200e6, 100e6))
    assert e_frac == pytest.approx(want, rel=1e-12)
    assert s.PF[L.PTA, 0] == 0.0 and s.PF[L.PTB, 0] == pytest.approx(100e6, rel=1e-15)


# ---- the contact rules after a plastic scaling (pass 6) ----------------------------------------
def test_plastic_scaling_beyond_the_sticking_limit_opens_the_pair_and_books_the_energy(ns):
    """Element i yielded (M = 0.5, mean stress 700 MPa): its half of a touching unbonded pair
    is scaled from 400 to 700 + 0.5 (400 - 700) = 550 MPa, above sigma_0 = 460 MPa.  As in
    the pair update, the pair opens: both halves take sigma_0 and no shear, and the elastic
    energy they lose is booked as contact energy.  (Before: the halves were clamped to
    sigma_0 and the pair stayed in contact, nothing booked.)"""
    p = Pair().set(400e6, ta=20e6)
    s = p.sys
    s.E[L.EMSC, 0] = 0.5
    s.E[L.ESM, 0] = 700e6
    broke, e_frac, e_cont, e_fric = p.scale_break(ns)
    assert (broke, e_frac, e_fric) == (0, 0.0, 0.0)
    assert s.PI[L.QSTATE, 0] == UNBONDED and s.PI[L.QSUB, 0] == L.OPEN and s.PF[L.PGAP, 0] == 0.0
    assert s.PF[L.PSA, 0] == SIG0 and s.PF[L.PSB, 0] == SIG0
    assert s.PF[L.PTA, 0] == 0.0 and s.PF[L.PTB, 0] == 0.0
    want = half_energy(550e6, 10e6) + half_energy(400e6, 20e6) - 2.0 * half_energy(SIG0)
    assert e_cont == pytest.approx(want, rel=1e-12)
    # a higher sigma_0: the scaled pair sticks; in tension its shear slips (Coulomb: 0)
    p.set(400e6, ta=20e6)
    broke, e_frac, e_cont, e_fric = p.scale_break(ns, sig0=600e6)
    assert s.PI[L.QSUB, 0] == L.TOUCHING and e_cont == 0.0 and e_fric == 0.0
    assert s.PF[L.PSA, 0] == pytest.approx(550e6, rel=1e-15) and s.PF[L.PSB, 0] == 400e6
    assert s.PF[L.PTA, 0] == 0.0 and s.PF[L.PTB, 0] == 0.0


@pytest.mark.parametrize("mu", [MU, 0.3])
def test_friction_slip_after_a_plastic_scaling_is_booked(ns, mu):
    """A compressed touching pair (-200 MPa, shear 90 MPa) sticks; element i yields (M = 0.5,
    mean stress 100 MPa): its half goes to 100 + 0.5 (-200 - 100) = -50 MPa, shear 45 MPa,
    above the limit mu 50 MPa.  The shear slips to the limit and the dissipation is booked
    as in the pair update: S (l_a + l_b) / 2 x slip, slip = sum (|tau| - l) R / (2G) over the
    halves that slip.  (Before: the shear was clamped, nothing booked.)"""
    p = Pair().set(-200e6, ta=90e6)
    s = p.sys
    s.E[L.EMSC, 0] = 0.5
    s.E[L.ESM, 0] = 100e6
    broke, e_frac, e_cont, e_fric = p.scale_break(ns, mu=mu)
    assert (broke, e_frac, e_cont) == (0, 0.0, 0.0) and s.PI[L.QSUB, 0] == L.TOUCHING
    la, lb = mu * 50e6, mu * 200e6
    ta, tb = 45e6, 90e6
    assert s.PF[L.PTA, 0] == pytest.approx(min(ta, la), rel=1e-15)
    assert s.PF[L.PTB, 0] == pytest.approx(min(tb, lb), rel=1e-15)
    slip = (max(ta - la, 0.0) + max(tb - lb, 0.0)) * R / (2.0 * G)
    assert slip > 0.0
    assert e_fric == pytest.approx(S * 0.5 * (la + lb) * slip, rel=1e-12)
