"""Composition of the MCA step kernel for the laws a scene uses, with an on-disk cache.

:func:`compose` takes the jitted functions of the laws a scene names and returns one specialised
Numba kernel, ``run_steps`` (the time step itself is the template
:mod:`mcaframe.kernel.template`: one module in six parts, the passes each a function).  A family that is
switched off (``law = "none"``) is a compile-time constant ``False``: its branch is removed by
the compiler and costs nothing.  Law *parameters* are runtime arrays, so a sweep over sigma_0,
mu or K_e never recompiles.

Caching, in two levels:

* in the process: a dict keyed on the law functions and the options that change code;
* on disk: ``compose`` writes the step template (its parts joined) with its configuration
  block filled in -- the
  flags, and one ``from <plugin module> import <function>`` line per law -- to
  ``<cache>/kernels/step_<hash>.py`` and imports it; the kernel is compiled with
  ``cache=True``, so a fresh process loads the machine code instead of compiling again.
  ``<hash>`` covers the template, :mod:`mcaframe.layout`, :mod:`mcaframe.kernel.control`,
  :mod:`mcaframe.kernel.hooke`, :mod:`mcaframe.kernel.return_map`, the source files of the law
  functions and of the jitted functions and project modules they reach through their globals,
  the switches and the Numba and Python versions, so an edited law, helper or core gets a new
  file (Numba's own cache checks only the timestamp of the file that holds the kernel, not of
  what it calls).  Not covered: Numba options set by environment variables (NUMBA_OPT, ...).
  Old files are not removed; deleting the folder is safe.
* shared passes: the passes that call no law function (drift, kinematics, mean stress, force
  gather, ... -- :func:`law_free_passes` finds them by following each pass's globals) are
  taken from ``<cache>/kernels/core_<hash>.py``, the template with the same switches and no
  law imports, whose hash covers no law file.  Every law combination with the same switches
  shares them, so a new or edited law compiles only the passes that call a law (a plugin
  author's ``check_law`` after an edit: 15.5 s before, 6.4 s with them, 2026-12-25).
  A pass is taken first from the module with every law family off (shared by all law
  combinations), where :func:`reached_globals` finds every global it reaches bound alike,
  else from the module with exactly the kernel's switches.
  ``MCAFRAME_SHARE_PASSES=0`` turns this off.

``<cache>`` is ``$MCAFRAME_CACHE_DIR``, else ``$XDG_CACHE_HOME/mcaframe``, else
``~/.cache/mcaframe``.  ``MCAFRAME_KERNEL_CACHE=0`` turns the disk cache off.  A law whose
function cannot be imported by name (defined inside a function, e.g. in a test) and an
unwritable cache folder (or any other failure of the disk cache, with a warning) fall back to
an in-memory kernel that is compiled in every process.

The cache runs code (Numba's index and data files are pickles, and hold machine code), so it is
used only where this user alone can have written it: the folders are created with mode 0700, a
folder that another user owns or that the group or others may write is not used (in-memory
kernel, one warning), a file in it that fails the same check is deleted unread, the kernel
module is compiled from the generated source (never from a ``.pyc``), and a damaged cache file
is reported once, recompiled and replaced.  See :mod:`mcaframe._numba_cache`.
"""
from __future__ import annotations

import atexit
import hashlib
import importlib.util
import os
import shutil
import sys
import tempfile
import warnings
from pathlib import Path

import numba as nb

from .. import _numba_cache as _nbc
from .. import layout as _layout
from . import control as _control
from . import hooke as _hooke
from . import return_map as _return_map
from . import template as _template
from .control import (  # noqa: F401  (re-exported: the control vector layout)
    BONDED, C_ADH_INTER, C_ALLB, C_DRAG, C_EQH, C_LX, C_LY, C_NCH, C_NITER, C_NQUIET, C_PMOD, C_QKG,
    C_QKP, C_QKZ, C_QUIET, C_RAMP, C_SKIN2, C_STOP_BREAK, C_TVISC, DRIVEN, FACE, FIXED, N_CTRL,
    UNBONDED,
)

