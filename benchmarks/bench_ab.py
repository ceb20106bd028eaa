"""Two source trees side by side: the step's speed of tree A against tree B, interleaved.

    python benchmarks/bench_ab.py --a /path/to/old/checkout --b . [--rounds 7] [--cases ...]

Each tree runs in its own worker process (``PYTHONPATH`` set to that tree and its ``plugins/``,
and its own kernel cache folder, so no compiled kernel is shared between the trees).  Each
worker builds its case once and compiles (not timed in the ratio), then the parent asks the
workers in turn, A B A B ..., to step the same number of steps; only one worker runs at a time.
The figure per round is µs per step, in wall time and in the worker's CPU time; the report
gives each tree's median and min and the ratio B / A, the median of the per-round ratios
(below 1: B is faster).  On a loaded machine the CPU-time ratio is the one to read for a serial
kernel: the wall time also counts the time the process waited for a core.  This is how a change
of the kernel is shown to be "no slower", on a shared machine where absolute timings drift.

Cases (same inputs in both trees):

* ``block40k-serial`` / ``block40k-parallel``: the free elastic hex block of
  ``bench_core.py`` (about 40k elements, excited by a shear wave), elasticity only;
* ``scene-serial`` / ``scene-parallel``: the paper's scene (``recipes/asperity_contact.toml``,
  all five law families on) from the middle of its pass, where the asperities are in contact.

After the timed rounds both workers have stepped the same steps from the same state, so each
prints a SHA-256 digest of its state arrays (E, EI, PF, PI) and the report says whether the two
trajectories are bit-identical ("state bit-identical" / "DIFFERS").

``--check-identity RECIPE`` instead runs a whole recipe in both trees and compares the final
checkpoints array by array (float64 bit-identity of a refactoring).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CASES = ("block40k-serial", "block40k-parallel", "scene-serial", "scene-parallel")


# --------------------------------------------------------------------------- worker side
def _worker(case: str, tree: str) -> None:
    sys.path.insert(0, str(Path(tree) / "benchmarks"))
    if case.startswith("block"):
        from bench_core import mca_integrator
        from mcaframe.model import build_model  # noqa: F401  (same import path in both trees)
        integ = mca_integrator(40000, {}, case.endswith("parallel"))
        n = integ.sys.n
    else:
        from mcaframe.recipe import load_recipe
        from mcaframe.runner import build
        par = "true" if case.endswith("parallel") else "false"
        rec = load_recipe(Path(tree) / "recipes" / "asperity_contact.toml", [f"run.parallel={par}"])
        scene, integ, _ = build(rec)
        scene.observe(integ)
        integ.advance(scene.total_steps(integ) // 2)
        n = integ.sys.n
    t0 = time.perf_counter()
    integ.advance(1)                                  # compile (or load from the cache)
    print(json.dumps({"ready": True, "elements": n, "first_step_s": time.perf_counter() - t0}),
          flush=True)
    for line in sys.stdin:
        steps = int(line)
        if steps <= 0:
            # both trees have now stepped the same steps: a digest of the state says whether
            # their trajectories are bit-identical (float64)
            import hashlib
            import numpy as np
            h = hashlib.sha256()
            for name in ("E", "EI", "PF", "PI"):
                a = getattr(integ.sys, name, None)
                if a is not None:
                    h.update(np.ascontiguousarray(a).tobytes())
            print(json.dumps({"digest": h.hexdigest()}), flush=True)
            break
        t0, c0 = time.perf_counter(), time.process_time()
        integ.advance(steps)
        print(json.dumps({"s": time.perf_counter() - t0, "cpu": time.process_time() - c0}),
              flush=True)


# --------------------------------------------------------------------------- parent side
def _env(tree: Path, cache_root: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = f"{tree}{os.pathsep}{tree / 'plugins'}"
    tag = hashlib.sha1(str(tree.resolve()).encode()).hexdigest()[:12]   # stable across runs
    env["MCAFRAME_CACHE_DIR"] = str(cache_root / tag / "mcaframe")
    env["NUMBA_CACHE_DIR"] = str(cache_root / tag / "numba")
    return env


def _start(tree: Path, case: str, cache_root: Path) -> tuple[subprocess.Popen, dict]:
    p = subprocess.Popen([sys.executable, __file__, "--worker", case, "--tree", str(tree)],
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                         env=_env(tree, cache_root), cwd=str(tree))
    hello = json.loads(p.stdout.readline())
    return p, hello


def _ask(p: subprocess.Popen, steps: int, what: str = "s") -> float:
    p.stdin.write(f"{steps}\n")
    p.stdin.flush()
    return json.loads(p.stdout.readline())[what]


def _ask2(p: subprocess.Popen, steps: int) -> tuple[float, float]:
    p.stdin.write(f"{steps}\n")
    p.stdin.flush()
    r = json.loads(p.stdout.readline())
    return r["s"], r["cpu"]


def compare(a: Path, b: Path, cases, rounds: int, target_s: float, cache_root: Path) -> list[dict]:
    out = []
    for case in cases:
        pa, ha = _start(a, case, cache_root)
        pb, hb = _start(b, case, cache_root)
        assert ha["elements"] == hb["elements"], (ha, hb)
        n = ha["elements"]
        probe = max(10, int(2e6 / n))                 # calibrate on A: about target_s per call
        t = _ask(pa, probe)
        _ask(pb, probe)
        steps = max(10, int(probe * target_s / max(t, 1e-6)))
        ta, tb, ca, cb = [], [], [], []
        for _ in range(rounds):
            for p, t, c in ((pa, ta, ca), (pb, tb, cb)):
                w, cpu = _ask2(p, steps)
                t.append(w / steps * 1e6)
                c.append(cpu / steps * 1e6)
        digests = []
        for p in (pa, pb):
            p.stdin.write("0\n")
            p.stdin.flush()
            digests.append(json.loads(p.stdout.readline()).get("digest"))
            p.wait(timeout=60)
        ratio = statistics.median(y / x for x, y in zip(ta, tb))
        # CPU time of the process: on a shared machine far less disturbed by other processes
        # than the wall time (a serial kernel's CPU time is its stepping; with threads it also
        # counts the time the threads spin)
        cratio = statistics.median(y / x for x, y in zip(ca, cb))
        row = {"case": case, "elements": n, "steps_per_round": steps, "rounds": rounds,
               "a_us_per_step_median": statistics.median(ta), "a_min": min(ta),
               "b_us_per_step_median": statistics.median(tb), "b_min": min(tb),
               "b_over_a": ratio, "a_cpu_us_per_step_median": statistics.median(ca),
               "b_cpu_us_per_step_median": statistics.median(cb), "b_over_a_cpu": cratio,
               "same_state_after": digests[0] == digests[1],
               "a_first_step_s": ha["first_step_s"],
               "b_first_step_s": hb["first_step_s"]}
        out.append(row)
        print(f"{case:18s} n={n:6d}  A {row['a_us_per_step_median']:9.1f} us/step "
              f"(min {row['a_min']:.1f})  B {row['b_us_per_step_median']:9.1f} "
              f"(min {row['b_min']:.1f})  B/A {ratio:.3f} (CPU time: {cratio:.3f})  "
              f"state {'bit-identical' if row['same_state_after'] else 'DIFFERS'}", flush=True)
    return out


def check_identity(a: Path, b: Path, recipe: str, sets: list[str], cache_root: Path,
                   sets_b: list[str] = ()) -> dict:
    """Run ``recipe`` in both trees and compare the final checkpoints array by array
    (``sets_b``: overrides for tree B only, e.g. a key tree A does not know)."""
    import h5py
    import numpy as np
    res = {}
    with tempfile.TemporaryDirectory() as tmp:
        cks = []
        for tag, tree in (("a", a), ("b", b)):
            out = Path(tmp) / tag
            cmd = [sys.executable, "-c", "import sys; from mcaframe.cli import main; "
                   "sys.exit(main(sys.argv[1:]))", "run", str(tree / recipe), "--out", str(out),
                   "--no-progress", "--quiet", "--set", 'outputs.checkpoint="ck.h5"',
                   "--set", "outputs.plots=false"]
            for s in list(sets) + (list(sets_b) if tag == "b" else []):
                cmd += ["--set", s]
            t0 = time.perf_counter()
            r = subprocess.run(cmd, env=_env(tree, cache_root), cwd=str(tree),
                               capture_output=True, text=True)
            res[f"{tag}_wall_s"] = time.perf_counter() - t0
            if r.returncode != 0:
                raise SystemExit(f"{tag}: {tree}: exit {r.returncode}: {r.stderr[-2000:]}")
            cks.append(out / "ck.h5")
        diff, same, n = [], 0, 0

        def arrays(f):
            d = {}
            f.visititems(lambda k, v: d.__setitem__(k, v[()]) if isinstance(v, h5py.Dataset)
                         else None)
            return d
        with h5py.File(cks[0], "r") as fa, h5py.File(cks[1], "r") as fb:
            da, db = arrays(fa), arrays(fb)
        for k in sorted(set(da) & set(db)):
            x, y = np.asarray(da[k]), np.asarray(db[k])
            if x.dtype.kind not in "fiub" or x.shape != y.shape:
                continue
            n += 1
            if x.dtype.kind == "f" and "checksum" not in k:
                eq = np.array_equal(x, y, equal_nan=True)
            else:
                eq = np.array_equal(x, y)
            same += eq
            if not eq:
                diff.append(k)
        res.update({"recipe": recipe, "sets": sets, "arrays_compared": n, "identical": same,
                    "different": diff, "only_a": sorted(set(da) - set(db)),
                    "only_b": sorted(set(db) - set(da))})
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--a", type=Path, help="the reference tree (before)")
    ap.add_argument("--b", type=Path, default=Path(__file__).resolve().parents[1],
                    help="the tree under test (after; default: this checkout)")
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--seconds", type=float, default=1.0, help="target seconds per call")
    ap.add_argument("--cache-root", type=Path, default=Path(tempfile.gettempdir()) / "mcaframe-ab")
    ap.add_argument("--check-identity", metavar="RECIPE", help="compare final checkpoints")
    ap.add_argument("--set", action="append", default=[], help="override for --check-identity")
    ap.add_argument("--set-b", action="append", default=[],
                    help="override for --check-identity, tree B only")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--tree", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        return _worker(args.worker, args.tree)
    if args.a is None:
        ap.error("--a is required")
    a, b = args.a.resolve(), args.b.resolve()
    if args.check_identity:
        print(json.dumps(check_identity(a, b, args.check_identity, args.set, args.cache_root,
                                         args.set_b),
                         indent=1))
        return 0
    print(f"A = {a}\nB = {b}\n{time.strftime('%Y-%m-%d %H:%M')}, load average "
          f"{os.getloadavg()[0]:.2f}, {os.cpu_count()} CPUs", flush=True)
    rows = compare(a, b, [c for c in args.cases.split(",") if c], args.rounds, args.seconds,
                   args.cache_root)
    print(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
