"""Checkpoints: the complete state as one HDF5 file, written atomically.

Layout: one HDF5 group per entry of ``groups`` holding one dataset per array (same name, same
dtype and shape, bit-exact; gzip level 1 + shuffle, both lossless), and five root attributes:
``format = "mcaframe-checkpoint"``, ``format_version = 2``, ``meta_json`` (``meta`` as a JSON
string), ``manifest_json`` and ``manifest_sha256``.  Nothing is pickled; reading executes nothing
from the file.

Checksums (format 2).  ``manifest_json`` lists, in order, every group and array with its dtype,
shape and the SHA-256 of its bytes, and the SHA-256 of ``meta_json``; ``manifest_sha256`` is the
SHA-256 of ``manifest_json``.  :func:`read_checkpoint` checks all of them, and the shape and
dtype of each dataset before reading it, so a damaged file (a bit flip anywhere, a cut, a
renamed array) gives either the exact state that was written or a ``UserError`` "damaged
checkpoint: ..." that names what is damaged.  Format-1 files (no checksums) are still read.

Atomicity: the file is written to a temporary file in the same directory, flushed, closed and
fsync'ed, then moved over ``path`` with :func:`os.replace` and the directory is fsync'ed.  A crash at
any point leaves either the old checkpoint or the new one at ``path``, never a partial file (a
crash may leave a ``.<name>.*.tmp`` file behind, which is never read).
"""
from __future__ import annotations

import hashlib
import json
import os
import pathlib
import uuid

import h5py
import numpy as np

from mcaframe.errors import UserError

FORMAT = "mcaframe-checkpoint"
FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)   # 1: before the checksums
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