# a read-only package and no writable cache folder: Numba functions declared with cache=True
# (neighbours, analysis) get a private per-process cache and one warning instead of failing at
# import (the integrator imports this module before mcaframe.system)
_nbc.install_fallback_locator()

_CACHE: dict = {}
_N_MEM = 0          # in-memory kernels made in this process (unique module names)
_LIBRARIES = {"numba", "numpy", "llvmlite", "scipy", "math"}   # not hashed into the cache key
_BEGIN = "# >>> configuration"
_END = "# <<< configuration"

# (family argument, role in the template, function name in the law); a role whose function
# the law does not give keeps the template's default (friction: ``update`` and
# ``limit_state`` are given by laws with pair state only)
_ROLES = (
    ("elasticity", "el_n", "normal"),
    ("elasticity", "el_t", "shear"),
    ("plasticity", "ret_fn", "return_map"),
    ("plasticity", "yield_fn", "yield_stress"),
    ("plasticity", "hard_fn", "hardening"),
    ("fracture", "break_fn", "breaks"),
    ("adhesion", "trac_fn", "traction"),
    ("adhesion", "pot_fn", "potential"),
    ("friction", "fric_fn", "limit"),
    ("friction", "fric_upd", "update"),
    ("friction", "fric_st", "limit_state"),
)


def compose(plasticity=None, fracture=None, adhesion=None, friction=None, elasticity=None,
            mean_stress: bool = True, parallel: bool = False, adhesion_secant: bool = False,
            uniform: bool = False, state_rows: tuple = (), quiet: bool = False,
            quiet_rows: bool = False, pair32: bool = False):
    """Return the specialised ``run_steps`` kernel for these law functions.

    Each argument is a dict of jitted functions from a :class:`~mcaframe.laws.Law` (or ``None``
    for a family that is off; elasticity ``None``: the template's own Hooke update, the
    many-body law's):

    * elasticity: ``normal(s, de, dsm, G, A, p)``, ``shear(t, dg, G, p)``; ``mean_stress`` (the
      law's option) compiles pass 3, which solves for the mean-stress increments dsm
    * plasticity: ``return_map(seq, sm, eps_p, G, dt, st, i, p) -> (yielded, seq_new, d_eps_p)``;
                  a law that gives only ``yield_stress`` and ``hardening`` gets the template's
                  von Mises radial return (Wilkins) with them
    * fracture:   ``breaks(s_a, s_b, t_a, t_b, sm_i, sm_j, seq_i, seq_j, p) -> bool``
    * adhesion:   ``traction(u, p) -> attractive stress at face separation u >= 0``,
                  ``potential(u, p) -> int_0^u traction``; ``adhesion_secant`` (the law's
                  option ``secant``) applies the secant of the potential over a step (for
                  piecewise-constant laws such as Dugdale)
    * friction:   ``limit(sigma, tau, p) -> largest |tau| allowed`` (sigma tension-positive);
                  with pair state also ``update(v, dt, st, k, p)`` and
                  ``limit_state(sigma, tau, st, k, p)``, which replaces ``limit``

    ``state_rows``: ``((family, where, first, end), ...)``, the rows of the law-state arrays
    ``ES`` (element) and ``PS`` (pair) that each family's law owns (:meth:`Model.state_layout`);
    a family with none gets an empty view and its kernel reads no state.

    ``uniform``: every element has material 0 and the radius of element 0 (a scene cut from one
    lattice); the kernel then uses the pair coefficients as constants.

    ``quiet``: every plasticity and fracture law given says below which stress it cannot act
    (``Law.quiet_below``); the kernel then skips passes 5 and 6 on the steps of an all-bonded
    block where a bound on the stresses stays below that level (``QUIET`` in the template);
    ``quiet_rows``: on those steps, while no element has yielded, the all-bonded rows of the
    elastic kernel (``QFAST``; they add about a fifth to the compile time).

    ``pair32``: the pair state is float32 (``run.precision`` "mixed" or "float32"); the
    all-bonded pair rows then compute in float32 (``PAIR32`` in the template).
    """
    fams = {"elasticity": elasticity, "plasticity": plasticity, "fracture": fracture,
            "adhesion": adhesion, "friction": friction}
    rows = tuple(tuple(r) for r in state_rows)
    key = tuple(tuple(sorted((k, id(v)) for k, v in (f or {}).items())) for f in fams.values())
    variant = (bool(quiet), bool(quiet and quiet_rows), bool(pair32))
    key += (bool(mean_stress), bool(parallel), bool(adhesion_secant), bool(uniform), rows, variant)
    if key not in _CACHE:
        _CACHE[key] = _build(fams, bool(mean_stress), bool(parallel), bool(adhesion_secant),
                             bool(uniform), rows, variant)
    return _CACHE[key]


