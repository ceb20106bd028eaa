"""Speed against accuracy: what each numerical knob costs and what it buys.

    python benchmarks/bench_tradeoff.py [--quick]

The test problem has an exact answer: the elastic plane-strain tension specimen of
``recipes/uniaxial_tension.toml`` (plasticity and fracture off, grip strain 0.2 %), whose fitted
Young's modulus and Poisson's ratio must equal the input E = 206 GPa, nu = 0.28.  One knob is
changed at a time from the recipe's defaults (dt_factor 0.25, 2 mean-stress sweeps, float64,
d = 25 um); the specimen keeps its size (0.8 x 0.35 mm), so a finer d means more elements and
more (smaller) steps.  Reported per setting: the error of E and nu, the energy-balance residual
(W_ext - K - U - dissipation, over W_ext: the integration error), the stepping wall time and
its ratio to the default setting (fastest of 3 interleaved repeats), all from one run of this script (the machine is shared, so
compare ratios, not seconds between runs).  Serial kernel.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for _p in (ROOT, ROOT / "plugins"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

from mcaframe.recipe import load_recipe  # noqa: E402
from mcaframe.runner import run_recipe  # noqa: E402

RECIPE = ROOT / "recipes" / "uniaxial_tension.toml"
BASE = ["run.parallel=false", 'laws.plasticity.law="none"', 'laws.fracture.law="none"',
        "scene.strain=0.002"]

SETTINGS = [
    ("default", []),
    ("dt_factor 0.1", ["run.dt_factor=0.1"]),
    ("dt_factor 0.4", ["run.dt_factor=0.4"]),
    ("mean-stress sweeps 1 (predictor only)", ["run.mean_stress_iterations=1"]),
    ("mean-stress sweeps 4", ["run.mean_stress_iterations=4"]),
    ("precision mixed (float32 pairs)", ['run.precision="mixed"']),
    ("precision float32", ['run.precision="float32"']),
    ("d = 50 um (8 x 16 elements)", ['scene.element_size="50 um"', "scene.rows=8", "scene.columns=16"]),
    ("d = 12.5 um (32 x 64 elements)", ['scene.element_size="12.5 um"', "scene.rows=32", "scene.columns=64"]),
]


def run(extra, out):
    rec = load_recipe(RECIPE, BASE + extra)
    t = time.perf_counter()
    s = run_recipe(rec, out, progress=False, quiet=True)
    wall = time.perf_counter() - t
    r = s["run"]
    return {"E": s["youngs_modulus_Pa"] / s["youngs_modulus_input_Pa"] - 1.0,
            "nu": s["poisson_ratio"] / s["poisson_ratio_input"] - 1.0,
            "step_s": r["wall_time_s"], "total_s": wall, "n": r["elements"], "steps": r["steps"],
            "rate": r["element_steps_per_s"],
            "bal": s["energy"]["balance_residual"] / s["energy"]["external_work"]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the d = 12.5 um setting")
    args = ap.parse_args(argv)
    settings = SETTINGS[:-1] if args.quick else SETTINGS
    print(f"load average at start {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        for i, (name, extra) in enumerate(settings):       # compile every kernel once, untimed
            if i < 7:           # (too short for the elastic fit: only the compile matters)
                run_recipe(load_recipe(RECIPE, BASE + extra + ["scene.strain=0.0001"]),
                           Path(tmp) / f"warm{i}", progress=False, quiet=True)
        res = {}
        for rep in range(3):                                 # interleaved; fastest of 3 kept
            for i, (name, extra) in enumerate(settings):
                r = run(extra, Path(tmp) / f"r{i}_{rep}")
                if name not in res or r["step_s"] < res[name]["step_s"]:
                    res[name] = r
    base = res["default"]["step_s"]
    print(f"{'setting':40s} {'elements':>8} {'steps':>7} {'E error':>8} {'nu error':>9} "
          f"{'energy resid':>12} {'stepping s':>10} {'x default':>9}")
    for name, r in res.items():
        print(f"{name:40s} {r['n']:8d} {r['steps']:7d} {r['E']:+8.2%} {r['nu']:+9.2%} "
              f"{r['bal']:+12.2e} {r['step_s']:10.2f} {r['step_s'] / base:9.2f}")
    print(f"load average at end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
