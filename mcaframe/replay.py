"""Read recordings back without the solver: replay summaries, PNG/movie rendering, export and
MCAP -> Rerun conversion.

Reading API::

    from mcaframe.replay import open_recording, read_frames, snapshot_from_frame

    for frame in read_frames("run.mcap"):     # or "run.rrd"
        frame["index"], frame["step"], frame["time"], frame["event"]
        frame["fields"]["eps_p"]              # (N,) float32, bit-exact as recorded
        frame["scalars"]["wear_volume"]       # the snapshot's scalars (float or None)
        frame["bonds"]                        # (B, 2) int32 bonded pairs last recorded, or None

    rec = open_recording("run.mcap")          # UserError for missing / foreign / damaged files
    frames = list(rec.frames())
    rec.notice                                # "... truncated after frame K ..." or None

Truncated files (a run killed with ``kill -9``, a copy cut short) read up to the last complete
chunk (MCAP) or message (RRD); :attr:`Recording.notice` says so and :func:`read_frames` issues a
:class:`TruncatedRecordingWarning`.  Nothing read from a file is ever executed (no pickle, no eval);
protobuf, JSON and Arrow are parsed as data.

CLI (registered by :func:`add_commands`)::

    mcaframe replay FILE [--png FRAMES] [--movie OUT.gif|OUT.mp4] [--export N --format csv|npz]
                         [--field NAME] [--outdir DIR] [-o PATH] [--fps F] [--stride K] [--no-bonds]
    mcaframe convert RUN.mcap RUN.rrd [--color-by NAME]     # or OUT.mcap: recover a truncated file
"""
from __future__ import annotations

import argparse
import json
import math
import mmap
import os
import pathlib
import struct
import tempfile
import warnings
from typing import Any, Iterator

import numpy as np

from mcaframe.errors import UserError

MCAP_MAGIC = b"\x89MCAP0\r\n"
RRD_MAGICS = (b"RRF0", b"RRF1", b"RRF2")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

#: Scalars reported as "final wear figures" by the replay summary: names starting with these.
WEAR_PREFIXES = ("wear", "fragments", "broken")


class TruncatedRecordingWarning(UserWarning):
    """The recording ends early (crash, kill -9, cut copy); frames up to the cut were read."""


# --------------------------------------------------------------------------------------------
# format detection
# --------------------------------------------------------------------------------------------
def _one_bit_off(a: bytes, b: bytes) -> bool:
    return len(a) == len(b) and sum(bin(x ^ y).count("1") for x, y in zip(a, b)) == 1


def _rrd_magic_flipped(path) -> bool:
    """An RRF2 file whose magic has one flipped bit: the first message's header after it says
    so (a store-info message, kind 1, of a plausible length)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(28)
            size = os.fstat(fh.fileno()).st_size
    except OSError:
        return False
    if len(head) < 28 or not _one_bit_off(head[:4], b"RRF2"):
        return False
    kind, length = struct.unpack_from("<QQ", head, 12)
    return kind == 1 and 0 < length < min(size, 1 << 20)


def detect_format(path) -> str:
    """``"mcap"`` or ``"rrd"`` from the file's magic bytes; UserError otherwise."""
    path = pathlib.Path(path)
    if not path.exists():
        raise UserError("recording not found", file=str(path))
    if not path.is_file():
        raise UserError("not a file", file=str(path))
    try:
        with open(path, "rb") as fh:
            head = fh.read(8)
    except OSError as e:
        raise UserError(f"cannot read the file ({e.strerror})", file=str(path)) from None
    if not head:
        raise UserError("the file is empty, not a recording", file=str(path),
                        allowed="an .mcap or .rrd recording")
    if head.startswith(MCAP_MAGIC[:6]):
        if head != MCAP_MAGIC and len(head) < 8:
            raise UserError("MCAP file cut inside its magic bytes; nothing to read", file=str(path))
        return "mcap"
    if head[:4] in RRD_MAGICS or _rrd_magic_flipped(path):
        return "rrd"
    kind = "a PNG image" if head == PNG_MAGIC else "neither MCAP nor Rerun (.rrd) data"
    raise UserError(f"not a recording: the file is {kind}", file=str(path),
                    allowed="an .mcap or .rrd file written by mcaframe (or a foxglove.PointCloud MCAP)")


# --------------------------------------------------------------------------------------------
# Recording: one readable file
# --------------------------------------------------------------------------------------------
class Recording:
    """A recording opened for reading.  :meth:`frames` may be called repeatedly (each call reads
    the file again).  After the first complete pass, :attr:`n_frames`, :attr:`channels`,
    :attr:`truncated` and :attr:`notice` are set."""

    def __init__(self, path, fmt: str):
        self.path = pathlib.Path(path)
        self.format = fmt
        self.metadata: dict[str, str] = {}       # mcaframe run info (strings, JSON where structured)
        self.channels: dict[str, dict] = {}      # topic/entity -> {"schema": ..., "count": n}
        self.complete: bool | None = None
        self.truncated: bool = False
        self.summary_damaged: bool = False       # MCAP: data complete, index/footer damaged
        self.damaged_at: int | None = None       # MCAP: byte offset of an unreadable record mid-file
        self.damaged_frames: list[int] = []      # frames skipped as damaged (recorded numbers)
        self.damaged_chunks: list[dict] = []     # MCAP: skipped stretches (offset, bytes, steps)
        self.read_error: BaseException | None = None   # MCAP: why reading stopped early
        self.record_offset: int | None = None    # MCAP: offset of the record being read
        self.frames_counted: bool = True         # MCAP: lost frames could be counted (ours)
        self.mcap_summary = None                 # MCAP: the summary section, when it reads
        self.metadata_damaged: bool = False      # the run metadata fails its checksum
        self.notice: str | None = None
        self.n_frames: int | None = None
        self.last_frame: dict | None = None

    # the per-format generators fill in the attributes above as they go
    def frames(self) -> Iterator[dict]:
        """Yield the frames in recorded order (see the module docstring for the frame dict)."""
        gen = _mcap_frames(self) if self.format == "mcap" else _rrd_frames(self)
        n = 0
        last = None
        for frame in gen:
            n += 1
            last = frame
            yield frame
        self.n_frames, self.last_frame = n, last
        if self.truncated:
            what = "truncated"
            if self.damaged_at is not None:
                what = f"damaged (unreadable record near byte {self.damaged_at}), i.e. truncated"
            if last is None:
                self.notice = (f"notice: {self.path.name} is {what} before the first complete frame; "
                               "no frame is readable")
            else:
                self.notice = (f"notice: {self.path.name} is {what} after frame {last['index']} "
                               f"(step {last['step']}, t = {last['time']:.6g} s); frames 0..{last['index']} "
                               "were read, the rest is lost")
        elif self.summary_damaged:
            self.notice = (f"notice: {self.path.name} has a damaged index/footer after the data; all "
                           f"{n} frames were read, but tools that seek (Foxglove) may refuse the file")
        else:
            self.notice = None
        if self.damaged_chunks:
            def _where(c):
                if c["offset"] is None:
                    return "not located: a damaged record that still parsed"
                return f"byte {c['offset']}" + (f", steps {c['steps'][0]}..{c['steps'][1]}"
                                                if c["steps"] else "")
            where = "; ".join(_where(c) for c in self.damaged_chunks[:5])
            more = " ..." if len(self.damaged_chunks) > 5 else ""
            lost = self.damaged_frames
            if not self.frames_counted and self.format == "rrd":
                lost_text = ("the frames lost cannot be counted (no frame numbers in the file, "
                             "or no frame survived)")
            elif not self.frames_counted:
                lost_text = "the frames lost cannot be counted (not an mcaframe recording)"
            elif lost:
                lost_text = ("recorded frames " + ", ".join(map(str, lost[:10]))
                             + (" ..." if len(lost) > 10 else "") + " are lost")
            else:
                lost_text = "no frame is lost"
            text = (f"notice: {self.path.name} is damaged: {len(self.damaged_chunks)} damaged "
                    f"record(s) skipped (checksum or framing; at {where}{more}); {lost_text}; the "
                    f"other {n} frames were read and pass their "
                    f"{'chunks' if self.format == 'mcap' else 'frames'}' checksums")
            self.notice = text if self.notice is None else self.notice + "\n" + text
        elif self.damaged_frames:
            bad = ", ".join(map(str, self.damaged_frames[:10])) + (" ..." if len(self.damaged_frames) > 10 else "")
            text = (f"notice: {self.path.name} is damaged: {len(self.damaged_frames)} frame(s) fail "
                    f"their checksum and were skipped (recorded frame numbers {bad}); the other "
                    f"{n} frames are intact")
            self.notice = text if self.notice is None else self.notice + "\n" + text

        if self.metadata_damaged:
            text = (f"notice: {self.path.name} is damaged: its run metadata (the recipe, versions, "
                    "thickness, density, dt) fails its checksum; do not trust the recipe stored in it")
            self.notice = text if self.notice is None else self.notice + "\n" + text

    def scan(self) -> "Recording":
        """Read the whole file once (fills :attr:`n_frames`, :attr:`notice`, ...)."""
        for _ in self.frames():
            pass
        return self

    @property
    def run_info(self) -> dict:
        """The stored run info with JSON values decoded (recipe, versions, dt, ...)."""
        out: dict[str, Any] = {}
        for k, v in self.metadata.items():
            try:
                out[k] = json.loads(v)
            except (TypeError, ValueError):
                out[k] = v
        return out


