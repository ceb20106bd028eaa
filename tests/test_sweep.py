"""The sweep machinery (mcaframe.sweep): grid expansion, threshold searches, open-ended and
failing points, resume, and the same results from 1 and 2 workers -- on a real Dask
LocalCluster.

Most tests use the synthetic runner of ``tests/sweep_synthetic.py``: it writes a run folder at
once, with a regime that switches at a known stress (400 MPa - 2000 MPa * mu), so each check
has an independent expectation (the bracket must hold the known switch and be no wider than
the tolerance).  One test runs the real coarse asperity scene through the same machinery.
No test waits on a timer: the engine returns when every future is in.
"""
from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from mcaframe.errors import UserError
from mcaframe.sweep import load_sweep, run_sweep
from mcaframe.sweep.search import Search, rounds_needed

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).parent))
import sweep_synthetic  # noqa: E402


def _write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text.replace("RECIPE", str(ROOT / "recipes" / "asperity_contact_small.toml")))
    return p


SYN = '''
[sweep]
recipe = "RECIPE"
runner = "sweep_synthetic:run"
[grid]
"laws.friction.coefficient" = MUS
[threshold]
key = "laws.adhesion.stress"
lo = "0 MPa"
hi = "900 MPa"
tol = "TOL MPa"
sections = SECTIONS
'''


def _syn(tmp_path, mus="[0.0, 0.1]", tol=20, sections="1", name="s.toml"):
    return _write(tmp_path, SYN.replace("MUS", mus).replace("TOL", str(tol))
                  .replace("SECTIONS", sections), name)


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=None)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# --- the sweep file ---------------------------------------------------------------------

def test_grid_expansion_lists_ranges_logs_and_zips(tmp_path):
    p = _write(tmp_path, '''
[sweep]
recipe = "RECIPE"
[grid]
"laws.friction.coefficient" = [0.0, 0.1]
"material.hardening_modulus" = { start = "1 GPa", stop = "100 GPa", num = 3, spacing = "log" }
"scene.clearance" = { start = "20 um", stop = "60 um", step = "20 um" }
[[grid.zip]]
"scene.element_size" = ["50 um", "25 um"]
"scene.thickness" = ["50 um", "25 um"]
''')
    spec = load_sweep(p)
    pts = spec.points()
    assert len(pts) == 2 * 3 * 3 * 2
    ke = sorted({p["material.hardening_modulus"][1] for p in pts})
    assert ke == pytest.approx([1e9, 1e10, 1e11], rel=1e-12)
    cl = sorted({p["scene.clearance"][1] for p in pts})
    assert cl == pytest.approx([20e-6, 40e-6, 60e-6], rel=1e-12)
    # zipped keys vary together: never 50 um elements with a 25 um thickness
    assert {(round(p["scene.element_size"][1] * 1e6, 9), round(p["scene.thickness"][1] * 1e6, 9))
            for p in pts} == {(50.0, 50.0), (25.0, 25.0)}
    # every point is a valid recipe: the scene reads the value the grid says
    from mcaframe.recipe import load_recipe
    from mcaframe.units import to_si
    for pt in (pts[0], pts[-1]):
        rec = load_recipe(spec.recipe, [f"{k}={t}" for k, (t, _) in pt.items()])
        got = to_si(rec.section("scene")["clearance"], "m", source="t", key="scene.clearance")
        assert got == pytest.approx(pt["scene.clearance"][1], rel=1e-12)


