"""Plugin discovery (pluggy, entry-point group ``mcaframe``) and lookup of laws, scenes, recorders.

The hooks are called once per process and the results cached; nothing here runs per step.
"""
from __future__ import annotations

import functools
import importlib

import pluggy

from . import hookspecs
from .laws import FAMILIES, Law

ENTRY_POINT_GROUP = "mcaframe"
_BUNDLED = ("elasticity", "plasticity", "fracture", "contact", "scenes", "recorders")


@functools.lru_cache(maxsize=1)
def plugin_manager() -> pluggy.PluginManager:
    pm = pluggy.PluginManager(hookspecs.PROJECT)
    pm.add_hookspecs(hookspecs)
    n = pm.load_setuptools_entrypoints(ENTRY_POINT_GROUP)
    if n == 0:
        # running from a source tree that was not pip-installed: register the bundled plugins
        for mod in _BUNDLED:
            try:
                pm.register(importlib.import_module(f"mcaframe_plugins.{mod}"))
            except ImportError:
                pass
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