def _check_metadata(rec: Recording) -> None:
    """Check the run metadata against its stored checksum (recordings from before it have none)."""
    from mcaframe.recorders.base import METADATA_CHECKSUM_KEY, metadata_digest

    want = rec.metadata.get(METADATA_CHECKSUM_KEY)
    rec.metadata_damaged = want is not None and metadata_digest(rec.metadata) != want


def open_recording(path) -> Recording:
    """Open ``path`` (.mcap or .rrd, detected from its content).  Raises UserError for a missing,
    empty or foreign file; damage found while reading raises UserError from :meth:`Recording.frames`
    (a torn tail is not an error: it sets :attr:`Recording.notice`)."""
    return Recording(path, detect_format(path))


def read_frames(path) -> Iterator[dict]:
    """Iterate over the frames of a recording.  A missing, empty or foreign file raises UserError
    at once; damage found while reading raises UserError during the iteration; a truncated file
    warns :class:`TruncatedRecordingWarning` after its last readable frame."""
    rec = open_recording(path)

    def gen():
        yield from rec.frames()
        if rec.truncated or rec.damaged_frames or rec.damaged_chunks or rec.metadata_damaged:
            warnings.warn(rec.notice, TruncatedRecordingWarning, stacklevel=2)

    return gen()


def _frame(index, step, time, event, fields, scalars, bonds) -> dict:
    return {"index": int(index), "step": int(step), "time": float(time), "event": str(event),
            "fields": fields, "scalars": scalars, "bonds": bonds}


# --------------------------------------------------------------------------------------------
# MCAP
# --------------------------------------------------------------------------------------------
_PEF_DTYPES = {1: "u1", 2: "i1", 3: "<u2", 4: "<i2", 5: "<u4", 6: "<i4", 7: "<f4", 8: "<f8"}


def _decode_pointcloud(data: bytes, drop_z: bool) -> tuple[dict[str, np.ndarray], int]:
    from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud

    pc = PointCloud.FromString(data)
    stride = int(pc.point_stride)
    if stride <= 0 or not pc.fields:
        raise ValueError(f"PointCloud with point_stride {stride} and {len(pc.fields)} fields")
    names, formats, offsets = [], [], []
    for f in pc.fields:
        if f.type not in _PEF_DTYPES:
            raise ValueError(f"PointCloud field {f.name!r} has unknown numeric type {f.type}")
        dt = np.dtype(_PEF_DTYPES[f.type])
        if f.offset + dt.itemsize > stride or not f.name or f.name in names:
            raise ValueError(f"PointCloud field {f.name!r} (offset {f.offset}) does not fit the stride {stride}")
        names.append(f.name)
        formats.append(dt)
        offsets.append(f.offset)
    if len(pc.data) % stride:
        raise ValueError(f"PointCloud data of {len(pc.data)} bytes is not a multiple of the stride {stride}")
    rec = np.frombuffer(pc.data, np.dtype({"names": names, "formats": formats, "offsets": offsets,
                                           "itemsize": stride}))
    fields = {n: np.ascontiguousarray(rec[n]) for n in names if not (drop_z and n == "z")}
    t_ns = pc.timestamp.seconds * 1_000_000_000 + pc.timestamp.nanos
    return fields, t_ns


def _decode_bonds(data: bytes) -> np.ndarray | None:
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    su = SceneUpdate.FromString(data)
    for ent in su.entities:
        if ent.id == "bonds" and ent.lines:
            idx = np.asarray(ent.lines[0].indices, dtype=np.int64)
            if idx.size % 2:
                raise ValueError("bond line list with an odd number of indices")
            return idx.astype(np.int32).reshape(-1, 2)
    return None


_MCAP_OPCODES = frozenset(range(0x01, 0x10))   # Header .. DataEnd
_CHUNK_MIN_BODY = 40     # a chunk's fixed fields: 3 x u64 times/size, u32 CRC, two lengths


class _LostChunk:
    """Yielded by :func:`_mcap_records` where a damaged stretch of the file was skipped."""


def _mcap_parse(buf: bytes):
    """One top-level MCAP record (header included) parsed by the ``mcap`` library; chunks are
    returned whole."""
    import io

    from mcap.stream_reader import StreamReader

    return next(StreamReader(io.BytesIO(buf), skip_magic=True, emit_chunks=True).records)


def _mcap_chunk_records(buf: bytes):
    """The records of the chunk record ``buf``, its CRC checked (raises when it fails)."""
    from mcap.records import Chunk
    from mcap.stream_reader import breakup_chunk

    chunk = _mcap_parse(buf)
    if not isinstance(chunk, Chunk):
        raise ValueError("not a chunk")
    return chunk, breakup_chunk(chunk, validate_crc=True)


def _mcap_next_chunk(mm, start: int, size: int) -> int | None:
    """Offset of the first chunk at or after ``start`` that parses and passes its CRC (a
    resynchronisation point after damaged framing), or None."""
    c = start
    while True:
        c = mm.find(b"\x06", c, size - 9)
        if c < 0:
            return None
        length = struct.unpack_from("<Q", mm, c + 1)[0]
        if _CHUNK_MIN_BODY <= length <= size - c - 9:
            try:
                chunk, _ = _mcap_chunk_records(mm[c:c + 9 + length])
                if chunk.uncompressed_crc != 0:
                    return c
            except KeyboardInterrupt:
                raise
            except Exception:         # noqa: BLE001 -- not a chunk: keep looking
                pass
        c += 1


def _mcap_summary(fh):
    """The file's summary section (chunk index, repeated schemas and channels, statistics) when
    the footer and summary read, else None (a cut file has none)."""
    from mcap.reader import make_reader

    try:
        return make_reader(fh).get_summary()
    except KeyboardInterrupt:
        raise
    except Exception:                     # noqa: BLE001 -- no usable summary
        return None


_DATA_END = bytes([0x0F]) + (4).to_bytes(8, "little")    # a DataEnd record's opcode and length