@pytest.mark.parametrize("text, key", [
    ('[sweep]\nrecipe = "RECIPE"\n[grid]\n"laws.friction" = [1]\n[oops]\n', "oops"),
    ('[sweep]\nrecipe = "RECIPE"\n[grid]\n"friction" = [1]\n', "grid.friction"),
    ('[sweep]\nrecipe = "RECIPE"\n[grid]\n"run.damping" = { start = 0, stop = 1 }\n', "grid.run.damping"),
    ('[sweep]\nrecipe = "RECIPE"\n[[grid.zip]]\n"run.damping" = [0, 1]\n"run.drag" = [0]\n', "grid.zip[0]"),
    ('[sweep]\nrecipe = "RECIPE"\n[threshold]\nkey = "laws.adhesion.stress"\nlo = "1 MPa"\n'
     'hi = "0.5 MPa"\ntol = "1 MPa"\n', "threshold.hi"),
    ('[sweep]\nrecipe = "RECIPE"\n[threshold]\nkey = "laws.adhesion.stress"\nlo = "1 MPa"\n'
     'hi = "5 m"\ntol = "1 MPa"\n', "threshold.hi"),
    ('[sweep]\nrecipe = "nothere.toml"\n', "sweep.recipe"),
    # a plain start with a step in metres on a Poisson ratio: the unit would be dropped unchecked
    ('[sweep]\nrecipe = "RECIPE"\n[grid]\n"material.poisson_ratio" = { start = 0.2, stop = 0.3, '
     'step = "1 m" }\n', "grid.material.poisson_ratio.step"),
])
def test_bad_sweep_files_name_the_key(tmp_path, text, key):
    with pytest.raises(UserError) as e:
        load_sweep(_write(tmp_path, text))
    assert f"'{key}'" in str(e.value) or key in str(e.value)
    assert str(tmp_path) in str(e.value)


# --- the search, without Dask -----------------------------------------------------------

@pytest.mark.parametrize("k", [1, 2, 3])
@pytest.mark.parametrize("star", [0.123, 0.5, 0.987])
def test_ksection_brackets_the_known_switch(k, star):
    s = Search(0.0, 1.0, 1e-3)
    rounds = 0
    while not s.done:
        vals = s.next_values(k)
        rounds += 1
        for v in vals:
            s.record(v, "high" if v > star else "low")
    assert s.status == "converged"
    a, b = s.bracket()
    assert a <= star < b and b - a <= 1e-3
    # ends in one round, then each round cuts the bracket by k + 1
    assert rounds <= 1 + rounds_needed(1.0, 1e-3, k)
    assert len(s.seen) <= 2 + k * rounds_needed(1.0, 1e-3, k)


def test_open_ended_and_inverted_searches():
    for regimes, status, bound in ((("high", "high"), "open_below", "< 0"),
                                   (("low", "low"), "open_above", "> 1"),
                                   (("high", "low"), "inverted", None)):
        s = Search(0.0, 1.0, 0.1)
        for v, r in zip(s.next_values(), regimes):
            s.record(v, r)
        assert s.done and s.status == status
        assert s.result()["bound"] == bound
        assert s.next_values() == []


# --- on a LocalCluster --------------------------------------------------------------------

def test_threshold_per_point_open_ended_and_failing_points(tmp_path, client):
    spec = load_sweep(_syn(tmp_path, mus="[0.0, 0.1, 0.25, 0.5]", tol=20))
    res = run_sweep(spec, tmp_path / "out", client=client, progress=False)
    th = {float(t["laws.friction.coefficient"]): t for t in res.thresholds}
    for mu in (0.0, 0.1):
        t = th[mu]
        assert t["status"] == "converged"
        lo, hi = t["bracket_low_si"], t["bracket_high_si"]
        assert lo <= sweep_synthetic.star(mu) < hi and hi - lo <= 20e6 * (1 + 1e-9)
    assert th[0.25]["status"] == "open_below" and th[0.25]["bound"] == "< 0"
    assert th[0.5]["status"] == "failed" and "synthetic divergence" in th[0.5]["error"]
    assert res.failures == 2            # the two ends of the failing point, nothing else
    # the tables on disk say the same
    rows = _rows(tmp_path / "out" / "thresholds.csv")
    assert [r["status"] for r in rows] == ["converged", "converged", "open_below", "failed"]
    runs = _rows(tmp_path / "out" / "runs.csv")
    assert sum(r["status"] == "diverged" for r in runs) == 2
    assert all(r["message"] for r in runs if r["status"] != "completed")


def test_a_runner_that_raises_is_recorded_and_the_sweep_goes_on(tmp_path, client):
    spec = load_sweep(_syn(tmp_path, mus="[0.7, 0.0]", tol=100))
    res = run_sweep(spec, tmp_path / "out", client=client, progress=False)
    st = {float(t["laws.friction.coefficient"]): t["status"] for t in res.thresholds}
    assert st == {0.7: "failed", 0.0: "converged"}
    assert any("synthetic failure raised" in m for m in res.failure_messages)