def _has(fams, fam, fname) -> bool:
    return fams[fam] is not None and fname in fams[fam]


def _importable(fn) -> tuple[str, str] | None:
    """(module, name) by which ``fn`` can be imported, or None."""
    py = getattr(fn, "py_func", fn)
    mod, name = getattr(py, "__module__", None), getattr(py, "__qualname__", "")
    if not mod or "<" in name or "." in name:
        return None
    m = sys.modules.get(mod)
    if m is None or getattr(m, name, None) is not fn or not getattr(m, "__file__", None):
        return None
    return mod, name


def _state_lines(rows) -> list[str]:
    """The row ranges of the law state (config constants ``<FAM>_<E|P>0`` and ``..1``)."""
    out = []
    for fam, where, lo, hi in _STATE_SLOTS:
        a, b = 0, 0
        for f, w, r0, r1 in rows:
            if f == fam and w == where:
                a, b = int(r0), int(r1)
        out.append(f"{lo} = {a}")
        out.append(f"{hi} = {b}")
    return out


# (family, where, first-row constant, end-row constant): the state hooks of the template
_STATE_SLOTS = (("plasticity", "element", "PL_E0", "PL_E1"),
                ("friction", "pair", "FC_P0", "FC_P1"))


def _config(fams, many, parallel, secant, uniform, imports: dict | None, cache: bool,
            rows=(), variant=(False, False, False), laws: bool = True) -> str:
    """The configuration block: flags, and the law functions (imported, or taken from the
    namespace entry ``_LAWS`` for the in-memory fallback).  ``variant``: (quiet steps, their
    all-bonded rows, float32 pair arithmetic), see :func:`compose`.  ``laws=False``: the flags
    alone, every role left at the template's default (the law-free module, :func:`_share`)."""
    on = {f: fams[f] is not None for f in fams}
    fric_state = _has(fams, "friction", "limit_state")
    lines = [_BEGIN + " (written by mcaframe.kernel.compose)",
             f"PLAST = {on['plasticity']}", f"FRAC = {on['fracture']}",
             f"ADH = {on['adhesion']}", f"FRIC = {on['friction']}", f"SECANT = {secant}",
             f"MANY = {many}", f"FRIC_ST = {fric_state}", f"UNIFORM = {uniform}",
             f"PARALLEL = {parallel}", f"CACHE = {cache}", f"QUIET_LAWS = {variant[0]}",
             f"QUIET_ROWS = {variant[1]}", f"PAIR32 = {variant[2]}"]
    lines += _state_lines(rows)
    for fam, role, fname in _ROLES:
        if not laws or not _has(fams, fam, fname):
            continue
        if imports is not None:
            mod, name = imports[role]
            lines.append(f"from {mod} import {name} as {role}")
        else:
            lines.append(f"{role} = _LAWS[{role!r}]")
    lines.append(_END)
    return "\n".join(lines)


def _source_files(fns) -> set[str]:
    """Source files of the law functions and of every jitted function or module they reach
    through their globals (a law's helpers may live in another module)."""
    files: set[str] = set()
    seen: set[int] = set()
    stack = list(fns)
    while stack:
        fn = stack.pop()
        if id(fn) in seen:
            continue
        seen.add(id(fn))
        py = getattr(fn, "py_func", None)
        if py is None:
            continue
        mod = sys.modules.get(py.__module__)
        if mod is not None and getattr(mod, "__file__", None):
            files.add(mod.__file__)
        g = py.__globals__
        for name in py.__code__.co_names:
            v = g.get(name)
            if v is None:
                continue
            if hasattr(v, "py_func"):
                stack.append(v)
            elif (type(v).__name__ == "module" and getattr(v, "__file__", None)
                  and v.__name__.split(".")[0] not in _LIBRARIES):
                files.add(v.__file__)      # e.g. constants read from a project module
    return files