def _mcap_records(rec: "Recording", fh, size: int) -> Iterator[Any]:
    """The MCAP records of the file in order, chunks broken up into their records with their CRCs
    checked.  Damage does not end the reading: a chunk that fails its CRC or does not decode is
    skipped and reading goes on at the record after it; where the record framing itself is
    damaged (an opcode or a length, also one that turns a chunk into another valid record, which
    the summary's chunk index shows when the file has one), at the next chunk that passes its
    CRC or that the index names.  Each skipped stretch is listed in ``rec.damaged_chunks`` (byte
    offset where it starts, its length, the steps it held when its header or the index says) and
    marked by a :class:`_LostChunk` in the stream; ``rec.record_offset`` is the offset of the
    record being yielded.  Sets ``rec.complete`` at the data end, ``rec.summary_damaged`` when
    the summary after it does not read to the footer; a file that ends inside a record (a torn
    tail) just ends."""
    import mmap

    from mcap.records import Chunk, DataEnd, Footer

    if size < len(MCAP_MAGIC):
        rec.read_error = EOFError("file shorter than the MCAP magic")
        return
    try:
        mm = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
    except (OSError, ValueError) as e:
        raise UserError(f"cannot map the file for reading ({e})", file=str(rec.path)) from None
    rec.mcap_summary = summ = _mcap_summary(fh)
    # chunk offset -> (record length, first and last log time)
    index = {} if summ is None else {
        int(ci.chunk_start_offset): (int(ci.chunk_length), int(ci.message_start_time),
                                     int(ci.message_end_time)) for ci in summ.chunk_indexes}
    starts = sorted(index)

    def resync(after: int) -> int | None:
        """Where reading goes on after damage at ``after``: the next chunk that passes its CRC
        or that the index names, else (when the file has an intact summary) the data end."""
        cands = [c for c in (_mcap_next_chunk(mm, after + 1, size),
                             next((o for o in starts if o > after), None)) if c is not None]
        if cands:
            return min(cands)
        if index:
            k = mm.find(_DATA_END, after + 1)
            return k if k >= 0 else None
        return None

    def lose(at: int, nxt: int, steps=None):
        if steps is None and at in index:
            steps = index[at][1:]
        rec.damaged_chunks.append({"offset": at, "bytes": nxt - at, "steps": steps})

    try:
        if mm[:len(MCAP_MAGIC)] != MCAP_MAGIC:
            rec.read_error = ValueError("no MCAP magic at the start")
            return
        pos = len(MCAP_MAGIC)
        in_summary = False
        while pos < size:
            if pos + 9 > size:
                rec.read_error = EOFError(f"the file ends inside a record header at byte {pos}")
                break                                  # torn tail
            opcode, length = struct.unpack_from("<BQ", mm, pos)
            end = pos + 9 + length
            framing_ok = (opcode in _MCAP_OPCODES and end <= size
                          and (pos not in index or (opcode == 0x06 and end - pos == index[pos][0]))
                          and (opcode != 0x0F or length == 4)
                          and (opcode != 0x02 or (in_summary and length == 20)))
            if not framing_ok:
                if in_summary:
                    break
                nxt = resync(pos)
                if nxt is None:
                    if opcode not in _MCAP_OPCODES:    # not a torn tail: damage near the end
                        rec.damaged_at = pos
                        rec.read_error = ValueError(f"invalid MCAP opcode {opcode:#x} at byte {pos}")
                    else:                              # torn tail
                        rec.read_error = EOFError(f"the file ends inside the record at byte {pos}")
                    break
                lose(pos, nxt)
                yield _LostChunk()
                pos = nxt
                continue
            buf = mm[pos:end]
            try:
                if opcode == 0x06:
                    _, records = _mcap_chunk_records(buf)
                else:
                    records = [_mcap_parse(buf)]
            except KeyboardInterrupt:
                raise
            except Exception:   # noqa: BLE001 -- a damaged record: skip it, go on after it
                if in_summary:
                    break
                steps = None
                if opcode == 0x06 and pos not in index:
                    try:
                        ch = _mcap_parse(buf)
                        steps = (int(ch.message_start_time), int(ch.message_end_time))
                    except Exception:   # noqa: BLE001 -- its header is damaged too
                        pass
                lose(pos, end, steps)
                yield _LostChunk()
                pos = end
                continue
            rec.record_offset = pos
            pos = end
            for r in records:
                if isinstance(r, DataEnd):
                    rec.complete = True       # all data is here; the summary section follows
                    in_summary = True
                elif isinstance(r, Footer):
                    if mm[pos:pos + len(MCAP_MAGIC)] != MCAP_MAGIC:
                        rec.summary_damaged = True     # the closing magic is cut or damaged
                    return
                elif not isinstance(r, Chunk):
                    yield r
        if in_summary:
            rec.summary_damaged = True    # the data is complete; only the index is damaged
        elif rec.read_error is None:
            rec.read_error = EOFError(f"the file ends at byte {size} before its data end")
    finally:
        mm.close()


def _mcap_frames(rec: Recording) -> Iterator[dict]:
    from google.protobuf.message import DecodeError
    from mcap.records import Channel, Message, Metadata, Schema, Statistics

    size = rec.path.stat().st_size
    schemas: dict[int, Any] = {}
    channels: dict[int, Any] = {}
    rec.channels, rec.metadata = {}, {}
    rec.truncated, rec.complete, rec.summary_damaged = False, False, False
    rec.damaged_at = None
    rec.damaged_chunks, rec.damaged_frames, rec.read_error = [], [], None
    ours = False
    elements_ch: int | None = None
    pending_scalars: dict[int, dict] = {}
    latest_scalars: dict | None = None
    bonds: np.ndarray | None = None
    index = 0
    seen: set[int] = set()                 # sequence numbers of the frames read
    recorded_frames: int | None = None     # from the summary's statistics, when it is intact

    with open(rec.path, "rb") as fh:
        for r in _mcap_records(rec, fh, size):
            if isinstance(r, _LostChunk):
                # a chunk that fails its checksum was skipped: the bonds last read may have
                # changed in it, so frames show none until the next bond message
                bonds = None
                continue
            if isinstance(r, Schema):
                schemas[r.id] = r
            elif isinstance(r, Channel):
                channels[r.id] = r
                sch = schemas.get(r.schema_id)
                rec.channels.setdefault(r.topic, {"schema": sch.name if sch else "", "count": 0,
                                                  "encoding": r.message_encoding})
            elif isinstance(r, Metadata):
                if r.name == "mcaframe":
                    rec.metadata = dict(r.metadata)
                    ours = rec.metadata.get("format", "").startswith("mcaframe")
                    _check_metadata(rec)
            elif isinstance(r, Statistics):
                el = next((c for c, ch in channels.items() if ch.topic == "/elements"), None)
                if el is not None and el in r.channel_message_counts:
                    recorded_frames = int(r.channel_message_counts[el])
            elif isinstance(r, Message):
                ch = channels.get(r.channel_id)
                if ch is None and rec.damaged_chunks:
                    # its channel was defined in a skipped chunk: the summary repeats it
                    summ = rec.mcap_summary
                    sch_ch = summ.channels.get(r.channel_id) if summ is not None else None
                    if sch_ch is not None:
                        ch = channels[r.channel_id] = sch_ch
                        sch = summ.schemas.get(sch_ch.schema_id)
                        if sch is not None:
                            schemas.setdefault(sch.id, sch)
                        rec.channels.setdefault(ch.topic, {"schema": sch.name if sch else "",
                                                           "count": 0,
                                                           "encoding": ch.message_encoding})
                    else:
                        continue          # lost with its chunk's frames (reported)
                if ch is None:
                    # no channel of that id anywhere: a damaged record that still parsed
                    at = rec.record_offset
                    rec.damaged_chunks.append({"offset": at, "bytes": 0, "steps": None})
                    continue
                sch = schemas.get(ch.schema_id)
                sname = sch.name if sch else ""
                rec.channels[ch.topic]["count"] += 1
                frame = None
                try:
                    if sname == "foxglove.PointCloud" and ch.message_encoding == "protobuf":
                        if elements_ch is None and (ch.topic == "/elements" or not ours):
                            elements_ch = ch.id
                        if ch.id != elements_ch:
                            continue
                        fields, t_ns = _decode_pointcloud(r.data, drop_z=ours)
                        if ours:
                            s = pending_scalars.pop(r.sequence, None)
                            pending_scalars.clear()
                        else:
                            s = latest_scalars
                        if s is not None:
                            step, time, event = s["step"], s["time"], s["event"]
                            scalars = s["scalars"]
                        else:
                            step, time, event, scalars = r.log_time, t_ns * 1e-9, "cadence", {}
                        frame = _frame(index, step, time, event, fields, scalars, bonds)
                        seen.add(int(r.sequence))
                    elif ch.topic == "/scalars" and ch.message_encoding == "json":
                        obj = json.loads(r.data)
                        if not isinstance(obj, dict):
                            raise ValueError("scalars message is not a JSON object")
                        s = {"step": int(obj.get("step", r.log_time)),
                             "time": float(obj["time"]) if obj.get("time") is not None else math.nan,
                             "event": str(obj.get("event", "cadence")),
                             "scalars": {k: (None if v is None else float(v)) for k, v in obj.items()
                                         if k not in ("step", "time", "event")}}
                        pending_scalars[r.sequence] = s
                        latest_scalars = s
                    elif ch.topic == "/bonds" and sname == "foxglove.SceneUpdate":
                        b = _decode_bonds(r.data)
                        if b is not None:
                            bonds = b
                except (DecodeError, ValueError, TypeError, KeyError, OverflowError) as e:
                    raise UserError(f"malformed message on {ch.topic} at log time {r.log_time} "
                                    f"({type(e).__name__}: {e})", file=str(rec.path)) from None
                if frame is not None:
                    yield frame
                    index += 1

    if not rec.complete:
        rec.truncated = True
    if ours:
        # frame numbers (the messages' sequence) that no intact record holds; frames missing
        # with no damaged record found mean damage that still parsed (reported, unlocated)
        top = recorded_frames if recorded_frames is not None else (max(seen) + 1 if seen else 0)
        rec.damaged_frames = sorted(set(range(top)) - seen)
        if rec.damaged_frames and not rec.damaged_chunks:
            rec.damaged_chunks.append({"offset": None, "bytes": 0, "steps": None})
    rec.frames_counted = ours
    error = rec.read_error
    if elements_ch is None and not ours:
        if error is not None and not channels:
            raise UserError(f"damaged MCAP file, no record could be read ({type(error).__name__}: "
                            f"{error})", file=str(rec.path))
        raise UserError("MCAP file without a foxglove.PointCloud channel: not a recording that "
                        "mcaframe can replay", file=str(rec.path),
                        value=sorted(rec.channels) or None)


