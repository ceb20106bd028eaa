"""Guards around Numba's on-disk cache: who may have written it, whether it is intact, and what
to do when no folder is writable.

Threat model.  A Numba cache file is executable: its index and data files are pickles (loading
one runs whatever it names) and the data holds machine code.  So anyone who can write to the
cache folder can run code as the user.  mcaframe therefore uses a cache folder, or a file in it,
only when it is owned by the user and is not writable by the group or by others
(:func:`unsafe_reason`).  A folder that fails the check is not used at all (the kernel is
compiled in memory, with a warning); a file that fails it is deleted (it is never read) and
recompiled.  The folders mcaframe creates are mode 0700.

Integrity.  A truncated or garbage cache file (a full disk, a crash of another process, a disk
fault) would give a traceback on every later run.  The data files written through
:class:`SafeFunctionCache` carry a SHA-256 of their content; a file that fails it, or that does
not load for any other reason, is reported once (a ``RuntimeWarning``), deleted and recompiled,
and the new file replaces it.

No writable folder.  With a read-only package and no writable HOME, Numba raises at import
("cannot cache function ...: no locator available").  :func:`install_fallback_locator` (run when
the package is imported) adds a last locator that puts the cache in a private temporary folder
of the process: the functions are compiled in every process, with one warning.
"""
from __future__ import annotations

import atexit
import hashlib
import os
import pickle
import shutil
import stat
import tempfile
import warnings

from numba.core import caching as _nc

NO_WRITABLE_FOLDER = (
    "mcaframe: no writable folder for the compiled-code cache (read-only package folder and "
    "cache folder, e.g. a read-only HOME); compiling in memory, so every run compiles again "
    "(set MCAFRAME_CACHE_DIR and NUMBA_CACHE_DIR to a writable folder to keep the compiled code)")

_WARNED: set = set()
_MAGIC = b"MCAFRAME-NBC1\n"       # header of a checksummed data file: magic, sha256, pickle


def warn_once(key, message: str) -> None:
    """One ``RuntimeWarning`` per ``key`` and process."""
    if key in _WARNED:
        return
    _WARNED.add(key)
    warnings.warn(message, RuntimeWarning, stacklevel=3)


def unsafe_reason(path, *, follow: bool = True) -> str | None:
    """Why ``path`` must not be trusted as (part of) a code cache, or None when it may.

    Trusted: owned by the effective user and not writable by group or others; with
    ``follow=False`` also not a symbolic link.  A missing path is None (nothing to trust)."""
    try:
        st = os.stat(path) if follow else os.lstat(path)
    except FileNotFoundError:
        return None
    except OSError as e:
        return f"cannot check it ({e.strerror or e})"
    if stat.S_ISLNK(st.st_mode):
        return "it is a symbolic link"
    if st.st_uid != os.geteuid():
        return f"it is owned by uid {st.st_uid}, not by this user (uid {os.geteuid()})"
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        who = " and ".join(w for w, bit in (("group", stat.S_IWGRP), ("others", stat.S_IWOTH))
                           if st.st_mode & bit)
        return f"it is writable by {who} (mode {stat.S_IMODE(st.st_mode):o})"
    return None


def make_private_dir(path) -> None:
    """Create ``path`` (and missing parents) with mode 0700; an existing folder is left as is."""
    path = os.fspath(path)
    if os.path.isdir(path):
        return
    parent = os.path.dirname(path.rstrip(os.sep))
    if parent and not os.path.isdir(parent):
        make_private_dir(parent)
    try:
        os.mkdir(path, 0o700)
    except FileExistsError:
        return
    os.chmod(path, 0o700)                       # whatever the umask


class CacheDamaged(Exception):
    pass


class CheckedCacheFile(_nc.IndexDataCacheFile):
    """Numba's index/data files, with a SHA-256 in front of each data file's pickle."""

    def _save_data(self, name, data):
        raw = self._dump(data)
        with self._open_for_write(self._data_path(name)) as f:
            f.write(_MAGIC + hashlib.sha256(raw).digest() + raw)

    def _load_data(self, name):
        path = self._data_path(name)
        with open(path, "rb") as f:
            blob = f.read()
        if blob.startswith(_MAGIC):
            digest, raw = blob[len(_MAGIC):len(_MAGIC) + 32], blob[len(_MAGIC) + 32:]
            if hashlib.sha256(raw).digest() != digest:
                raise CacheDamaged(f"{path} fails its checksum ({len(blob)} bytes)")
        else:
            raw = blob                          # written without the checksum (older mcaframe)
        return pickle.loads(raw)


