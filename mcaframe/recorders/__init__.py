"""Recorders (MCAP, Rerun), checkpoints, and the interface they share.

* :class:`~mcaframe.recorders.base.Recorder` -- the abstract ``(path, options, run_info)`` /
  ``write(snapshot)`` / ``close()`` interface.
* :class:`~mcaframe.recorders.mcap_recorder.McapRecorder` (``name = "mcap"``) and
  :class:`~mcaframe.recorders.rerun_recorder.RerunRecorder` (``name = "rerun"``), registered
  through the ``mcaframe_recorders`` hook in ``mcaframe_plugins.recorders``.
* :func:`~mcaframe.recorders.checkpoint.write_checkpoint` /
  :func:`~mcaframe.recorders.checkpoint.read_checkpoint` -- atomic HDF5 checkpoints.

Reading recordings back: :mod:`mcaframe.recording` (``read_frames``, ``open_recording``), with
the readers beside the writers (``mcap_reader``, ``rrd_reader``).
The recorder classes are imported lazily, so importing this package does not load rerun.
"""
from __future__ import annotations

from mcaframe.recorders.base import ELEMENT_FIELDS, Recorder, element_fields, scalar_record

__all__ = ["ELEMENT_FIELDS", "Recorder", "element_fields", "scalar_record",
           "McapRecorder", "RerunRecorder", "write_checkpoint", "read_checkpoint"]


def __getattr__(name):
    if name == "McapRecorder":
        from mcaframe.recorders.mcap_recorder import McapRecorder
        return McapRecorder
    if name == "RerunRecorder":
        from mcaframe.recorders.rerun_recorder import RerunRecorder
        return RerunRecorder
    if name in ("write_checkpoint", "read_checkpoint"):
        from mcaframe.recorders import checkpoint
        return getattr(checkpoint, name)
    raise AttributeError(f"module 'mcaframe.recorders' has no attribute {name!r}")
