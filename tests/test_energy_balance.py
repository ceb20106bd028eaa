"""Energy balance of a run in which every dissipative mechanism acts: the coarse asperity
contact (recipes/asperity_contact_small.toml) with Coulomb friction mu = 0.3 yields, breaks
bonds, slides with friction and adheres (Dugdale, sigma_0 = 460 MPa).  The external work on the
driven layer must equal the change of kinetic + elastic energy plus everything dissipated
(plastic, fracture, adhesion, friction, contact, damping) to 1 % of the external work.
"""
from __future__ import annotations

from pathlib import Path

from mcaframe.recipe import load_recipe
from mcaframe.runner import run_recipe

ROOT = Path(__file__).resolve().parents[1]


def test_asperity_run_with_all_mechanisms_closes_the_balance(tmp_path):
    rec = load_recipe(ROOT / "recipes" / "asperity_contact_small.toml",
                      ["run.parallel=false", "laws.friction.coefficient=0.3"])
    s = run_recipe(rec, tmp_path, progress=False, quiet=True)
    e = s["energy"]
    W = e["external_work"]
    # every mechanism really acted, with a share of the work that matters
    assert e["plastic_dissipation"] > 0.1 * W
    assert e["friction_dissipation"] > 0.01 * W
    assert e["fracture_energy"] > 0.0 and s["broken_bonds"] > 0
    assert e["adhesion_work"] > 0.0
    assert abs(e["balance_residual"]) < 0.01 * W, e