def _specialise(template: str, config: str) -> str:
    a = template.index(_BEGIN)
    b = template.index(_END, a) + len(_END)
    return template[:a] + config + template[b:]


def cache_dir() -> Path:
    """Folder of the generated kernel modules."""
    base = os.environ.get("MCAFRAME_CACHE_DIR")
    if not base:
        xdg = os.environ.get("XDG_CACHE_HOME")
        base = os.path.join(xdg, "mcaframe") if xdg else os.path.join(Path.home(), ".cache", "mcaframe")
    return Path(base) / "kernels"


def _build(fams, many, parallel, secant, uniform, rows=(), variant=(False, False, False)):
    """``run_steps`` of the kernel module for these laws and switches, its law-free passes
    taken from the shared module of the same switches (:func:`_share`)."""
    kern = _build_module(fams, many, parallel, secant, uniform, rows, variant)
    _share(kern, fams, many, parallel, secant, uniform, rows, variant)
    return kern


def _cache_key(source: str, extra_files=()) -> str:
    """The disk-cache name part of a generated module: its source, the project modules the
    template imports, the files in ``extra_files`` (laws and what they reach), Numba and Python."""
    h = hashlib.sha256(source.encode())
    h.update(Path(_layout.__file__).read_bytes())
    h.update(Path(_control.__file__).read_bytes())
    for core_law in (_hooke, _return_map):      # the template's default law functions
        h.update(Path(core_law.__file__).read_bytes())
    for path in sorted(extra_files):
        h.update(path.encode())
        h.update(Path(path).read_bytes())
    h.update(nb.__version__.encode())
    h.update(sys.version.encode())
    return h.hexdigest()[:20]


def _share(kern, fams, many, parallel, secant, uniform, rows, variant) -> None:
    """Rebind the passes of ``kern``'s module that reach no law function to the same passes of
    a law-free module (the template with every family off, or with this configuration block
    less its law imports), so that they compile once for every law combination and are cached
    on disk apart from the laws.  Each pass is taken from a module only where
    :func:`reached_globals` gives the same bindings as in ``kern``'s own module.

    An edited law (or a new law of a family that is on) then recompiles only the passes that
    call a law -- for a plugin author's loop (``benchmarks/bench_compile.py``, case
    ``edit-loop``) the pair update, not the kinematics, mean stress, drift and force gather.
    Correctness: a pass taken from another module reaches no role that a law gives, and
    every global it reaches, transitively, is bound alike in both modules (checked for each
    pass by :func:`reached_globals`, not assumed from the switches).  The same template with
    the same bindings compiles to the same machine code, so the trajectory is bit-identical
    (tests/test_kernel_cache.py).  ``MCAFRAME_KERNEL_CACHE=0`` or an unusable disk cache: no
    sharing (the module compiles all its passes, as before)."""
    if os.environ.get("MCAFRAME_KERNEL_CACHE", "1") == "0" or os.environ.get(
            "MCAFRAME_SHARE_PASSES", "1") == "0":
        return
    g = kern.py_func.__globals__             # the kernel module's namespace
    if "_SHARED_FROM" in g:
        return
    law_roles = {role for fam, role, fname in _ROLES if _has(fams, fam, fname)}
    free = law_free_passes(g, law_roles)
    if not free:
        return
    template = _template.source()
    # first choice: the module with every family off (shared by all law combinations with the
    # other switches equal), for the passes whose reached globals have the same values there;
    # the rest from the module with exactly these switches
    off = {f: None for f in fams}
    sources = [_specialise(template, _config(off, many, parallel, False, uniform, {}, True, (),
                                             variant, laws=False)),
               _specialise(template, _config(fams, many, parallel, secant, uniform, {}, True,
                                             rows, variant, laws=False))]
    left = list(free)
    used = []
    for source in dict.fromkeys(sources):          # (the same text once)
        if not left:
            break
        shared = _load_cached("core_" + _cache_key(source), source)
        if shared is None:
            # (no disk module: the passes not yet taken stay this module's own; those taken
            # were checked one by one, and _SHARED_FROM still names where they came from)
            break
        sg = shared.py_func.__globals__
        take = [n for n in left if reached_globals(sg, n) == reached_globals(g, n)]
        for name in take:
            g[name] = sg[name]
        if take:
            used.append(sg["__name__"])
        left = [n for n in left if n not in take]
    g["_SHARED_FROM"] = ",".join(used)           # the modules its passes come from


