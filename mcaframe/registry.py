"""Plugin discovery (pluggy, entry-point group ``mcaframe``) and lookup of laws, scenes, recorders.

The hooks are called once per process and the results cached; nothing here runs per step.

Where plugins come from:

* the bundled ones (``plugins/mcaframe_plugins``), registered by module name;
* every entry point of the group ``mcaframe`` of any other installed distribution;
* the files a recipe names in ``[plugins] files = [...]`` (:func:`load_files`).

A plugin that fails -- its module does not import, a hook raises, it returns something that is
not a valid law -- is reported once on stderr, by package and entry point, and skipped: the
other plugins and every run that does not use it go on.  A recipe that names one of its laws
gets an error that says why the law is missing (:func:`resolve`).

Names: a law is found by its plain name when one package gives it, and always by its qualified
name ``package:name``.  Two packages that give a law of the same family and name make the plain
name ambiguous: a recipe that uses it gets an error naming both packages and the qualified names.
"""
from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.metadata
import importlib.util
import sys
import traceback
from dataclasses import dataclass
from pathlib import Path

import pluggy

from . import hookspecs
from .errors import UserError
from .laws import BUNDLED_PACKAGE, FAMILIES, Law

ENTRY_POINT_GROUP = "mcaframe"
DIST = BUNDLED_PACKAGE           # the distribution that ships the bundled plugins
# the bundled plugin modules (the [project.entry-points.mcaframe] table of pyproject.toml)
_BUNDLED = ("laws.elasticity", "laws.plasticity", "laws.fracture", "laws.adhesion",
            "laws.friction", "scenes", "bundled_recorders")


@dataclass(frozen=True)
class PluginProblem:
    """A plugin that was skipped: its package, entry point (or file) and what went wrong."""
    package: str
    entry_point: str
    error: str

    def message(self) -> str:
        return f"plugin {self.package} ({self.entry_point}) skipped: {self.error}"


_PROBLEMS: list[PluginProblem] = []
_REPORTED: set = set()
_PACKAGE_OF: dict[str, str] = {}      # pluggy plugin name -> package
_ORIGIN: dict[str, str] = {}          # pluggy plugin name -> entry point / file text
_LOCAL: dict[str, object] = {}        # resolved path -> module of a recipe-local file


def _problem(package: str, entry_point: str, error: str) -> None:
    pr = PluginProblem(package, entry_point, error)
    if pr not in _PROBLEMS:
        _PROBLEMS.append(pr)
    if pr not in _REPORTED:
        _REPORTED.add(pr)
        print(f"mcaframe: warning: {pr.message()}", file=sys.stderr)


def problems() -> list[PluginProblem]:
    """The plugins skipped so far in this process."""
    plugin_manager()
    return list(_PROBLEMS)


def _err(e: BaseException) -> str:
    return f"{type(e).__name__}: {e}"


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
        _PACKAGE_OF[name] = DIST
        _ORIGIN[name] = f"module {name}"
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        dist = ep.dist.name if ep.dist is not None else "?"
        if dist == DIST:
            continue
        origin = f"entry point {ep.name} = {ep.value}"
        name = f"{dist}:{ep.name}"
        if pm.get_plugin(name) is not None or pm.is_blocked(name):
            continue
        try:
            pm.register(ep.load(), name=name)
        except Exception as e:  # noqa: BLE001 -- any failure of a plugin: report it, skip it
            _problem(dist, origin, _err(e))
            continue
        _PACKAGE_OF[name] = dist
        _ORIGIN[name] = origin
    return pm


def _collect(hook_name: str, family: str | None = None) -> list[tuple[str, object]]:
    """(package, item) for every item the plugins return from ``hook_name``; a plugin whose
    hook raises or returns a wrong item is reported and skipped."""
    pm = plugin_manager()
    out = []
    for impl in getattr(pm.hook, hook_name).get_hookimpls():
        pname = impl.plugin_name
        pkg, origin = _PACKAGE_OF.get(pname, pname), _ORIGIN.get(pname, pname)
        try:
            res = list(impl.function() or [])
        except Exception as e:  # noqa: BLE001
            _problem(pkg, origin, f"{hook_name}() raised {_err(e)}")
            continue
        good = []
        for item in res:
            if family is not None:
                if not isinstance(item, Law):
                    _problem(pkg, origin, f"{hook_name}() returned {item!r}, not a "
                                          "mcaframe.laws.Law")
                    good = None
                    break
                if item.family != family:
                    _problem(pkg, origin, f"{hook_name}() returned the {item.family} law "
                                          f"{item.name!r}")
                    good = None
                    break
            good.append(item)
        if good is None:
            continue
        out.extend((pkg, item) for item in good)
    return out


