"""What a reader found in a recording besides its frames: the damage report shared by the MCAP
and RRD readers, and the notice it makes.

The readers (:func:`~mcaframe.recorders.mcap_reader.mcap_frames`,
:func:`~mcaframe.recorders.rrd_reader.rrd_frames`) fill a :class:`ReadState` as they go;
:class:`mcaframe.recording.Recording` is one, and dispatches to them.
"""
from __future__ import annotations

import json
import pathlib
from typing import Any

from mcaframe.snapshot import Frame


class TruncatedRecordingWarning(UserWarning):
    """The recording ends early (crash, kill -9, cut copy); frames up to the cut were read."""


class ReadState:
    """The run info, channels and damage of one recording, as its reader found them."""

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
        self.last_frame: Frame | None = None

    def check_metadata(self) -> None:
        """Check the run metadata against its stored checksum (recordings from before it have
        none)."""
        from mcaframe.recorders.base import METADATA_CHECKSUM_KEY, metadata_digest

        want = self.metadata.get(METADATA_CHECKSUM_KEY)
        self.metadata_damaged = want is not None and metadata_digest(self.metadata) != want

    def finish(self, n: int, last: Frame | None) -> None:
        """After a complete pass over ``n`` frames (``last`` the last one): set
        :attr:`n_frames`, :attr:`last_frame` and :attr:`notice` (None for an intact file)."""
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

