"""``mcaframe convert``: an MCAP recording to Rerun (.rrd), or rewritten as a complete, indexed
MCAP (recovers a truncated file).  Reads with :mod:`mcaframe.recording`, writes with the
recorders."""
from __future__ import annotations

import pathlib

from mcaframe.errors import UserError
from mcaframe.recording import Recording, open_recording
from mcaframe.snapshot import snapshot_from_frame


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
