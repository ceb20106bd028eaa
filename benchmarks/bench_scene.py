"""Speed of the paper's scene with all laws on, against the bare spring-lattice kernel, and the
cost of recording at the default cadence.

    python benchmarks/bench_scene.py [--recipe recipes/asperity_contact.toml] [--steps 2000]

Everything is measured side by side in one process and interleaved over rounds (the machine is
shared and noisy), and reported as ratios:

* asperity scene (all five law families on), element-steps/s, and its ratio to the bare 6-bond
  spring kernel of ``bench_core.py`` on a block with the same number of elements;
* the whole ``run_recipe`` path with and without ``[outputs] mcap + rerun`` at the default
  cadence (one frame per load-curve row, plus bond-break frames), on the same recipe.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numba

sys.path.insert(0, str(Path(__file__).parent))
from bench_core import Bare, block, calibrate, rate  # noqa: E402

from mcaframe.recipe import load_recipe  # noqa: E402
from mcaframe.runner import build, run_recipe  # noqa: E402


def scene_rate(recipe_path, parallel, rounds, steps):
    rec = load_recipe(recipe_path, [f"run.parallel={'true' if parallel else 'false'}"])
    scene, integ, _ = build(rec)
    # go to the middle of the pass, where the asperities are in contact
    scene.observe(integ)
    integ.advance(scene.total_steps(integ) // 2)
    n = integ.sys.n
    bare = Bare(block(n), parallel, integ.dt)
    bare.advance(2)
    rs, rb = [], []
    for _ in range(rounds):
        rs.append(rate(integ, n, steps))
        rb.append(rate(bare, bare.n, calibrate(bare, bare.n, 0.5)))
    return n, statistics.median(rs), statistics.median(rb)


def recording_cost(recipe_path, rounds, parallel):
    base = [f"run.parallel={'true' if parallel else 'false'}", "scene.sliding_distance=\"0.2 mm\""]
    times = {"none": [], "mcap+rerun": []}
    for _ in range(rounds):
        for key in times:
            ov = list(base)
            if key != "none":
                ov += ['outputs.mcap="run.mcap"', 'outputs.rerun="run.rrd"']
            rec = load_recipe(recipe_path, ov)
            with tempfile.TemporaryDirectory() as td:
                t = time.perf_counter()
                run_recipe(rec, td, progress=False, quiet=True)
                times[key].append(time.perf_counter() - t)
    return {k: statistics.median(v) for k, v in times.items()}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--recipe", default="recipes/asperity_contact.toml")
    ap.add_argument("--small", default="recipes/asperity_contact_small.toml")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--serial-only", action="store_true")
    a = ap.parse_args(argv)
    print(f"numba {numba.__version__}, {numba.get_num_threads()} threads, {os.cpu_count()} cores")
    modes = [False] if a.serial_only else [False, True]
    for par in modes:
        n, rs, rb = scene_rate(a.recipe, par, a.rounds, a.steps)
        print(f"asperity scene, {n} elements, {'parallel' if par else 'serial  '}: "
              f"{rs:.3e} element-steps/s; bare spring kernel {rb:.3e}; ratio {rs / rb:.3f}")
    t = recording_cost(a.small, a.rounds, parallel=False)
    print(f"recording at the default cadence ({a.small}, serial, whole run incl. compile-free "
          f"second rounds): none {t['none']:.2f} s, mcap+rerun {t['mcap+rerun']:.2f} s, "
          f"overhead {100 * (t['mcap+rerun'] / t['none'] - 1):.1f} %")


if __name__ == "__main__":
    main()
