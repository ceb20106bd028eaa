"""The composed kernel's on-disk cache (mcaframe.kernel).

Expectations: a second fresh process loads the compiled kernel from disk (Numba reports a cache
hit and no miss); the cached kernel computes exactly what the in-memory kernel computes (same
source, same arithmetic); an edit of a law's module gives a new kernel file (no stale machine
code); a law that cannot be imported by name still works, without a disk cache.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numba as nb
import numpy as np

from mcaframe import kernel as K

ROOT = Path(__file__).resolve().parents[1]

CHILD = textwrap.dedent("""
    import json, sys
    sys.path[:0] = [{root!r}, {plugins!r}, {extra!r}]
    import numpy as np
    from mcaframe.lattice import Rectangle, hex_points
    from mcaframe.system import Material, SceneData, System
    from mcaframe.integrator import Integrator
    from mcaframe.model import build_model
    laws = json.loads({laws!r})
    d = 25e-6
    pts = hex_points(Rectangle(0, 12 * d, 0, 10 * d), d)
    n = len(pts)
    sc = SceneData(x=pts, d=d, thickness=d, body=np.zeros(n, np.int32), group=np.zeros(n, np.int8),
                   bcmask=np.zeros(n, np.int32), bcv=np.zeros((n, 2)),
                   materials=[Material(7800.0, 206e9, 0.28)],
                   material=np.zeros(n, np.int32))
    s = System(sc)
    from mcaframe import layout as L
    s.E[L.EVX] = 2.0 * np.sin(s.E[L.EY] / (3 * d))
    s.E[L.EVY] = 0.0
    it = Integrator(s, build_model(laws, {{}}), damping=0.0)
    it.advance(60)
    k = it.kernel
    np.save({out!r}, np.concatenate([s.E.ravel(), s.PF.ravel()]))
    print(json.dumps({{"hits": sum(k.stats.cache_hits.values()) if hasattr(k, "stats") else -1,
                      "misses": sum(k.stats.cache_misses.values()) if hasattr(k, "stats") else -1,
                      "shared": k.py_func.__globals__.get("_SHARED_FROM")}}))
""")

LAWS = {"plasticity": {"law": "wilkins", "yield_stress": 300e6, "hardening_modulus": 1e9},
        "fracture": {"law": "von_mises", "tensile_strength": 2e9},
        "friction": {"law": "coulomb", "coefficient": 0.3}}


def _child(tmp_path, tag, env_extra, laws=LAWS, extra=""):
    out = tmp_path / f"{tag}.npy"
    code = CHILD.format(root=str(ROOT), plugins=str(ROOT / "plugins"), extra=extra or str(ROOT),
                        laws=json.dumps(laws), out=str(out))
    env = dict(os.environ, MCAFRAME_CACHE_DIR=str(tmp_path / "cache"), **env_extra)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1]), np.load(out)


def test_second_process_loads_kernel_from_disk_and_matches_in_memory_kernel(tmp_path):
    first, a = _child(tmp_path, "first", {})
    files = list((tmp_path / "cache" / "kernels").glob("step_*.py"))
    assert len(files) == 1
    assert first["misses"] >= 1                      # compiled (and saved) in the first process
    second, b = _child(tmp_path, "second", {})
    assert second["hits"] >= 1 and second["misses"] == 0, second
    mem, c = _child(tmp_path, "mem", {"MCAFRAME_KERNEL_CACHE": "0"})
    assert np.isfinite(a).all()
    np.testing.assert_array_equal(a, b)
    # the disk kernel takes its law-free passes from the shared module; the in-memory kernel
    # compiles every pass itself: the same machine code, so the same bits
    names = first["shared"].split(",")
    assert names and all(n.startswith("mcaframe_kernel_core_") for n in names), first
    files = {f.stem for f in (tmp_path / "cache" / "kernels").glob("core_*.py")}
    assert files == {n[len("mcaframe_kernel_"):] for n in names}
    assert mem["shared"] is None
    np.testing.assert_array_equal(a, c)


def test_edited_law_module_gets_a_new_kernel_file(tmp_path):
    mod = tmp_path / "mylaw.py"
    src = textwrap.dedent('''
        import numba as nb
        @nb.njit
        def limit(sig, tau, p):
            return p[0] * max(-sig, 0.0)   # VERSION 1
    ''')
    mod.write_text(src)
    code = textwrap.dedent(f"""
        import sys; sys.path[:0] = [{str(tmp_path)!r}, {str(ROOT)!r}]
        import mylaw
        from mcaframe import kernel as K
        K.compose(friction={{"limit": mylaw.limit}})
    """)
    env = dict(os.environ, MCAFRAME_CACHE_DIR=str(tmp_path / "cache"))
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=600)
    mod.write_text(src.replace("VERSION 1", "VERSION 2"))
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=600)
    files = sorted((tmp_path / "cache" / "kernels").glob("step_*.py"))
    assert len(files) == 2
    assert all("from mylaw import limit as fric_fn" in f.read_text() for f in files)


def test_edited_helper_module_of_a_law_gets_a_new_kernel_file(tmp_path):
    """Numba's own cache would not see an edit of a module the law calls into; the kernel
    file's hash must (and an unchanged rerun must reuse the file)."""
    (tmp_path / "helper.py").write_text(textwrap.dedent('''
        import numba as nb
        @nb.njit(inline="always")
        def scale(x):
            return 1.0 * x   # VERSION 1
    '''))
    (tmp_path / "mylaw2.py").write_text(textwrap.dedent('''
        import numba as nb
        from helper import scale
        @nb.njit
        def limit(sig, tau, p):
            return scale(p[0] * max(-sig, 0.0))
    '''))
    code = textwrap.dedent(f"""
        import sys; sys.path[:0] = [{str(tmp_path)!r}, {str(ROOT)!r}]
        import mylaw2
        from mcaframe import kernel as K
        K.compose(friction={{"limit": mylaw2.limit}})
    """)
    env = dict(os.environ, MCAFRAME_CACHE_DIR=str(tmp_path / "cache"))
    kernels = tmp_path / "cache" / "kernels"
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=600)
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=600)
    assert len(list(kernels.glob("step_*.py"))) == 1            # unchanged: reused
    h = tmp_path / "helper.py"
    h.write_text(h.read_text().replace("1.0 * x   # VERSION 1", "2.0 * x   # VERSION 2"))
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=600)
    assert len(list(kernels.glob("step_*.py"))) == 2            # edited helper: new kernel