# --------------------------------------------------------------------------------------------
# RRD
# --------------------------------------------------------------------------------------------
def _salvage_rrd(path: pathlib.Path, out: pathlib.Path) -> int:
    """Copy the complete messages of a torn .rrd (header + {kind u64, len u64, payload}*) to
    ``out``; returns the number of messages kept."""
    data = path.read_bytes()
    if len(data) < 12:
        raise ValueError("shorter than the RRD stream header")
    off, n = 12, 0
    while off + 16 <= len(data):
        kind, length = struct.unpack_from("<QQ", data, off)
        if kind == 0 or off + 16 + length > len(data):
            break
        off += 16 + length
        n += 1
    out.write_bytes(data[:off])
    return n


_RRD_KINDS = (1, 2, 3)     # SetStoreInfo, ArrowMsg, BlueprintActivationCommand; 0 ends the stream
_RRD_TRAILER = 64          # bytes after the end-of-stream message's payload (Rerun writes 32)


def _rrd_framing(data: bytes):
    """Walk the message framing of an .rrd (12-byte header, then {kind u64, len u64, payload}*,
    a kind-0 message ends the stream) without trusting it: returns (messages as (offset, kind,
    length), damaged stretches as (offset, bytes), ended).  A header whose kind or length is
    damaged is skipped to the next offset where two headers chain (or the end marker follows);
    a last message cut short with nothing readable after it is a torn tail (``ended`` False),
    not damage."""
    n = len(data)

    def is_end(p, length) -> bool:
        """An end-of-stream message: its payload (the footer) reaches to the end of the file,
        but for a short trailer."""
        return p + 16 + length <= n and n - (p + 16 + length) <= _RRD_TRAILER

    def head(p):
        if p + 16 > n:
            return None
        return struct.unpack_from("<QQ", data, p)

    def chains(p, hops=2) -> bool:
        """A valid header at p whose successor is valid too (or the end of the data)."""
        for _ in range(hops):
            if p == n:
                return True
            h = head(p)
            if h is None:
                return False
            k, length = h
            if k == 0:
                return is_end(p, length)
            if k not in _RRD_KINDS or p + 16 + length > n:
                return False
            p += 16 + length
        return True

    def resync(p):
        """The next offset >= p where a chain of headers starts, or None."""
        pats = [struct.pack("<Q", k) for k in (0,) + _RRD_KINDS]
        while True:
            cands = [q for q in (data.find(pt, p) for pt in pats) if q >= 0]
            if not cands:
                return None
            q = min(cands)
            if chains(q):
                return q
            p = q + 1

    def skip_ok(p) -> bool:
        """The header at p has a damaged kind but a length that lands on a valid header."""
        h = head(p)
        return h is not None and h[1] > 0 and chains(p + 16 + h[1], 1)

    msgs, damaged = [], []
    off = 12
    ended = False
    while off + 16 <= n:
        k, length = head(off)
        nxt = off + 16 + length
        if k == 0 and is_end(off, length):
            ended = True
            break
        if k in _RRD_KINDS and nxt <= n:
            if chains(nxt, 1) or skip_ok(nxt):
                msgs.append((off, k, length))
                off = nxt
                continue
            q = resync(off + 16)
            if q is None or nxt <= q:
                # this header is plausible and the one after it is damaged (or torn): keep this
                # message (its payload is checked when it is decoded)
                msgs.append((off, k, length))
                if q is not None and nxt < q:
                    damaged.append((nxt, q - nxt))
                off = nxt if q is None else q
            else:
                damaged.append((off, q - off))           # this length overshoots a valid header
                off = q
            continue
        if k not in _RRD_KINDS and 0 < length and nxt <= n and chains(nxt, 1):
            damaged.append((off, 16 + length))          # damaged kind, intact length
            off = nxt
            continue
        q = resync(off + 1)
        if q is None:
            if not (k in _RRD_KINDS and nxt > n):
                damaged.append((off, n - off))
            break                                        # else: a torn last message
        damaged.append((off, q - off))
        off = q
    return msgs, damaged, ended


def _rrd_stream(p):
    import rerun.chunk as rc
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        chunks = list(rc.RrdReader(str(p)).stream())
    no_footer = any("footer" in str(w.message).lower() for w in caught)
    return chunks, no_footer


def _reraise_interrupt(e: BaseException) -> None:
    """Let Ctrl-C and exit through; anything else a decoder raises on damaged bytes is a damaged
    message."""
    if isinstance(e, (KeyboardInterrupt, SystemExit, GeneratorExit, MemoryError)):
        raise e


class _RrdChunk:
    """What the frame reader takes from a Rerun chunk (``rerun.chunk`` gives the same)."""

    __slots__ = ("entity_path", "is_static", "_rb")

    def __init__(self, entity_path: str, is_static: bool, rb):
        self.entity_path, self.is_static, self._rb = entity_path, is_static, rb

    def to_record_batch(self):
        return self._rb


def _pb_fields(b: bytes) -> dict:
    """The top-level fields of a protobuf message (field number -> int or bytes); strict: any
    inconsistency raises ValueError."""
    def varint(i):
        r = sh = 0
        while True:
            if i >= len(b) or sh > 63:
                raise ValueError("bad varint")
            c = b[i]
            i += 1
            r |= (c & 0x7F) << sh
            sh += 7
            if not c & 0x80:
                return r, i
    out, i = {}, 0
    while i < len(b):
        key, i = varint(i)
        f, wt = key >> 3, key & 7
        if wt == 0:
            v, i = varint(i)
        elif wt == 2:
            n, i = varint(i)
            if i + n > len(b):
                raise ValueError("field runs past the message")
            v, i = b[i:i + n], i + n
        elif wt in (1, 5):
            n = 8 if wt == 1 else 4
            if i + n > len(b):
                raise ValueError("field runs past the message")
            v, i = b[i:i + n], i + n
        else:
            raise ValueError(f"wire type {wt}")
        out[f] = v
    return out


def _rrd_arrow_msg(payload: bytes) -> _RrdChunk:
    """Decode one ArrowMsg (protobuf: 2 compression, 3 uncompressed size, 4 encoding, 5 Arrow IPC
    payload) with pyarrow, fully validated: damaged bytes raise here, in Python, instead of
    reaching Rerun's decoder (which can abort the process on them)."""
    import lz4.block
    import pyarrow as pa

    fs = _pb_fields(payload)
    body, comp, size, enc = fs.get(5), fs.get(2, 1), fs.get(3), fs.get(4, 1)
    if not isinstance(body, bytes) or enc != 1:
        raise ValueError("not an Arrow IPC message")
    if comp == 2:
        if not isinstance(size, int) or size > 64 * len(body) + 4096:
            raise ValueError("implausible uncompressed size")
        raw = lz4.block.decompress(body, uncompressed_size=size)
        if len(raw) != size:
            raise ValueError("uncompressed size differs")
    elif comp == 1:
        raw = body
    else:
        raise ValueError(f"unknown compression {comp}")
    batches = list(pa.ipc.open_stream(raw))
    if not batches:
        raise ValueError("no record batch")
    rb = (batches[0] if len(batches) == 1
          else pa.Table.from_batches(batches).combine_chunks().to_batches()[0])
    rb.validate(full=True)            # offsets, lengths, UTF-8 of the strings
    names = rb.schema.names           # (field names must decode too)
    meta = rb.schema.metadata or {}
    path = meta.get(b"rerun:entity_path")
    if path is None or not names:
        raise ValueError("no entity path")
    static = not any((f.metadata or {}).get(b"rerun:kind") == b"index" for f in rb.schema)
    return _RrdChunk(path.decode("utf-8"), static, rb)