@functools.lru_cache(maxsize=None)
def _all_laws(family: str) -> tuple[Law, ...]:
    """Every law of the family, each with its ``package`` set; a package that gives the same
    name twice is reported (its later copy skipped)."""
    if family not in FAMILIES:
        raise KeyError(family)
    seen: dict[tuple[str, str], Law] = {}
    for pkg, law in _collect(f"mcaframe_{family}_laws", family):
        if law.package and law.package != pkg:
            # one Law object handed out by two packages: the first one owns it
            law = _copy_law(law)
        law.package = pkg
        if (pkg, law.name) in seen:
            if seen[(pkg, law.name)] is not law:
                _problem(pkg, f"{family} law {law.name!r}", "the package gives two laws of "
                         "this name; the second is skipped")
            continue
        seen[(pkg, law.name)] = law
    return tuple(seen.values())


def _copy_law(law: Law) -> Law:
    import copy
    return copy.copy(law)


@functools.lru_cache(maxsize=None)
def laws(family: str) -> dict[str, Law]:
    """The laws of a family by the name a recipe uses: the plain name where one package gives
    it, ``package:name`` for each of the laws whose name two packages give."""
    by_name: dict[str, list[Law]] = {}
    for law in _all_laws(family):
        by_name.setdefault(law.name, []).append(law)
    out: dict[str, Law] = {}
    for name, group in by_name.items():
        if len(group) == 1:
            out[name] = group[0]
            group[0].listed_name = name
        else:
            for law in group:
                out[law.qualified_name] = law
                law.listed_name = law.qualified_name
    return out


def resolve(family: str, name: str, *, source: str = "", key: str | None = None) -> Law:
    """The law a recipe names (``name`` or ``package:name``), or one UserError that says what
    is allowed -- and, when the law may be missing because a plugin was skipped, which plugin
    and why."""
    key = key or f"laws.{family}.law"
    every = _all_laws(family)
    if not isinstance(name, str):
        raise UserError(f"a {family} law name must be a string", file=source, key=key,
                        value=name, allowed=", ".join(sorted(laws(family))))
    if ":" in name:
        pkg, _, plain = name.rpartition(":")
        hit = [law for law in every if law.package == pkg and law.name == plain]
    else:
        hit = [law for law in every if law.name == name]
    if len(hit) == 1:
        return hit[0]
    if len(hit) > 1:
        pk = " and ".join(f"{law.package} ({_origin_of(law)})" for law in hit)
        raise UserError(f"the {family} law name '{name}' is given by two packages: {pk}; name "
                        "the one meant by its qualified name", file=source, key=key, value=name,
                        allowed=", ".join(repr(law.qualified_name) for law in hit))
    allowed = sorted(laws(family))
    msg = f"unknown {family} law"
    skipped = problems()
    if skipped:
        msg += ("; skipped plugins that may have given it: "
                + "; ".join(pr.message() for pr in skipped))
    raise UserError(msg, file=source, key=key, value=name,
                    allowed=", ".join((["none"] if family != "elasticity" else []) + allowed))


def _origin_of(law: Law) -> str:
    for pname, pkg in _PACKAGE_OF.items():
        if pkg == law.package:
            return _ORIGIN.get(pname, pname)
    return law.package


@functools.lru_cache(maxsize=1)
def scenes() -> dict:
    return {s.name: s for _, s in _collect("mcaframe_scenes")}


@functools.lru_cache(maxsize=1)
def recorders() -> dict:
    return {r.name: r for _, r in _collect("mcaframe_recorders")}


def plugin_versions() -> dict[str, str]:
    out = {}
    for fam in FAMILIES:
        for name, law in laws(fam).items():
            out[f"{fam}/{law.recorded_name if name == law.name else name}"] = law.version
    return out