def test_law_defined_in_a_function_falls_back_to_memory(tmp_path, monkeypatch):
    """The in-memory kernel runs, and on a bonded block (where friction never acts) it
    computes what the cached elastic kernel computes."""
    import sys as _sys
    _sys.path.insert(0, str(ROOT / "benchmarks"))
    import bench_core as b
    from mcaframe import layout as L
    monkeypatch.setenv("MCAFRAME_CACHE_DIR", str(tmp_path / "cache"))

    @nb.njit
    def limit(sig, tau, p):
        return 0.0

    k = K.compose(friction={"limit": limit}, uniform=True)
    assert not list((tmp_path / "cache" / "kernels").glob("step_*.py"))
    runs = []
    for kern in (None, k):
        it = b.mca_integrator(300, {}, False)
        if kern is not None:
            it.kernel = kern
        it.advance(50)
        runs.append(it.sys.E[[L.EX, L.EY, L.ESM]].copy())
    assert np.isfinite(runs[1]).all()
    np.testing.assert_allclose(runs[1], runs[0], rtol=1e-12, atol=0)


def test_law_free_passes_are_those_that_reach_no_law_function():
    """The passes shared between law combinations (kernel._share) are exactly those from which
    no law role is reachable through the module's globals, however deep the call chain."""
    src = textwrap.dedent("""
        import numba as nb
        @nb.njit
        def fric_fn(s, t, p):            # a law role (bound to a law's function)
            return 0.0
        @nb.njit
        def helper(x):
            return fric_fn(x, x, x)
        @nb.njit
        def deep(x):
            return helper(x) + 1.0
        @nb.njit
        def pure(x):
            return x * 2.0
        @nb.njit
        def uses_pure(x):
            return pure(x)
        @nb.njit
        def loops_pure(x):
            y = 0.0
            for i in range(3):
                y += pure(x)
            return y
        @nb.njit
        def run_steps(x):
            return deep(x) + uses_pure(x) + loops_pure(x) + fric_fn(x, x, x)
    """)
    g = {"__name__": "fake_kernel"}
    exec(compile(src, "fake_kernel.py", "exec"), g)
    assert K.law_free_passes(g, {"fric_fn"}) == ["loops_pure", "uses_pure"]
    # with no law given, every function of the module that run_steps calls is law-free
    assert K.law_free_passes(g, set()) == ["deep", "fric_fn", "loops_pure", "uses_pure"]


def test_a_pass_that_calls_a_law_is_never_shared():
    """With an adhesion law, the pair update (which calls the traction) stays in the law's own
    module, while the kinematics and drift (which call no law) are taken from the shared one
    (composing builds the modules; nothing is compiled here)."""
    import mcaframe_plugins.laws.adhesion as adh

    fns = {"traction": adh.dugdale_traction, "potential": adh.dugdale_potential}
    k = K.compose(adhesion=fns, uniform=True)
    g = k.py_func.__globals__
    shared = g["_SHARED_FROM"].split(",")
    assert all(n.startswith("mcaframe_kernel_core_") for n in shared)
    for name in ("kinematics", "drift", "gather_kick"):
        assert g[name].py_func.__module__ in shared, name
        # and it reaches the same bindings there as in the law's own module
        src = g[name].py_func.__globals__
        assert K.reached_globals(src, name) == K.reached_globals(g, name)
    assert g["pair_update"].py_func.__module__ == g["__name__"]
    # the shared module holds no law: its namespace does not bind the adhesion law
    assert g["trac_fn"] is adh.dugdale_traction
    assert g["kinematics"].py_func.__globals__.get("trac_fn") is not adh.dugdale_traction


def test_reached_globals_tell_apart_what_changes_the_code():
    """The test by which a pass is taken from another module: the same bindings compare equal
    (values by value, functions of the module by name), a changed switch or a different
    function behind a name does not."""
    src = textwrap.dedent("""
        import numba as nb
        import numpy as np
        FLAG = {flag}
        ONE = np.float32(1.0)
        @nb.njit
        def a(x):
            return x
        @nb.njit
        def b(x):
            return -x
        h = {h}
        @nb.njit
        def p(x):
            return h(x) * ONE if FLAG else x
    """)

    def ns(flag, h):
        g = {"__name__": f"fake_{flag}_{h}"}
        exec(compile(src.format(flag=flag, h=h), "fake.py", "exec"), g)
        return g

    base = K.reached_globals(ns(True, "a"), "p")
    assert K.reached_globals(ns(True, "a"), "p") == base
    assert K.reached_globals(ns(False, "a"), "p") != base
    assert K.reached_globals(ns(True, "b"), "p") != base
