"""Bundled recorders: MCAP (``[outputs] mcap``) and Rerun (``[outputs] rerun``)."""
from __future__ import annotations

from mcaframe.hookspecs import hookimpl


@hookimpl
def mcaframe_recorders():
    from mcaframe.recorders.mcap_recorder import McapRecorder
    try:
        from mcaframe.recorders.rerun_recorder import RerunRecorder
    except ImportError as e:        # core install, no [rerun] extra: one clear error if asked for
        from mcaframe.extras import missing_recorder
        RerunRecorder = missing_recorder("rerun", "mcaframe.recorders.rerun_recorder",
                                         "RerunRecorder", e)

    return [McapRecorder, RerunRecorder]
