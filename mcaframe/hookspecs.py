"""Plugin hook specifications (pluggy project name ``mcaframe``).

Every hook here is called **once, when a simulation is configured** -- never per step or per
pair.  A law hook returns :class:`mcaframe.laws.Law` descriptors: jitted functions with the fixed
signature of their family, their parameters and the state they keep.  The core then composes one
specialised Numba kernel from the laws a scene names (see :mod:`mcaframe.kernel`).

Plugins are discovered through the entry-point group ``mcaframe``::

    [project.entry-points.mcaframe]
    my_laws = "my_package.my_module"     # a module with @hookimpl functions

The bundled ones in ``plugins/mcaframe_plugins`` are declared the same way in mcaframe's
pyproject.toml and registered by module name (:mod:`mcaframe.registry`); a recipe's
``[plugins] files`` are registered as plugin modules too.  See docs/plugins.md.
"""
from __future__ import annotations

import pluggy

PROJECT = "mcaframe"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@hookspec
def mcaframe_elasticity_laws():
    """Return a list of elasticity :class:`~mcaframe.laws.Law` objects (family ``elasticity``)."""


@hookspec
def mcaframe_plasticity_laws():
    """Return a list of plasticity laws (family ``plasticity``): element-level return maps."""


@hookspec
def mcaframe_fracture_laws():
    """Return a list of fracture laws (family ``fracture``): bond-breaking criteria."""


@hookspec
def mcaframe_adhesion_laws():
    """Return a list of adhesion laws (family ``adhesion``): traction-separation of unbonded pairs."""


@hookspec
def mcaframe_friction_laws():
    """Return a list of friction laws (family ``friction``): tangential limit of contacts."""


@hookspec
def mcaframe_scenes():
    """Return a list of :class:`mcaframe.scenes.SceneSpec` (geometry, loading and results of a job)."""


@hookspec
def mcaframe_recorders():
    """Return a list of recorder classes.  Each has a class attribute ``name`` (the ``[outputs]``
    key that selects it, e.g. ``"mcap"``) and the interface of :class:`mcaframe.recorders.base.Recorder`."""
