"""Uniaxial tension of a free-sided specimen (the ``tension`` scene): the elastic constants
measured from the simulated specimen (grip force, grip distance, lateral contraction) must be
the input ones.  Seed/formalism section 12.2.

The scene reports E and nu converted from the apparent plane-strain constants
(E' = E / (1 - nu^2), nu' = nu / (1 - nu)); these tests compare them with the recipe's input.
All runs are elastic: plasticity and fracture off, final strain 0.002, one loading rate.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from mcaframe.recipe import load_recipe
from mcaframe.runner import run_recipe

ROOT = Path(__file__).resolve().parents[1]
RECIPE = ROOT / "recipes" / "uniaxial_tension.toml"

# Everything that decides the elastic measurement is set here, so the test does not depend on
# what the shipped recipe currently demonstrates (it is the elastoplastic steel of the paper).
ELASTIC = [
    "run.parallel=false",
    'laws.plasticity.law="none"',
    'laws.fracture.law="none"',
    'laws.elasticity.law="many_body"',
    "scene.strain=0.002",
    "scene.columns=32",
    "scene.rows=16",
    'scene.strain_rate="500 1/s"',
    # one rate throughout: the scene raises the rate to plastic_strain_rate once the strain
    # passes 1.2 x the elastic fit cap, and without plasticity that cap is 0 (see the report)
    'scene.plastic_strain_rate="500 1/s"',
    'run.plane="strain"',
]


def run_tension(tmp_path, *extra):
    recipe = load_recipe(RECIPE, ELASTIC + list(extra))
    return run_recipe(recipe, tmp_path, progress=False, quiet=True)


@pytest.mark.parametrize("nu", [0.1, 0.28, 0.4])
def test_tension_recovers_E_and_nu_steel(tmp_path, nu):
    s = run_tension(tmp_path, f"material.poisson_ratio={nu}", 'material.youngs_modulus="206 GPa"',
                    'material.density="7800 kg/m^3"')
    assert s["status"] == "completed"
    assert s["fit_points"] >= 20
    assert s["youngs_modulus_Pa"] == pytest.approx(206e9, rel=0.02)
    assert s["poisson_ratio"] == pytest.approx(nu, rel=0.02)


def test_tension_recovers_E_and_nu_aluminium(tmp_path):
    s = run_tension(tmp_path, "material.poisson_ratio=0.33", 'material.youngs_modulus="70 GPa"',
                    'material.density="2700 kg/m^3"')
    assert s["youngs_modulus_Pa"] == pytest.approx(70e9, rel=0.02)
    assert s["poisson_ratio"] == pytest.approx(0.33, rel=0.02)


def test_tension_plane_stress(tmp_path):
    """Plane stress: the apparent constants are E and nu themselves."""
    s = run_tension(tmp_path, 'run.plane="stress"', "material.poisson_ratio=0.28")
    assert s["apparent_modulus_Pa"] == pytest.approx(206e9, rel=0.02)
    assert s["apparent_poisson_ratio"] == pytest.approx(0.28, rel=0.02)


def test_pair_law_cannot_reach_nu_04(tmp_path):
    """Without the many-body term the lattice is a plain normal+shear spring network, whose 2D
    Poisson ratio is fixed by the lattice and the spring ratio, (k_n - k_s) / (3 k_n + k_s)
    <= 1/3 (here k_n = k_s = 2G: nu_2D ~ 0), whatever nu the input asks.  The same recipe with
    the many-body law does give nu = 0.4 (test above): that is what the many-body term is for."""
    s = run_tension(tmp_path, 'laws.elasticity.law="pair"', "material.poisson_ratio=0.4")
    assert s["apparent_poisson_ratio"] < 1.0 / 3.0          # the pair-lattice bound
    assert abs(s["poisson_ratio"] - 0.4) > 0.2               # nowhere near the input
    # the spring ratio k_n / k_s = 1 of this lattice gives nu_2D = 0
    assert abs(s["apparent_poisson_ratio"]) < 0.02
    many = run_tension(tmp_path / "many", "material.poisson_ratio=0.4")
    assert many["poisson_ratio"] == pytest.approx(0.4, rel=0.02)


def test_tension_energy_balance(tmp_path):
    """Driven, damped run: work of the grips = stored + kinetic + damping dissipation.

    What is left over comes from the mean-stress iteration not being converged (with 2 sweeps
    the pair forces are not exactly the gradient of the many-body energy): 6e-4 of the external
    work at nu = 0.28, 4e-3 at nu = 0.4 with the default 2 sweeps, ~1e-5 with 10 sweeps."""
    s = run_tension(tmp_path, "material.poisson_ratio=0.28", "run.damping=0.1")
    e = s["energy"]
    assert e["external_work"] > 0
    assert e["damping_dissipation"] > 0
    assert abs(e["balance_residual"]) < 2e-3 * e["external_work"]
    s10 = run_tension(tmp_path / "n10", "material.poisson_ratio=0.4", "run.damping=0.1",
                      "run.mean_stress_iterations=10")
    e10 = s10["energy"]
    assert abs(e10["balance_residual"]) < 2e-4 * e10["external_work"]


def _mcaframe_cmd():
    exe = shutil.which("mcaframe")
    return [exe] if exe else [sys.executable, "-m", "mcaframe.cli"]


def test_cli_end_to_end(tmp_path):
    """The shipped recipe, unchanged, through the command line."""
    out = tmp_path / "out"
    p = subprocess.run(_mcaframe_cmd() + ["run", str(RECIPE), "--out", str(out), "--set",
                                          "run.parallel=false", "--no-progress", "--quiet"],
                       capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    for key in ("youngs_modulus_Pa", "poisson_ratio", "energy", "run", "recipe"):
        assert key in s
    assert s["youngs_modulus_Pa"] == pytest.approx(s["youngs_modulus_input_Pa"], rel=0.02)
    assert s["poisson_ratio"] == pytest.approx(s["poisson_ratio_input"], rel=0.02)
    csv = out / "load_curve.csv"
    assert csv.is_file() and len(csv.read_text().splitlines()) > 10
    png = out / "load_curve.png"
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# (was a strict xfail until the fix: @pytest.mark.xfail(strict=True, reason=tension.py update_loading: with plasticity none the  elastic fit cap is 0, so the rate is raised to plastic_str...)
def test_recipe_elastic_only_hint(tmp_path):
    """The overrides that recipes/uniaxial_tension.toml documents for an elastic-only run."""
    recipe = load_recipe(RECIPE, ["run.parallel=false", 'laws.plasticity.law="none"',
                                  'laws.fracture.law="none"', "scene.strain=0.002"])
    s = run_recipe(recipe, tmp_path, progress=False, quiet=True)
    assert s["fit_points"] >= 20
    assert s["youngs_modulus_Pa"] == pytest.approx(s["youngs_modulus_input_Pa"], rel=0.01)