def _rrd_chunks_legacy(rec: Recording):
    """Older RRD encodings: Rerun's own reader (a torn tail is cut at the last whole message)."""
    try:
        chunks, no_footer = _rrd_stream(rec.path)
        return chunks, not no_footer
    except (RuntimeError, ValueError, OSError) as first:
        with tempfile.TemporaryDirectory() as tmp:
            fixed = pathlib.Path(tmp) / "salvaged.rrd"
            try:
                kept = _salvage_rrd(rec.path, fixed)
                if kept == 0:
                    raise ValueError("no complete message")
                chunks, _ = _rrd_stream(fixed)
            except (RuntimeError, ValueError, OSError) as e:
                raise UserError(f"damaged Rerun file, cannot read it ({first}; salvage: {e})",
                                file=str(rec.path)) from None
        return chunks, False


def _rrd_chunks(rec: Recording):
    """(chunks, complete): the chunk of every intact message, in file order.  Each message is
    framed and decoded on its own, so damage loses only the messages it hits; the damaged
    stretches go to :attr:`Recording.damaged_chunks`.  A torn tail makes ``complete`` False."""
    rec.damaged_chunks = []
    try:
        import lz4.block  # noqa: F401
    except ImportError:
        return _rrd_chunks_legacy(rec)
    with open(rec.path, "rb") as fh:
        magic = fh.read(4)
        if os.fstat(fh.fileno()).st_size < 12 or (magic != b"RRF2"
                                                  and not _rrd_magic_flipped(rec.path)):
            return _rrd_chunks_legacy(rec)
        with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as data:
            msgs, damaged, ended = _rrd_framing(data)
            if magic != b"RRF2":
                damaged.append((0, 4))     # a flipped bit in the magic: the messages are fine
            chunks = []
            for off, kind, length in msgs:
                if kind != 2:
                    continue               # store info and blueprint commands: not needed
                try:
                    chunks.append(_rrd_arrow_msg(data[off + 16:off + 16 + length]))
                except BaseException as e:  # noqa: BLE001 -- anything the bytes make the decoders raise
                    _reraise_interrupt(e)
                    damaged.append((off, 16 + length))
    if not chunks and not damaged and msgs:
        return _rrd_chunks_legacy(rec)     # an encoding this reader does not know
    rec.damaged_chunks = [{"offset": o, "bytes": nb, "steps": None} for o, nb in sorted(damaged)]
    return chunks, ended


def _rrd_frames(rec: Recording) -> Iterator[dict]:
    import pyarrow as pa

    chunks, complete = _rrd_chunks(rec)
    rec.complete, rec.truncated = complete and not rec.damaged_chunks, not complete
    rec.damaged_frames = []
    rec.channels, rec.metadata = {}, {}
    rows = []        # (row id bytes, kind, record batch, row)
    total_frames = None   # frames written (property at close), when it is intact
    for ch in chunks:
        path = ch.entity_path
        rb = ch.to_record_batch()
        names = rb.schema.names
        info = rec.channels.setdefault(path, {"schema": "", "count": 0})
        comps = sorted({n.split(":")[0] for n in names if ":" in n and not n.startswith("rerun.")})
        if comps:
            info["schema"] = ",".join(sorted(set(info["schema"].split(",")) - {""} | set(comps)))
        info["count"] += rb.num_rows
        if path == "/__properties/mcaframe":
            row = rb.to_pylist()[0]
            rec.metadata = {k: (v[0] if isinstance(v, list) and v else v) for k, v in row.items()
                            if not k.startswith("rerun.")}
            _check_metadata(rec)
            continue
        if path == "/__properties/mcaframe_end":
            try:
                total_frames = int(rb.to_pylist()[0]["frames"][0])
            except (KeyError, IndexError, TypeError, ValueError):
                pass
            continue
        if ch.is_static:
            continue
        if path not in ("/elements", "/bonds"):
            continue
        ids = rb.column(0).to_pylist()
        kind = "e" if path == "/elements" else "b"
        for i, rid in enumerate(ids):
            rows.append((rid, kind, rb, i))
    if not any(k == "e" for _, k, _, _ in rows) and not rec.metadata.get("format", "").startswith("mcaframe"):
        raise UserError("Rerun file without an 'elements' entity: not a recording mcaframe can replay",
                        file=str(rec.path), value=sorted(rec.channels) or None)
    rows.sort(key=lambda t: t[0])       # row ids (TUIDs) sort in logging order
    from mcaframe.recorders.base import ELEMENT_FIELDS, NON_POSITION_FIELDS as crc_names, frame_crc
    from mcaframe.recorders.base import bonds_crc
    order = {k: i for i, k in enumerate(ELEMENT_FIELDS)}
    recorded = 0     # frames in the file, damaged ones included

    def cell(rb, name, i):
        if name not in rb.schema.names:
            return None
        v = rb.column(name)[i]
        if not v.is_valid:
            return None
        vals = getattr(v, "values", None)
        if vals is None:     # a column whose type a damaged byte changed (e.g. to a duration)
            raise TypeError(f"column {name!r} has the type {v.type}, not a list")
        return vals

    bonds = None
    index = 0
    numbers: set[int] = set()     # recorded frame numbers seen (column "frame", when written)
    numbered = False
    bonds_from = None             # frame number of the last bond row (column "frame")
    for _rid, kind, rb, i in rows:
        crc = None
        number = None
        try:
            if kind == "b":
                bi, bj = cell(rb, "bond_i", i), cell(rb, "bond_j", i)
                if bi is not None and bj is not None:
                    bonds = np.stack([bi.to_numpy(zero_copy_only=False),
                                      bj.to_numpy(zero_copy_only=False)], axis=1).astype(np.int32)
                    bfno = cell(rb, "frame", i)
                    bonds_from = (int(bfno[0].as_py()) if bfno is not None and len(bfno)
                                  and bfno[0].is_valid else None)
                    bcrc = cell(rb, "bonds_crc", i)
                    if bcrc is not None and len(bcrc) and bonds_crc(bonds) != bcrc[0].as_py():
                        # a bond list that decodes to other pairs: never paired with a frame
                        bonds, bonds_from = None, None
                        rec.damaged_chunks.append({"offset": None, "bytes": 0, "steps": None})
                        rec.complete = False
                continue
            pos = cell(rb, "Points2D:positions", i)
            if pos is None:
                continue
            xy = pos.flatten().to_numpy(zero_copy_only=False).astype(np.float32, copy=False).reshape(-1, 2)
            fields = {"x": np.ascontiguousarray(xy[:, 0]), "y": np.ascontiguousarray(xy[:, 1])}
            for name in rb.schema.names:
                if ":" in name or name in ("step", "sim_time", "time_s", "event", "scalars_json") \
                        or name.startswith("rerun."):
                    continue
                v = cell(rb, name, i)
                if v is not None and pa.types.is_floating(v.type) and len(v) == len(xy):
                    fields[name] = v.to_numpy(zero_copy_only=False).copy()
            fields = dict(sorted(fields.items(), key=lambda kv: order.get(kv[0], len(order))))
            step = rb.column("step")[i].as_py() if "step" in rb.schema.names else index
            t = cell(rb, "time_s", i)
            if t is not None and len(t):
                time = float(t[0].as_py())
            elif "sim_time" in rb.schema.names and rb.column("sim_time")[i].is_valid:
                time = rb.column("sim_time")[i].cast(pa.int64()).as_py() * 1e-9
            else:
                time = math.nan
            ev = cell(rb, "event", i)
            event = ev[0].as_py() if ev is not None and len(ev) else "cadence"
            sj = cell(rb, "scalars_json", i)
            sj_text = sj[0].as_py() if sj is not None and len(sj) else None
            recorded += 1
            fno = cell(rb, "frame", i)
            number = recorded - 1
            if fno is not None and len(fno) and fno[0].is_valid:
                number = int(fno[0].as_py())
                numbered = True
            crc = cell(rb, "crc32", i)
            if crc is not None and len(crc):
                # (recordings from before the checksum have no such column: not checked)
                ok = (sj_text is not None and all(k in fields for k in crc_names)
                      and frame_crc(xy, fields, crc_names, time, event, sj_text) == crc[0].as_py())
                if not ok:
                    rec.damaged_frames.append(number)
                    rec.complete = False
                    continue
            scalars = {}
            if sj_text is not None:
                obj = json.loads(sj_text)
                scalars = {k: (None if v is None else float(v)) for k, v in obj.items()
                           if k not in ("step", "time", "event")}
        except (ValueError, TypeError, KeyError, AttributeError, pa.ArrowException) as e:
            if kind == "e" and (crc is not None or "crc32" in rb.schema.names):
                # a frame with a checksum that does not even decode is a damaged frame
                if number is None:          # it failed before it was counted
                    recorded += 1
                    number = recorded - 1
                rec.damaged_frames.append(number)
                rec.complete = False
                continue
            if kind == "b" and "bonds_crc" in rb.schema.names:
                # a checksummed bond list that does not decode: no frame is paired with it
                bonds, bonds_from = None, None
                rec.damaged_chunks.append({"offset": None, "bytes": 0, "steps": None})
                rec.complete = False
                continue
            raise UserError(f"malformed Rerun row ({type(e).__name__}: {e})", file=str(rec.path)) from None
        # the bond network of this frame: the last one logged, when the frame says it is that one
        # (column bonds_frame); after damage without that column it cannot be confirmed
        bf_bad = False
        try:
            bf = cell(rb, "bonds_frame", i)
        except TypeError:                   # a damaged column: the bonds cannot be confirmed
            bf, bf_bad = None, True
            rec.complete = False
        if bf_bad:
            frame_bonds = None              # the frame names its bonds, but not readably
        elif bf is not None and len(bf) and bf[0].is_valid:
            frame_bonds = bonds if bonds_from == int(bf[0].as_py()) else None
        else:
            frame_bonds = None if rec.damaged_chunks else bonds
        numbers.add(number)
        yield _frame(index, step, time, event, fields, scalars, frame_bonds)
        index += 1
    # frames lost: the gaps in the recorded frame numbers (up to the count written at close),
    # with a damaged message, a failed checksum, or damage that still decoded (e.g. a changed
    # entity name) -- never a silent loss
    if numbered or total_frames:
        top = max(numbers | set(rec.damaged_frames) | {(total_frames or 0) - 1} | {-1})
        failed = set(rec.damaged_frames)
        rec.damaged_frames = sorted(set(range(top + 1)) - numbers)
        if set(rec.damaged_frames) - failed and not rec.damaged_chunks:
            rec.damaged_chunks.append({"offset": None, "bytes": 0, "steps": None})
        if rec.damaged_frames:
            rec.complete = False
    elif rec.damaged_chunks:
        rec.frames_counted = False