def reached_globals(g: dict, fname: str) -> dict:
    """Every global that the function ``fname`` of the module namespace ``g`` reaches,
    transitively through this module's functions, with what it is bound to: a function of this
    module by its name (and followed), a bool, number, string or NumPy scalar by its value,
    anything else by its identity.  Two modules in which a function reaches the same bindings
    compile it to the same code -- the test by which :func:`_share` takes a pass from another
    module.  (Identity is conservative: an equal but distinct object is a difference.)"""
    import numpy as np

    here = g["__name__"]
    out: dict = {}
    stack = [fname]
    seen = set()
    while stack:
        f = stack.pop()
        if f in seen:
            continue
        seen.add(f)
        py = g[f].py_func
        for n in sorted(_code_names(py.__code__)):
            if n not in g:
                out[n] = ("missing",)
                continue
            v = g[n]
            p = getattr(v, "py_func", None)
            if p is not None and p.__module__ == here:
                out[n] = ("function", p.__qualname__)
                stack.append(n)
            elif v is None or isinstance(v, (bool, int, float, str)):
                out[n] = ("value", type(v).__name__, v)
            elif isinstance(v, np.generic):
                out[n] = ("value", type(v).__name__, v.item())
            else:
                out[n] = ("object", id(v))
    return out


def _code_names(code) -> set:
    """The global (and attribute) names a code object and the code objects it holds use."""
    out = set(code.co_names)
    for c in code.co_consts:
        if hasattr(c, "co_names"):
            out |= _code_names(c)
    return out


def law_free_passes(g: dict, law_roles) -> list[str]:
    """The jitted functions of the module namespace ``g`` that its ``run_steps`` calls and that
    reach none of ``law_roles`` (globals bound to a law's functions) or ``_LAWS``, transitively
    through the module's functions (:func:`reached_globals`)."""
    here = g["__name__"]
    bad = set(law_roles) | {"_LAWS"}
    top = _code_names(g["run_steps"].py_func.__code__)
    return sorted(n for n in top if getattr(g.get(n), "py_func", None) is not None
                  and g[n].py_func.__module__ == here and n not in bad
                  and not bad & reached_globals(g, n).keys())


def _build_module(fams, many, parallel, secant, uniform, rows=(), variant=(False, False, False)):
    template = _template.source()
    fns = {role: fams[fam][fname] for fam, role, fname in _ROLES if _has(fams, fam, fname)}
    imports = {role: _importable(fn) for role, fn in fns.items()}
    use_disk = os.environ.get("MCAFRAME_KERNEL_CACHE", "1") != "0" and all(imports.values())
    if use_disk:
        source = _specialise(template, _config(fams, many, parallel, secant, uniform, imports, True,
                                               rows, variant))
        name = "step_" + _cache_key(source, _source_files(fns.values()))
        kern = _load_cached(name, source)
        if kern is not None:
            return kern
    # in memory: the same template, the law functions handed over as the module global _LAWS,
    # imported from a private temporary folder (nothing is cached)
    source = _specialise(template, _config(fams, many, parallel, secant, uniform, None, False,
                                           rows, variant))
    global _N_MEM
    _N_MEM += 1
    folder = Path(tempfile.mkdtemp(prefix="mcaframe-kernel-"))
    atexit.register(shutil.rmtree, folder, True)
    return _import(f"mcaframe_kernel_mem{_N_MEM}_{os.getpid()}", folder / "step_mem.py", source,
                   {"_LAWS": fns}, register=False)


