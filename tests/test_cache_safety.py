"""The kernel cache must not run code that someone else wrote, must survive damaged files and
must not stop mcaframe when no folder is writable (issue 18, items 8, 9 and 15).

The cache machinery of ``mcaframe.kernel`` is exercised with a tiny generated module (one
cached Numba function named ``run_steps``): the same path as the real kernel (folder checks,
the module compiled from its source, Numba's index and data files), at a compile cost of a
fraction of a second instead of ten.  Each case runs in fresh processes, as a later run would.
"""
from __future__ import annotations

import json
import os
import pickle
import py_compile
import shutil
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NAME = "step_cachesafetytest0001"
SRC = textwrap.dedent("""
    import numba as nb

    @nb.njit(cache=True)
    def run_steps(x):
        return x * 2.0 + 1.0
""")

CHILD = textwrap.dedent("""
    import json, sys, warnings
    warnings.simplefilter("always")
    sys.path.insert(0, {root!r})
    from mcaframe import kernel as K
    f = K._load_cached({name!r}, {src!r})
    if f is None:                            # what compose does: the in-memory kernel
        import tempfile, pathlib
        d = pathlib.Path(tempfile.mkdtemp())
        f = K._import("mem", d / "m.py", {src!r}.replace("cache=True", "cache=False"), {{}},
                      register=False)
    v = f(3.0)
    print(json.dumps({{"v": v, "hits": sum(f.stats.cache_hits.values()),
                      "misses": sum(f.stats.cache_misses.values())}}))
""")


def _child(cache: Path, env_extra=None):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(MCAFRAME_CACHE_DIR=str(cache), **(env_extra or {}))
    r = subprocess.run([sys.executable, "-c", CHILD.format(root=str(ROOT), name=NAME, src=SRC)],
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "Traceback" not in r.stderr, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1]), r.stderr


def _numba_files(cache: Path, ext: str):
    return sorted((cache / "kernels" / "__pycache__").glob(f"{NAME}.run_steps-*{ext}"))


