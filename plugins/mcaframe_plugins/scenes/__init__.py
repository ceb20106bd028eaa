"""The bundled scenes (jobs): registered through the ``mcaframe_scenes`` hook."""
from mcaframe.hookspecs import hookimpl


@hookimpl
def mcaframe_scenes():
    from .asperity import AsperityContact
    from .pulloff import PullOff
    from .shear import SimpleShear
    from .sliding import Sliding
    from .tension import Tension
    return [Tension, AsperityContact, PullOff, Sliding, SimpleShear]
