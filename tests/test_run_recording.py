"""Recordings and checkpoints of real solver runs (issue 5).

* The final frame read back from MCAP and RRD equals the solver's final state (float32 of the
  float64 state in the final checkpoint).
* A run resumed from a mid-run checkpoint ends bit-for-bit where the uninterrupted run ends
  (serial kernel).
* ``kill -9`` in the middle of a run leaves an MCAP file that replays up to its last flushed
  chunk, with a notice that it is truncated.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from mcaframe import layout as L
from mcaframe.recipe import load_recipe
from mcaframe.recorders.checkpoint import read_checkpoint
from mcaframe.recording import read_frames
from mcaframe.runner import run_recipe

RECIPE = textwrap.dedent("""
    [scene]
    type = "tension"
    columns = 16
    rows = 6
    strain = 0.01
    strain_rate = "2000 1/s"
    [material]
    density = "7800 kg/m^3"
    youngs_modulus = "206 GPa"
    poisson_ratio = 0.28
    yield_stress = "600 MPa"
    hardening_modulus = "1200 MPa"
    tensile_strength = "920 MPa"
    [laws.plasticity]
    law = "wilkins"
    [run]
    parallel = false
    damping = 0.1
    [outputs]
    checkpoint = "ck.h5"
    mcap = "run.mcap"
    rerun = "run.rrd"
    """)


@pytest.fixture(scope="module")
def recipe_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("rec") / "tension.toml"
    p.write_text(RECIPE)
    return p


@pytest.fixture(scope="module")
def full_run(recipe_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("full")
    run_recipe(load_recipe(recipe_file), out, progress=False, quiet=True)
    return out


@pytest.mark.parametrize("name", ["run.mcap", "run.rrd"])
def test_final_frame_equals_solver_state(full_run, name):
    groups, meta = read_checkpoint(full_run / "ck.h5")
    el = groups["elements"]
    last = None
    for fr in read_frames(full_run / name):
        last = fr
    assert last is not None and last["event"] == "final"
    assert last["step"] == meta["integrator"]["step"]
    f = last["fields"]
    for rec_name, state_name in (("x", "x"), ("y", "y"), ("vx", "vx"), ("eps_p", "eps_p"),
                                 ("seq", "seq"), ("sm", "sm"), ("theta", "theta")):
        np.testing.assert_array_equal(f[rec_name], el[state_name].astype(np.float32))


def test_resume_is_bit_identical(recipe_file, full_run, tmp_path):
    # stop half-way (same recipe with a smaller final strain), then continue with the full one
    out = tmp_path / "resumed"
    run_recipe(load_recipe(recipe_file, ["scene.strain=0.005"]), out, progress=False, quiet=True)
    g_half, m_half = read_checkpoint(out / "ck.h5")
    assert 0 < m_half["integrator"]["step"] < read_checkpoint(full_run / "ck.h5")[1]["integrator"]["step"]
    run_recipe(load_recipe(recipe_file), out, progress=False, quiet=True, resume=out / "ck.h5")
    a, ma = read_checkpoint(full_run / "ck.h5")
    b, mb = read_checkpoint(out / "ck.h5")
    assert ma["integrator"]["step"] == mb["integrator"]["step"]
    for grp in ("elements", "element_ints", "pairs", "pair_ints", "integrator"):
        for k in a[grp]:
            np.testing.assert_array_equal(a[grp][k], b[grp][k], err_msg=f"{grp}/{k}")


def test_ctrl_c_then_resume_is_bit_identical(recipe_file, full_run, tmp_path, monkeypatch):
    """Ctrl-C half-way: the run stops at the end of that output row, writes its results and a
    checkpoint on the row grid, and the run resumed from it ends bit-for-bit where the
    uninterrupted run ends, with the same load curve."""
    import json

    from mcaframe.integrator import Integrator
    n_full = read_checkpoint(full_run / "ck.h5")[1]["integrator"]["step"]
    orig = Integrator.advance
    fired = []

    def advance(self, n):
        done = orig(self, n)
        if not fired and self.step >= n_full // 2:
            fired.append(self.step)
            os.kill(os.getpid(), signal.SIGINT)      # delivered here, in the main thread
        return done

    monkeypatch.setattr(Integrator, "advance", advance)
    out = tmp_path / "ctrl_c"
    run_recipe(load_recipe(recipe_file), out, progress=False, quiet=True)
    monkeypatch.setattr(Integrator, "advance", orig)
    assert fired
    assert json.loads((out / "summary.json").read_text())["status"] == "interrupted"
    step_ck = read_checkpoint(out / "ck.h5")[1]["integrator"]["step"]
    assert fired[0] <= step_ck < n_full
    run_recipe(load_recipe(recipe_file), out, progress=False, quiet=True, resume=out / "ck.h5")
    a, _ = read_checkpoint(full_run / "ck.h5")
    b, mb = read_checkpoint(out / "ck.h5")
    assert mb["integrator"]["step"] == n_full
    for grp in ("elements", "element_ints", "pairs", "pair_ints", "integrator"):
        for k in a[grp]:
            np.testing.assert_array_equal(a[grp][k], b[grp][k], err_msg=f"{grp}/{k}")
    rows_full = (full_run / "load_curve.csv").read_text().splitlines()
    rows_res = (out / "load_curve.csv").read_text().splitlines()
    assert len(rows_res) == len(rows_full)


def test_damaged_rrd_frame_is_caught_by_its_checksum(full_run, tmp_path):
    """Bytes flipped inside a frame's payload can decode to wrong numbers (the RRD format has no
    checksum of its own).  Each frame carries a CRC-32 of what a reader gets back: the damaged
    frame is reported and skipped, and the frames read are the recorded ones, bit for bit."""
    from mcaframe.recording import open_recording
    good = list(read_frames(full_run / "run.rrd"))
    data = (full_run / "run.rrd").read_bytes()
    bad = tmp_path / "bad.rrd"
    found = None
    for off in range(len(data) // 3, len(data) - 64, 997):
        d = bytearray(data)
        for k in range(8):
            d[off + k] ^= 0x5A
        bad.write_bytes(bytes(d))
        rec = open_recording(bad)
        try:
            frames = list(rec.frames())
        except Exception:              # this damage broke the decoding: reported as before
            continue
        if rec.damaged_frames:
            found = (rec, frames)
            break
    assert found is not None, "no offset gave a frame that decodes but is damaged"
    rec, frames = found
    assert "checksum" in rec.notice and len(frames) == len(good) - len(rec.damaged_frames)
    by_step = {g["step"]: g for g in good}
    for f in frames:
        for k, v in f["fields"].items():
            np.testing.assert_array_equal(v, by_step[f["step"]]["fields"][k])


def test_kill_9_leaves_a_replayable_mcap(recipe_file, tmp_path):
    out = tmp_path / "killed"
    rec = recipe_file.read_text().replace('strain = 0.01', 'strain = 0.2') \
        .replace('mcap = "run.mcap"', 'mcap = "run.mcap"\nflush_seconds = 0.2')
    rp = tmp_path / "long.toml"
    rp.write_text(rec)
    proc = subprocess.Popen([sys.executable, "-m", "mcaframe.cli", "run", str(rp), "--out", str(out),
                             "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        mc = out / "run.mcap"
        while time.time() < deadline and (not mc.exists() or mc.stat().st_size < 200_000):
            time.sleep(0.2)
        time.sleep(1.0)
        assert proc.poll() is None, "the run ended before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    frames = list(read_frames(mc))
    assert len(frames) >= 2
    steps = [f["step"] for f in frames]
    assert steps == sorted(steps)
    r = subprocess.run([sys.executable, "-m", "mcaframe.cli", "replay", str(mc)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "truncated" in (r.stdout + r.stderr).lower()
    # results already computed are kept: the CSV rows written before the kill are there
    assert sum(1 for _ in open(out / "load_curve.csv")) > 2