class _Payload:
    """A pickle that creates ``marker`` when it is loaded (what an attacker would plant)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


@pytest.fixture(scope="module")
def warm_cache(tmp_path_factory) -> Path:
    """A cache folder after a first run (compiled and saved), copied for each test."""
    cache = tmp_path_factory.mktemp("warm") / "cache"
    out, err = _child(cache)
    assert out["v"] == 7.0 and out["misses"] == 1 and "RuntimeWarning" not in err, err
    return cache


@pytest.fixture
def _warm(warm_cache):
    def copy(tmp_path) -> Path:
        cache = tmp_path / "cache"
        shutil.copytree(warm_cache, cache, copy_function=shutil.copy2)
        for d in (cache, cache / "kernels", cache / "kernels" / "__pycache__"):
            os.chmod(d, stat.S_IMODE(warm_cache.stat().st_mode))
        return cache
    return copy


# ---------------------------------------------------------------------------------- item 8
def test_cache_folders_are_created_private(warm_cache):
    cache = warm_cache
    for d in (cache, cache / "kernels", cache / "kernels" / "__pycache__"):
        assert stat.S_IMODE(d.stat().st_mode) == 0o700, (d, oct(d.stat().st_mode))


def test_warm_cache_is_a_quiet_hit(_warm, tmp_path):
    out, err = _child(_warm(tmp_path))
    assert out["hits"] == 1 and out["misses"] == 0 and "RuntimeWarning" not in err, err


@pytest.mark.parametrize("how", ["world-writable", "other-owner"])
def test_planted_pickle_in_the_numba_index_is_never_loaded(_warm, tmp_path, how):
    cache = _warm(tmp_path)
    (nbi,) = _numba_files(cache, ".nbi")
    marker = tmp_path / "pwned"
    nbi.write_bytes(pickle.dumps(_Payload(marker)))
    if how == "world-writable":
        os.chmod(nbi, 0o666)
    else:
        if os.geteuid() != 0:
            pytest.skip("chown to another user needs root")
        os.chown(nbi, 65534, 65534)
    out, err = _child(cache)
    assert not marker.exists(), "the planted pickle ran"
    assert out["v"] == 7.0
    assert err.count("ignoring the compiled-code cache file") == 1, err
    assert ("writable by group and others" if how == "world-writable" else "owned by uid 65534") in err
    # the planted file was replaced by an own one: the next run loads from disk, quietly
    out, err = _child(cache)
    assert not marker.exists() and out["hits"] == 1 and "RuntimeWarning" not in err, err


def test_planted_pyc_of_the_kernel_module_is_never_run(_warm, tmp_path):
    cache = _warm(tmp_path)
    marker = tmp_path / "pwned"
    kern = cache / "kernels"
    evil = tmp_path / "evil.py"
    evil.write_text(f"import os\nos.mkdir({str(marker)!r})\n" + SRC)
    # an unchecked-hash .pyc is used by Python's import system without looking at the source
    for tag in (sys.implementation.cache_tag,):
        py_compile.compile(str(evil), cfile=str(kern / "__pycache__" / f"{NAME}.{tag}.pyc"),
                           invalidation_mode=py_compile.PycInvalidationMode.UNCHECKED_HASH)
    out, _ = _child(cache)
    assert not marker.exists(), "the planted .pyc ran"
    assert out["v"] == 7.0


@pytest.mark.parametrize("which", ["kernels", "base"])
def test_group_writable_cache_folder_is_refused(_warm, tmp_path, which):
    cache = _warm(tmp_path)
    folder = cache / "kernels" if which == "kernels" else cache
    os.chmod(folder, 0o775)
    (nbi,) = _numba_files(cache, ".nbi")
    marker = tmp_path / "pwned"
    nbi.write_bytes(pickle.dumps(_Payload(marker)))
    os.chmod(nbi, 0o600)                     # owned by us: only the folder is wrong
    out, err = _child(cache)
    assert not marker.exists()
    assert out["v"] == 7.0 and out["hits"] == 0
    assert err.count("not using the kernel cache folder") == 1, err
    assert "writable by group" in err


def test_kernel_file_written_by_another_user_is_replaced(_warm, tmp_path):
    cache = _warm(tmp_path)
    py = cache / "kernels" / f"{NAME}.py"
    os.chmod(py, 0o666)
    out, _ = _child(cache)
    assert out["v"] == 7.0
    assert not stat.S_IMODE(py.stat().st_mode) & 0o022


# ---------------------------------------------------------------------------------- item 9
@pytest.mark.parametrize("damage", ["truncated-data", "flipped-data", "garbage-index"])
def test_damaged_numba_cache_file_is_replaced_after_one_warning(_warm, tmp_path, damage):
    cache = _warm(tmp_path)
    what, ext = damage.split("-")[0], ".nbc" if damage.endswith("data") else ".nbi"
    (f,) = _numba_files(cache, ext)
    blob = f.read_bytes()
    if what == "truncated":
        f.write_bytes(blob[: len(blob) // 2])
    elif what == "garbage":
        f.write_bytes(os.urandom(len(blob)))
    else:                                    # one flipped bit in the machine code's pickle
        b = bytearray(blob)
        b[len(b) * 2 // 3] ^= 0x10
        f.write_bytes(bytes(b))
    out, err = _child(cache)
    assert out["v"] == 7.0 and out["misses"] == 1
    if ext == ".nbc":
        assert err.count("damaged compiled-code cache") == 1, err
    assert "Traceback" not in err
    # replaced: the next run is a quiet cache hit
    out, err = _child(cache)
    assert out["hits"] == 1 and out["misses"] == 0 and "RuntimeWarning" not in err, err


# --------------------------------------------------------------------------------- item 15
READONLY = textwrap.dedent("""
    set -e
    mount --bind {root} {root} && mount -o remount,ro,bind {root}
    mount --bind {home} {home} && mount -o remount,ro,bind {home}
    cd {home}
    exec {py} -W always -c '
    import sys, json
    sys.path.insert(0, "{root}")
    from mcaframe import kernel as K
    import mcaframe.system as S           # its neighbour search is a cached Numba function
    import numpy as np
    try:
        K._private_cache_folder()
        folder = "usable"
    except K._NotWritable:
        folder = "not writable"
    print(json.dumps({{"folder": folder}}))
    '
