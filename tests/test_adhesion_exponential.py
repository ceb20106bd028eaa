"""The exponential cohesive law (``laws.adhesion.law = "exponential"``; Xu and Needleman 1994,
the normal part; Rose, Ferrante and Smith 1983) in the ``pulloff`` scene.

Expected values, written out here from the law's equation (not from the code):
T(u) = (w / delta) (u / delta) exp(-u / delta) truncated at u = c delta and rescaled by
1 / (1 - (1 + c) e^-c) so that the work of separation is w.  Peak at u = delta:
w / (e delta) / (1 - (1 + c) e^-c).  The pull-off interface has the law's traction and work per
area (tests/test_adhesion: the core evaluates the law at the face separation), so the measured
peak interface traction is the law's peak and the work of separation from the energy balance is
w.  Initial slope w / delta^2: at delta = 0.3 nm (the issue's case, 1.1e19 Pa/m) the default
time step is refused instead of giving a wrong pull-off with exit 0.
"""
from __future__ import annotations

import math
import tempfile
from pathlib import Path

import pytest

from mcaframe.errors import UnstableTimeStep
from mcaframe.recipe import load_recipe
from mcaframe.runner import run_recipe

ROOT = Path(__file__).resolve().parents[1]
PULLOFF = ROOT / "recipes" / "pulloff.toml"
BASE = ["run.parallel=false", "run.damping=0.1", "run.mean_stress_iterations=10",
        'scene.element_size="25 um"', 'scene.thickness="25 um"', "scene.columns=8",
        "scene.rows=6", "scene.outer_rows=1"]


def expected_peak(w, delta, c=10.0):
    return w / (math.e * delta) / (1.0 - (1.0 + c) * math.exp(-c))


def test_exponential_pulloff_peak_and_work():
    """w = 1 J/m^2, delta = 10 nm (slope 1e16 Pa/m, about the lattice's 2 G / d)."""
    law = 'laws.adhesion={law="exponential", work_of_separation=1.0, length="10 nm"}'
    s = run_recipe(load_recipe(PULLOFF, BASE + [law]), tempfile.mkdtemp(prefix="exp_"),
                   progress=False, quiet=True)
    assert s["status"] == "completed" and s["separated"]
    assert s["laws"]["adhesion"]["law"] == "exponential"
    assert s["peak_traction_Pa"] == pytest.approx(expected_peak(1.0, 10e-9), rel=0.03)
    assert s["work_of_separation_J_m2"] == pytest.approx(1.0, rel=0.03)


def test_exponential_stiff_law_refused_at_the_default_step(tmp_path):
    """The issue's law (w = 1 J/m^2, 0.3 nm; peak 1226 MPa) is refused, before any compile."""
    law = 'laws.adhesion={law="exponential", work_of_separation=1.0, length="0.3 nm"}'
    assert expected_peak(1.0, 0.3e-9) == pytest.approx(1226e6, rel=1e-3)
    with pytest.raises(UnstableTimeStep, match="exponential adhesion law is too stiff"):
        run_recipe(load_recipe(PULLOFF, BASE + [law]), tmp_path / "o", progress=False, quiet=True)