class SafeFunctionCache(_nc.FunctionCache):
    """Numba's per-function cache that reads only files this user alone can have written, and
    that recompiles (once, with a warning) instead of failing on a damaged file."""

    def _label(self) -> str:
        return self._impl.filename_base

    def _own_files(self):
        base = self._impl.filename_base
        try:
            names = os.listdir(self._cache_path)
        except OSError:
            return []
        return [os.path.join(self._cache_path, n) for n in sorted(names) if n.startswith(base)]

    def _remove(self, files) -> bool:
        ok = True
        for p in files:
            try:
                os.unlink(p)
            except FileNotFoundError:
                pass
            except OSError:
                ok = False
        return ok

    def _trusted(self) -> bool:
        """Check the cache folder and this function's files; drop an untrusted file, and stop
        using the disk cache for this function when the folder itself is untrusted."""
        why = unsafe_reason(self._cache_path)
        if why:
            warn_once(("folder", self._cache_path),
                      f"mcaframe: not using the compiled-code cache folder {self._cache_path}: "
                      f"{why}; compiling in memory (make it private: chmod 700, owned by you)")
            self.disable()
            return False
        for p in self._own_files():
            why = unsafe_reason(p, follow=False)
            if why:
                warn_once(("file", p), f"mcaframe: ignoring the compiled-code cache file {p}: "
                                       f"{why}; it was deleted and is recompiled")
                if not self._remove([p]):
                    self.disable()
                    return False
        return True

    def load_overload(self, sig, target_context):
        if not self._enabled or not self._trusted():
            return None
        try:
            return super().load_overload(sig, target_context)
        except Exception as e:  # noqa: BLE001 -- any unreadable cache entry: recompile
            warn_once(("damaged", self._cache_path, self._label()),
                      f"mcaframe: damaged compiled-code cache for {self._label()} in "
                      f"{self._cache_path} ({type(e).__name__}: {str(e)[:200]}); recompiling "
                      "and replacing it")
            self._remove(self._own_files())
            return None

    def save_overload(self, sig, data):
        if not self._enabled or not self._trusted():
            return
        try:
            super().save_overload(sig, data)
        except Exception:  # noqa: BLE001 -- e.g. an index that does not load: start afresh
            self._remove(self._own_files())
            try:
                super().save_overload(sig, data)
            except Exception as e:  # noqa: BLE001
                warn_once(("save", self._cache_path),
                          f"mcaframe: cannot write the compiled-code cache in {self._cache_path} "
                          f"({type(e).__name__}: {e}); continuing without it")


def guard(dispatcher) -> None:
    """Put the guards on a Numba dispatcher's disk cache (no effect without one)."""
    c = getattr(dispatcher, "_cache", None)
    if type(c) is _nc.FunctionCache:
        c.__class__ = SafeFunctionCache
        if type(c._cache_file) is _nc.IndexDataCacheFile:
            c._cache_file.__class__ = CheckedCacheFile


def guard_module(module) -> None:
    """:func:`guard` every cached dispatcher defined in ``module``."""
    for v in list(vars(module).values()):
        if hasattr(v, "py_func") and getattr(v.py_func, "__module__", None) == module.__name__:
            guard(v)


# --- read-only package and HOME: a private per-process cache folder ---------------------------
_PROCESS_DIR: list[str] = []


def _process_dir() -> str:
    if not _PROCESS_DIR:
        d = tempfile.mkdtemp(prefix="mcaframe-numba-")
        atexit.register(shutil.rmtree, d, True)
        _PROCESS_DIR.append(d)
    return _PROCESS_DIR[0]


class ProcessCacheLocator(_nc._SourceFileBackedLocatorMixin, _nc._CacheLocator):
    """The last resort: a cache folder private to this process (removed at exit)."""

    def __init__(self, py_func, py_file):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        self._cache_path = os.path.join(_process_dir(), self.get_suitable_cache_subpath(py_file))

    def get_cache_path(self):
        return self._cache_path

    @classmethod
    def from_function(cls, py_func, py_file):
        if not os.path.exists(py_file):
            return None
        try:
            self = cls(py_func, py_file)
            self.ensure_cache_path()
        except OSError:
            return None
        warn_once("no-writable-folder", NO_WRITABLE_FOLDER)
        return self


def install_fallback_locator() -> None:
    locs = _nc.CacheImpl._locator_classes
    if ProcessCacheLocator not in locs:
        locs.append(ProcessCacheLocator)
