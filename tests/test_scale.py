"""``scene.scale`` of the asperity scene: dimensional analysis as the independent expectation.

Scaling every length of the scene by s at a fixed velocity, with the Dugdale range scaled by s
too, is the same run in scaled units: the material has no length of its own, the time step is
dt ∝ d, the number of steps is the same, and the dashpot is a fraction of critical.  So the
positions scale by s, the stresses and the regime are the same, the forces (per body, with the
thickness scaled as well) scale by s^2, the energies and the worn mass by s^3.  Round-off is
the only difference.  The route Fig. 4 of the seed paper takes -- L/delta changed by changing L
at fixed delta -- rests on this.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mcaframe.recipe import load_recipe
from mcaframe.runner import build

ROOT = Path(__file__).resolve().parents[1]
SMALL = ROOT / "recipes" / "asperity_contact_small.toml"


def _run(scale: float, delta: str, steps: int = 2500):
    rec = load_recipe(SMALL, ["run.parallel=false", f"scene.scale={scale!r}",
                              f'laws.adhesion.range="{delta}"', 'laws.adhesion.stress="828 MPa"'])
    scene, integ, _ = build(rec)
    integ.run(steps, every=steps)
    return scene, integ


def test_scale_two_with_delta_two_is_the_same_run():
    s = 2.0
    a_scene, a = _run(1.0, "1 nm")
    b_scene, b = _run(s, "2 nm")
    assert a.sys.n == b.sys.n and b.dt == pytest.approx(s * a.dt, rel=1e-12)
    xa, xb = a.snapshot().elements["x"], b.snapshot().elements["x"]
    d = a_scene.p["element_size"]
    assert np.abs(xb / s - xa).max() < 1e-9 * d
    sa, sb = a.snapshot().elements["seq"], b.snapshot().elements["seq"]
    assert np.abs(sb - sa).max() < 1e-6 * np.abs(sa).max()
    # the driven layer's reaction: force per body, thickness scaled too -> s^2
    fa, fb = a.reactions()["driven_fx"], b.reactions()["driven_fx"]
    assert fb == pytest.approx(s ** 2 * fa, rel=1e-6, abs=1e-9 * abs(fa))
    ea, eb = a.energies(), b.energies()
    assert eb["external_work"] == pytest.approx(s ** 3 * ea["external_work"], rel=1e-6)
    assert eb["elastic"] == pytest.approx(s ** 3 * ea["elastic"], rel=1e-6)


def test_scale_without_delta_changes_L_over_delta_only():
    """scale = 2 at the same delta is a different run (L/delta doubled), not a relabelling."""
    _, a = _run(1.0, "1 nm", steps=1200)
    _, b = _run(2.0, "1 nm", steps=1200)
    assert a.sys.n == b.sys.n
    assert b.dt == pytest.approx(2 * a.dt, rel=1e-12)