def _digest(arr: np.ndarray) -> str:
    """SHA-256 of an array's dtype, shape and bytes (C order)."""
    h = hashlib.sha256()
    h.update(arr.dtype.str.encode())
    h.update(repr(tuple(int(n) for n in arr.shape)).encode())
    h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def write_checkpoint(path, groups: dict[str, dict[str, np.ndarray]], meta: dict) -> pathlib.Path:
    """Write ``groups`` (group name -> array name -> numpy array) and ``meta`` (JSON-serialisable)
    to ``path`` atomically, with checksums; returns the path.  Raises ``TypeError``/``ValueError``
    before touching the disk if an array has a non-numeric dtype, a name contains '/' or ``meta``
    is not JSON."""
    path = pathlib.Path(path)
    groups = _validated(groups)
    meta_json = json.dumps(meta, sort_keys=True, allow_nan=True)   # TypeError if not serialisable
    manifest = {"meta_sha256": _sha(meta_json),
                "groups": [[g, [[k, arr.dtype.str, [int(n) for n in arr.shape], _digest(arr)]
                                for k, arr in arrays.items()]]
                           for g, arrays in groups.items()]}
    manifest_json = json.dumps(manifest, sort_keys=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        with h5py.File(tmp, "w", track_order=True) as f5:
            f5.attrs["format"] = FORMAT
            f5.attrs["format_version"] = FORMAT_VERSION
            f5.attrs["meta_json"] = meta_json
            f5.attrs["manifest_json"] = manifest_json
            f5.attrs["manifest_sha256"] = _sha(manifest_json)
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


class _Damaged(Exception):
    """What is damaged, for the one-line message."""


def _text_attr(f5, name: str) -> str:
    raw = f5.attrs.get(name)
    if raw is None:
        raise _Damaged(f"the attribute {name!r} is missing")
    if isinstance(raw, bytes):
        raw = raw.decode("utf-8")
    if not isinstance(raw, str):
        raise _Damaged(f"the attribute {name!r} is not text")
    return raw


def _read_v2(f5) -> tuple[dict, dict]:
    manifest_json = _text_attr(f5, "manifest_json")
    if _sha(manifest_json) != _text_attr(f5, "manifest_sha256"):
        raise _Damaged("the table of checksums fails its own checksum")
    manifest = json.loads(manifest_json)
    meta_json = _text_attr(f5, "meta_json")
    if _sha(meta_json) != manifest["meta_sha256"]:
        raise _Damaged("the metadata (recipe, time step, step number, field names) fails its "
                       "checksum")
    meta = json.loads(meta_json)
    listed = {g: [a[0] for a in arrays] for g, arrays in manifest["groups"]}
    present = {g: list(grp.keys()) if isinstance(grp, h5py.Group) else None
               for g, grp in f5.items()}
    for g in present:
        if g not in listed:
            raise _Damaged(f"unexpected entry {g!r} at the root (a damaged name?)")
    groups: dict[str, dict[str, np.ndarray]] = {}
    for g, arrays in manifest["groups"]:
        if g not in present or present[g] is None:
            raise _Damaged(f"the group {g!r} is missing (a damaged name?)")
        extra = set(present[g]) - set(listed[g])
        if extra:
            raise _Damaged(f"unexpected array {g}/{sorted(extra)[0]} (a damaged name?)")
        groups[g] = {}
        for k, dtype, shape, digest in arrays:
            if k not in present[g]:
                raise _Damaged(f"the array {g}/{k} is missing (a damaged name?)")
            ds = f5[g][k]
            if not isinstance(ds, h5py.Dataset):
                raise _Damaged(f"{g}/{k} is not an array")
            if ds.dtype.str != dtype or list(ds.shape) != list(shape):
                raise _Damaged(f"the array {g}/{k} has dtype {ds.dtype.str} and shape "
                               f"{tuple(ds.shape)}, its checksum entry says {dtype} {tuple(shape)}")
            try:
                arr = np.asarray(ds[()], dtype=np.dtype(dtype))
            except Exception as e:  # noqa: BLE001 -- a damaged chunk or filter stream
                raise _Damaged(f"the array {g}/{k} cannot be read ({type(e).__name__}: "
                               f"{str(e)[:120]})") from None
            if _digest(arr) != digest:
                raise _Damaged(f"the array {g}/{k} fails its checksum")
            groups[g][k] = arr
    return groups, meta


def _read_v1(f5) -> tuple[dict, dict]:
    meta_raw = f5.attrs.get("meta_json", "{}")
    if isinstance(meta_raw, bytes):
        meta_raw = meta_raw.decode("utf-8")
    meta = json.loads(meta_raw)
    groups: dict[str, dict[str, np.ndarray]] = {}
    for g, grp in f5.items():
        if not isinstance(grp, h5py.Group):
            raise _Damaged(f"unexpected dataset {g!r} at the checkpoint root")
        groups[g] = {}
        for k, ds in grp.items():
            if not isinstance(ds, h5py.Dataset) or ds.dtype.kind not in _KINDS:
                raise _Damaged(f"unexpected entry {g}/{k}")
            groups[g][k] = np.asarray(ds[()], dtype=ds.dtype)
    return groups, meta


def read_checkpoint(path) -> tuple[dict[str, dict[str, np.ndarray]], dict]:
    """Read a checkpoint written by :func:`write_checkpoint`: ``(groups, meta)`` with every array
    in its stored dtype and shape, checked against the stored checksums.  A missing, foreign or
    damaged file raises :class:`~mcaframe.errors.UserError` (a damaged one: "damaged checkpoint:
    <what>")."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise UserError("checkpoint file not found", file=str(path))
    try:
        f5 = h5py.File(path, "r")
    except Exception as e:  # noqa: BLE001 -- whatever the HDF5 library makes of the bytes
        with open(path, "rb") as fh:
            head = fh.read(8)
        if head == b"\x89HDF\r\n\x1a\n":
            # an HDF5 file that the library cannot open: cut short or damaged (checkpoints are
            # written atomically, so this is a copy or a disk fault, not a crash of the run)
            raise UserError(f"damaged checkpoint: damaged or truncated HDF5 file ({e})",
                            file=str(path),
                            allowed="an intact checkpoint; the run writes each one whole "
                                    "(temporary file, then rename)") from None
        raise UserError(f"not an HDF5 file, cannot read it as a checkpoint (a damaged "
                        f"checkpoint, or another kind of file: {e})", file=str(path)) from None
    try:
        with f5:
            fmt = f5.attrs.get("format")
            if isinstance(fmt, bytes):
                fmt = fmt.decode("utf-8", "replace")
            if fmt != FORMAT:
                raise UserError(f"HDF5 file is not an mcaframe checkpoint, or a damaged checkpoint "
                                f"(no format='{FORMAT}' attribute)", file=str(path))
            try:
                version = int(f5.attrs.get("format_version", -1))
            except (TypeError, ValueError):
                version = -1
            if version not in READABLE_VERSIONS:
                raise UserError("damaged checkpoint, or an unsupported checkpoint format version",
                                file=str(path), value=version,
                                allowed=", ".join(map(str, READABLE_VERSIONS)))
            return _read_v2(f5) if version == 2 else _read_v1(f5)
    except UserError:
        raise
    except _Damaged as e:
        raise UserError(f"damaged checkpoint: {e}", file=str(path),
                        allowed="an intact checkpoint (the file was changed after it was "
                                "written: a disk fault or a bad copy)") from None
    except Exception as e:  # noqa: BLE001 -- damaged structure, bad JSON, anything h5py raises
        raise UserError(f"damaged checkpoint ({type(e).__name__}: {str(e)[:200]})",
                        file=str(path)) from None