""")


def _can_unshare() -> bool:
    if not shutil.which("unshare"):
        return False
    r = subprocess.run(["unshare", "-rm", "true"], capture_output=True)
    return r.returncode == 0


@pytest.mark.skipif(not _can_unshare(), reason="needs unshare -rm for a read-only mount")
def test_read_only_package_and_home_fall_back_with_one_warning(tmp_path):
    home = tmp_path / "home"
    home.mkdir()
    script = READONLY.format(root=str(ROOT), home=str(home), py=sys.executable)
    env = {k: v for k, v in os.environ.items()
           if k not in ("MCAFRAME_CACHE_DIR", "NUMBA_CACHE_DIR", "XDG_CACHE_HOME")}
    env["HOME"] = str(home)
    r = subprocess.run(["unshare", "-rm", "sh", "-c", script], capture_output=True, text=True,
                       env=env, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "Traceback" not in r.stderr
    assert r.stderr.count("no writable folder for the compiled-code cache") == 1, r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1]) == {"folder": "not writable"}


# ------------------------------------------------------- the real kernel, end to end (slow)
REAL = textwrap.dedent("""
    import json, sys, warnings
    warnings.simplefilter("always")
    sys.path[:0] = [{root!r}, {plugins!r}]
    import numpy as np
    from mcaframe.lattice import Rectangle, hex_points
    from mcaframe.system import Material, SceneData, System
    from mcaframe.integrator import Integrator
    from mcaframe.model import build_model
    from mcaframe import layout as L
    d = 25e-6
    pts = hex_points(Rectangle(0, 8 * d, 0, 6 * d), d)
    n = len(pts)
    sc = SceneData(x=pts, d=d, thickness=d, body=np.zeros(n, np.int32), group=np.zeros(n, np.int8),
                   bcmask=np.zeros(n, np.int32), bcv=np.zeros((n, 2)),
                   materials=[Material(7800.0, 206e9, 0.28)], material=np.zeros(n, np.int32))
    s = System(sc)
    s.E[L.EVX] = 2.0 * np.sin(s.E[L.EY] / (3 * d))
    it = Integrator(s, build_model({{}}, {{}}), damping=0.0)
    it.advance(30)
    k = it.kernel
    print(json.dumps({{"hits": sum(k.stats.cache_hits.values()),
                      "misses": sum(k.stats.cache_misses.values()),
                      "state": s.E.ravel().tolist()}}))
""")


@pytest.mark.slow
def test_real_kernel_with_a_truncated_cache_file_recompiles_once_and_replaces_it(tmp_path):
    """The composed step kernel (about 10 s to compile): a truncated data file gives one warning
    and the same state, and the next process loads the replaced file (a cache hit)."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["MCAFRAME_CACHE_DIR"] = str(tmp_path / "cache")
    code = REAL.format(root=str(ROOT), plugins=str(ROOT / "plugins"))

    def run():
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                           timeout=600)
        assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-3000:]
        return json.loads(r.stdout.strip().splitlines()[-1]), r.stderr

    first, _ = run()
    data = sorted((tmp_path / "cache" / "kernels" / "__pycache__").glob("step_*.run_steps-*.nbc"))
    assert len(data) == 1
    blob = data[0].read_bytes()
    data[0].write_bytes(blob[: len(blob) // 3])
    second, err = run()
    assert err.count("damaged compiled-code cache") == 1, err
    assert second["misses"] >= 1 and second["state"] == first["state"]
    third, err = run()
    assert third["hits"] >= 1 and third["misses"] == 0 and "RuntimeWarning" not in err, err
    assert third["state"] == first["state"]
