"""The measured limits of validity of the models: inputs refused before anything runs.

A limit belongs here when a run beyond it stays finite but its energy balance no longer closes
to the run's own warning bound (``runner.WARN_RESIDUAL``, 2 % of the energy scale), so that its
result cannot be vouched for, and no setting of the run (time step, sweeps) repairs it.  Each
limit states the measurement it rests on; ``tests/test_extremes.py`` runs the extremes.

Measured on the tiny asperity pair of ``tests/test_extremes.py`` (d = 50 um, ~100 elements, a
whole pass at sigma_0 = 0.5 sigma_b; 2026-12-17):

* **Adhesion range against the element size.**  The pair law gives the traction of the gap
  between two faces; the interface is the row of face pairs.  The residual was 0.49 % at
  delta = 0.1 d, 0.55 % at 0.2 d, 1.3 % at 0.5 d, 3.3 % at 0.7 d and 23 % at 1.2 d: as delta
  approaches the gap (sqrt(3) - 1) d = 0.73 d of the second neighbours across the interface,
  pairs that are not face pairs carry the traction as well, and the interface is counted more
  than once.  Refused: delta > d / 2.  (The paper's delta is 0.5 nm - 5 um, at most d / 5.)
* **Plasticity of auxetic materials.**  With the radial return on, the residual was 0.89 % at
  nu = -0.5, 1.1 % at -0.6, 2.0 % at -0.7 and 24 % at -0.9 (sigma_0 = 0 gives the same 24 %;
  without plasticity nu = -0.9 closes to 0.48 %).  Refused: plasticity with nu < -0.6.
"""
from __future__ import annotations

from .errors import UserError

MAX_RANGE_OVER_D = 0.5
MIN_NU_PLASTIC = -0.6


def check(recipe, system, model) -> None:
    """Refuse a scene beyond the measured limits above (a UserError naming the key)."""
    d = float(system.d)
    law = model.law("adhesion")
    if law is not None:
        delta = float(model.adhesion_range())
        if delta > MAX_RANGE_OVER_D * d:
            raise UserError(
                "adhesion range beyond the pair model's limit: the range must be at most half "
                "the element size (the energy balance fails beyond it: 3.3 % at 0.7 d, 23 % at "
                "1.2 d; see mcaframe/validity.py)",
                file=recipe.where("laws.adhesion.range"), key="laws.adhesion.range",
                value=f"{delta:.4g} m ({delta / d:.3g} d)",
                allowed=f"<= {MAX_RANGE_OVER_D * d:.4g} m (d / 2), or a larger element_size")
    nus = [float(m.poisson_ratio) for m in system.scene.materials]
    if model.law("plasticity") is not None and nus and min(nus) < MIN_NU_PLASTIC:
        raise UserError(
            "plasticity of an auxetic material beyond the radial return's limit (the energy "
            "balance fails: 2.0 % at nu = -0.7, 24 % at -0.9; see mcaframe/validity.py)",
            file=recipe.where("material.poisson_ratio"), key="material.poisson_ratio",
            value=min(nus), allowed=f">= {MIN_NU_PLASTIC} with plasticity, or laws.plasticity.law = \"none\"")
