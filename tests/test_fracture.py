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