def _clear_caches() -> None:
    for f in (_all_laws, laws, scenes, recorders):
        f.cache_clear()


# --------------------------------------------------------------------------------------------
# recipe-local plugin files
# --------------------------------------------------------------------------------------------
def load_files(paths, *, source: str = "", key: str = "plugins.files") -> list[str]:
    """Load recipe-local plugin files (``[plugins] files``): each is a module with the same
    ``@hookimpl`` functions as a plugin package (or, for a quick experiment, module-level
    :class:`~mcaframe.laws.Law` objects, which are registered as they are).  Each file is
    loaded once per process (again when its content changes).  Its laws get the file name as
    their package.  Any failure is one UserError naming the file and the line."""
    names = []
    for raw in paths:
        path = Path(raw)
        if not path.is_file():
            raise UserError("plugin file not found", file=source, key=key, value=str(raw),
                            allowed="a path to a .py file, relative to the recipe")
        names.append(_load_file(path.resolve()))
    return names


def _load_file(path: Path) -> str:
    text = path.read_bytes()
    digest = hashlib.sha256(str(path).encode() + b"\0" + text).hexdigest()[:12]
    if str(path) in _LOCAL and _LOCAL[str(path)][0] == digest:
        return _LOCAL[str(path)][1]
    stem = "".join(c if c.isalnum() else "_" for c in path.stem)
    # a stable module name (the kernel cache imports law functions by module name; the name
    # changes with the content, so an edited file is a new module)
    mod_name = f"mcaframe_local_{stem}_{digest}"
    pkg = path.name
    if mod_name not in sys.modules:
        spec = importlib.util.spec_from_file_location(mod_name, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[mod_name] = mod
        try:
            spec.loader.exec_module(mod)
        except BaseException as e:
            sys.modules.pop(mod_name, None)
            raise UserError(f"the plugin file failed to load: {_err(e)}",
                            file=_where(path, e)) from None
    mod = sys.modules[mod_name]
    pm = plugin_manager()
    marker = f"{hookspecs.PROJECT}_impl"          # what pluggy's HookimplMarker sets
    impls = [n for n, v in vars(mod).items() if callable(v) and hasattr(v, marker)]
    target = mod
    if not impls:
        # module-level Law objects only: wrap them in hook implementations
        target = _LawsPlugin([v for v in vars(mod).values() if isinstance(v, Law)])
        if not target.found:
            raise UserError("the plugin file defines no laws: give @hookimpl functions (e.g. "
                            "mcaframe_adhesion_laws) or module-level mcaframe.laws.Law objects",
                            file=str(path))
    name = f"file:{path}"
    old = pm.get_plugin(name)
    if old is not None:
        pm.unregister(old)
    _PACKAGE_OF[name] = pkg
    _ORIGIN[name] = f"file {path}"
    try:
        pm.register(target, name=name)
    except Exception as e:  # noqa: BLE001 (pluggy's validation of the hook functions)
        raise UserError(f"the plugin file's hooks are not valid: {_err(e)}", file=str(path)) from None
    before = set(_PROBLEMS)
    _clear_caches()
    for fam in FAMILIES:
        _all_laws(fam)
    new = [pr for pr in _PROBLEMS if pr not in before and pr.package == pkg]
    if new:
        pm.unregister(target)
        _clear_caches()
        raise UserError(new[0].error, file=str(path))
    _LOCAL[str(path)] = (digest, mod_name)
    return mod_name


def _where(path: Path, e: BaseException) -> str:
    """``file:line`` of the failure inside the plugin file."""
    line = None
    if isinstance(e, SyntaxError) and e.filename and Path(e.filename) == path:
        line = e.lineno
    for fr in traceback.extract_tb(e.__traceback__):
        if Path(fr.filename) == path:
            line = fr.lineno
    return f"{path}:{line}" if line else str(path)


class _LawsPlugin:
    """Hook implementations for a file that holds Law objects only."""

    def __init__(self, items: list[Law]):
        self.found = bool(items)
        for fam in FAMILIES:
            mine = [law for law in items if law.family == fam]
            if mine:
                setattr(self, f"mcaframe_{fam}_laws", self._hook(mine))

    @staticmethod
    def _hook(items):
        @hookspecs.hookimpl
        def impl():
            return list(items)
        return impl
