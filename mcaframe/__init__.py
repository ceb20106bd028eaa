"""mcaframe: movable cellular automata (2D DEM) for deformation, fracture and adhesive wear.

Data flows one way: recipe -> scene -> model (laws) -> integrator -> recorders -> replay/analysis.

As a library::

    import mcaframe
    sim = mcaframe.load("recipes/uniaxial_tension.toml", overrides={"scene.strain": 0.01})
    sim.run()
    sim.state.elements["x"], sim.load_curve, sim.summary()

See :mod:`mcaframe.api`.
"""
__version__ = "0.1.0"

# threads that wait at a barrier sleep instead of spinning (unless the user chose otherwise):
# set before Numba's OpenMP runtime starts, see mcaframe.threads
from .threads import default_wait_policy as _wait_policy  # noqa: E402

_wait_policy()

__all__ = ["__version__", "load", "open_recording", "Simulation"]


def __getattr__(name):
    # the API is imported on first use, so that ``import mcaframe`` stays cheap (no Numba)
    if name in ("load", "open_recording", "Simulation"):
        from . import api
        return getattr(api, name)
    raise AttributeError(f"module 'mcaframe' has no attribute {name!r}")
