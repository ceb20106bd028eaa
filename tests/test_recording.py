"""Recording, checkpoint and replay tests (synthetic snapshots; no solver, no network)."""
from __future__ import annotations

import json
import os
import random
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from recording_helpers import (FIELDS, RUN_INFO, _ROOT, expected_bond_array, expected_fields,
                               make_run, record, same_bits)

from mcaframe.errors import UserError
from mcaframe.recorders.checkpoint import read_checkpoint, write_checkpoint
from mcaframe.recorders.mcap_recorder import McapRecorder
from mcaframe import replay

rr_mod = pytest.importorskip("rerun")
from mcaframe.recorders.rerun_recorder import RerunRecorder  # noqa: E402


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(_ROOT), str(_ROOT / "plugins"), env.get("PYTHONPATH", "")])
    return env


def _check_frames(frames, snaps):
    assert len(frames) == len(snaps)
    for i, (fr, s) in enumerate(zip(frames, snaps)):
        assert fr["index"] == i
        assert fr["step"] == s.step
        assert fr["time"] == s.time                     # float64, exact
        assert fr["event"] == s.event
        exp = expected_fields(s)
        assert set(FIELDS) <= set(fr["fields"])
        for k in FIELDS:
            assert same_bits(fr["fields"][k], exp[k]), f"frame {i} field {k}"
        for k, v in s.scalars.items():
            if np.isnan(v):
                assert fr["scalars"][k] is None
            else:
                assert fr["scalars"][k] == v
        # bonds are written whenever the bonded set changes, so the latest recorded set is
        # always the current one
        assert np.array_equal(fr["bonds"], expected_bond_array(s)), f"frame {i} bonds"


# ---------------------------------------------------------------------------------------------
# round trips
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("threaded", [True, False])
def test_mcap_roundtrip_bit_exact(tmp_path, threaded):
    snaps = make_run()
    path = record(McapRecorder, tmp_path / "run.mcap", snaps, {"bonds_every": 3, "threaded": threaded})
    rec = replay.open_recording(path)
    frames = list(rec.frames())
    _check_frames(frames, snaps)
    assert rec.notice is None and not rec.truncated


def test_rrd_roundtrip_bit_exact(tmp_path):
    snaps = make_run(with_fragment=False)
    path = record(RerunRecorder, tmp_path / "run.rrd", snaps, {"bonds_every": 3, "color_by": "seq"})
    rec = replay.open_recording(path)
    frames = list(rec.frames())
    _check_frames(frames, snaps)
    assert all(not fr["fields"]["fragment"].any() for fr in frames)
    assert rec.notice is None and rec.run_info["recipe"] == RUN_INFO["recipe"]


def test_convert_mcap_to_rrd(tmp_path):
    snaps = make_run(seed=3)
    src = record(McapRecorder, tmp_path / "run.mcap", snaps)
    dst = tmp_path / "run.rrd"
    assert replay.main(["convert", str(src), str(dst)]) == 0
    _check_frames(list(replay.read_frames(dst)), snaps)
    assert replay.open_recording(dst).scan().run_info["recipe"] == RUN_INFO["recipe"]


