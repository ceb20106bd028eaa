"""Frames of a Rerun (.rrd) recording (the files :mod:`mcaframe.recorders.rerun_recorder` writes):
:func:`rrd_frames` yields :class:`mcaframe.snapshot.Frame` dicts in logging order and fills the
damage report of its :class:`~mcaframe.recorders.reading.ReadState`; each frame's checksum
(``crc32``, ``bonds_crc``) is checked where the file has one.  Arrow and JSON are parsed as data.
"""
from __future__ import annotations

import json
import math
from typing import Iterator

import numpy as np

from mcaframe.errors import UserError
from mcaframe.recorders.rrd_messages import rrd_chunks
from mcaframe.snapshot import Frame, make_frame

def rrd_frames(rec) -> Iterator[Frame]:
    """The frames of ``rec.path`` in logging order; ``rec`` (a ReadState) gets the damage found."""
    import pyarrow as pa

    chunks, complete = rrd_chunks(rec)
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
            if rb.num_rows == 0:        # emptied by damage: the frames carry their own checks
                rec.damaged_chunks.append({"offset": None, "bytes": 0, "steps": None})
                rec.complete = False
                continue
            row = rb.to_pylist()[0]
            rec.metadata = {k: (v[0] if isinstance(v, list) and v else v) for k, v in row.items()
                            if not k.startswith("rerun.")}
            rec.check_metadata()
            continue
        if path == "/__properties/mcaframe_end":
            try:
                total_frames = int(rb.to_pylist()[0]["frames"][0])
            except (KeyError, IndexError, TypeError, ValueError):
                pass
            continue
        if ch.is_static:
            continue
        if path not in ("/elements", "/bonds", "/pairs"):
            continue
        ids = rb.column(0).to_pylist()
        kind = {"/elements": "e", "/bonds": "b", "/pairs": "p"}[path]
        for i, rid in enumerate(ids):
            if rid is None:          # a row without its id cannot be placed in logging order
                rec.damaged_chunks.append({"offset": None, "bytes": 0, "steps": None})
                rec.complete = False
                continue
            rows.append((rid, kind, rb, i))
    if not any(k == "e" for _, k, _, _ in rows) and not rec.metadata.get("format", "").startswith("mcaframe"):
        raise UserError("Rerun file without an 'elements' entity: not a recording mcaframe can replay",
                        file=str(rec.path), value=sorted(rec.channels) or None)
    rows.sort(key=lambda t: t[0])       # row ids (TUIDs) sort in logging order
    from mcaframe.recorders.base import ELEMENT_FIELDS, crc_field_names, frame_crc
    from mcaframe.recorders.base import bonds_crc, pairs_crc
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
    pairs, pairs_from = None, None    # the last pair record (runs with pair law state), its frame
    for _rid, kind, rb, i in rows:
        crc = None
        number = None
        try:
            if kind == "p":
                pairs, pairs_from = None, None
                pi, pj, ps = cell(rb, "pair_i", i), cell(rb, "pair_j", i), cell(rb, "pair_state", i)
                pfno, pcrc = cell(rb, "frame", i), cell(rb, "pairs_crc", i)
                if pi is None or pj is None or ps is None or pfno is None or pcrc is None:
                    raise ValueError("pair record without pair_i, pair_j, pair_state, frame or pairs_crc")
                pr = {"pi": pi.to_numpy(zero_copy_only=False).astype(np.int32),
                      "pj": pj.to_numpy(zero_copy_only=False).astype(np.int32),
                      "state": ps.to_numpy(zero_copy_only=False).astype(np.int8)}
                for name in rb.schema.names:
                    if "." in name and ":" not in name and not name.startswith("rerun."):
                        v = cell(rb, name, i)
                        if v is not None and pa.types.is_floating(v.type):
                            pr[name] = v.to_numpy(zero_copy_only=False).astype(np.float32)
                if pairs_crc(pr) != pcrc[0].as_py():
                    raise ValueError("pair record fails its checksum")
                pairs, pairs_from = pr, int(pfno[0].as_py())
                continue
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
                crc_names = crc_field_names(fields)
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
        except (ValueError, TypeError, KeyError, IndexError, AttributeError, pa.ArrowException) as e:
            # (IndexError: a list cell a damaged byte emptied, e.g. pairs_crc of length 0)
            if kind == "e" and (crc is not None or "crc32" in rb.schema.names):
                # a frame with a checksum that does not even decode is a damaged frame
                if number is None:          # it failed before it was counted
                    recorded += 1
                    number = recorded - 1
                rec.damaged_frames.append(number)
                rec.complete = False
                continue
            if kind == "p":
                # a damaged pair record: no frame is paired with it (its frame reads, without
                # pair law state)
                rec.damaged_chunks.append({"offset": None, "bytes": 0, "steps": None})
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
        frame_pairs = pairs if pairs is not None and pairs_from == number else None
        yield make_frame(index, step, time, event, fields, scalars, frame_bonds, frame_pairs)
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
