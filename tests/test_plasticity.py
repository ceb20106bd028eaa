"""Plasticity: yield, hardening, elastic unloading (tension scene) and shear yield (simple_shear).

Expectations (rail steel of the seed paper, von Mises with linear hardening):

* tension (plane strain, free sides): the specimen's von Mises stress at the 5e-4 offset is
  sigma_y; the neck section's von Mises stress against its kinematic plastic strain rises with
  K_e (the tension scene's docstring: hardening is measured in the neck section);
* elastic unloading: the grip stress falls along the elastic line of the specimen, whose slope
  in plane strain with free sides (sigma_lateral = 0, eps_zz = 0) is E / (1 - nu^2), and the
  elements' plastic strain does not grow while it does;
* simple shear: sigma_eq = sqrt(3) tau, so the shear yield stress is sigma_y / sqrt(3);
* the ``power_law`` (Swift) law yields at its own sigma_y0.
"""
from __future__ import annotations

import functools
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest

from mcaframe import layout as L
from mcaframe.recipe import load_recipe
from mcaframe.runner import build, run_recipe
from mcaframe.scenes import linear_fit

ROOT = Path(__file__).resolve().parents[1]
TENSION = ROOT / "recipes" / "uniaxial_tension.toml"
SHEAR = ROOT / "recipes" / "simple_shear.toml"

SY, KE, E, NU = 600e6, 1200e6, 206e9, 0.28
STEEL = ('material.yield_stress="600 MPa"', 'material.hardening_modulus="1200 MPa"',
         'material.youngs_modulus="206 GPa"', "material.poisson_ratio=0.28",
         'material.density="7800 kg/m^3"', 'laws.plasticity.law="wilkins"', 'run.plane="strain"',
         "run.parallel=false")


@functools.lru_cache(maxsize=None)
def tension(*overrides: str) -> dict:
    """The tension recipe at its own size (32 x 16), fracture on (shared with test_fracture)."""
    out = tempfile.mkdtemp(prefix="tension_")
    return run_recipe(load_recipe(TENSION, list(STEEL) + list(overrides)), out,
                      progress=False, quiet=True)


@functools.lru_cache(maxsize=None)
def shear(*overrides: str) -> dict:
    out = tempfile.mkdtemp(prefix="shear_")
    return run_recipe(load_recipe(SHEAR, list(STEEL) + list(overrides)), out,
                      progress=False, quiet=True)


def test_tension_yield_and_hardening():
    s = tension('material.tensile_strength="920 MPa"')
    assert s["status"] == "completed"
    assert s["yield_stress_Pa"] == pytest.approx(SY, rel=0.03)
    assert s["hardening_modulus_Pa"] == pytest.approx(KE, rel=0.05)
    assert s["hardening_fit_range"][1] > 0.03          # fitted over a real plastic range


def test_unloading_is_elastic():
    """Load past yield (grip strain 1 %), then reverse the grip velocity smoothly (cosine over
    the scene's ramp, 5 P-wave transits) and unload to 30 % of the stress; fit the unloading
    branch between 85 % and 40 % of the stress at reversal."""
    rec = load_recipe(TENSION, list(STEEL) + ['laws.fracture.law="none"', "scene.columns=24",
                                              "scene.rows=12", 'scene.strain_rate="500 1/s"',
                                              'scene.plastic_strain_rate="500 1/s"',
                                              "scene.strain=0.05"])
    scene, integ, _ = build(rec)
    nsteps = scene.total_steps(integ)
    every = scene.output_every(integ, nsteps)
    rows = [scene.observe(integ)]
    Ev = integ.sys.E
    drv = Ev[L.EBCVX] != 0.0
    v0 = Ev[L.EBCVX, drv].copy()
    T = scene.ramp
    t_rev = i_rev = s_rev = ep_ref = None
    for _ in range(nsteps // every + 1):
        integ.advance(every)
        r = scene.observe(integ)
        rows.append(r)
        if t_rev is None and r["strain_yy"] >= 0.01:
            t_rev, i_rev, s_rev = integ.t, len(rows) - 1, r["stress_yy_Pa"]
        if t_rev is not None and ep_ref is None and r["stress_yy_Pa"] < 0.85 * s_rev:
            ep_ref = Ev[L.EEPS].copy()           # start of the fitted unloading branch
        if t_rev is not None:
            tt = integ.t + 0.5 * every * integ.dt - t_rev      # mid-interval of the next chunk
            Ev[L.EBCVX, drv] = v0 * math.cos(math.pi * min(tt, T) / T)
            if r["stress_yy_Pa"] < 0.3 * s_rev:
                break
    assert t_rev is not None and r["stress_yy_Pa"] < 0.3 * s_rev
    a = {k: np.array([q[k] for q in rows]) for k in ("strain_yy", "stress_yy_Pa", "eps_p_max")}
    assert s_rev > 1.05 * SY                       # unloading from the plastic range
    assert a["eps_p_max"][i_rev] > 1e-3
    un = np.arange(len(rows)) > i_rev
    sel = un & (a["stress_yy_Pa"] < 0.85 * s_rev) & (a["stress_yy_Pa"] > 0.4 * s_rev)
    assert sel.sum() >= 20
    slope, _ = linear_fit(a["strain_yy"][sel], a["stress_yy_Pa"][sel])
    assert slope == pytest.approx(E / (1.0 - NU ** 2), rel=0.02)
    # no element flowed plastically on the way down
    assert (Ev[L.EEPS] - ep_ref).max() < 1e-3 * ep_ref.max()


def test_simple_shear_yield():
    s = shear("scene.shear_strain=0.012")
    assert s["status"] == "completed"
    assert s["shear_modulus_Pa"] == pytest.approx(E / (2 * (1 + NU)), rel=0.02)
    assert s["shear_yield_stress_Pa"] == pytest.approx(SY / math.sqrt(3.0), rel=0.03)


def test_power_law_yields_at_its_yield_stress():
    """Swift law with its own sigma_y0 = 500 MPa (not the material's 600): shear yield at
    500 / sqrt(3) MPa.  The 5e-4 offset adds (1 + 5e-4 / eps_0)^n - 1 = 1 % for n = 0.2,
    eps_0 = 0.01."""
    s = shear('laws.plasticity={law="power_law", yield_stress="500 MPa", exponent=0.2, '
              'reference_strain=0.01}', "scene.shear_strain=0.012")
    assert s["laws"]["plasticity"]["law"] == "power_law"
    assert s["shear_yield_stress_Pa"] == pytest.approx(500e6 / math.sqrt(3.0), rel=0.03)


def test_simple_shear_hardening():
    """d tau / d gamma_p = K_e / 3 = 400 MPa, with gamma_p from the interior kinematics
    (du_x/dy of the interior rows minus tau / G) over 0.009 < gamma_p < 0.02.  The mean element
    sigma_xy follows it to 2 %; the driven reaction to 5 % (it outgrows the element stress at
    finite strain: the length-based pair strains of MCA build a mean tension in simple shear,
    see plugins/mcaframe_plugins/scenes/shear.py).  The brief's gamma = dx_top / H includes the stiff
    layers next to the non-rotating boundary rows and reads higher."""
    s = shear()
    assert s["hardening_fit_range"][1] - s["hardening_fit_range"][0] > 0.01
    assert s["shear_hardening_element_Pa"] == pytest.approx(KE / 3.0, rel=0.02)
    assert s["shear_hardening_Pa"] == pytest.approx(KE / 3.0, rel=0.05)
    assert s["shear_hardening_boundary_Pa"] > s["shear_hardening_Pa"]
