"""The Python API (mcaframe.load / Simulation) against what `mcaframe run` records of the same run.

The reference is independent of the API: a run of run_recipe (the command line's path) with an
MCAP recording, read back by the replay reader, and its load_curve.csv and summary.json.  The
scene is the tension specimen (serial, 512 elements) stopped at 0.5 % strain: a few seconds.
"""
from __future__ import annotations

import csv
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

import mcaframe
from mcaframe.recipe import load_recipe
from mcaframe.runner import run_recipe

ROOT = Path(__file__).resolve().parents[1]
RECIPE = ROOT / "recipes" / "uniaxial_tension.toml"
OVR = {"scene.strain": 0.005, "run.parallel": False}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli")
    recipe = load_recipe(RECIPE, ["scene.strain=0.005", "run.parallel=false",
                                  'outputs.mcap="run.mcap"'])
    summary = run_recipe(recipe, out, progress=False, quiet=True)
    frames = list(mcaframe.open_recording(out / "run.mcap").frames())
    with open(out / "load_curve.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return {"out": out, "summary": summary, "final": frames[-1], "rows": rows,
            "json": json.loads((out / "summary.json").read_text())}


def _assert_state_equals_frame(state, frame):
    f = frame["fields"]
    el = state.elements
    assert state.step == frame["step"]
    # the recorders store float32: the API's float64 arrays, rounded, must be those bits
    np.testing.assert_array_equal(el["x"][:, 0].astype(np.float32), f["x"])
    np.testing.assert_array_equal(el["x"][:, 1].astype(np.float32), f["y"])
    np.testing.assert_array_equal(el["v"][:, 0].astype(np.float32), f["vx"])
    np.testing.assert_array_equal(el["v"][:, 1].astype(np.float32), f["vy"])
    for k in ("theta", "omega", "radius", "eps_p", "seq", "sm"):
        np.testing.assert_array_equal(el[k].astype(np.float32), f[k], err_msg=k)
    np.testing.assert_array_equal(el["body"].astype(np.float32), f["body"])
    bonds = {tuple(sorted(b)) for b in state.bonds().tolist()}
    assert bonds == {tuple(sorted(b)) for b in np.asarray(frame["bonds"]).tolist()}


def test_api_run_equals_recorded_final_frame(recorded):
    sim = mcaframe.load(RECIPE, overrides=OVR)
    assert sim.step == 0 and not sim.done
    sim.run()
    assert sim.done
    _assert_state_equals_frame(sim.state, recorded["final"])
    assert sim.state.elements["x"].dtype == np.float64 and sim.state.elements["x"].shape == (512, 2)

    # the load curve: the same rows as load_curve.csv, parsed here as plain text
    lc = sim.load_curve
    rows = recorded["rows"]
    assert len(lc) == len(rows)
    for col in ("step", "strain_yy", "time_s"):
        got = np.asarray(lc[col], dtype=float)
        want = np.array([float(r[col]) for r in rows])
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=0)

    # the scene's results and the energy balance: those of summary.json
    s = sim.summary()
    ref = recorded["json"]
    assert s["status"] == ref["status"] == "completed"
    for k in ("youngs_modulus_Pa", "poisson_ratio"):
        assert s[k] == pytest.approx(ref[k], rel=1e-12)
    assert s["energy"]["elastic"] == pytest.approx(ref["energy"]["elastic"], rel=1e-12)
    assert s["run"]["steps"] == ref["run"]["steps"]


def test_api_run_in_pieces_keeps_the_row_grid(recorded):
    # steps that do not fall on the row grid must not move the loading updates: run in pieces,
    # the trajectory is the one recorded
    sim = mcaframe.load(RECIPE, overrides=OVR)
    sim.run(steps=1001)
    assert sim.step == 1001
    sim.run(until="3 us")
    assert sim.time == pytest.approx(3e-6, abs=sim.integrator.dt)
    sim.run(until=lambda s: s.step >= 5000)
    assert 5000 <= sim.step < 5000 + sim.output_every + 1
    sim.run()
    _assert_state_equals_frame(sim.state, recorded["final"])


def test_api_from_dict_and_checkpoint(recorded, tmp_path):
    from mcaframe.recorders.checkpoint import read_checkpoint

    data = tomllib.loads(RECIPE.read_text())
    sim = mcaframe.load(data, overrides=OVR)
    sim.run(steps=800)
    ck = sim.checkpoint(tmp_path / "ck.h5")
    groups, meta = read_checkpoint(ck)
    assert meta["integrator"]["step"] == 800
    np.testing.assert_array_equal(groups["elements"]["x"], sim.state.elements["x"][:, 0])
    # the checkpoint, continued from Python, ends in the recorded final state
    sim2 = mcaframe.load(ck)
    assert sim2.step == 800
    sim2.run()
    _assert_state_equals_frame(sim2.state, recorded["final"])
    # and through the command line's resume path
    out = tmp_path / "resumed"
    summary = run_recipe(None, out, progress=False, quiet=True, resume=ck)
    assert summary["run"]["steps"] == recorded["final"]["step"]


def test_api_load_errors_name_the_key():
    from mcaframe.errors import UserError

    with pytest.raises(UserError, match="material.poisson_ratio"):
        mcaframe.load(RECIPE, overrides={"material.poisson_ratio": 0.7})
    with pytest.raises(UserError, match="unknown section"):
        mcaframe.load({"scen": {}})


NOTEBOOK = ROOT / "examples" / "quickstart.ipynb"


@pytest.mark.slow
def test_quickstart_notebook_runs(tmp_path):
    """examples/quickstart.ipynb, its code cells run in order as one script (IPython magics
    dropped), from the examples folder, with a non-interactive backend.  About 30 s: a full
    pass of the coarse scene."""
    import subprocess
    import sys

    nb = json.loads(NOTEBOOK.read_text())
    assert nb["nbformat"] == 4
    code = []
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            src = "".join(cell["source"])
            code.append("\n".join(ln for ln in src.splitlines() if not ln.lstrip().startswith("%")))
    script = tmp_path / "quickstart.py"
    script.write_text("\n\n".join(code) + "\nprint('NOTEBOOK-DONE', sim.done, len(sim.load_curve))\n")
    env = {**__import__("os").environ, "MPLBACKEND": "Agg"}
    r = subprocess.run([sys.executable, str(script)], cwd=NOTEBOOK.parent, env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    last = r.stdout.strip().splitlines()[-1].split()
    assert last[0] == "NOTEBOOK-DONE" and last[1] == "True" and int(last[2]) > 100
    assert "regime" in r.stdout
