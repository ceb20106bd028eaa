"""The tension scene's fit: the yield reading, the quality of the elastic fit, and the inputs
it refuses (issue 17 item 5, issue 18 item 2).

* The estimators (``fit_plastic``, ``r_squared``, ``elastic_fit_problems``) are checked on
  synthetic diagrams whose constants are known by construction.
* Two steels that appear nowhere else in the tests, at sigma_y / E = 0.0012 and 0.0049 (the
  ends of the range 0.001-0.005 the yield reading must cover), are run (slow): sigma_y within
  2 % of the input.
* A material the lattice does not represent (nu = -0.9) must not come out as a plain result.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mcaframe.errors import UserError
from mcaframe.recipe import load_recipe
from mcaframe.runner import run_recipe
from mcaframe_plugins.scenes.tension import elastic_fit_problems, fit_plastic, r_squared, slope_stderr

ROOT = Path(__file__).resolve().parents[1]
RECIPE = ROOT / "recipes" / "uniaxial_tension.toml"


# ---------------------------------------------------------------------------------------------
# estimators on synthetic diagrams
# ---------------------------------------------------------------------------------------------
def synthetic_diagram(sy, K, E, bump=15e6, n=600):
    """A loading diagram of a linear-hardening material, sigma_eq = sy + K eps_p, with a
    first-yield transition that reads high: over eps_p < 0.004 the section stress carries an
    extra ``bump`` that decays to zero (elements yielding one after the other, the rate change).
    The specimen columns follow the same curve.  No bond breaks until the last row."""
    ep = np.concatenate([np.zeros(n // 4), np.linspace(1e-5, 0.08, n - n // 4)])
    sq = sy * np.minimum(1.0, np.linspace(0.0, 1.0, n) * 4.0) + K * ep
    sq += bump * np.exp(-ep / 0.001) * (ep > 0)
    eel = sq / E
    eps = eel + ep
    a = {"strain_yy": eps, "stress_yy_Pa": sq, "von_mises_Pa": sq,
         "section_plastic_strain": ep, "section_von_mises_Pa": sq,
         "broken_bonds": np.r_[np.zeros(n - 1), 3.0]}
    return a


@pytest.mark.parametrize("sy, K, E", [(200e6, 2.0e9, 200e9), (1000e6, 4.0e9, 200e9),
                                      (600e6, 1.2e9, 206e9)])
def test_yield_is_the_intercept_of_the_hardening_line(sy, K, E):
    a = synthetic_diagram(sy, K, E)
    out = fit_plastic(a, E, {}, E)
    assert out["yield_stress_Pa"] == pytest.approx(sy, rel=1e-3)
    assert out["hardening_modulus_Pa"] == pytest.approx(K, rel=1e-3)
    # the offset reading inside the transition is high; it is kept, under its own name
    assert out["yield_stress_offset_Pa"] > sy * 1.005
    assert "intercept" in out["yield_method"]


def test_yield_falls_back_to_the_offset_reading_with_a_warning():
    a = synthetic_diagram(350e6, 2.5e9, 200e9)
    a["broken_bonds"] = (a["section_plastic_strain"] > 0.0015).astype(float)   # breaks early
    out = fit_plastic(a, 200e9, {}, 200e9)
    assert "hardening_modulus_Pa" not in out
    assert "offset" in out["yield_method"] and out["warnings"]
    assert out["yield_stress_Pa"] == out["yield_stress_offset_Pa"]


def test_r_squared_is_the_squared_correlation_of_a_least_squares_line():
    rng = np.random.default_rng(3)
    x = np.linspace(0.0, 1.0, 50)
    y = 2.0 * x + 0.3 + 0.1 * rng.standard_normal(50)
    k, b = np.polyfit(x, y, 1)
    assert r_squared(x, y, k, b) == pytest.approx(np.corrcoef(x, y)[0, 1] ** 2, rel=1e-12)


def test_slope_stderr_matches_the_textbook_formula():
    """Compared with numpy's covariance of a polyfit (its diagonal is the slope's variance,
    scaled by SS_res / (n - 2))."""
    rng = np.random.default_rng(5)
    x = np.linspace(0.0, 2e-3, 40)
    y = 0.4 * x + 1e-6 * rng.standard_normal(40)
    (k, b), cov = np.polyfit(x, y, 1, cov="unscaled")
    res = y - (k * x + b)
    assert slope_stderr(x, y, k, b) == pytest.approx(math.sqrt(cov[0, 0] * (res @ res) / 38), rel=1e-9)


def _fit(**kw):
    f = {"youngs_modulus_Pa": 2e11, "poisson_ratio": 0.3, "r2_stress": 0.9999999,
         "r2_lateral": 0.99999, "lateral_slope_stderr": 1e-4, "strain_range": [3e-4, 1.4e-3],
         "points": 50}
    f.update(kw)
    return f


def test_elastic_fit_problems():
    assert elastic_fit_problems(_fit()) == []
    assert any("R^2" in p for p in elastic_fit_problems(_fit(r2_stress=0.98)))
    assert any("standard error" in p for p in elastic_fit_problems(_fit(lateral_slope_stderr=0.02)))
    # a flat lateral line (nu ~ 0: the pair law) is a valid fit whatever its R^2
    assert elastic_fit_problems(_fit(r2_lateral=0.1, poisson_ratio=0.001)) == []
    assert any("rows" in p for p in elastic_fit_problems(_fit(points=2)))
    assert any("(-1, 0.5)" in p for p in elastic_fit_problems(_fit(poisson_ratio=0.58)))
    assert any("positive" in p for p in elastic_fit_problems(_fit(youngs_modulus_Pa=-1.0)))


# ---------------------------------------------------------------------------------------------
# refused up front
# ---------------------------------------------------------------------------------------------
def test_strength_below_yield_is_refused_with_file_key_value_and_limit(tmp_path):
    rec = load_recipe(RECIPE, ["run.parallel=false", 'material.tensile_strength="500 MPa"'])
    with pytest.raises(UserError) as e:
        run_recipe(rec, tmp_path / "x", progress=False, quiet=True)
    msg = str(e.value)
    assert "uniaxial_tension.toml" in msg or "--set" in msg
    assert "material.tensile_strength" in msg and "500 MPa" in msg
    assert "6e+08" in msg or "600" in msg                 # the yield stress it must reach


def test_strength_below_yield_in_the_law_table_names_that_key(tmp_path):
    rec = load_recipe(RECIPE, ["run.parallel=false", 'laws.fracture.tensile_strength="550 MPa"'])
    with pytest.raises(UserError) as e:
        run_recipe(rec, tmp_path / "x", progress=False, quiet=True)
    assert "laws.fracture.tensile_strength" in str(e.value)


def test_analysis_keys_are_refused_by_the_tension_scene(tmp_path):
    rec = load_recipe(RECIPE, ["run.parallel=false", 'analysis.rule="wear_depth"'])
    with pytest.raises(UserError) as e:
        run_recipe(rec, tmp_path / "x", progress=False, quiet=True)
    assert "analysis.rule" in str(e.value)


# ---------------------------------------------------------------------------------------------
# runs (slow)
# ---------------------------------------------------------------------------------------------
STEELS = {
    # sigma_y / E = 0.00119: a mild structural steel
    "mild": dict(E="210 GPa", nu=0.29, sy=250e6, K="1.8 GPa", sb="410 MPa"),
    # sigma_y / E = 0.00487: a quenched and tempered high-strength steel
    "hard": dict(E="195 GPa", nu=0.27, sy=950e6, K="4.5 GPa", sb="1300 MPa"),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(STEELS))
def test_yield_read_within_2_percent(tmp_path, name):
    m = STEELS[name]
    rec = load_recipe(RECIPE, ["run.parallel=false", f'material.youngs_modulus="{m["E"]}"',
                               f"material.poisson_ratio={m['nu']}",
                               f"material.yield_stress={m['sy']!r}",
                               f'material.hardening_modulus="{m["K"]}"',
                               f'material.tensile_strength="{m["sb"]}"'])
    s = run_recipe(rec, tmp_path, progress=False, quiet=True)
    assert s["yield_stress_Pa"] == pytest.approx(m["sy"], rel=0.02)
    assert s["elastic_fit"]["ok"]


@pytest.mark.slow
def test_unrepresentable_material_is_not_a_plain_result(tmp_path):
    """nu = -0.9: the lattice gives E = 40.6 GPa against 206 GPa (issue 18).  The summary
    flags it: a note, and the deviation named in the warnings or the fit withheld."""
    rec = load_recipe(RECIPE, ["run.parallel=false", "material.poisson_ratio=-0.9",
                               'laws.plasticity.law="none"', 'laws.fracture.law="none"',
                               "scene.strain=0.002", 'scene.plastic_strain_rate="500 1/s"'])
    s = run_recipe(rec, tmp_path, progress=False, quiet=True)
    assert "fit_note" in s
    ef = s["elastic_fit"]
    withheld = s["youngs_modulus_Pa"] is None and not ef["ok"]
    flagged = ef.get("matches_input") is False
    assert withheld or flagged
    assert 0.0 < ef["strain_range"][0] < ef["strain_range"][1] and ef["points"] >= 1
    assert math.isfinite(ef["r2_stress"])


@pytest.mark.parametrize("rate, status", [("5000 1/s", "unverified"), ("1000 1/s", "completed")])
def test_a_run_whose_elastic_fit_fails_is_unverified(tmp_path, rate, status):
    """A small specimen pulled at 5000/s reaches the fit's strain cap before the ramp has settled,
    so the fit falls back to rows far into the plastic range (R^2 0.06, E < 0): E and nu are
    withheld, and the run must not say "completed" (exit 4, the fit's problems as the reason,
    its energy balance closed).  At 1000/s the same specimen gives a fit that holds."""
    small = ["scene.columns=16", "scene.rows=8", "scene.strain=0.3", f"scene.strain_rate='{rate}'",
             "scene.plastic_strain_rate='50000 1/s'", "run.parallel=false", "run.output_every=40",
             "outputs.plots=false"]
    s = run_recipe(load_recipe(RECIPE, small), tmp_path, progress=False, quiet=True)
    assert s["status"] == status
    # the Python API says the same
    import mcaframe
    sim = mcaframe.load(RECIPE, overrides={
        "scene.columns": 16, "scene.rows": 8, "scene.strain": 0.3, "scene.strain_rate": rate,
        "scene.plastic_strain_rate": "50000 1/s", "run.parallel": False, "run.output_every": 40})
    sim.run()
    api = sim.summary()
    assert api["status"] == status
    assert api.get("unverified", {}).get("source") == s.get("unverified", {}).get("source")
    assert s["energy_residual"]["relative"] < 0.02
    if status == "unverified":
        assert s["run"]["exit_code"] == 4
        assert s["unverified"]["source"] == "scene"
        assert "elastic fit" in s["unverified"]["reason"]
        assert s["youngs_modulus_Pa"] is None and not s["elastic_fit"]["ok"]
    else:
        assert s["elastic_fit"]["ok"] and s["youngs_modulus_Pa"] is not None