# ---------------------------------------------------------------------------------------------
# the files pass the official readers
# ---------------------------------------------------------------------------------------------
def test_mcap_reads_with_official_reader(tmp_path):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    snaps = make_run(n=3000, frames=8, seed=1)          # 3000 x 52 B = 156 kB per frame
    path = record(McapRecorder, tmp_path / "run.mcap", snaps, {"bonds_every": 4})
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summ = reader.get_summary()
        counts = {summ.channels[c].topic: n for c, n in summ.statistics.channel_message_counts.items()}
        assert counts["/elements"] == 8 and counts["/scalars"] == 8
        assert 3 <= counts["/bonds"] <= 8
        for ci in summ.chunk_indexes:
            assert ci.compression == "zstd"
            assert ci.uncompressed_size <= 1 << 20
        meta = list(reader.iter_metadata())
        assert [m.name for m in meta] == ["mcaframe"]
        assert all(isinstance(v, str) for v in meta[0].metadata.values())
        assert json.loads(meta[0].metadata["recipe"]) == RUN_INFO["recipe"]
        assert json.loads(meta[0].metadata["versions"]) == RUN_INFO["versions"]
        assert float(meta[0].metadata["dt"]) == RUN_INFO["dt"]

        k = 0
        for schema, channel, message, pc in reader.iter_decoded_messages(topics=["/elements"]):
            assert schema.name == "foxglove.PointCloud"
            assert message.log_time == snaps[k].step and message.sequence == k
            names = [f.name for f in pc.fields]
            assert names[:3] == ["x", "y", "z"] and set(FIELDS) <= set(names)
            assert all(f.type == 7 for f in pc.fields)              # FLOAT32
            table = np.frombuffer(pc.data, "<f4").reshape(-1, pc.point_stride // 4)
            exp = expected_fields(snaps[k])
            for f in pc.fields:
                col = table[:, f.offset // 4]
                if f.name == "z":
                    assert not col.any()
                else:
                    assert same_bits(col, exp[f.name])
            assert pc.timestamp.ToNanoseconds() == round(snaps[k].time * 1e9)
            k += 1
        assert k == 8
        for _, _, message in reader.iter_messages(topics=["/scalars"]):
            obj = json.loads(message.data)
            assert obj["time"] == snaps[message.sequence].time
            assert obj["wear_volume"] == snaps[message.sequence].scalars["wear_volume"]
        su = [m for _, _, _, m in reader.iter_decoded_messages(topics=["/bonds"])]
        line = su[0].entities[0].lines[0]
        assert np.array_equal(np.asarray(line.indices).reshape(-1, 2), expected_bond_array(snaps[0]))
        assert len(line.points) == 3000 and line.points[5].x == snaps[0].elements["x"][5, 0]


def test_hand_built_protobuf_equals_reference():
    """The numpy-assembled /bonds and /elements messages parse to exactly the messages the
    protobuf API builds point by point."""
    from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from mcaframe.recorders.mcap_recorder import scene_update_bytes

    rng = np.random.default_rng(9)
    xy = rng.normal(size=(50, 2))
    pairs = rng.integers(0, 50, (70, 2)).astype(np.int32)
    got = SceneUpdate.FromString(scene_update_bytes(xy, pairs, 0.25, 123456789))
    ref = SceneUpdate()
    ent = ref.entities.add(frame_id="world", id="bonds")
    ent.timestamp.FromNanoseconds(123456789)
    line = ent.lines.add(type=LinePrimitive.LINE_LIST, thickness=0.25)
    line.pose.orientation.w = 1.0
    line.color.r = line.color.g = line.color.b = 0.7
    line.color.a = 1.0
    for x, y in xy.tolist():
        line.points.add(x=x, y=y)
    line.indices.extend(pairs.ravel().tolist())
    assert got == ref
    empty = SceneUpdate.FromString(scene_update_bytes(xy[:0], pairs[:0], 0.0, 0))
    assert len(empty.entities[0].lines[0].points) == 0 and len(empty.entities[0].lines[0].indices) == 0


def _rerun_cli():
    try:
        import rerun_cli
    except ImportError:
        return None
    exe = os.path.join(os.path.dirname(rerun_cli.__file__), "rerun")
    return exe if os.path.exists(exe) else None


def test_rrd_passes_rerun_reader_and_verify(tmp_path):
    import rerun.chunk as rc

    snaps = make_run(seed=2)
    path = record(RerunRecorder, tmp_path / "run.rrd", snaps)
    # Rerun's own reader, independently of mcaframe.replay
    rows = []
    for ch in rc.RrdReader(str(path)).stream():
        if ch.entity_path == "/elements" and not ch.is_static:
            tbl = ch.to_record_batch()
            for i in range(tbl.num_rows):
                pos = tbl.column("Points2D:positions")[i].values.flatten().to_numpy().reshape(-1, 2)
                rows.append((tbl.column("step")[i].as_py(), pos,
                             tbl.column("eps_p")[i].values.to_numpy()))
    rows.sort(key=lambda r: r[0])
    assert [r[0] for r in rows] == [s.step for s in snaps]
    for (_, pos, eps), s in zip(rows, snaps):
        exp = expected_fields(s)
        assert same_bits(np.ascontiguousarray(pos[:, 0]), exp["x"])
        assert same_bits(np.ascontiguousarray(pos[:, 1]), exp["y"])
        assert same_bits(eps, exp["eps_p"])
    exe = _rerun_cli()
    if exe is None:
        pytest.skip("rerun CLI binary not bundled")
    env = dict(os.environ, RERUN_ANALYTICS="false")
    res = subprocess.run([exe, "rrd", "verify", str(path)], capture_output=True, text=True,
                         timeout=60, env=env)
    assert res.returncode == 0, res.stderr


# ---------------------------------------------------------------------------------------------
# truncation and crashes
# ---------------------------------------------------------------------------------------------
def test_truncated_mcap_replays_up_to_cut(tmp_path, capsys):
    from mcap.reader import make_reader

    snaps = make_run(n=200, frames=20, seed=4, break_at=(3, 9, 15))
    full = record(McapRecorder, tmp_path / "full.mcap", snaps, {"chunk_bytes": 4096})
    data = full.read_bytes()
    with open(full, "rb") as fh:                      # chunk layout from the official index
        summ = make_reader(fh).get_summary()
    el_id = next(c for c, ch in summ.channels.items() if ch.topic == "/elements")
    el_chunks = sorted((ci.chunk_start_offset + ci.chunk_length, ci.message_end_time)
                       for ci in summ.chunk_indexes if el_id in ci.message_index_offsets)
    first_end, last_end = el_chunks[0][0], el_chunks[-1][0]
    rng = random.Random(12345)
    cuts = [rng.randrange(first_end, last_end) for _ in range(6)] + [first_end, last_end - 1]
    for cut in cuts:
        p = tmp_path / "cut.mcap"
        p.write_bytes(data[:cut])
        n_expected = sum(1 for end, _ in el_chunks if end <= cut)
        rec = replay.open_recording(p)
        frames = list(rec.frames())
        assert len(frames) == n_expected, cut
        _check_frames(frames, snaps[:n_expected])
        assert rec.truncated
        assert f"truncated after frame {n_expected - 1}" in rec.notice
        with pytest.warns(replay.TruncatedRecordingWarning):
            assert len(list(replay.read_frames(p))) == n_expected
        assert replay.main(["replay", str(p)]) == 0
        out = capsys.readouterr().out
        assert f"truncated after frame {n_expected - 1}" in out and f"frames: {n_expected}" in out
    # the last cut file, recovered into a complete MCAP that the seeking reader accepts
    from mcap.exceptions import McapError
    with open(p, "rb") as fh, pytest.raises((McapError, ValueError, EOFError)):
        list(make_reader(fh).iter_messages())
    fixed = tmp_path / "fixed.mcap"
    assert replay.main(["convert", str(p), str(fixed)]) == 0
    with open(fixed, "rb") as fh:
        assert sum(1 for _ in make_reader(fh).iter_messages(topics=["/elements"])) == n_expected
    _check_frames(list(replay.read_frames(fixed)), snaps[:n_expected])
    # cut inside the footer: every frame is there, only the index is damaged
    p.write_bytes(data[:-3])
    rec = replay.open_recording(p)
    _check_frames(list(rec.frames()), snaps)
    assert not rec.truncated and "damaged index" in rec.notice
    # cut before the first frame is complete
    p.write_bytes(data[:first_end - 1])
    rec = replay.open_recording(p)
    assert list(rec.frames()) == [] and "before the first complete frame" in rec.notice


def _chunks_with_frames(data: bytes):
    """(offset, length, frame numbers of the /elements messages inside) of every chunk, read
    from the official index and the official chunk decoder of the intact file."""
    import io

    from mcap.reader import make_reader
    from mcap.stream_reader import StreamReader, breakup_chunk

    summ = make_reader(io.BytesIO(data)).get_summary()
    el_id = next(c for c, ch in summ.channels.items() if ch.topic == "/elements")
    out = []
    for ci in sorted(summ.chunk_indexes, key=lambda c: c.chunk_start_offset):
        buf = data[ci.chunk_start_offset:ci.chunk_start_offset + ci.chunk_length]
        chunk = next(StreamReader(io.BytesIO(buf), skip_magic=True, emit_chunks=True).records)
        seqs = [r.sequence for r in breakup_chunk(chunk, validate_crc=True)
                if getattr(r, "channel_id", None) == el_id and hasattr(r, "sequence")]
        out.append((ci.chunk_start_offset, ci.chunk_length, seqs))
    return out


@pytest.mark.parametrize("where, how", [("middle", "payload"), ("middle", "opcode"),
                                        ("middle", "length"), ("first", "payload"),
                                        ("middle", 0x07), ("middle", 0x0F), ("middle", 0x02),
                                        ("middle", 0x05), ("last", "length")])
def test_damaged_mcap_chunk_is_skipped_and_the_rest_read(tmp_path, capsys, where, how):
    """A chunk damaged in the middle of a complete file (flipped bytes in its compressed data,
    or in its record header) fails its CRC, or breaks the record framing: it is reported where
    it starts, its frames are listed as lost, and every frame in the intact chunks after it is
    read, bit for bit as recorded.  The first chunk also defines the channels (the summary
    repeats them)."""
    snaps = make_run(n=200, frames=20, seed=4, break_at=(3, 9, 15))
    full = record(McapRecorder, tmp_path / "full.mcap", snaps, {"chunk_bytes": 4096})
    data = full.read_bytes()
    chunks = _chunks_with_frames(data)
    with_frames = [k for k, c in enumerate(chunks) if c[2]]
    k = {"middle": with_frames[len(with_frames) // 2], "first": 0, "last": with_frames[-1]}[where]
    off, length, lost = chunks[k]
    d = bytearray(data)
    if isinstance(how, int):                        # the chunk's opcode turned into another valid one
        d[off] = how
    elif how == "payload":
        for b in range(16):
            d[off + length // 2 + b] ^= 0x5A
    elif how == "opcode":
        d[off] = 0xEE
    else:                                           # the record's length field
        d[off + 1:off + 9] = (len(data) * 7).to_bytes(8, "little")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(d))
    rec = replay.open_recording(bad)
    frames = list(rec.frames())
    keep = [s for i, s in enumerate(snaps) if i not in set(lost)]
    assert [f["step"] for f in frames] == [s.step for s in keep]
    for fr, s in zip(frames, keep):
        exp = expected_fields(s)
        for f in FIELDS:
            assert same_bits(fr["fields"][f], exp[f]), (fr["step"], f)
        assert fr["time"] == s.time
        # bonds after the lost chunk: unknown until the next bond message, never a stale set
        assert fr["bonds"] is None or np.array_equal(fr["bonds"], expected_bond_array(s))
    assert frames[-1]["bonds"] is not None          # restored by a later bond message
    assert rec.damaged_frames == sorted(lost)
    assert rec.damaged_chunks[0]["offset"] == off and not rec.truncated
    assert f"byte {off}" in rec.notice and "skipped" in rec.notice
    if lost:
        assert f"recorded frames {lost[0]}" in rec.notice
    with pytest.warns(replay.TruncatedRecordingWarning):
        assert len(list(replay.read_frames(bad))) == len(keep)
    assert replay.main(["replay", str(bad)]) == 0
    out = capsys.readouterr().out
    assert "DAMAGED" in out and f"frames: {len(keep)}" in out


def test_mcap_with_magic_only_is_reported_as_damaged(tmp_path):
    p = tmp_path / "m.mcap"
    p.write_bytes(replay.MCAP_MAGIC)
    with pytest.raises(UserError, match="damaged MCAP file, no record could be read"):
        list(replay.open_recording(p).frames())


def test_truncated_rrd_replays_up_to_cut(tmp_path):
    snaps = make_run(n=2000, frames=12, seed=5)
    full = record(RerunRecorder, tmp_path / "full.rrd", snaps, {"flush_seconds": 1e-6})
    data = full.read_bytes()
    for frac in (0.35, 0.8):
        p = tmp_path / "cut.rrd"
        p.write_bytes(data[: int(len(data) * frac)])
        rec = replay.open_recording(p)
        frames = list(rec.frames())
        assert 1 <= len(frames) < len(snaps)
        _check_frames(frames, snaps[: len(frames)])
        assert rec.truncated and f"truncated after frame {len(frames) - 1}" in rec.notice


_KILL_SCRIPT = textwrap.dedent("""
    import os, signal, sys, time, pathlib
    from recording_helpers import make_run, RUN_INFO
    from mcaframe.recorders.mcap_recorder import McapRecorder
    from mcaframe.recorders.rerun_recorder import RerunRecorder
    cls = {"mcap": McapRecorder, "rerun": RerunRecorder}[sys.argv[1]]
    rec = cls(pathlib.Path(sys.argv[2]), {"flush_seconds": 0.05}, RUN_INFO)
    for s in make_run(n=500, frames=15, seed=6):
        rec.write(s)
        time.sleep(0.01)
    time.sleep(0.5)                      # longer than flush_seconds: the idle flush must run
    os.kill(os.getpid(), signal.SIGKILL)
""")


@pytest.mark.parametrize("kind", ["mcap", "rerun"])
def test_kill_9_leaves_readable_file(tmp_path, kind):
    script = tmp_path / "kill.py"
    script.write_text(_KILL_SCRIPT)
    out = tmp_path / f"run.{'mcap' if kind == 'mcap' else 'rrd'}"
    env = _env()
    env["PYTHONPATH"] = os.pathsep.join([str(_ROOT / "tests"), env["PYTHONPATH"]])
    res = subprocess.run([sys.executable, str(script), kind, str(out)], env=env, timeout=60,
                         capture_output=True, text=True)
    assert res.returncode == -9, res.stderr
    rec = replay.open_recording(out)
    frames = list(rec.frames())
    snaps = make_run(n=500, frames=15, seed=6)
    _check_frames(frames, snaps)                      # every frame flushed before the kill
    assert rec.truncated and "truncated after frame 14" in rec.notice


def test_exit_without_close_finishes_files(tmp_path):
    script = tmp_path / "noclose.py"
    script.write_text(textwrap.dedent("""
        import sys, pathlib
        from recording_helpers import make_run, RUN_INFO
        from mcaframe.recorders.mcap_recorder import McapRecorder
        from mcaframe.recorders.rerun_recorder import RerunRecorder
        recs = [McapRecorder(pathlib.Path(sys.argv[1]), {}, RUN_INFO),
                RerunRecorder(pathlib.Path(sys.argv[2]), {}, RUN_INFO)]
        for s in make_run(n=100, frames=5, seed=10):
            for r in recs:
                r.write(s)
        # no close(): the atexit hook must finish both files
    """))
    env = _env()
    env["PYTHONPATH"] = os.pathsep.join([str(_ROOT / "tests"), env["PYTHONPATH"]])
    m, r = tmp_path / "a.mcap", tmp_path / "a.rrd"
    res = subprocess.run([sys.executable, str(script), str(m), str(r)], env=env, timeout=60,
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    snaps = make_run(n=100, frames=5, seed=10)
    for p in (m, r):
        rec = replay.open_recording(p)
        _check_frames(list(rec.frames()), snaps)
        assert not rec.truncated and rec.notice is None


# ---------------------------------------------------------------------------------------------
# malformed input
# ---------------------------------------------------------------------------------------------
def _foreign_mcap(path):
    from mcap.writer import Writer

    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema("other.Thing", "jsonschema", b"{}")
        cid = w.register_channel("/thing", "json", sid)
        w.add_message(cid, log_time=1, data=b'{"a": 1}', publish_time=1)
        w.finish()


def test_malformed_files_are_user_errors(tmp_path, capsys):
    import imageio.v3 as iio

    files = {}
    files["random.mcap"] = np.random.default_rng(0).integers(0, 256, 4096).astype(np.uint8).tobytes()
    files["empty.mcap"] = b""
    files["magic_only.mcap"] = b"\x89MCAP0\r\n" + b"\x01" * 5 + b"garbage" * 30
    files["rrd_garbage.rrd"] = b"RRF2" + np.random.default_rng(1).integers(0, 256, 600).astype(np.uint8).tobytes()
    files["text.rrd"] = b"hello, this is not a recording\n"
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    iio.imwrite(tmp_path / "image.png", np.zeros((8, 8, 3), np.uint8))
    shutil.copy(tmp_path / "image.png", tmp_path / "image_named.mcap")
    _foreign_mcap(tmp_path / "foreign.mcap")
    names = list(files) + ["image.png", "image_named.mcap", "foreign.mcap", "missing.mcap"]
    for name in names:
        p = tmp_path / name
        with pytest.raises(UserError):
            list(replay.read_frames(p))
        assert replay.main(["replay", str(p)]) == 2, name
        err = capsys.readouterr().err
        assert err.startswith("error: ") and "Traceback" not in err and err.count("\n") == 1, err
    with pytest.raises(UserError):
        replay.convert(tmp_path / "image.png", tmp_path / "x.rrd")


def test_cli_subprocess_exit_code_2(tmp_path):
    p = tmp_path / "junk.mcap"
    p.write_bytes(b"\x00" * 100)
    res = subprocess.run([sys.executable, "-m", "mcaframe.replay", "replay", str(p)], env=_env(),
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "Traceback" not in res.stderr and "not a recording" in res.stderr
    assert "is now 'mcaframe replay'" in res.stderr       # the old entry point says where it went


# ---------------------------------------------------------------------------------------------
# rendering and export
# ---------------------------------------------------------------------------------------------
def test_png_movie_export(tmp_path, capsys):
    import imageio.v3 as iio

    snaps = make_run(n=150, frames=4, seed=7)
    path = record(McapRecorder, tmp_path / "run.mcap", snaps)
    assert replay.main(["replay", str(path), "--png", "0,-1", "--field", "seq",
                        "--outdir", str(tmp_path / "png")]) == 0
    pngs = sorted((tmp_path / "png").glob("*.png"))
    assert [p.name for p in pngs] == ["run_frame00000.png", "run_frame00003.png"]
    img = iio.imread(pngs[0])
    assert img.ndim == 3 and img.shape[0] >= 400 and img.std() > 0

    gif = tmp_path / "run.gif"
    assert replay.main(["replay", str(path), "--movie", str(gif)]) == 0
    assert iio.imread(gif, index=None).shape[0] == 4

    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        assert replay.main(["replay", str(path), "--movie", str(tmp_path / "run.mp4")]) == 2
        assert "gif" in capsys.readouterr().err

    csv = tmp_path / "f.csv"
    assert replay.main(["replay", str(path), "--export", "-1", "--format", "csv", "-o", str(csv)]) == 0
    header = csv.read_text().splitlines()[0].split(",")
    table = np.loadtxt(csv, delimiter=",", skiprows=1)
    exp = expected_fields(snaps[-1])
    for j, name in enumerate(header):
        assert same_bits(table[:, j].astype(np.float32), exp[name]), name

    npz = tmp_path / "f.npz"
    assert replay.main(["replay", str(path), "--export", "1", "-o", str(npz)]) == 0
    with np.load(npz, allow_pickle=False) as z:
        assert int(z["step"]) == snaps[1].step and float(z["time"]) == snaps[1].time
        for k in FIELDS:
            assert same_bits(z[k], expected_fields(snaps[1])[k])
        assert np.array_equal(z["bonds"], expected_bond_array(snaps[1]))

    assert replay.main(["replay", str(path), "--export", "9"]) == 2
    assert replay.main(["replay", str(path), "--png", "1,zz"]) == 2
    assert replay.main(["replay", str(path), "--png", "0", "--field", "nope"]) == 2


def test_snapshot_from_frame_rerecords_identically(tmp_path):
    snaps = make_run(n=100, frames=3, seed=8)
    frames = list(replay.read_frames(record(McapRecorder, tmp_path / "a.mcap", snaps)))
    again = [replay.snapshot_from_frame(f) for f in frames]
    frames2 = list(replay.read_frames(record(McapRecorder, tmp_path / "b.mcap", again)))
    _check_frames(frames2, snaps)


# ---------------------------------------------------------------------------------------------
# options and plugin
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("cls,opts", [
    (McapRecorder, {"bonds_every": 0}), (McapRecorder, {"fsync": "yes"}),
    (McapRecorder, {"flush_seconds": -1}), (RerunRecorder, {"color_by": "temperature"}),
    (RerunRecorder, {"color_range": [1, 0]}), (RerunRecorder, {"bonds_every": 1.5}),
])
def test_bad_options_are_user_errors(tmp_path, cls, opts):
    with pytest.raises(UserError, match="outputs\\."):
        cls(tmp_path / "x.out", opts, RUN_INFO)


def test_plugin_registers_recorders():
    import pluggy

    from mcaframe import hookspecs
    import mcaframe_plugins.bundled_recorders as plug

    pm = pluggy.PluginManager(hookspecs.PROJECT)
    pm.add_hookspecs(hookspecs)
    pm.register(plug)
    classes = [c for batch in pm.hook.mcaframe_recorders() for c in batch]
    assert {c.name: c for c in classes} == {"mcap": McapRecorder, "rerun": RerunRecorder}


# ---------------------------------------------------------------------------------------------
# checkpoints
# ---------------------------------------------------------------------------------------------
def _state(seed):
    rng = np.random.default_rng(seed)
    n = 300
    return {
        "elements": {
            "x": rng.normal(size=(n, 2)), "v": rng.normal(size=(n, 2)).astype(np.float32),
            "body": rng.integers(-5, 5, n).astype(np.int32), "group": rng.integers(0, 3, n).astype(np.int8),
            "flags": rng.random(n) < 0.5, "ids": np.arange(n, dtype=np.uint64) * (2 ** 40),
            "odd": np.array([np.nan, -0.0, np.inf, -np.inf, 5e-324, 1.7976931348623157e308]),
            "big_endian": rng.normal(size=7).astype(">f8"),
        },
        "pairs": {"pi": rng.integers(0, n, 900).astype(np.int32), "state": rng.integers(0, 3, 900).astype(np.int8),
                  "empty": np.zeros((0, 3)), "scalar": np.array(2.5)},
    }


def test_checkpoint_roundtrip_bit_exact(tmp_path):
    groups = _state(0)
    rng_state = np.random.default_rng(42).bit_generator.state
    meta = {"step": 123456, "time": 1.2345678901234567e-6, "rng": rng_state, "note": "ünïcode"}
    path = tmp_path / "ck.h5"
    write_checkpoint(path, groups, meta)
    got, got_meta = read_checkpoint(path)
    assert got_meta == meta
    assert list(got) == list(groups)
    for g in groups:
        assert list(got[g]) == list(groups[g])
        for k, a in groups[g].items():
            assert same_bits(got[g][k], a), f"{g}/{k}"
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    with pytest.raises(TypeError):
        write_checkpoint(path, {"g": {"o": np.array(["a", object()], dtype=object)}}, {})
    with pytest.raises(TypeError):
        write_checkpoint(path, groups, {"bad": object()})
    assert same_bits(read_checkpoint(path)[0]["elements"]["x"], groups["elements"]["x"])


def test_checkpoint_crash_mid_write_keeps_old(tmp_path, monkeypatch):
    import h5py

    path = tmp_path / "ck.h5"
    old = _state(1)
    write_checkpoint(path, old, {"step": 1})
    calls = {"n": 0}
    real = h5py.Group.create_dataset

    def failing(self, *a, **k):
        calls["n"] += 1
        if calls["n"] == 4:
            raise OSError("simulated disk failure")
        return real(self, *a, **k)

    monkeypatch.setattr(h5py.Group, "create_dataset", failing)
    with pytest.raises(OSError, match="simulated"):
        write_checkpoint(path, _state(2), {"step": 2})
    monkeypatch.undo()
    got, meta = read_checkpoint(path)
    assert meta == {"step": 1} and same_bits(got["elements"]["x"], old["elements"]["x"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ck.h5"]


def test_checkpoint_hard_crash_keeps_old(tmp_path):
    path = tmp_path / "ck.h5"
    old = _state(3)
    write_checkpoint(path, old, {"step": 3})
    script = tmp_path / "crash.py"
    script.write_text(textwrap.dedent(f"""
        import os, h5py, numpy as np
        from mcaframe.recorders.checkpoint import write_checkpoint
        real = h5py.Group.create_dataset
        n = [0]
        def dying(self, *a, **k):
            n[0] += 1
            if n[0] == 3:
                os._exit(7)                  # no cleanup, no flush: like a power cut / kill -9
            return real(self, *a, **k)
        h5py.Group.create_dataset = dying
        write_checkpoint({str(path)!r}, {{"g": {{"a": np.ones(10**6), "b": np.ones(10**6), "c": np.ones(3)}}}}, {{}})
    """))
    res = subprocess.run([sys.executable, str(script)], env=_env(), timeout=60, capture_output=True, text=True)
    assert res.returncode == 7, res.stderr
    got, meta = read_checkpoint(path)
    assert meta == {"step": 3}
    for g in old:
        for k in old[g]:
            assert same_bits(got[g][k], old[g][k])


def test_checkpoint_foreign_files_are_user_errors(tmp_path):
    import h5py

    (tmp_path / "junk.h5").write_bytes(b"not hdf5 at all")
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["data"] = np.arange(3)
    for name in ("junk.h5", "other.h5", "missing.h5"):
        with pytest.raises(UserError):
            read_checkpoint(tmp_path / name)


def test_truncated_checkpoint_is_reported_as_damaged(tmp_path):
    """A checkpoint cut short (a partial copy) is named damaged or truncated, not 'not HDF5'."""
    groups = {"elements": {"x": np.linspace(0.0, 1.0, 5000)}}
    path = tmp_path / "ck.h5"
    write_checkpoint(path, groups, {"step": 1})
    data = path.read_bytes()
    cut = tmp_path / "cut.h5"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(UserError, match="damaged or truncated"):
        read_checkpoint(cut)
    (tmp_path / "junk.h5").write_bytes(b"not hdf5 at all")
    with pytest.raises(UserError, match="not an HDF5 file"):
        read_checkpoint(tmp_path / "junk.h5")
