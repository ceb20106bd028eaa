"""Checkpoints: the complete state as one HDF5 file, written atomically.

Layout: one HDF5 group per entry of ``groups`` holding one dataset per array (same name, same
dtype and shape, bit-exact; gzip level 1 + shuffle, both lossless), and three root attributes:
``format = "mcaframe-checkpoint"``, ``format_version = 1`` and ``meta_json`` (``meta`` as a JSON
string).  Nothing is pickled; reading executes nothing from the file.

Atomicity: the file is written to a temporary file in the same directory, flushed, closed and
fsync'ed, then moved over ``path`` with :func:`os.replace` and the directory is fsync'ed.  A crash at
any point leaves either the old checkpoint or the new one at ``path``, never a partial file (a
crash may leave a ``.<name>.*.tmp`` file behind, which is never read).
"""
from __future__ import annotations

import json
import os
import pathlib
import uuid

import h5py
import numpy as np

from mcaframe.errors import UserError

FORMAT = "mcaframe-checkpoint"
FORMAT_VERSION = 1
_KINDS = "biufc"      # bool, signed, unsigned, float, complex


def _check_name(name, what: str) -> str:
    if not isinstance(name, str) or not name or "/" in name or name in (".", ".."):
        raise ValueError(f"checkpoint {what} name must be a non-empty string without '/': {name!r}")
    return name


def _validated(groups: dict) -> dict[str, dict[str, np.ndarray]]:
    out: dict[str, dict[str, np.ndarray]] = {}
    for g, arrays in groups.items():
        _check_name(g, "group")
        if not isinstance(arrays, dict):
            raise TypeError(f"checkpoint group {g!r} must be a dict of arrays, got {type(arrays).__name__}")
        out[g] = {}
        for k, a in arrays.items():
            _check_name(k, "array")
            arr = np.asarray(a)
            if arr.dtype.kind not in _KINDS or arr.dtype.fields is not None:
                raise TypeError(f"checkpoint array {g}/{k}: dtype {arr.dtype} is not a plain numeric "
                                "or bool dtype (only those are stored)")
            out[g][k] = arr
    return out


def _fsync_dir(directory: pathlib.Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return                       # e.g. platforms that cannot open directories
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_checkpoint(path, groups: dict[str, dict[str, np.ndarray]], meta: dict) -> pathlib.Path:
    """Write ``groups`` (group name -> array name -> numpy array) and ``meta`` (JSON-serialisable)
    to ``path`` atomically; returns the path.  Raises ``TypeError``/``ValueError`` before touching
    the disk if an array has a non-numeric dtype, a name contains '/' or ``meta`` is not JSON."""
    path = pathlib.Path(path)
    groups = _validated(groups)
    meta_json = json.dumps(meta, sort_keys=True)          # TypeError if not serialisable
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        with h5py.File(tmp, "w", track_order=True) as f5:
            f5.attrs["format"] = FORMAT
            f5.attrs["format_version"] = FORMAT_VERSION
            f5.attrs["meta_json"] = meta_json
            for g, arrays in groups.items():
                grp = f5.create_group(g, track_order=True)
                for k, arr in arrays.items():
                    if arr.ndim == 0 or arr.size == 0:
                        grp.create_dataset(k, data=arr)
                    else:
                        grp.create_dataset(k, data=arr, compression="gzip", compression_opts=1,
                                           shuffle=True)
            f5.flush()
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    _fsync_dir(path.parent if str(path.parent) else pathlib.Path("."))
    return path


def read_checkpoint(path) -> tuple[dict[str, dict[str, np.ndarray]], dict]:
    """Read a checkpoint written by :func:`write_checkpoint`: ``(groups, meta)`` with every array
    in its stored dtype and shape.  A missing, foreign or damaged file raises
    :class:`~mcaframe.errors.UserError`."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise UserError("checkpoint file not found", file=str(path))
    try:
        f5 = h5py.File(path, "r")
    except OSError as e:
        with open(path, "rb") as fh:
            head = fh.read(8)
        if head == b"\x89HDF\r\n\x1a\n":
            # an HDF5 file that the library cannot open: cut short or damaged (checkpoints are
            # written atomically, so this is a copy or a disk fault, not a crash of the run)
            raise UserError(f"damaged or truncated HDF5 checkpoint ({e})", file=str(path),
                            allowed="an intact checkpoint; the run writes each one whole "
                                    "(temporary file, then rename)") from None
        raise UserError(f"not an HDF5 file, cannot read it as a checkpoint ({e})", file=str(path)) from None
    try:
        with f5:
            if f5.attrs.get("format") != FORMAT:
                raise UserError(f"HDF5 file is not an mcaframe checkpoint (no format='{FORMAT}' attribute)",
                                file=str(path))
            version = int(f5.attrs.get("format_version", -1))
            if version != FORMAT_VERSION:
                raise UserError("unsupported checkpoint format version", file=str(path), value=version,
                                allowed=str(FORMAT_VERSION))
            meta_raw = f5.attrs.get("meta_json", "{}")
            if isinstance(meta_raw, bytes):
                meta_raw = meta_raw.decode("utf-8")
            meta = json.loads(meta_raw)
            groups: dict[str, dict[str, np.ndarray]] = {}
            for g, grp in f5.items():
                if not isinstance(grp, h5py.Group):
                    raise UserError(f"unexpected dataset {g!r} at the checkpoint root", file=str(path))
                groups[g] = {}
                for k, ds in grp.items():
                    if not isinstance(ds, h5py.Dataset) or ds.dtype.kind not in _KINDS:
                        raise UserError(f"unexpected entry {g}/{k} in checkpoint", file=str(path))
                    groups[g][k] = np.asarray(ds[()], dtype=ds.dtype)
            return groups, meta
    except UserError:
        raise
    except (OSError, KeyError, ValueError, TypeError) as e:   # damaged file, bad JSON
        raise UserError(f"damaged checkpoint ({type(e).__name__}: {e})", file=str(path)) from None
