"""Cold start, as a user meets it: the compile time of the kernels people hit first.

    python benchmarks/bench_compile.py [--cases all|name,name] [--parallel]

Every case runs in a fresh Python process whose caches are empty (``MCAFRAME_CACHE_DIR`` and
``NUMBA_CACHE_DIR`` point at new temporary folders: a fresh machine), unless it says otherwise.
Wall time is what the user waits; the CPU time of the process is printed beside it, because on
a shared machine it is the steadier figure.

Cases:

* ``main-ready``: the paper's scene (``recipes/asperity_contact.toml``, its defaults): from the
  start of the process until the kernel is ready to step (recipe read, scene built, kernel
  compiled, one step run).  Target (issue 19): under 30 s.
* ``small-total``: ``mcaframe run recipes/asperity_contact_small.toml`` whole, plots off.
  Target: under 45 s.
* ``edit-loop``: a plugin author's loop.  The example plugin (``examples/plugin_template``) is
  copied to a temporary folder and its conformance test, ``check_law`` with the two-element
  scene checks, runs three times: cold (a fresh machine), after an edit of the law's source
  (a comment: the kernel hash covers the file, so the law's kernel compiles again; Numba's
  other caches are warm) and again without an edit (warm).  The second figure is the loop.
  Target: under 15 s.
* ``block``: the elastic block of ``bench_core.py`` (500 elements), serial, and with
  ``--parallel`` also the parallel kernel.
"""
from __future__ import annotations

import argparse
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import textwrap
import time

_ROOT = pathlib.Path(__file__).resolve().parents[1]

MAIN_READY = textwrap.dedent("""
    import time; t0 = time.perf_counter()
    from mcaframe.recipe import load_recipe
    from mcaframe.runner import build
    rec = load_recipe({recipe!r}, [])
    scene, integ, _ = build(rec)
    integ.advance(1)
    print("RESULT", time.perf_counter() - t0, time.process_time())
""")

EDIT_LOOP = textwrap.dedent("""
    import sys, time; t0 = time.perf_counter()
    sys.path.insert(0, {pkg!r})
    from mcaframe.testing import check_law
    from mcaframe_example_law import LINEAR_SOFTENING
    check_law(LINEAR_SOFTENING, values={{"strength": "200 MPa", "critical_opening": "10 nm"}})
    print("RESULT", time.perf_counter() - t0, time.process_time())
""")

BLOCK = textwrap.dedent("""
    import sys, time; t0 = time.perf_counter()
    sys.path.insert(0, {bench!r})
    import bench_core as b
    it = b.mca_integrator(500, {{}}, {parallel})
    it.advance(1)
    print("RESULT", time.perf_counter() - t0, time.process_time())
""")


def _env(cache: pathlib.Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(_ROOT), str(_ROOT / "plugins")])
    env["MCAFRAME_CACHE_DIR"] = str(cache / "mcaframe")
    env["NUMBA_CACHE_DIR"] = str(cache / "numba")
    return env


def _python(code: str, cache: pathlib.Path) -> tuple[float, float]:
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env=_env(cache), cwd=str(_ROOT), timeout=1200)
    if r.returncode != 0:
        raise SystemExit(r.stderr[-2000:])
    line = [x for x in r.stdout.splitlines() if x.startswith("RESULT")][-1]
    _, wall, cpu = line.split()
    return float(wall), float(cpu)


def main_ready(tmp: pathlib.Path) -> list[tuple[str, float, float]]:
    recipe = str(_ROOT / "recipes" / "asperity_contact.toml")
    return [("main job: ready to step (cold)", *_python(MAIN_READY.format(recipe=recipe),
                                                         tmp / "main"))]


def small_total(tmp: pathlib.Path) -> list[tuple[str, float, float]]:
    cache = tmp / "small"
    cmd = [sys.executable, "-m", "mcaframe", "run",
           str(_ROOT / "recipes" / "asperity_contact_small.toml"), "--out", str(tmp / "small-out"),
           "--no-progress", "--quiet", "--set", "outputs.plots=false"]
    t0 = time.perf_counter()
    c0 = os.times()
    r = subprocess.run(cmd, capture_output=True, text=True, env=_env(cache), cwd=str(_ROOT))
    c1 = os.times()
    if r.returncode != 0:
        raise SystemExit(r.stderr[-2000:])
    cpu = (c1.children_user - c0.children_user) + (c1.children_system - c0.children_system)
    return [("small recipe: whole run (cold)", time.perf_counter() - t0, cpu)]


def edit_loop(tmp: pathlib.Path) -> list[tuple[str, float, float]]:
    pkg = tmp / "plugin"
    shutil.copytree(_ROOT / "examples" / "plugin_template", pkg)
    src = pkg / "mcaframe_example_law" / "__init__.py"
    code = EDIT_LOOP.format(pkg=str(pkg))
    cache = tmp / "edit"
    rows = [("plugin check_law: cold", *_python(code, cache))]
    src.write_text(src.read_text() + "\n# an edit\n")
    rows.append(("plugin check_law: after an edit", *_python(code, cache)))
    rows.append(("plugin check_law: no edit (warm)", *_python(code, cache)))
    return rows


def block(tmp: pathlib.Path, parallel: bool) -> list[tuple[str, float, float]]:
    rows = []
    for par in ((False, True) if parallel else (False,)):
        code = BLOCK.format(bench=str(_ROOT / "benchmarks"), parallel=par)
        rows.append((f"elastic block, {'parallel' if par else 'serial'} (cold)",
                     *_python(code, tmp / f"block{par}")))
    return rows


CASES = {"main-ready": main_ready, "small-total": small_total, "edit-loop": edit_loop,
         "block": block}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default="all")
    ap.add_argument("--parallel", action="store_true", help="block: the parallel kernel too")
    a = ap.parse_args(argv)
    names = list(CASES) if a.cases == "all" else a.cases.split(",")
    print(f"{time.strftime('%Y-%m-%d %H:%M')}, load average {os.getloadavg()[0]:.2f}, "
          f"{os.cpu_count()} CPUs", flush=True)
    with tempfile.TemporaryDirectory(prefix="mcaframe-compile-") as tmp:
        tmp = pathlib.Path(tmp)
        for name in names:
            fn = CASES[name]
            rows = fn(tmp, a.parallel) if name == "block" else fn(tmp)
            for what, wall, cpu in rows:
                print(f"{what:40s} {wall:7.1f} s wall  {cpu:7.1f} s CPU", flush=True)
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