def test_the_cli_exits_nonzero_with_a_count_of_failures(tmp_path):
    p = _syn(tmp_path, mus="[0.5]", tol=100)
    env = {**__import__("os").environ, "PYTHONPATH": str(Path(__file__).parent)}
    r = subprocess.run([sys.executable, "-m", "mcaframe.cli", "sweep", str(p), "--out",
                        str(tmp_path / "o"), "--workers", "1", "--quiet"],
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 1, r.stderr
    assert "2 run(s) failed" in r.stderr
    assert "Traceback" not in r.stderr


def test_resume_repeats_no_completed_run(tmp_path, client, monkeypatch):
    log = tmp_path / "executed.log"
    monkeypatch.setenv("SWEEP_SYNTHETIC_LOG", str(log))
    # the workers were started before the variable was set: pass it through the task's env
    client.run(lambda p=str(log): __import__("os").environ.__setitem__("SWEEP_SYNTHETIC_LOG", p))
    spec = load_sweep(_syn(tmp_path, mus="[0.0, 0.1]", tol=20))
    first = run_sweep(spec, tmp_path / "out", client=client, progress=False, max_new_runs=5)
    assert first.interrupted and first.runs_executed == 5
    second = run_sweep(spec, tmp_path / "out", client=client, progress=False)
    assert not second.interrupted and second.runs_reused >= 5
    lines = log.read_text().splitlines()
    keys = {r["run_key"] for r in _rows(tmp_path / "out" / "runs.csv")}
    # every run was executed exactly once over the two calls
    assert len(lines) == len(set(lines)) == len(keys)
    # and the result is that of an uninterrupted sweep
    fresh = run_sweep(spec, tmp_path / "fresh", client=client, progress=False)
    a = [(t["point"], t["bracket_low"], t["bracket_high"]) for t in second.thresholds]
    b = [(t["point"], t["bracket_low"], t["bracket_high"]) for t in fresh.thresholds]
    assert sorted(a) == sorted(b)
    client.run(lambda: __import__("os").environ.pop("SWEEP_SYNTHETIC_LOG", None))


def test_an_edit_of_the_base_recipe_during_the_sweep_does_not_reach_its_runs(tmp_path, client):
    """The base recipe is read once: a run that edits it (as a user saving the file while a
    sweep runs) changes none of the later runs, so one table never mixes two recipes."""
    import shutil
    base = tmp_path / "base.toml"
    shutil.copy(ROOT / "recipes" / "asperity_contact_small.toml", base)
    sweep = tmp_path / "s.toml"
    sweep.write_text(SYN.replace("RECIPE", str(base)).replace("MUS", "[0.0, 0.1]")
                     .replace("TOL", "50").replace("SECTIONS", "1"))
    client.run(lambda p=str(base): __import__("os").environ.__setitem__("SWEEP_SYNTHETIC_EDIT", p))
    try:
        res = run_sweep(load_sweep(sweep), tmp_path / "out", client=client, progress=False)
    finally:
        client.run(lambda: __import__("os").environ.pop("SWEEP_SYNTHETIC_EDIT", None))
    assert "edited-during-the-sweep" in base.read_text()          # the edit did happen
    rows = _rows(tmp_path / "out" / "runs.csv")
    assert len(rows) > 4 and res.failures == 0
    assert all(r["status"] == "completed" for r in rows)
    for r in rows:
        s = json.loads((tmp_path / "out" / r["folder"] / "summary.json").read_text())
        assert "analysis" not in s["recipe"] or "note" not in s["recipe"]["analysis"]


def _table(path, drop=("wall_time_s",)):
    return [{k: v for k, v in r.items() if k not in drop} for r in _rows(path)]


def test_same_tables_from_one_and_two_workers(tmp_path):
    spec = load_sweep(_syn(tmp_path, mus="[0.0, 0.1, 0.25]", tol=30, sections="1"))
    r1 = run_sweep(spec, tmp_path / "w1", workers=1, progress=False)
    r2 = run_sweep(spec, tmp_path / "w2", workers=2, progress=False)
    assert r1.failures == r2.failures == 0
    assert _table(tmp_path / "w1" / "thresholds.csv") == _table(tmp_path / "w2" / "thresholds.csv")
    assert _table(tmp_path / "w1" / "runs.csv") == _table(tmp_path / "w2" / "runs.csv")


def test_auto_sections_hold_the_switch_and_use_idle_workers(tmp_path, client):
    """One search on two workers: "auto" evaluates two interior points per round (a
    trisection), so it needs fewer rounds than bisection for the same tolerance."""
    spec = load_sweep(_syn(tmp_path, mus="[0.0]", tol=10, sections='"auto"'))
    res = run_sweep(spec, tmp_path / "out", client=client, progress=False)
    t = res.thresholds[0]
    assert t["status"] == "converged"
    assert t["bracket_low_si"] <= 400e6 < t["bracket_high_si"]
    assert t["bracket_high_si"] - t["bracket_low_si"] <= 10e6 * (1 + 1e-9)
    interior = t["runs"] - 2
    # 2 points per round in at most 5 rounds (the last may need only one point), against 7
    # rounds of one point for bisection
    assert rounds_needed(900, 10, 1) < interior <= 2 * rounds_needed(900, 10, 2)


def test_real_runs_of_the_coarse_scene(tmp_path, client):
    """Two short real runs of the coarse asperity scene as one sweep: each is a normal run in
    its own folder, and a second call reuses both."""
    p = _write(tmp_path, '''
[sweep]
recipe = "RECIPE"
set = ["scene.sliding_distance=\\"0.12 mm\\"", "scene.wear_every=1"]
[grid]
"laws.adhesion.stress" = ["0 MPa", "460 MPa"]
''')
    spec = load_sweep(p)
    res = run_sweep(spec, tmp_path / "out", client=client, progress=False)
    assert res.failures == 0 and res.runs_executed == 2
    for r in res.runs:
        assert r["status"] == "completed" and r["regime"] in ("low", "high")
        folder = tmp_path / "out" / r["folder"]
        s = json.loads((folder / "summary.json").read_text())
        assert s["run"]["threads"] == 1                # workers run the serial kernel
        assert (folder / "load_curve.csv").is_file()
        assert float(r["energy_residual"]) == pytest.approx(
            s["energy"]["balance_residual"] / s["energy"]["external_work"])
    again = run_sweep(spec, tmp_path / "out", client=client, progress=False)
    assert again.runs_executed == 0 and again.runs_reused == 2


def test_default_marker_and_case_labels(tmp_path):
    spec = load_sweep(_write(tmp_path, '''
[sweep]
recipe = "RECIPE"
[[grid.zip]]
case = ["base", "slow"]
"scene.velocity" = ["@default", "5 m/s"]
'''))
    from mcaframe.recipe import load_recipe
    from mcaframe.sweep.engine import _Engine
    pts = spec.points()
    assert [p["case"][0] for p in pts] == ['"base"', '"slow"']
    ov = [_Engine.overrides(type("E", (), {"spec": spec, "points": pts,
                                            "parallel_given": False})(), i, None)
          for i in range(2)]
    # the marker sets nothing; the label is not a recipe key
    assert not any(o.startswith("scene.velocity") for o in ov[0])
    assert 'scene.velocity="5 m/s"' in ov[1]
    assert not any(o.startswith("case") for o in ov[0] + ov[1])
    base = load_recipe(spec.recipe).section("scene")["velocity"]
    assert load_recipe(spec.recipe, ov[0]).section("scene")["velocity"] == base


def test_logistic_fit_recovers_a_known_sigmoid():
    import numpy as np
    from mcaframe.sweep.figures import fit_logistic, logistic
    x = np.logspace(-3, -0.7, 9)
    true = (0.75, 0.2, -1.7, 0.2)
    y = logistic(np.log10(x), *true) + 0.01 * np.array([1, -1, 0, 1, -1, 1, 0, -1, 1])
    f = fit_logistic(x, y, np.full(9, 0.02))
    assert f["fitted"]
    for name, v in zip(("plateau_low_x", "plateau_high_x", "midpoint_log10_x", "width_log10_x"),
                       true):
        assert abs(f[name] - v) < max(4 * f[name + "_stderr"], 0.03), (name, f)
    assert not fit_logistic(x[:4], y[:4], np.full(4, 0.02))["fitted"]


def test_figure_with_series_arrows_and_fit(tmp_path, client):
    p = _write(tmp_path, SYN.replace("MUS", "[0.0, 0.1, 0.25]").replace("TOL", "50")
               .replace("SECTIONS", "1") + '''
[plot]
file = "fig.png"
x = "laws.friction.coefficient"
x_log = false
y_divide = 920e6
series = "laws.friction.coefficient"
[[plot.paper]]
label = "a band"
x = [0.0, 0.1]
y = [0.3, 0.5]
''')
    res = run_sweep(load_sweep(p), tmp_path / "out", client=client, progress=False)
    assert res.figure and Path(res.figure).stat().st_size > 10000


def test_killed_sweep_resumes_without_repeating_completed_runs(tmp_path):
    """SIGKILL the whole sweep (client and workers) once some runs are in the table, then run
    the same command again: every run the table had at the kill is reused, none is repeated."""
    import os
    import signal
    p = _syn(tmp_path, mus="[0.0, 0.1]", tol=20)
    log = tmp_path / "executed.log"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parent), "SWEEP_SYNTHETIC_LOG": str(log),
           "SWEEP_SYNTHETIC_WORK_S": "0.3"}
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "mcaframe.cli", "sweep", str(p), "--out", str(out),
           "--workers", "2", "--quiet"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    done_at_kill = []
    try:
        # wait for a condition, not a time: the table has at least 4 completed runs
        import time
        t_end = time.monotonic() + 240
        while time.monotonic() < t_end and proc.poll() is None:
            if (out / "runs.csv").is_file():
                rows = [r for r in _rows(out / "runs.csv") if r["status"] == "completed"]
                if len(rows) >= 4:
                    done_at_kill = [r["run_key"] for r in rows]
                    break
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert len(done_at_kill) >= 4, "the sweep never got 4 runs into its table"
    before = log.read_text().splitlines()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    after = log.read_text().splitlines()[len(before):]
    rows = {row["run_key"]: row for row in _rows(out / "runs.csv")}
    assert all(rows[k]["reused"] == "True" for k in done_at_kill)
    # the second call executed only what the first had not completed
    assert len(after) == len(rows) - sum(row["reused"] == "True" for row in rows.values())
    assert len(after) < len(rows)
    th = {t["laws.friction.coefficient"]: t for t in _rows(out / "thresholds.csv")}
    for mu in ("0.0", "0.1"):
        assert float(th[mu]["bracket_low_si"]) <= sweep_synthetic.star(float(mu)) < \
            float(th[mu]["bracket_high_si"])


def test_scheduler_address_runs_the_same_sweep(tmp_path, client):
    """--scheduler: the sweep connects to a running scheduler by its address."""
    spec = load_sweep(_syn(tmp_path, mus="[0.1]", tol=50))
    res = run_sweep(spec, tmp_path / "out", scheduler=client.scheduler.address, progress=False)
    t = res.thresholds[0]
    assert t["status"] == "converged" and t["bracket_low_si"] <= 200e6 < t["bracket_high_si"]


@pytest.mark.parametrize("path", sorted(str(p.relative_to(ROOT)) for p in (ROOT / "sweeps").rglob("*.toml")))
def test_shipped_sweep_files_are_valid(path):
    """Every shipped sweep file parses, and every one of its points is a valid recipe."""
    from mcaframe.recipe import load_recipe
    from mcaframe.sweep.engine import _Engine
    spec = load_sweep(ROOT / path)
    eng = type("E", (), {"spec": spec, "points": spec.points(), "parallel_given": False})()
    values = [None] if spec.threshold is None else [spec.threshold.lo, spec.threshold.hi]
    for i in range(len(eng.points)):
        for v in values:
            load_recipe(spec.recipe, _Engine.overrides(eng, i, v))
