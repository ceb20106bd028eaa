"""Frames of an MCAP recording (the files :mod:`mcaframe.recorders.mcap_recorder` writes, or any
MCAP file with a ``foxglove.PointCloud`` channel): :func:`mcap_frames` yields
:class:`mcaframe.snapshot.Frame` dicts and fills the damage report of its
:class:`~mcaframe.recorders.reading.ReadState`.  Protobuf and JSON are parsed as data.
"""
from __future__ import annotations

import json
import math
from typing import Any, Iterator

import numpy as np

from mcaframe.errors import UserError
from mcaframe.recorders.mcap_records import LostChunk, mcap_records
from mcaframe.snapshot import Frame, make_frame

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


def _decode_pairs(data: bytes) -> dict[str, np.ndarray]:
    """A ``/pairs`` PointCloud as a pair record: ``pi``, ``pj`` (int32), ``state`` (int8) and the
    law state rows by name (float32); the display midpoints x, y, z are dropped."""
    cols, _ = _decode_pointcloud(data, drop_z=True)
    if not all(k in cols for k in ("pi", "pj", "state")):
        raise ValueError("/pairs PointCloud without pi, pj, state")
    out = {"pi": cols.pop("pi").astype(np.int32), "pj": cols.pop("pj").astype(np.int32),
           "state": cols.pop("state").astype(np.int8)}
    cols.pop("x", None), cols.pop("y", None)
    out.update(cols)
    return out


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


def mcap_frames(rec) -> Iterator[Frame]:
    """The frames of ``rec.path`` in file order; ``rec`` (a ReadState) gets the damage found."""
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
    pending_pairs: dict[int, dict] = {}    # /pairs of a frame, until its /elements message
    latest_scalars: dict | None = None
    bonds: np.ndarray | None = None
    index = 0
    seen: set[int] = set()                 # sequence numbers of the frames read
    recorded_frames: int | None = None     # from the summary's statistics, when it is intact

    with open(rec.path, "rb") as fh:
        for r in mcap_records(rec, fh, size):
            if isinstance(r, LostChunk):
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
                    rec.check_metadata()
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
                    if (ours and ch.topic == "/pairs" and sname == "foxglove.PointCloud"
                            and ch.message_encoding == "protobuf"):
                        pending_pairs[r.sequence] = _decode_pairs(r.data)
                    elif sname == "foxglove.PointCloud" and ch.message_encoding == "protobuf":
                        if elements_ch is None and (ch.topic == "/elements" or not ours):
                            # a file without (readable) mcaframe metadata: its first point cloud,
                            # unless it has an /elements channel -- an mcaframe file whose
                            # metadata a damaged byte lost must not replay its /pairs as elements
                            summ = rec.mcap_summary
                            known = {**(summ.channels if summ is not None else {}), **channels}
                            named = [c for c, cc in known.items() if cc.topic == "/elements"]
                            if ch.topic == "/elements" or not named:
                                elements_ch = ch.id
                            else:
                                elements_ch = named[0]
                        if ch.id != elements_ch:
                            continue
                        fields, t_ns = _decode_pointcloud(r.data, drop_z=ours)
                        pairs = None
                        if ours:
                            s = pending_scalars.pop(r.sequence, None)
                            pending_scalars.clear()
                            pairs = pending_pairs.pop(r.sequence, None)
                            pending_pairs.clear()
                        else:
                            s = latest_scalars
                        if s is not None:
                            step, time, event = s["step"], s["time"], s["event"]
                            scalars = s["scalars"]
                        else:
                            step, time, event, scalars = r.log_time, t_ns * 1e-9, "cadence", {}
                        frame = make_frame(index, step, time, event, fields, scalars, bonds, pairs)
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
