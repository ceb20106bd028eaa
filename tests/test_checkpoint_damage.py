"""Damaged checkpoints (issue 18, item 10): a flipped bit anywhere in a checkpoint gives either
the exact state that was written or a UserError "damaged checkpoint: <what>" (exit 2), never a
silently changed state and never a traceback; the stored time step is checked against the
stability limit on resume.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mcaframe.errors import UserError
from mcaframe.recorders.checkpoint import read_checkpoint, write_checkpoint

ROOT = Path(__file__).resolve().parents[1]


def _groups(n=40, p=90):
    """A small checkpoint shaped like a run's (float64 element and pair rows, int32 rows,
    the integrator's vectors, law parameters) and metadata with a recipe."""
    rng = np.random.default_rng(7)
    return {
        "elements": {f"e{k}": rng.normal(size=n) for k in range(6)},
        "element_ints": {f"i{k}": rng.integers(0, 9, n).astype(np.int32) for k in range(3)},
        "pairs": {f"p{k}": rng.normal(size=p) for k in range(4)},
        "pair_ints": {"pi": rng.integers(0, n, p).astype(np.int32),
                      "pj": rng.integers(0, n, p).astype(np.int32)},
        "integrator": {"acc": rng.normal(size=14), "ctrl": rng.normal(size=12)},
        "law_params": {"plasticity": np.array([3e8, 1e9])},
    }, {
        "integrator": {"step": 12345, "dt": 2.5e-10, "n": n, "ke0": 0.0, "ke_presc0": 1e-9,
                       "acc_fields": ["w_int", "w_ext"]},
        "recipe": {"scene": {"name": "uniaxial_tension", "strain": 0.4},
                   "material": {"young_modulus": 206e9, "poisson_ratio": 0.28},
                   "outputs": {"checkpoint": "ck.h5"}},
    }


def _same(got, want) -> bool:
    g, m = got
    wg, wm = want
    if json.dumps(m, sort_keys=True) != json.dumps(wm, sort_keys=True):
        return False
    if list(g) != list(wg):
        return False
    for name in wg:
        if list(g[name]) != list(wg[name]):
            return False
        for k, a in wg[name].items():
            b = g[name][k]
            if b.dtype != a.dtype or b.shape != a.shape or b.tobytes() != a.tobytes():
                return False
    return True


def test_checkpoint_round_trip_is_exact(tmp_path):
    want = _groups()
    write_checkpoint(tmp_path / "ck.h5", *want)
    assert _same(read_checkpoint(tmp_path / "ck.h5"), want)


def test_bit_flip_sweep_gives_the_exact_state_or_damaged_checkpoint(tmp_path):
    """300 single-bit flips: 100 bytes of the first 2 KiB (superblock, root
    object header, attributes) and 200 spread over the whole file."""
    want = _groups()
    path = tmp_path / "ck.h5"
    write_checkpoint(path, *want)
    data = path.read_bytes()
    rng = np.random.default_rng(2026)
    spots = [int(b) for b in rng.choice(min(2048, len(data)), 100, replace=False)]
    spots += [int(b) for b in rng.integers(0, len(data), 200)]
    counts = {"exact": 0, "damaged": 0}
    bad = []
    flipped = tmp_path / "flip.h5"
    for k, byte in enumerate(spots):
        b = bytearray(data)
        b[byte] ^= 1 << int(rng.integers(0, 8))
        flipped.write_bytes(bytes(b))
        try:
            got = read_checkpoint(flipped)
        except UserError as e:
            if "damaged checkpoint" in str(e):
                counts["damaged"] += 1
            else:
                bad.append((byte, f"UserError without 'damaged checkpoint': {e}"))
            continue
        except Exception as e:  # noqa: BLE001 -- what the test counts
            bad.append((byte, f"{type(e).__name__}: {e}"))
            continue
        if _same(got, want):
            counts["exact"] += 1
        else:
            bad.append((byte, "silently changed state"))
    print(f"{len(spots)} flips of a {len(data)}-byte checkpoint: {counts}")
    assert not bad, f"{len(bad)} of {len(spots)} flips: {bad[:10]}"
    assert counts["damaged"] > 30 and counts["exact"] + counts["damaged"] == len(spots)


def test_damage_message_names_what_is_damaged(tmp_path):
    import h5py

    want = _groups()
    path = tmp_path / "ck.h5"
    write_checkpoint(path, *want)
    with h5py.File(path, "r+") as f5:             # one changed value in the recipe
        f5.attrs["meta_json"] = f5.attrs["meta_json"].replace("0.28", "0.29")
    with pytest.raises(UserError, match=r"damaged checkpoint: the metadata \(recipe"):
        read_checkpoint(path)
    write_checkpoint(path, *want)
    with h5py.File(path, "r+") as f5:             # one changed number in an array
        f5["pairs"]["p2"][5] = 1.0
    with pytest.raises(UserError, match="damaged checkpoint: the array pairs/p2 fails its checksum"):
        read_checkpoint(path)
    write_checkpoint(path, *want)
    with h5py.File(path, "r+") as f5:             # a renamed array
        f5["pairs"].move("p2", "q2")
    with pytest.raises(UserError, match="damaged checkpoint: unexpected array pairs/q2"):
        read_checkpoint(path)


def test_resume_from_a_damaged_checkpoint_exits_2_with_one_line(tmp_path):
    want = _groups()
    path = tmp_path / "ck.h5"
    write_checkpoint(path, *want)
    data = bytearray(path.read_bytes())
    at = bytes(data).index(b"uniaxial_tension")   # inside the stored recipe
    data[at + 3] ^= 0x04
    path.write_bytes(bytes(data))
    r = subprocess.run([sys.executable, "-m", "mcaframe", "run", "--resume", str(path),
                        "--out", str(tmp_path / "out")], capture_output=True, text=True,
                       timeout=120, cwd=tmp_path, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "damaged checkpoint" in lines[0], r.stderr
    assert "metadata" in lines[0]


def test_stored_dt_above_the_stability_limit_is_refused_on_resume(make_block, make_integrator):
    sysm = make_block(6, 6)
    integ = make_integrator(sysm)
    groups, meta = integ.state()
    good = dict(meta)
    for dt in (integ.dt_crit * 1.5, -integ.dt, float("nan"), float("inf"), 0.0):
        meta = dict(good, dt=dt)
        with pytest.raises(UserError, match="damaged checkpoint: stored time step"):
            integ.load_state(groups, meta, source="ck.h5")
    integ.load_state(groups, good, source="ck.h5")     # the intact state loads
    assert integ.dt == good["dt"]


def test_out_of_range_indices_in_a_crafted_checkpoint_are_refused(make_block, make_integrator):
    """The kernel does not check bounds: a pair index out of range must never reach it."""
    sysm = make_block(6, 6)
    integ = make_integrator(sysm)
    groups, meta = integ.state()
    pi = groups["pair_ints"]["pi"].copy()
    groups["pair_ints"]["pi"] = pi.copy()
    groups["pair_ints"]["pi"][0] = sysm.n + 5
    with pytest.raises(UserError, match="damaged checkpoint: pair element indices out of range"):
        integ.load_state(groups, meta, source="ck.h5")
    groups["pair_ints"]["pi"] = pi
    groups["elements"]["x"] = groups["elements"]["x"][:-1]
    with pytest.raises(UserError, match="damaged checkpoint"):
        integ.load_state(groups, meta, source="ck.h5")
