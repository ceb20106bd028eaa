"""Fracture (von Mises bond strength) in the tension scene: the specimen breaks at sigma_b.

The scene's ``ultimate_stress_Pa`` is the largest von Mises true stress of the neck section
(its mean element stress tensor) -- the stress at which the material separates.  The bonds
break when the pair's von Mises intensity reaches sigma_b, so the section that fails carries
sigma_b, less the spread between its most and least stressed elements (a few per cent).
"""
from __future__ import annotations

import pytest

from test_plasticity import tension


@pytest.mark.parametrize("sigma_b", [920e6, 750e6])
def test_ultimate_stress_is_the_bond_strength(sigma_b):
    s = tension(f'material.tensile_strength="{sigma_b / 1e6:g} MPa"')
    assert s["status"] == "completed"
    assert s["fractured"]
    assert s["ultimate_stress_Pa"] == pytest.approx(sigma_b, rel=0.05)
    assert s["laws"]["fracture"]["tensile_strength"] == sigma_b


def test_weaker_bonds_break_earlier():
    hi = tension('material.tensile_strength="920 MPa"')
    lo = tension('material.tensile_strength="750 MPa"')
    assert lo["ultimate_stress_Pa"] < hi["ultimate_stress_Pa"] - 100e6
    assert lo["run"]["simulated_time_s"] < hi["run"]["simulated_time_s"]


@pytest.mark.parametrize("sigma_0", [460e6, 1840e6])
def test_breaking_bonds_release_energy_with_adhesion(sigma_0):
    """A breaking bond cannot gain elastic energy.  With crack faces that adhere (Dugdale,
    sigma_0 below and above sigma_b), a bond that breaks in tension below sigma_0 stays in
    contact with its stress, as the contact rules let an unbonded pair carry tension up to the
    adhesion traction; it opens, at that traction, only beyond it.  (Opening it at the traction
    raised its stress: the fracture energy of the default asperity run was -1.05e-8 J.)  The
    energy balance closes with the adhesion terms booked."""
    s = tension('material.tensile_strength="920 MPa"',
                'laws.adhesion={law="dugdale", stress="%g MPa", range="1 nm"}' % (sigma_0 / 1e6))
    e = s["energy"]
    assert s["fractured"]
    assert e["fracture_energy"] >= 0.0
    assert abs(e["balance_residual"]) < 0.01 * e["external_work"]
