"""Plugin discovery (pluggy, entry-point group ``mcaframe``) and lookup of laws, scenes, recorders.

The hooks are called once per process and the results cached; nothing here runs per step.
"""
from __future__ import annotations

import functools
import importlib
import importlib.metadata

import pluggy

from . import hookspecs
from .laws import FAMILIES, Law

ENTRY_POINT_GROUP = "mcaframe"
DIST = "mcaframe"                # the distribution that ships the bundled plugins
# the bundled plugin modules (the [project.entry-points.mcaframe] table of pyproject.toml)
_BUNDLED = ("laws.elasticity", "laws.plasticity", "laws.fracture", "laws.adhesion",
            "laws.friction", "scenes", "bundled_recorders")


@functools.lru_cache(maxsize=1)
def plugin_manager() -> pluggy.PluginManager:
    pm = pluggy.PluginManager(hookspecs.PROJECT)
    pm.add_hookspecs(hookspecs)
    # the bundled plugins are registered by module name, not through this distribution's
    # entry points: a source tree that was not pip-installed, or an install made before a
    # module moved, finds the same modules
    for mod in _BUNDLED:
        name = f"mcaframe_plugins.{mod}"
        pm.register(importlib.import_module(name), name=name)
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        if ep.dist is not None and ep.dist.name == DIST:
            continue
        if pm.get_plugin(ep.name) is not None or pm.is_blocked(ep.name):
            continue
        pm.register(ep.load(), name=ep.name)
    return pm


def _collect(hook_name: str) -> list:
    out = []
    for result in getattr(plugin_manager().hook, hook_name)():
        out.extend(result or [])
    return out


@functools.lru_cache(maxsize=None)
def laws(family: str) -> dict[str, Law]:
    if family not in FAMILIES:
        raise KeyError(family)
    found: dict[str, Law] = {}
    for law in _collect(f"mcaframe_{family}_laws"):
        if law.family != family:
            raise ValueError(f"plugin returned {law.family}/{law.name} from the {family} hook")
        found[law.name] = law
    return found


@functools.lru_cache(maxsize=1)
def scenes() -> dict:
    return {s.name: s for s in _collect("mcaframe_scenes")}


@functools.lru_cache(maxsize=1)
def recorders() -> dict:
    return {r.name: r for r in _collect("mcaframe_recorders")}


def plugin_versions() -> dict[str, str]:
    out = {}
    for fam in FAMILIES:
        for name, law in laws(fam).items():
            out[f"{fam}/{name}"] = law.version
    return out