# --------------------------------------------------------------------------------------------
# frames -> snapshots, conversion
# --------------------------------------------------------------------------------------------
def snapshot_from_frame(frame: dict, bonds: np.ndarray | None = None):
    """A :class:`~mcaframe.snapshot.Snapshot` holding what a frame recorded: element fields
    ``x``, ``v``, ``theta``, ``omega``, ``radius``, ``eps_p``, ``seq``, ``sm`` (float64 from the
    float32 values), ``body`` (int32), ``fragment`` (int8) and the bonded pairs as ``pairs`` with
    ``state = BONDED``.  Fields a recording lacks are absent (not invented)."""
    from mcaframe.snapshot import BONDED, Snapshot

    f = frame["fields"]
    n = len(f["x"])
    el: dict[str, np.ndarray] = {"x": np.stack([f["x"], f["y"]], axis=1).astype(np.float64)}
    if "vx" in f and "vy" in f:
        el["v"] = np.stack([f["vx"], f["vy"]], axis=1).astype(np.float64)
    for k in ("theta", "omega", "radius", "eps_p", "seq", "sm"):
        if k in f:
            el[k] = f[k].astype(np.float64)
    if "body" in f:
        el["body"] = f["body"].astype(np.int32)
    if "fragment" in f:
        el["fragment"] = f["fragment"].astype(np.int8)
    b = frame.get("bonds") if bonds is None else bonds
    b = np.zeros((0, 2), np.int32) if b is None else np.asarray(b, np.int32)
    pairs = {"pi": b[:, 0].copy(), "pj": b[:, 1].copy(), "state": np.full(len(b), BONDED, np.int8)}
    scalars = {k: (math.nan if v is None else v) for k, v in frame.get("scalars", {}).items()}
    del n
    return Snapshot(step=frame["step"], time=frame["time"], elements=el, pairs=pairs,
                    scalars=scalars, event=frame.get("event", "cadence"))


def convert(src, dst, *, color_by: str = "eps_p") -> Recording:
    """Convert an MCAP recording to Rerun (``dst`` ending in ``.rrd``: all frames, bonds and
    scalars) or rewrite it as a complete, indexed MCAP (``dst`` ending in ``.mcap``; recovers a
    truncated file).  Returns the source :class:`Recording` (its ``notice`` tells of truncation)."""
    from mcaframe.recorders.base import ELEMENT_FIELDS
    from mcaframe.recorders.mcap_recorder import McapRecorder
    from mcaframe.recorders.rerun_recorder import RerunRecorder

    src, dst = pathlib.Path(src), pathlib.Path(dst)
    rec = open_recording(src)
    if rec.format != "mcap":
        raise UserError("convert reads an MCAP recording", file=str(src), value=rec.format,
                        allowed="an .mcap file")
    if dst.suffix not in (".rrd", ".mcap"):
        raise UserError("convert writes a Rerun (.rrd) or a complete MCAP (.mcap) recording",
                        file=str(dst), allowed="a path ending in .rrd or .mcap")
    if dst.exists() and dst.resolve() == src.resolve():
        raise UserError("output would overwrite the input", file=str(dst))
    if color_by not in ELEMENT_FIELDS:
        raise UserError("unknown colour field", key="--color-by", value=color_by,
                        allowed=", ".join(ELEMENT_FIELDS))
    writer = None
    try:
        for frame in rec.frames():
            if writer is None:
                missing = [k for k in ELEMENT_FIELDS if k not in frame["fields"]]
                if missing:
                    raise UserError("the MCAP file lacks element fields mcaframe records, cannot "
                                    "convert it", file=str(src), value=missing)
                info = rec.run_info
                run_info = {k: info[k] for k in ("recipe", "versions", "thickness", "density", "dt")
                            if k in info}
                run_info["converted_from"] = src.name
                if dst.suffix == ".rrd":
                    writer = RerunRecorder(dst, {"color_by": color_by, "flush_seconds": 5.0}, run_info)
                else:
                    writer = McapRecorder(dst, {"flush_seconds": 5.0}, run_info)
            writer.write(snapshot_from_frame(frame))
    finally:
        if writer is not None:
            writer.close()
    if writer is None:
        raise UserError("the MCAP file has no readable frame, nothing to convert", file=str(src))
    return rec