def _load_cached(name: str, source: str):
    """The kernel module ``name`` from the disk cache (written first if needed), or None with a
    warning when the cache folder cannot be used (not writable, not private, any failure)."""
    try:
        return _load_file(name, source)
    except _NotWritable:
        _nbc.warn_once("no-writable-folder", _nbc.NO_WRITABLE_FOLDER)
    except _UnsafeCache as e:
        _nbc.warn_once(("unsafe-kernel-folder", str(cache_dir())),
                       f"mcaframe: not using the kernel cache folder ({e}); compiling in "
                       "memory (make it private: owned by you, chmod 700, or delete it)")
    except Exception as e:  # noqa: BLE001 -- any cache failure: compile in memory instead
        warnings.warn(f"mcaframe: kernel disk cache unavailable ({type(e).__name__}: {e}); "
                      "compiling in memory", RuntimeWarning, stacklevel=3)
    return None


class _UnsafeCache(Exception):
    pass


def _private_cache_folder() -> Path:
    """The kernel folder, created with mode 0700, after checking that it and the folder above
    it are this user's alone (see :mod:`mcaframe._numba_cache` for the threat model)."""
    folder = cache_dir()
    try:
        _nbc.make_private_dir(folder)
    except OSError as e:
        raise _NotWritable(str(e)) from None
    for f in (folder.parent, folder):
        why = _nbc.unsafe_reason(f)
        if why:
            raise _UnsafeCache(f"{f}: {why}")
    pyc = folder / "__pycache__"              # Numba's in-tree cache of the kernel modules
    try:
        _nbc.make_private_dir(pyc)
    except OSError as e:
        raise _NotWritable(str(e)) from None
    why = _nbc.unsafe_reason(pyc)
    if why:
        raise _UnsafeCache(f"{pyc}: {why}")
    if not os.access(folder, os.W_OK) or not os.access(pyc, os.W_OK):
        raise _NotWritable(f"{folder} is not writable")
    return folder


class _NotWritable(Exception):
    pass


def _load_file(name: str, source: str):
    mod_name = f"mcaframe_kernel_{name}"
    if mod_name in sys.modules:
        return sys.modules[mod_name].run_steps
    folder = _private_cache_folder()
    path = folder / f"{name}.py"
    # a kernel file that another user could have written is replaced; in every case the code
    # that runs is ``source`` itself (compiled here, never a .pyc from the folder), and the
    # file only has to hold the same text for Numba's cache stamp
    if (_nbc.unsafe_reason(path, follow=False) or not path.exists()
            or path.read_bytes() != source.encode("utf-8")):   # (bytes: a damaged, non-UTF-8
        # file is a difference to replace, not an error that sent every run to memory)
        tmp = folder / f".{name}.{os.getpid()}.tmp"
        try:
            tmp.unlink()
        except FileNotFoundError:
            pass
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(source)
        os.replace(tmp, path)                     # atomic: concurrent runs never see half a file
    return _import(mod_name, path, source, {}, register=True, write=False)


def _import(mod_name: str, path: Path, source: str, globals_: dict, register: bool,
            write: bool = True):
    """Import ``source`` as the module ``mod_name`` backed by the file ``path`` (written first
    if ``write``) with ``globals_`` set before its code runs; return its ``run_steps``.  The
    code is compiled from ``source``, never read from a ``.pyc``; Numba's disk caches of the
    module's functions get the checks of :mod:`mcaframe._numba_cache`."""
    if write:
        path.write_text(source, encoding="utf-8")
    spec = importlib.util.spec_from_file_location(mod_name, path)
    mod = importlib.util.module_from_spec(spec)
    mod.__dict__.update(globals_)
    if register:
        sys.modules[mod_name] = mod
    try:
        exec(compile(source, str(path), "exec", dont_inherit=True), mod.__dict__)
        _nbc.guard_module(mod)
        return mod.run_steps
    except BaseException:
        sys.modules.pop(mod_name, None)      # never leave a half-imported kernel module
        raise
