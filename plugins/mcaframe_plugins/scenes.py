from mcaframe.hookspecs import hookimpl


@hookimpl
def mcaframe_scenes():
    return []
