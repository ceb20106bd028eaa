"""Threshold search: bisect one recipe value for the switch of the wear regime.

    mcaframe threshold recipes/asperity_contact.toml --key laws.adhesion.stress \\
        --lo "92 MPa" --hi "874 MPa" --tol "10 MPa" --out out/threshold

The seed paper's central quantity is the adhesion stress sigma_0* at which one pass of the
asperities switches from low to high wear.  :func:`bisect_threshold` finds such a switch for any
recipe value (sigma_0, mu, K_e, a geometric key) by bisection on the regime label the scene
reports (``summary["regime"]``, ``"low"`` or ``"high"``), assuming the label switches once in
the bracket.  Each evaluation is a complete run in its own folder under ``--out``; a run whose
``summary.json`` is already there is read instead of repeated, so an interrupted search resumes
where it stopped.  The result, every run and the final bracket go to ``threshold.json``.

Law parameters are runtime arrays, so every run of a search reuses one compiled kernel.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Callable

from .errors import UserError


def _quantity(text: str, source: str):
    """(magnitude, unit string) of a number or a string with units, via pint."""
    from .units import _ureg
    if isinstance(text, (int, float)):
        return float(text), ""
    try:
        q = _ureg().Quantity(str(text).strip())
    except Exception:
        raise UserError("cannot read this quantity", file=source, value=text,
                        allowed="a number or a string with units, e.g. '92 MPa'") from None
    if isinstance(q, (int, float)):
        return float(q), ""
    return float(q.magnitude), format(q.units, "~")


def bisect_threshold(evaluate: Callable[[float], str], lo: float, hi: float, tol: float,
                     max_runs: int = 30) -> dict:
    """Bisect ``evaluate(value) -> "low" | "high"`` between ``lo`` (expected low) and ``hi``
    (expected high) until the bracket is at most ``tol`` wide.

    Returns ``{"bracket": [a, b], "threshold": (a + b) / 2, "evaluations": [(value, regime)]}``,
    where ``a`` is the largest value seen low and ``b`` the smallest seen high.  Raises
    :class:`UserError` when the ends do not bracket a switch."""
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise UserError("the bracket must satisfy lo < hi", file="--lo/--hi", value=f"{lo}, {hi}",
                        allowed="two finite values with lo < hi")
    if not tol > 0:
        raise UserError("the tolerance must be positive", file="--tol", value=tol, allowed="> 0")
    seen = []
    r_lo = evaluate(lo)
    seen.append((lo, r_lo))
    r_hi = evaluate(hi)
    seen.append((hi, r_hi))
    if r_lo != "low" or r_hi != "high":
        raise UserError(f"the ends do not bracket a switch from low to high wear (lo gives "
                        f"'{r_lo}', hi gives '{r_hi}')", file="--lo/--hi", value=f"{lo}, {hi}",
                        allowed="lo giving low wear and hi giving high wear")
    a, b = lo, hi
    while b - a > tol and len(seen) < max_runs:
        mid = 0.5 * (a + b)
        r = evaluate(mid)
        seen.append((mid, r))
        if r == "high":
            b = mid
        elif r == "low":
            a = mid
        else:
            raise UserError(f"the scene reported the regime '{r}'", file="threshold",
                            value=mid, allowed="'low' or 'high'")
    return {"bracket": [a, b], "threshold": 0.5 * (a + b), "evaluations": seen}


def run_threshold(recipe_path: str, key: str, lo: str, hi: str, tol: str, out: str | Path,
                  overrides: list[str] | None = None, progress: bool = False) -> dict:
    """Bisect recipe value ``key`` (dotted path) between ``lo`` and ``hi`` (numbers or strings
    with units) to within ``tol``, one run per value under ``out``."""
    from .recipe import load_recipe
    from .runner import run_recipe
    out = Path(out)
    m_lo, u = _quantity(lo, "--lo")
    m_hi, u_hi = _quantity(hi, "--hi")
    m_tol, u_tol = _quantity(tol, "--tol")
    from .units import to_si
    if u_hi != u:                       # express hi and tol in lo's unit
        m_hi = to_si(hi, u or "1", source="--hi")
    if u_tol != u and u_tol:
        m_tol = to_si(tol, u or "1", source="--tol")
    load_recipe(recipe_path, list(overrides or []) + [f"{key}={_toml(m_lo, u)}"])  # fail early
    runs = []

    def evaluate(v: float) -> str:
        folder = out / f"{key.replace('.', '_')}={v:.6g}{u.replace(' ', '')}"
        summary_file = folder / "summary.json"
        summary = None
        if summary_file.is_file():
            try:
                summary = json.loads(summary_file.read_text())
            except ValueError:
                summary = None
        if summary is None or summary.get("status") != "completed":
            rec = load_recipe(recipe_path, list(overrides or []) + [f"{key}={_toml(v, u)}"])
            summary = run_recipe(rec, folder, progress=progress, quiet=True)
        if "regime" not in summary:
            raise UserError("the scene reports no wear regime", file=recipe_path, key="scene.type",
                            allowed="a scene whose summary has 'regime' (asperity_contact)")
        runs.append({"value": v, "unit": u, "folder": str(folder), "regime": summary["regime"],
                     "regime_detail": summary.get("regime_detail"),
                     "fragments": summary.get("fragments"),
                     "wear_mass_kg": summary.get("wear_mass_kg"),
                     "broken_bonds": summary.get("broken_bonds")})
        if progress:
            print(f"  {key} = {v:.6g} {u}: {summary['regime']} ({summary.get('regime_detail')})",
                  flush=True)
        return summary["regime"]

    res = bisect_threshold(evaluate, m_lo, m_hi, m_tol)
    result = {"recipe": str(recipe_path), "key": key, "unit": u, "overrides": list(overrides or []),
              "bracket": res["bracket"], "threshold": res["threshold"], "tolerance": m_tol,
              "runs": runs}
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / "threshold.json.tmp"
    tmp.write_text(json.dumps(result, indent=2))
    os.replace(tmp, out / "threshold.json")
    return result


def _toml(v: float, unit: str) -> str:
    """A TOML value for an override: a quoted quantity, or a bare number."""
    return f'"{v!r} {unit}"' if unit else repr(v)
