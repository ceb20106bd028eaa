"""Coulomb friction in the ``sliding`` scene: a block sliding on a substrate under a prescribed
normal interference (plugins/mcaframe_plugins/scenes/sliding.py).

The interface pairs are normal to the interface (the block's bottom row stacked in register on
the substrate's top row), so the pair normal stress is the contact pressure and the pair shear
the interface shear: in steady sliding every pair is at its limit |tau| = mu p, and
T = mu N for the whole interface.  The pairs tilt by slip / d as the block slides (the scene's
``pair_tilt_max``), which lowers T by about N slip / d; the default sliding distance keeps that
below 0.5 % of mu N.
"""
from __future__ import annotations

import functools
import tempfile
from pathlib import Path

import pytest

from mcaframe.recipe import load_recipe
from mcaframe.runner import run_recipe

ROOT = Path(__file__).resolve().parents[1]
SLIDING = ROOT / "recipes" / "sliding.toml"
BASE = ("run.parallel=false", 'scene.pressure="20 MPa"', "scene.columns=8",
        "scene.substrate_rows=6", "scene.block_rows=6")


@functools.lru_cache(maxsize=None)
def sliding(*overrides: str) -> dict:
    out = tempfile.mkdtemp(prefix="sliding_")
    return run_recipe(load_recipe(SLIDING, list(BASE) + list(overrides)), out,
                      progress=False, quiet=True)


@pytest.mark.parametrize("mu", [0.1, 0.5])
def test_coulomb_sliding_force_is_mu_N(mu):
    s = sliding(f"laws.friction.coefficient={mu}")
    assert s["status"] == "completed"
    N, T = s["normal_force_N"], s["tangential_force_N"]
    # a real normal load, steady over the averaging window
    assert s["normal_stress_Pa"] > 10e6
    assert s["normal_force_std_N"] < 0.01 * N
    assert s["steady_rows"] >= 50
    # the interface really slid (beyond the elastic shear of the blocks)
    assert s["interface_slip_m"] > 0.3 * s["sliding_distance_m"]
    assert T == pytest.approx(mu * N, rel=0.02)
    assert s["laws"]["friction"]["coefficient"] == mu


def test_frictionless_sliding_has_no_tangential_force():
    s = sliding("laws.friction.coefficient=0.0")
    assert s["normal_stress_Pa"] > 10e6
    assert abs(s["tangential_force_N"]) < 1e-3 * s["normal_force_N"]


def test_no_friction_law_is_frictionless():
    """``law = "none"``: touching unbonded pairs carry no shear at all."""
    s = sliding('laws.friction.law="none"')
    assert abs(s["tangential_force_N"]) < 1e-3 * s["normal_force_N"]
