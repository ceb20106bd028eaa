"""Every law family runs with its alternative law through the recipe alone (``--set``), and the
alternative changes the result the way its equation says.

* plasticity ``power_law`` (Swift, sigma_y0 (1 + eps_p / eps_0)^n) against ``wilkins``
  (sigma_y0 + K_e eps_p) in simple shear: same yield, then a much higher flow stress; at the
  end of the run tau follows the Swift curve tau = sigma_y(gamma_p / sqrt 3) / sqrt 3;
* fracture ``drucker_prager`` (0.5 (a + 1) sigma_eq + 1.5 (a - 1) sigma_m >= a sigma_t,
  a = 3) against ``von_mises`` (sigma_eq >= sigma_t) in plane-strain tension: both break at
  sigma_t in uniaxial stress (sigma_m = sigma_eq / 3), but the plastic neck of a plane-strain
  specimen carries sigma_zz = sigma / 2, i.e. sigma_m / sigma_eq >= 1 / sqrt 3, where
  Drucker-Prager breaks at sigma_eq <= 3 sigma_t / (2 + 3 / sqrt 3) = 0.80 sigma_t;
* adhesion ``lennard_jones`` against ``dugdale`` in the pull-off: the peak traction is each
  law's own peak (the recipe carries Dugdale's keys, which Lennard-Jones refuses, so the whole
  ``[laws.adhesion]`` table is replaced by one ``--set`` with an inline TOML table);
* elasticity ``pair`` against ``many_body`` in elastic tension: without the mean-stress term a
  pair carries the traction 2 G eps.n (normal 2 G eps_n, shear 2 G eps_t), and the element
  stress (1/3) sum over the six neighbours of (2 G eps.n) (x) n = 2 G eps: a 2D law with no
  lambda, so the specimen has nu' = 0 and E' = 2 G whatever the input nu; the many-body law
  gives the plane-strain constants nu' = nu / (1 - nu), E' = E / (1 - nu^2);
* ``--set laws.adhesion.stress=500e6`` reaches the law (the summary's ``laws`` table and the
  pull-off traction).
"""
from __future__ import annotations

import math
import tempfile
from pathlib import Path

import pytest

from mcaframe.recipe import load_recipe
from mcaframe.runner import run_recipe
from test_adhesion import SOFT_LJ, lj_peak, pulloff
from test_plasticity import shear, tension

ROOT = Path(__file__).resolve().parents[1]


def test_plasticity_power_law_hardens_more():
    w = shear()
    p = shear('laws.plasticity.law="power_law"')
    assert w["laws"]["plasticity"]["law"] == "wilkins" and p["laws"]["plasticity"]["law"] == "power_law"
    # same initial yield (both read material.yield_stress = 600 MPa)
    assert p["shear_yield_stress_Pa"] == pytest.approx(w["shear_yield_stress_Pa"], rel=0.03)
    # Swift with n = 0.2, eps_0 = 0.01 starts at d(sigma)/d(eps_p) = sigma_y0 n / eps_0 = 12 GPa,
    # 10 x the linear law's K_e = 1.2 GPa
    assert p["max_shear_stress_Pa"] > w["max_shear_stress_Pa"] + 50e6
    ep = p["plastic_shear_strain"] / math.sqrt(3.0)
    swift = 600e6 * (1.0 + ep / 0.01) ** 0.2 / math.sqrt(3.0)
    assert p["max_shear_stress_Pa"] == pytest.approx(swift, rel=0.05)
    lin = (600e6 + 1200e6 * w["plastic_shear_strain"] / math.sqrt(3.0)) / math.sqrt(3.0)
    assert w["max_shear_stress_Pa"] == pytest.approx(lin, rel=0.03)


def test_fracture_drucker_prager_breaks_earlier_in_plane_strain():
    vm = tension('material.tensile_strength="920 MPa"')
    dp = tension('material.tensile_strength="920 MPa"', 'laws.fracture.law="drucker_prager"')
    assert dp["laws"]["fracture"]["law"] == "drucker_prager"
    assert dp["laws"]["fracture"]["strength_ratio"] == 3.0
    assert vm["fractured"] and dp["fractured"]
    ratio = dp["ultimate_stress_Pa"] / vm["ultimate_stress_Pa"]
    assert 0.65 < ratio < 0.9, ratio


def test_adhesion_lennard_jones_replaces_dugdale():
    d = pulloff('laws.adhesion={law="dugdale", stress="460 MPa", range="1 nm"}')
    lj = pulloff(SOFT_LJ, "run.damping=0.1")
    assert d["laws"]["adhesion"]["law"] == "dugdale" and lj["laws"]["adhesion"]["law"] == "lennard_jones"
    assert d["peak_traction_Pa"] == pytest.approx(460e6, rel=0.02)
    assert lj["peak_traction_Pa"] == pytest.approx(lj_peak(1.0, 50e-9, 500e-9), rel=0.02)
    # w = 1 J/m^2 against sigma_0 delta = 0.46 J/m^2: more work for a 22 x weaker peak
    assert lj["work_of_separation_J_m2"] > 1.5 * d["adhesion_work_J_m2"]


def _elastic_tension(*extra):
    rec = load_recipe(ROOT / "recipes" / "uniaxial_tension.toml", [
        "run.parallel=false", 'laws.plasticity.law="none"', 'laws.fracture.law="none"',
        "scene.strain=0.002", "scene.columns=24", "scene.rows=12",
        'scene.plastic_strain_rate="500 1/s"', "material.poisson_ratio=0.28",
        'material.youngs_modulus="206 GPa"', *extra])
    return run_recipe(rec, tempfile.mkdtemp(prefix="el_"), progress=False, quiet=True)


def test_elasticity_pair_law_loses_the_poisson_ratio():
    mb = _elastic_tension()
    pr = _elastic_tension('laws.elasticity.law="pair"')
    assert pr["laws"]["elasticity"]["law"] == "pair"
    E, nu = 206e9, 0.28
    assert mb["apparent_poisson_ratio"] == pytest.approx(nu / (1 - nu), rel=0.02)
    assert mb["apparent_modulus_Pa"] == pytest.approx(E / (1 - nu ** 2), rel=0.02)
    assert abs(pr["apparent_poisson_ratio"]) < 0.01
    assert pr["apparent_modulus_Pa"] == pytest.approx(E / (1 + nu), rel=0.02)     # 2 G


def test_set_adhesion_stress_override():
    s = pulloff("laws.adhesion.stress=500e6")
    assert s["laws"]["adhesion"]["stress"] == 5e8
    assert "laws.adhesion.stress=500e6" in s["overrides"]
    assert s["peak_traction_Pa"] == pytest.approx(500e6, rel=0.02)