# --------------------------------------------------------------------------------------------
# rendering
# --------------------------------------------------------------------------------------------
class _Renderer:
    def __init__(self, field: str, vmin: float, vmax: float, bbox, *, bonds: bool = True,
                 size_px: int = 800, dpi: int = 100):
        self.field, self.vmin, self.vmax, self.bbox = field, vmin, vmax, bbox
        self.draw_bonds = bonds
        self.size_px, self.dpi = size_px, dpi

    def render(self, frame: dict) -> np.ndarray:
        """RGB uint8 image (H, W, 3) of one frame."""
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import EllipseCollection, LineCollection
        from matplotlib.figure import Figure

        f = frame["fields"]
        x, y = f["x"].astype(np.float64), f["y"].astype(np.float64)
        r = f["radius"].astype(np.float64) if "radius" in f else np.full(len(x), self._default_r(x, y))
        c = f[self.field].astype(np.float64)
        (x0, x1), (y0, y1) = self.bbox
        # figure shaped after the data: axes w x h inches plus margins and the colour bar
        aspect = min(max((x1 - x0) / max(y1 - y0, 1e-300), 0.25), 6.0)
        w_in = self.size_px / self.dpi
        h_in = w_in / aspect
        left, right, bottom, top = 0.9, 1.3, 0.55, 0.45
        fig_w, fig_h = w_in + left + right, h_in + bottom + top
        fig_w, fig_h = (round(fig_w * self.dpi / 2) * 2 / self.dpi, round(fig_h * self.dpi / 2) * 2 / self.dpi)
        fig = Figure(figsize=(fig_w, fig_h), dpi=self.dpi)
        FigureCanvasAgg(fig)
        ax = fig.add_axes((left / fig_w, bottom / fig_h, w_in / fig_w, h_in / fig_h))
        cax = fig.add_axes(((left + w_in + 0.15) / fig_w, bottom / fig_h, 0.18 / fig_w, h_in / fig_h))
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        b = frame.get("bonds")
        if self.draw_bonds and b is not None and len(b):
            ok = (b[:, 0] < len(x)) & (b[:, 1] < len(x)) & (b.min(axis=1) >= 0)
            b = b[ok]
            segs = np.stack([np.stack([x[b[:, 0]], y[b[:, 0]]], 1), np.stack([x[b[:, 1]], y[b[:, 1]]], 1)], 1)
            ax.add_collection(LineCollection(segs, colors="0.55", linewidths=0.3, zorder=1))
        ec = EllipseCollection(2 * r, 2 * r, np.zeros_like(r), units="xy", offsets=np.stack([x, y], 1),
                               offset_transform=ax.transData, cmap="viridis", zorder=2)
        ec.set_array(c)
        ec.set_clim(self.vmin, self.vmax)
        ax.add_collection(ec)
        fig.colorbar(ec, cax=cax, label=self.field)
        ax.set_title(f"frame {frame['index']}   step {frame['step']}   t = {frame['time']:.4g} s",
                     fontsize=10)
        fig.canvas.draw()
        img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
        return img

    @staticmethod
    def _default_r(x, y):
        span = max(float(np.ptp(x)) if len(x) else 1.0, float(np.ptp(y)) if len(y) else 1.0, 1e-30)
        return 0.5 * span / max(math.sqrt(len(x)), 1.0)


def _parse_frames(spec: str, n: int) -> list[int]:
    """'all', '0,-1', '3', '0:10', '::5' -> sorted unique frame indices in [0, n)."""
    spec = spec.strip()
    if spec in ("all", ":"):
        return list(range(n))
    out: set[int] = set()
    for part in spec.split(","):
        part = part.strip()
        try:
            if ":" in part:
                bits = [int(b) if b.strip() else None for b in part.split(":")]
                if len(bits) > 3:
                    raise ValueError
                out.update(range(n)[slice(*bits)])
            else:
                i = int(part)
                if not -n <= i < n:
                    raise UserError("frame index out of range", key="--png/--export", value=i,
                                    allowed=f"-{n}..{n - 1} ({n} frames)" if n else "none (no frames)")
                out.add(i % n)
        except ValueError:
            raise UserError("cannot read the frame list", key="--png", value=spec,
                            allowed="'all', comma-separated indices like '0,-1', or slices like '0:10:2'") from None
    return sorted(out)


def _field_stats(rec: Recording, field: str, stride: int = 1):
    lo, hi = math.inf, -math.inf
    bx = [math.inf, -math.inf, math.inf, -math.inf]
    n = 0
    for fr in rec.frames():
        n += 1
        if fr["index"] % stride:
            continue
        f = fr["fields"]
        if field not in f:
            raise UserError("unknown field", key="--field", value=field, allowed=", ".join(sorted(f)))
        v = f[field][np.isfinite(f[field])]
        if v.size:
            lo, hi = min(lo, float(v.min())), max(hi, float(v.max()))
        r = f["radius"] if "radius" in f else 0.0
        if len(f["x"]):
            bx = [min(bx[0], float(np.min(f["x"] - r))), max(bx[1], float(np.max(f["x"] + r))),
                  min(bx[2], float(np.min(f["y"] - r))), max(bx[3], float(np.max(f["y"] + r)))]
    if not math.isfinite(lo):
        lo, hi = 0.0, 1.0
    if hi <= lo:
        hi = lo + (abs(lo) * 1e-6 or 1.0)
    if not math.isfinite(bx[0]):
        bx = [0.0, 1.0, 0.0, 1.0]
    pad = 0.03 * max(bx[1] - bx[0], bx[3] - bx[2], 1e-30)
    return n, lo, hi, ((bx[0] - pad, bx[1] + pad), (bx[2] - pad, bx[3] + pad))


def render_pngs(path, frames: str = "0,-1", field: str = "eps_p", outdir=None, bonds: bool = True) -> list[pathlib.Path]:
    """Render the chosen frames of a recording to PNG files; returns their paths."""
    import imageio.v3 as iio

    rec = open_recording(path)
    n, lo, hi, bbox = _field_stats(rec, field)
    if n == 0:
        raise UserError("the recording has no readable frame to render", file=str(rec.path))
    want = set(_parse_frames(frames, n))
    outdir = pathlib.Path(outdir) if outdir else rec.path.parent
    outdir.mkdir(parents=True, exist_ok=True)
    ren = _Renderer(field, lo, hi, bbox, bonds=bonds)
    written = []
    for fr in rec.frames():
        if fr["index"] in want:
            p = outdir / f"{rec.path.stem}_frame{fr['index']:05d}.png"
            iio.imwrite(p, ren.render(fr))
            written.append(p)
    return written


def _check_movie_path(out: pathlib.Path) -> str:
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise UserError("unsupported movie format", key="--movie", value=str(out), allowed=".gif or .mp4")
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise UserError("writing .mp4 needs the 'imageio-ffmpeg' package, which is not installed "
                            "(pip install imageio-ffmpeg); or write a GIF instead: --movie "
                            f"{out.with_suffix('.gif').name}", key="--movie", value=str(out)) from None
    return suffix


def render_movie(path, out, field: str = "eps_p", fps: float = 10.0, stride: int = 1,
                 bonds: bool = True) -> int:
    """Render every ``stride``-th frame into ``out`` (.gif, or .mp4 with imageio-ffmpeg);
    returns the number of frames written."""
    import imageio.v2 as iio2

    out = pathlib.Path(out)
    suffix = _check_movie_path(out)
    if not (fps > 0):
        raise UserError("frames per second must be positive", key="--fps", value=fps)
    if stride < 1:
        raise UserError("stride must be >= 1", key="--stride", value=stride)
    rec = open_recording(path)
    n, lo, hi, bbox = _field_stats(rec, field, stride)
    if n == 0:
        raise UserError("the recording has no readable frame to render", file=str(rec.path))
    ren = _Renderer(field, lo, hi, bbox, bonds=bonds, size_px=600)
    out.parent.mkdir(parents=True, exist_ok=True)
    count = 0
    if suffix == ".gif":
        writer = iio2.get_writer(out, mode="I", duration=1000.0 / fps, loop=0)
    else:
        writer = iio2.get_writer(out, mode="I", fps=fps, macro_block_size=1)
    with writer:
        for fr in rec.frames():
            if fr["index"] % stride == 0:
                writer.append_data(ren.render(fr))
                count += 1
    return count


def export_frame(path, index: int, fmt: str = "npz", output=None) -> pathlib.Path:
    """Write frame ``index`` (negative: from the end) of a recording as CSV (one column per field,
    9 significant digits: float32-exact) or NPZ (float32 arrays + step, time, bonds)."""
    if fmt not in ("csv", "npz"):
        raise UserError("unknown export format", key="--format", value=fmt, allowed="csv, npz")
    rec = open_recording(path)
    fr = None
    if index >= 0:
        for f in rec.frames():
            if f["index"] == index:
                fr = f
                break
        if fr is None:
            n = rec.n_frames
    else:
        from collections import deque

        keep = deque(rec.frames(), maxlen=-index)
        n = rec.n_frames
        if len(keep) == -index:
            fr = keep[0]
    if fr is None:
        raise UserError("frame index out of range", key="--export", value=index,
                        allowed=f"-{n}..{n - 1} ({n} frames)" if n else "none (the recording has no frame)")
    out = pathlib.Path(output) if output else rec.path.parent / f"{rec.path.stem}_frame{fr['index']:05d}.{fmt}"
    names = list(fr["fields"])
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"cannot write the export ({e.strerror})", key="-o", value=str(out),
                        allowed="a file in a folder that exists or can be created") from None
    if fmt == "csv":
        table = np.stack([fr["fields"][k].astype(np.float64) for k in names], axis=1)
        fmts = ["%.9g" if np.issubdtype(fr["fields"][k].dtype, np.floating) else "%d" for k in names]
        np.savetxt(out, table, fmt=fmts, delimiter=",", header=",".join(names), comments="")
    else:
        extra = {"step": np.int64(fr["step"]), "time": np.float64(fr["time"])}
        if fr["bonds"] is not None:
            extra["bonds"] = fr["bonds"]
        clash = set(names) & set(extra)
        if clash:
            raise UserError("cannot export: field names clash with step/time/bonds", value=sorted(clash))
        np.savez(out, **fr["fields"], **extra)
    return out


