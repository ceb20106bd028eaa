"""A recording opened for reading: ``open_recording(path)`` -> :class:`Recording`, whose
:meth:`~Recording.frames` dispatches to the reader of its format (MCAP or Rerun, told from the
file's magic bytes).

::

    from mcaframe.recording import open_recording, read_frames

    for frame in read_frames("run.mcap"):     # or "run.rrd"
        frame["index"], frame["step"], frame["time"], frame["event"]
        frame["fields"]["eps_p"]              # (N,) float32, bit-exact as recorded
        frame["scalars"]["wear_volume"]       # the snapshot's scalars (float or None)
        frame["bonds"]                        # (B, 2) int32 bonded pairs last recorded, or None

    rec = open_recording("run.mcap")          # UserError for missing / foreign / damaged files
    frames = list(rec.frames())
    rec.notice                                # "... truncated after frame K ..." or None

A frame is a :class:`mcaframe.snapshot.Frame`; :func:`mcaframe.snapshot.snapshot_from_frame`
makes a Snapshot of it.  Truncated files (a run killed with ``kill -9``, a copy cut short) read
up to the last complete chunk (MCAP) or message (RRD); :attr:`Recording.notice` says so and
:func:`read_frames` issues a :class:`TruncatedRecordingWarning`.  Nothing read from a file is
ever executed (no pickle, no eval); protobuf, JSON and Arrow are parsed as data.  The readers
are :mod:`mcaframe.recorders.mcap_reader` and :mod:`mcaframe.recorders.rrd_reader`, beside the
recorders that write the files.
"""
from __future__ import annotations

import logging
import warnings
from typing import Iterator

from mcaframe.errors import UserError
from mcaframe.recorders.detect import detect_format
from mcaframe.recorders.reading import ReadState, TruncatedRecordingWarning
from mcaframe.snapshot import Frame

__all__ = ["Recording", "open_recording", "read_frames", "parse_frames", "recording_box",
           "TruncatedRecordingWarning"]

log = logging.getLogger("mcaframe")


class Recording(ReadState):
    """A recording opened for reading.  :meth:`frames` may be called repeatedly (each call reads
    the file again).  After the first complete pass, :attr:`n_frames`, :attr:`channels`,
    :attr:`truncated` and :attr:`notice` are set (see :class:`ReadState`)."""

    def frames(self) -> Iterator[Frame]:
        """Yield the frames in recorded order."""
        if self.format == "mcap":
            from mcaframe.recorders.mcap_reader import mcap_frames as reader
        else:
            from mcaframe.recorders.rrd_reader import rrd_frames as reader
        n = 0
        last = None
        for frame in reader(self):
            n += 1
            last = frame
            yield frame
        self.finish(n, last)

    def scan(self) -> "Recording":
        """Read the whole file once (fills :attr:`n_frames`, :attr:`notice`, ...)."""
        for _ in self.frames():
            pass
        return self


def open_recording(path) -> Recording:
    """Open ``path`` (.mcap or .rrd, detected from its content).  Raises UserError for a missing,
    empty or foreign file; damage found while reading raises UserError from :meth:`Recording.frames`
    (a torn tail is not an error: it sets :attr:`Recording.notice`)."""
    return Recording(path, detect_format(path))


def read_frames(path) -> Iterator[Frame]:
    """Iterate over the frames of a recording.  A missing, empty or foreign file raises UserError
    at once; damage found while reading raises UserError during the iteration; a truncated file
    warns :class:`TruncatedRecordingWarning` after its last readable frame."""
    rec = open_recording(path)

    def gen():
        yield from rec.frames()
        if rec.truncated or rec.damaged_frames or rec.damaged_chunks or rec.metadata_damaged:
            warnings.warn(rec.notice, TruncatedRecordingWarning, stacklevel=2)

    return gen()


def parse_frames(spec: str, n: int) -> list[int]:
    """A frame list of the command line -- 'all', '0,-1', '3', '0:10', '::5' -- as the sorted
    unique frame indices in [0, n)."""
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


def recording_box(rec: Recording, warn: bool = True) -> tuple[float, float]:
    """The periodic lengths (Lx, Ly; 0 = not periodic) of the scene a recording was made of,
    rebuilt from the recipe stored in the file (no kernel is compiled).  (0, 0) when the
    recording holds no recipe or the scene cannot be rebuilt here (e.g. a plugin is missing);
    ``warn`` says so on the ``mcaframe`` logger (else only at debug level)."""
    if rec.n_frames is None:
        rec.scan()                          # (the run info is read with the frames)
    recipe = rec.run_info.get("recipe")
    if not isinstance(recipe, dict):
        return 0.0, 0.0
    try:
        from mcaframe.model import build_model
        from mcaframe.recipe import Recipe
        from mcaframe.registry import scenes

        r = Recipe(recipe, source=f"{rec.path} (recipe)")
        material = r.material()
        model = build_model(r.section("laws"), material, source=r.source)
        scene = scenes()[r.section("scene")["type"]](r, material, model)
        box = scene.build().box
        return float(box[0]), float(box[1])
    except Exception as e:  # noqa: BLE001 -- the pictures and exports work without the box
        (log.warning if warn else log.debug)("the periodic box could not be rebuilt from the recording's recipe (%s); "
                    "treating the scene as non-periodic", e)
        return 0.0, 0.0
