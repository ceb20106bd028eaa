"""Bundled recorders: MCAP (``[outputs] mcap``) and Rerun (``[outputs] rerun``)."""
from __future__ import annotations

from mcaframe.hookspecs import hookimpl


@hookimpl
def mcaframe_recorders():
    from mcaframe.recorders.mcap_recorder import McapRecorder
    from mcaframe.recorders.rerun_recorder import RerunRecorder

    return [McapRecorder, RerunRecorder]
