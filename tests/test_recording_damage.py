"""Damaged recordings (issue 18, item 11): a flipped bit in an .rrd loses at most the messages
it hits, never the whole recording, and never gives a wrong frame or a frame with the wrong
bonds; the run metadata (the recipe) of both formats carries a checksum, and a damaged recipe
is reported.
"""
from __future__ import annotations

import os
import pathlib
import struct
import subprocess
import sys
import warnings

import numpy as np
import pytest

from recording_helpers import RUN_INFO, make_run
from mcaframe import replay
from mcaframe.errors import UserError
from mcaframe.recorders.mcap_recorder import McapRecorder
from mcaframe.recorders.rerun_recorder import RerunRecorder
from mcaframe.recorders.rrd_messages import rrd_arrow_msg

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _write(path, kind="rrd", frames=8, seed=0, flush_each=False):
    cls = RerunRecorder if kind == "rrd" else McapRecorder
    r = cls(pathlib.Path(path), {}, RUN_INFO)
    for s in make_run(n=50, frames=frames, seed=seed):
        r.write(s)
        if flush_each:
            r.flush()
    r.close()
    return path


def _read(path):
    rec = replay.open_recording(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        frames = list(rec.frames())
    return rec, frames


def _messages(data: bytes):
    out, off = [], 12
    while off + 16 <= len(data):
        k, ln = struct.unpack_from("<QQ", data, off)
        if k == 0:
            break
        out.append((off, k, ln))
        off += 16 + ln
    return out


def _check_subset(frames, good):
    """Every frame read is a recorded one, bit for bit; its bonds are the recorded ones or None."""
    by_step = {g["step"]: g for g in good}
    for f in frames:
        g = by_step[f["step"]]
        assert f["time"] == g["time"] and f["event"] == g["event"]
        for k, v in g["fields"].items():
            np.testing.assert_array_equal(f["fields"][k], v)
        if f["bonds"] is not None:
            np.testing.assert_array_equal(f["bonds"], g["bonds"])


@pytest.mark.parametrize("seed", [0, 1])
def test_flipped_bit_at_byte_126_of_an_rrd_keeps_every_frame(tmp_path, seed):
    """Byte 126 is in the header of the second message (a store info): 16 trials (8 bits, two
    recordings).  Before the fix the reader lost the whole recording in most of them."""
    src = _write(tmp_path / "run.rrd", seed=seed)
    _, good = _read(src)
    data = src.read_bytes()
    bad = tmp_path / "bad.rrd"
    for bit in range(8):
        d = bytearray(data)
        d[126] ^= 1 << bit
        bad.write_bytes(bytes(d))
        rec, frames = _read(bad)
        assert len(frames) == len(good), (bit, rec.notice)
        _check_subset(frames, good)
        assert all(f["bonds"] is not None for f in frames)
        assert rec.notice and "damaged" in rec.notice and "no frame is lost" in rec.notice


def test_rrd_bit_flip_sweep_never_gives_a_wrong_frame_or_a_traceback(tmp_path):
    src = _write(tmp_path / "run.rrd", frames=6, flush_each=True)
    _, good = _read(src)
    data = src.read_bytes()
    rng = np.random.default_rng(18)
    bad = tmp_path / "bad.rrd"
    outcomes = {"all frames": 0, "some frames lost": 0}
    for _ in range(120):
        d = bytearray(data)
        d[int(rng.integers(12, len(d)))] ^= 1 << int(rng.integers(0, 8))
        bad.write_bytes(bytes(d))
        rec, frames = _read(bad)         # never raises: at worst messages are lost
        _check_subset(frames, good)
        if len(frames) == len(good):
            outcomes["all frames"] += 1
        else:
            outcomes["some frames lost"] += 1
            assert "damaged" in rec.notice
            lost = sorted(set(range(len(good))) - {good.index(next(g for g in good if g["step"] == f["step"])) for f in frames})
            assert rec.damaged_frames == lost, (rec.damaged_frames, lost, rec.notice)
    print(outcomes)
    assert outcomes["all frames"] > 0


def test_lost_rrd_messages_name_the_lost_frames_and_drop_unconfirmed_bonds(tmp_path):
    src = _write(tmp_path / "run.rrd", frames=6, flush_each=True)
    _, good = _read(src)
    data = src.read_bytes()
    rec0, _ = _read(src)
    # destroy the payload of every /bonds message but the first, and one /elements message
    import pyarrow  # noqa: F401
    chunks = []
    for off, k, ln in _messages(data):
        if k != 2:
            continue
        c = rrd_arrow_msg(data[off + 16:off + 16 + ln])
        chunks.append((off, ln, c.entity_path, c.is_static))
    el = [c for c in chunks if c[2] == "/elements" and not c[3]]
    bo = [c for c in chunks if c[2] == "/bonds"]
    assert len(el) == len(good) and len(bo) >= 2
    d = bytearray(data)
    for off, ln, *_ in [el[2]] + bo[1:]:
        d[off + 16 + ln // 2: off + 16 + ln // 2 + 8] = b"\xff" * 8
    bad = tmp_path / "bad.rrd"
    bad.write_bytes(bytes(d))
    rec, frames = _read(bad)
    _check_subset(frames, good)
    assert rec.damaged_frames == [2]
    assert len(frames) == len(good) - 1
    assert "recorded frames 2 are lost" in rec.notice
    # frames whose bond network was in a lost message show no bonds, never the wrong ones
    assert frames[0]["bonds"] is not None
    assert any(f["bonds"] is None for f in frames[1:])


@pytest.mark.parametrize("kind", ["mcap", "rrd"])
def test_damaged_recipe_in_the_run_metadata_is_reported(tmp_path, kind):
    src = _write(tmp_path / f"run.{kind}", kind=kind)
    rec, good = _read(src)
    assert not rec.metadata_damaged and rec.notice is None
    data = bytearray(src.read_bytes())
    at = bytes(data).index(b"synthetic")          # the scene name inside the stored recipe
    data[at + 3] ^= 0x02
    bad = tmp_path / f"bad.{kind}"
    bad.write_bytes(bytes(data))
    rec, frames = _read(bad)
    assert rec.metadata_damaged
    assert "run metadata" in rec.notice and "fails its checksum" in rec.notice
    assert len(frames) == len(good)
    with pytest.warns(replay.TruncatedRecordingWarning, match="run metadata"):
        list(replay.read_frames(bad))
    r = subprocess.run([sys.executable, "-m", "mcaframe", "replay", str(bad)], capture_output=True,
                       text=True, timeout=120, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert "Traceback" not in r.stderr
    assert "fails its checksum" in r.stdout + r.stderr


def test_recordings_from_before_the_metadata_checksum_still_read(tmp_path):
    """Old files have no checksum entry: nothing to check, no notice."""
    from mcaframe.recorders import base

    orig = base.run_info_strings

    def old_style(*a, **k):
        out = orig(*a, **k)
        out.pop(base.METADATA_CHECKSUM_KEY)
        return out

    import mcaframe.recorders.mcap_recorder as M
    M.run_info_strings, saved = old_style, M.run_info_strings
    try:
        src = _write(tmp_path / "old.mcap", kind="mcap")
    finally:
        M.run_info_strings = saved
    rec, frames = _read(src)
    assert not rec.metadata_damaged and rec.notice is None and len(frames) == 8


def test_a_file_that_is_not_a_recording_is_still_refused(tmp_path):
    p = tmp_path / "x.rrd"
    p.write_bytes(b"RRF2" + os.urandom(400))
    with pytest.raises(UserError):
        _read(p)


def test_flipped_bit_in_the_rrd_magic_keeps_every_frame(tmp_path):
    src = _write(tmp_path / "run.rrd")
    _, good = _read(src)
    d = bytearray(src.read_bytes())
    d[1] ^= 0x04                                   # "RRF2" -> "RVF2"
    bad = tmp_path / "bad.rrd"
    bad.write_bytes(bytes(d))
    rec, frames = _read(bad)
    assert len(frames) == len(good) and "damaged" in rec.notice
    _check_subset(frames, good)