# --------------------------------------------------------------------------------------------
# summary
# --------------------------------------------------------------------------------------------
def summary(path) -> tuple[str, Recording]:
    """The replay summary text (frames, time span, channels/entities, final wear figures)."""
    rec = open_recording(path)
    first = None
    for fr in rec.frames():
        if first is None:
            first = fr
    last = rec.last_frame
    size = rec.path.stat().st_size
    kind = "MCAP" if rec.format == "mcap" else "Rerun RRD"
    fmt = rec.metadata.get("format")
    state = "TRUNCATED" if rec.truncated else ("DAMAGED" if rec.damaged_frames or rec.damaged_chunks
                                                else "complete")
    fmt_text = f" ({fmt} v{rec.metadata.get('format_version', '?')})" if fmt else ""
    lines = [f"{rec.path}: {kind}{fmt_text}, {_human(size)}, {state}"]
    if last is None:
        lines.append("frames: 0")
    else:
        lines.append(f"frames: {rec.n_frames}   steps {first['step']} .. {last['step']}   "
                     f"t = {first['time']:.6g} .. {last['time']:.6g} s")
        lines.append(f"elements: {len(last['fields']['x'])}   bonds (last recorded): "
                     f"{'-' if last['bonds'] is None else len(last['bonds'])}")
        lines.append("fields: " + ", ".join(last["fields"]))
    label = "channels" if rec.format == "mcap" else "entities"
    lines.append(f"{label}:")
    for name, info in sorted(rec.channels.items()):
        lines.append(f"  {name:<28} {info.get('schema', '') or '-':<36} {info['count']} "
                     f"{'messages' if rec.format == 'mcap' else 'rows'}")
    ri = rec.run_info
    if isinstance(ri.get("versions"), dict):
        v = ri["versions"]
        plug = v.get("plugins") or {}
        lines.append(f"versions: mcaframe {v.get('mcaframe', '?')}"
                     + (f"; plugins: {', '.join(f'{k} {val}' for k, val in plug.items())}" if plug else ""))
    if isinstance(ri.get("recipe"), dict):
        lines.append(f"recipe: stored ({len(ri['recipe'])} top-level keys: {', '.join(list(ri['recipe'])[:8])})")
    if last is not None:
        wear = {k: v for k, v in last["scalars"].items() if k.startswith(WEAR_PREFIXES)}
        if wear:
            lines.append(f"final wear figures (frame {last['index']}, step {last['step']}):")
            for k, v in wear.items():
                lines.append(f"  {k} = {v:.6g}" if v is not None else f"  {k} = n/a")
        else:
            lines.append("final wear figures: none recorded")
    if rec.notice:
        lines.append(rec.notice)
    return "\n".join(lines), rec


def _human(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------
def cmd_replay(args: argparse.Namespace) -> int:
    """Handler of ``mcaframe replay``: summary, then the requested PNGs / movie / export."""
    text, rec = summary(args.file)
    # check the requests against the file before printing anything
    n = rec.n_frames or 0
    if (args.png is not None or args.movie is not None) and rec.last_frame is not None \
            and args.field not in rec.last_frame["fields"]:
        raise UserError("unknown field", key="--field", value=args.field,
                        allowed=", ".join(rec.last_frame["fields"]))
    if args.png is not None:
        if n == 0:
            raise UserError("the recording has no readable frame to render", file=str(rec.path))
        _parse_frames(args.png, n)
    if args.export is not None and not -n <= args.export < n:
        raise UserError("frame index out of range", key="--export", value=args.export,
                        allowed=f"-{n}..{n - 1} ({n} frames)" if n else "none (the recording has no frame)")
    if args.movie is not None:
        _check_movie_path(pathlib.Path(args.movie))
    print(text)
    if args.png is not None:
        for p in render_pngs(args.file, args.png, args.field, args.outdir, bonds=not args.no_bonds):
            print(f"wrote {p}")
    if args.movie is not None:
        k = render_movie(args.file, args.movie, args.field, fps=args.fps, stride=args.stride,
                         bonds=not args.no_bonds)
        print(f"wrote {args.movie} ({k} frames)")
    if args.export is not None:
        p = export_frame(args.file, args.export, args.format, args.output)
        print(f"wrote {p}")
    return 0


def cmd_convert(args: argparse.Namespace) -> int:
    """Handler of ``mcaframe convert``."""
    rec = convert(args.src, args.dst, color_by=args.color_by)
    print(f"wrote {args.dst} ({rec.n_frames} frames from {args.src})")
    if rec.notice:
        print(rec.notice)
    return 0


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def add_commands(subparsers) -> None:
    """Register ``replay`` and ``convert`` on an argparse subparsers object; each sets
    ``func`` (call ``args.func(args)``; returns the exit code, raises UserError)."""
    from mcaframe.recorders.base import ELEMENT_FIELDS

    p = subparsers.add_parser("replay", help="summarise / render / export a recording (.mcap or .rrd)",
                              description="Read a recording without the solver: print a summary, "
                                          "render frames, a movie, or export one frame.")
    p.add_argument("file", help="recording (.mcap or .rrd)")
    p.add_argument("--png", metavar="FRAMES", help="render frames to PNG: 'all', '0,-1', '0:50:5'")
    p.add_argument("--field", default="eps_p", help=f"colour field (default eps_p; e.g. {', '.join(ELEMENT_FIELDS[2:])})")
    p.add_argument("--movie", metavar="OUT", help="render the run to OUT.gif (or OUT.mp4 with imageio-ffmpeg)")
    p.add_argument("--fps", type=float, default=10.0, help="movie frames per second (default 10)")
    p.add_argument("--stride", type=_int, default=1, help="movie: every K-th frame (default 1)")
    p.add_argument("--export", metavar="N|all|LIST", help="write frame N (negative: from the end); "
                   "with --format extxyz/vtu also 'all', '0,-1' or '0:100:10' (mcaframe/export.py)")
    p.add_argument("--format", choices=("csv", "npz", "extxyz", "vtu"), default=None,
                   help="export format: csv, npz (one frame; default npz), extxyz (OVITO, ASE), vtu (ParaView)")
    p.add_argument("-o", "--output", help="export file (default <stem>_frameNNNNN.<format>)")
    p.add_argument("--outdir", help="PNG directory (default: next to FILE)")
    p.add_argument("--no-bonds", action="store_true", help="do not draw the bond network")
    p.set_defaults(func=_replay_entry)

    c = subparsers.add_parser("convert", help="convert an MCAP recording to Rerun (.rrd), or "
                                                   "rewrite a truncated one as a complete .mcap",
                              description="Convert run.mcap to run.rrd (all frames, bonds, scalars); "
                                          "with an .mcap output, rewrite (recover) the recording as "
                                          "a complete, indexed MCAP file.")
    c.add_argument("src", help="input .mcap")
    c.add_argument("dst", help="output .rrd (Rerun) or .mcap (recovered copy)")
    c.add_argument("--color-by", default="eps_p", choices=ELEMENT_FIELDS, help="point colour field")
    c.set_defaults(func=cmd_convert)


def _replay_entry(args: argparse.Namespace) -> int:
    from mcaframe.export import handle_replay_args   # extxyz / vtu, several frames
    if (rc := handle_replay_args(args)) is not None:
        return rc
    if args.export is not None and args.format is None:
        args.format = "npz"
    if args.export is None and (args.format is not None or args.output is not None):
        raise UserError("--format and --output go with --export N", key="--export")
    return cmd_replay(args)


def main(argv=None) -> int:
    """``python -m mcaframe.replay replay FILE``: the same as the ``mcaframe`` command line."""
    from .cli import main as cli_main
    return cli_main(argv)


if __name__ == "__main__":
    raise SystemExit(main())
