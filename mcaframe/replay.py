"""The old home of the recording readers, kept so that existing imports keep working.

Reading recordings is now split by concept:

* :mod:`mcaframe.recording` -- :func:`open_recording`, :func:`read_frames`, :class:`Recording`
  (which dispatches to the readers beside their writers: :mod:`mcaframe.recorders.mcap_reader`,
  :mod:`mcaframe.recorders.rrd_reader`);
* :mod:`mcaframe.snapshot` -- the :class:`~mcaframe.snapshot.Frame` the readers yield and
  :func:`~mcaframe.snapshot.snapshot_from_frame`;
* :mod:`mcaframe.convert`, :mod:`mcaframe.render`, :mod:`mcaframe.export`,
  :mod:`mcaframe.recording_summary`;
* the ``mcaframe replay`` and ``mcaframe convert`` commands: :mod:`mcaframe.cli`.

``python -m mcaframe.replay replay FILE`` still works, and says that it is now
``mcaframe replay FILE`` (or ``python -m mcaframe replay FILE``).
"""
from __future__ import annotations

from mcaframe.convert import convert
from mcaframe.export import export_frame
from mcaframe.recorders.detect import MCAP_MAGIC, PNG_MAGIC, RRD_MAGICS, detect_format
from mcaframe.recording import (Recording, TruncatedRecordingWarning, open_recording,
                                read_frames)
from mcaframe.recording_summary import WEAR_PREFIXES, summary
from mcaframe.render import render_movie, render_pngs
from mcaframe.snapshot import snapshot_from_frame

__all__ = ["Recording", "TruncatedRecordingWarning", "open_recording", "read_frames",
           "snapshot_from_frame", "convert", "render_pngs", "render_movie", "export_frame",
           "summary", "detect_format", "MCAP_MAGIC", "RRD_MAGICS", "PNG_MAGIC", "WEAR_PREFIXES",
           "main"]


def main(argv=None) -> int:
    """The ``mcaframe`` command line (``main(["replay", FILE])``); kept for old callers."""
    from mcaframe.cli import main as cli_main
    return cli_main(argv)


if __name__ == "__main__":
    import sys

    print("note: 'python -m mcaframe.replay' is now 'mcaframe replay' (or 'python -m mcaframe "
          "replay'); this alias runs the same command line", file=sys.stderr)
    raise SystemExit(main())
