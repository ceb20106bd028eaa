"""The default run on a busy machine: each shipped recipe and the 40k block, idle and then with
one competing busy process, side by side in one script (issue 19: busy / idle <= 2).

    python benchmarks/bench_busy.py [--rounds 2] [--recipes all|name,name] [--no-block]

*Recipes.* Each shipped recipe runs through the command line exactly as a user runs it, with its
own defaults (``run.parallel = "auto"``), except ``outputs.plots = false`` (the plots are not the
step).  One warm-up run fills the kernel cache first, so the figures are stepping, not compiling.
Per round the recipe runs idle, then at once with the busy process; the figure is the whole
command's wall time, and the thread choice that ``auto`` made (``run.parallel_reason``).

*The 40k block.* The free elastic hex block of ``bench_core.py`` (about 40k elements), a fixed
number of steps with the kernel that ``mcaframe.threads.choose("auto", ...)`` picks at that
moment (both kernels compiled beforehand): idle it picks 2 threads, busy it must see the taken
core and pick serial.

The busy process is a pure Python loop (``bench_threads.Busy``), free to take any core.  The
ratio busy / idle is per round; the report gives the median and the worst round.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

_ROOT = pathlib.Path(__file__).resolve().parents[1]
for _p in (_ROOT, _ROOT / "plugins", _ROOT / "benchmarks"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

from bench_threads import Busy  # noqa: E402


def run_recipe(path: pathlib.Path, tmp: pathlib.Path, tag: str) -> tuple[float, str]:
    out = tmp / tag
    cmd = [sys.executable, "-m", "mcaframe", "run", str(path), "--out", str(out), "--no-progress",
           "--quiet", "--set", "outputs.plots=false", "--force"]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=str(_ROOT))
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"{path.name}: exit {r.returncode}: {r.stderr[-1500:]}")
    s = json.loads((out / "summary.json").read_text())
    return wall, s.get("run", {}).get("parallel_reason", "?")


def recipes(names, rounds: int) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        for name in names:
            path = _ROOT / "recipes" / f"{name}.toml"
            run_recipe(path, tmp, "warm")                      # fill the kernel cache
            idle, busy, why_i, why_b = [], [], set(), set()
            for r in range(rounds):
                t, w = run_recipe(path, tmp, f"i{r}")
                idle.append(t)
                why_i.add(w)
                with Busy():
                    t, w = run_recipe(path, tmp, f"b{r}")
                busy.append(t)
                why_b.add(w)
            ratios = [b / a for a, b in zip(idle, busy)]
            row = {"case": name, "idle_s": statistics.median(idle),
                   "busy_s": statistics.median(busy), "busy_over_idle": statistics.median(ratios),
                   "worst": max(ratios), "idle_choice": "; ".join(sorted(why_i)),
                   "busy_choice": "; ".join(sorted(why_b))}
            rows.append(row)
            _print(row)
    return rows


def block(rounds: int) -> dict:
    import numba as nb
    from bench_core import excite, mca_integrator
    from mcaframe import threads
    integ = {}
    for par in (False, True):
        it = mca_integrator(40000, {}, par)
        excite(it.sys)
        it.advance(1)                                          # compile / load
        integ[par] = it
    n = integ[True].sys.n
    steps = 300
    pool = int(nb.config.NUMBA_NUM_THREADS)

    def one() -> tuple[float, str]:
        c = threads.choose("auto", 0, n)
        nb.set_num_threads(c.threads if c.parallel else 1)
        t0 = time.perf_counter()
        integ[c.parallel].advance(steps)
        return time.perf_counter() - t0, c.reason

    idle, busy, why_i, why_b = [], [], set(), set()
    for _ in range(rounds):
        t, w = one()
        idle.append(t)
        why_i.add(w)
        with Busy():
            t, w = one()
        busy.append(t)
        why_b.add(w)
    nb.set_num_threads(pool)
    ratios = [b / a for a, b in zip(idle, busy)]
    row = {"case": f"40k block ({n} elements, {steps} steps)", "idle_s": statistics.median(idle),
           "busy_s": statistics.median(busy), "busy_over_idle": statistics.median(ratios),
           "worst": max(ratios), "idle_choice": "; ".join(sorted(why_i)),
           "busy_choice": "; ".join(sorted(why_b))}
    _print(row)
    return row


def _print(r: dict) -> None:
    print(f"{r['case']:40s} idle {r['idle_s']:7.2f} s  busy {r['busy_s']:7.2f} s  "
          f"busy/idle {r['busy_over_idle']:.2f} (worst {r['worst']:.2f})\n"
          f"{'':40s} idle: {r['idle_choice']}\n{'':40s} busy: {r['busy_choice']}", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--recipes", default="all")
    ap.add_argument("--no-block", action="store_true")
    ap.add_argument("--json", type=pathlib.Path, help="also write the rows here")
    a = ap.parse_args(argv)
    names = (sorted(p.stem for p in (_ROOT / "recipes").glob("*.toml")) if a.recipes == "all"
             else a.recipes.split(","))
    print(f"{time.strftime('%Y-%m-%d %H:%M')}, load average {os.getloadavg()[0]:.2f}, "
          f"{os.cpu_count()} CPUs; target busy/idle <= 2", flush=True)
    rows = recipes(names, a.rounds) if names and names != [""] else []
    if not a.no_block:
        rows.append(block(a.rounds))
    print(f"load average at the end {os.getloadavg()[0]:.2f}")
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
