"""Issue 18, item 1: no silent blow-up near incompressibility.

The cause: the mean-stress predictor-corrector (pass 3 of the step, mcaframe/kernel/template/passes.py: a predictor, then block-Jacobi
sweeps) converges more slowly as K/G grows (nu -> 1/2 in plane strain); with the fixed 2 sweeps
the mean stress was far from the solution, the pair forces were not conservative, and the
plastic tension specimen blew up (energy residual -4e7 % at nu = 0.49, -930 % at 0.45).  The
sweeps are now chosen from K/G (runner.mean_stress_sweeps_needed), a material that needs more
than the allowed 50 is refused, and a guard stops a run whose state leaves the physical bounds.

The expectations are physical: the energy balance of the run (work in = stored + dissipated)
and, for the guard, a blow-up that is known to happen (the old 2 sweeps at nu = 0.49).
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from mcaframe import cli
from mcaframe import layout as L
from mcaframe import runner
from mcaframe.errors import UserError
from mcaframe.recipe import load_recipe
from mcaframe.runner import mean_stress_sweeps_needed, run_recipe

ROOT = Path(__file__).resolve().parents[1]
TENSION = ROOT / "recipes" / "uniaxial_tension.toml"
# a small plastic specimen, serial: 128 elements, a few thousand steps
SMALL = ["scene.columns=16", "scene.rows=8", "scene.strain=0.05", "scene.strain_rate='5000 1/s'",
         "scene.plastic_strain_rate='50000 1/s'", "run.parallel=false"]


@pytest.fixture(autouse=True)
def _fresh_log_handler():
    # cli.main binds the "mcaframe" log handler to this test's (captured) stderr; a later
    # test's call must not flush the closed stream of an earlier one
    yield
    import logging
    lg = logging.getLogger("mcaframe")
    for h in [h for h in lg.handlers if getattr(h, "_mcaframe", False)]:
        lg.removeHandler(h)


def _plane_strain_row(nu: float) -> np.ndarray:
    E = 206e9
    G, K = E / (2 * (1 + nu)), E / (3 * (1 - 2 * nu))
    row = np.zeros(len(L.M_FIELDS))
    row[L.MG], row[L.MK], row[L.MKM], row[L.MA] = G, K, K, 1 - 2 * G / (3 * K)
    return row


def _jacobi_error(nu: float, sweeps: int, n: int = 24) -> float:
    """Largest relative error of the mean-stress increment after the predictor and
    ``sweeps - 1`` block-Jacobi sweeps, by iterating the linear system of a periodic n x n
    hexagonal patch of full elements (the equations of the step's pass 3, written out here), over
    random right-hand sides.  Independent of the closed form in the runner."""
    row = _plane_strain_row(nu)
    G, K, A = row[L.MG], row[L.MKM], row[L.MA]
    kd = K / 3.0                       # Km / (NC / 2)
    c = 1.0 / (4.0 * G)
    # neighbours of (i, j) on a triangular lattice with periodic wrap
    nbr = [(1, 0), (-1, 0), (0, 1), (0, -1), (1, -1), (-1, 1)]
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(4):
        b = rng.standard_normal((n, n))
        nsum = lambda x: sum(np.roll(np.roll(x, di, 0), dj, 1) for di, dj in nbr)
        # exact: x (1 + 6 kd c A) = kd b + kd c A sum_j x_j (Jacobi to convergence)
        x = kd * b
        for _ in range(20000):
            x_new = (kd * b + kd * c * A * nsum(x)) / (1 + 6 * kd * c * A)
            if np.abs(x_new - x).max() <= 1e-13 * np.abs(x_new).max():
                break
            x = x_new
        exact = x_new
        it = kd * b                    # predictor (neighbours assumed equal: their terms cancel)
        for _ in range(sweeps - 1):
            it = (kd * b + kd * c * A * nsum(it)) / (1 + 6 * kd * c * A)
        worst = max(worst, float(np.abs(it - exact).max() / np.abs(exact).max()))
    return worst


def test_sweeps_rule_keeps_the_default_and_converges_near_incompressibility():
    # the validated default (2 sweeps) stays for the paper's steel
    assert mean_stress_sweeps_needed(_plane_strain_row(0.28))[0] == 2
    need = {nu: mean_stress_sweeps_needed(_plane_strain_row(nu))[0] for nu in (0.4, 0.45, 0.49)}
    assert need[0.4] <= need[0.45] <= need[0.49]
    # measured on the lattice's own equations, the chosen sweeps bring the error of the
    # mean-stress solve under the rule's bound (0.5; steel with 2 sweeps: 0.08), while the
    # settings that blew up lie above it (0.45 with 2 sweeps: 0.89; 0.49 with 4: 1.47, which
    # diverged in a measured run, where 8 sweeps, 0.61, did not)
    for nu, n in need.items():
        assert _jacobi_error(nu, n) <= runner.SWEEP_TOL, (nu, n)
    assert _jacobi_error(0.28, 2) < 0.1
    assert _jacobi_error(0.45, 2) > runner.SWEEP_TOL
    assert _jacobi_error(0.49, 4) > 1.0


@pytest.mark.parametrize("nu", [0.45, 0.49])
def test_plastic_tension_near_incompressibility_closes_its_energy_balance(tmp_path, nu):
    """With 2 sweeps this run blew up (nu = 0.49: residual -2e7 % of W_ext, 11.6 plastic strain
    in one row); now the energy balance closes to well under 1 %."""
    s = run_recipe(load_recipe(TENSION, SMALL + [f"material.poisson_ratio={nu}"]), tmp_path,
                   progress=False, quiet=True)
    # the run ends; at this strain rate its elastic fit is not established (the scene then says
    # "unverified", source scene), but never for its energy balance
    assert s["status"] in ("completed", "unverified")
    assert s["status"] == "completed" or s["unverified"].get("source") == "scene", s["unverified"]
    e = s["energy"]
    assert e["external_work"] > 0
    assert abs(e["balance_residual"]) < 0.01 * e["external_work"]
    assert s["energy_residual"]["relative"] < 0.01
    assert not [w for w in s["warnings"] if "energy balance" in w]
    assert s["resolved"]["run"]["mean_stress_iterations"] > 2
    # the plastic strain stays physical (the blow-up reached 11.6 within one row)
    rows = list(csv.DictReader(open(tmp_path / "load_curve.csv")))
    assert max(float(r["eps_p_max"]) for r in rows) < 0.5


def test_a_material_beyond_the_sweep_limit_is_refused(tmp_path, capsys):
    out = tmp_path / "o"
    rc = cli.main(["run", str(TENSION), "--out", str(out)]
                  + sum((["--set", x] for x in SMALL + ["material.poisson_ratio=0.499"]), []))
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "material.poisson_ratio" in err and "incompressible" in err
    assert not out.exists()


def test_too_few_explicit_sweeps_are_refused(tmp_path, capsys):
    rc = cli.main(["run", str(TENSION), "--out", str(tmp_path / "o")]
                  + sum((["--set", x] for x in SMALL + ["material.poisson_ratio=0.49",
                                                       "run.mean_stress_iterations=4"]), []))
    err = capsys.readouterr().err
    assert rc == 2 and "run.mean_stress_iterations" in err and ">= " in err


def _force_two_sweeps(monkeypatch):
    # the run as it was before the fix: 2 sweeps whatever the material
    monkeypatch.setattr(runner, "_mean_stress_iterations", lambda recipe, system, opts: 2)


def test_guard_stops_a_blow_up_as_diverged(tmp_path, monkeypatch, capsys):
    _force_two_sweeps(monkeypatch)
    out = tmp_path / "o"
    rc = cli.main(["run", str(TENSION), "--out", str(out), "--no-progress",
                   "--set", "outputs.checkpoint=\"ck.h5\""]
                  + sum((["--set", x] for x in SMALL + ["material.poisson_ratio=0.49"]), []))
    err = capsys.readouterr().err
    assert rc == 3
    assert "diverged" in err and "Traceback" not in err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "diverged"
    assert "energy balance" in s["diverged"]["reason"] or "faster" in s["diverged"]["reason"]
    # stopped at the row where it left the bounds, long before the end
    assert s["diverged"]["step"] == s["run"]["steps"] < 5000
    rows = list(csv.DictReader(open(out / "load_curve.csv")))
    assert len(rows) >= 2 and int(rows[-1]["step"]) == s["diverged"]["step"]
    # the partial results are written; a diverged state is not checkpointed
    assert s["warnings"]
    if (out / "ck.h5").exists():            # only a periodic one, from before the blow-up
        from mcaframe.recorders.checkpoint import read_checkpoint
        assert read_checkpoint(out / "ck.h5")[1]["integrator"]["step"] < s["diverged"]["step"]


def test_guard_returns_the_summary_to_callers(tmp_path, monkeypatch):
    _force_two_sweeps(monkeypatch)
    s = run_recipe(load_recipe(TENSION, SMALL + ["material.poisson_ratio=0.49"]), tmp_path,
                   progress=False, quiet=True)
    assert s["status"] == "diverged"
    assert s["run"]["exit_code"] == 3


def test_a_large_residual_is_flagged_in_the_summary(tmp_path, monkeypatch):
    """An elastic specimen at nu = 0.49 with 2 sweeps does not blow up, but its balance is off
    by about 12 % (measured): the summary says so, and the run is "unverified", not
    "completed" (exit code 4)."""
    _force_two_sweeps(monkeypatch)
    s = run_recipe(load_recipe(TENSION, SMALL + ["material.poisson_ratio=0.49", "scene.strain=0.002",
                                                 "laws.plasticity.law='none'",
                                                 "laws.fracture.law='none'"]),
                   tmp_path, progress=False, quiet=True)
    chk = s["energy_residual"]
    assert s["status"] == "unverified" and s["run"]["exit_code"] == 4
    assert s["unverified"]["bound"] == runner.WARN_RESIDUAL
    e = s["energy"]
    assert chk["residual_J"] == e["balance_residual"]
    assert chk["relative"] == pytest.approx(abs(e["balance_residual"]) / chk["scale_J"])
    assert chk["relative"] > chk["warn_bound"] == runner.WARN_RESIDUAL
    assert any("energy balance" in w for w in s["warnings"])


def test_the_guard_reads_physical_bounds():
    """Unit check of the bounds on a built (not run) specimen: a resting state passes; an element
    faster than the P-wave speed, a non-finite position, a bond strained beyond 200 % do not."""
    scene, integ, _ = runner.build(load_recipe(TENSION, SMALL))
    assert runner.divergence(integ) is None
    free = np.where(integ.sys.EI[L.IBC] == 0)[0][0]
    calm = {k: 0.0 for k in integ.energies()}      # (the energy check apart)
    integ.sys.E[L.EVX, free] = 1.01 * integ.cp
    assert "P-wave" in runner.divergence(integ, calm)
    assert "energy balance" in runner.divergence(integ)       # kinetic energy from nowhere
    integ.sys.E[L.EVX, free] = 0.0
    b = np.where(integ.sys.PI[L.QSTATE] == 1)[0][0]
    integ.sys.PF[L.PEA, b] = 2.5
    assert "strain" in runner.divergence(integ, calm)
    integ.sys.PF[L.PEA, b] = 0.0
    integ.sys.E[L.EX, free] = math.nan
    assert "non-finite" in runner.divergence(integ)
