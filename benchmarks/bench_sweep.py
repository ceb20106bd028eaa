"""Sweep engine: 1 against 2 workers on the same sweep, and bisection against k-section.

    python benchmarks/bench_sweep.py                 # both parts, 2 rounds
    python benchmarks/bench_sweep.py --part workers  # 8 independent runs on 1 and 2 workers
    python benchmarks/bench_sweep.py --part ksection # one threshold search, k = 1 vs "auto"

Part ``workers``: a grid of 8 independent, short runs of the coarse asperity scene (sigma_0 from
0 to 0.95 sigma_b, sliding 0.25 mm), each into a fresh folder, on an embedded LocalCluster of 1
and then 2 worker processes, interleaved over the rounds.  The wall time includes starting the
cluster (what a user waits for).  Target (issue 16): 2 workers >= 1.7x faster than 1.

Part ``ksection``: one sigma_0 search on the coarse scene at K_e = 0.043 E, where it has a
switch inside the bracket (0 to 874 MPa, tol 92 MPa), on 2 idle
workers, with ``sections = 1`` (bisection: one worker idles) and ``sections = "auto"`` (two
interior points per round).  Printed: wall time and runs of each.

Ratios are measured side by side in one process on this (shared, noisy) machine.
"""
from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mcaframe.sweep import load_sweep, run_sweep  # noqa: E402

GRID = '''
[sweep]
recipe = "{recipe}"
set = ["scene.sliding_distance=\\"0.25 mm\\""]
[grid]
"laws.adhesion.stress" = {{ start = "0 MPa", stop = "874 MPa", num = 8 }}
'''

SEARCH = '''
[sweep]
recipe = "{recipe}"
set = ["material.hardening_modulus=\\"8.876 GPa\\""]   # K_e = 0.043 E: a switch inside (0, 0.95 sb)
[threshold]
key = "laws.adhesion.stress"
lo = "0 MPa"
hi = "874 MPa"
tol = "92 MPa"
sections = {sections}
'''


def _spec(tmp: Path, text: str, name: str):
    p = tmp / name
    p.write_text(text.format(recipe=ROOT / "recipes" / "asperity_contact_small.toml", sections="1")
                 if "{sections}" not in text else text)
    return load_sweep(p)


def part_workers(rounds: int, tmp: Path) -> None:
    spec = _spec(tmp, GRID, "grid.toml")
    # warm the kernel cache once, so that neither side pays the compile
    run_sweep(_spec(tmp, GRID.replace("num = 8", "num = 1"), "warm.toml"), tmp / "warm",
              workers=1, progress=False, plot=False)
    t = {1: [], 2: []}
    for r in range(rounds):
        for n in (1, 2):
            out = tmp / f"w{n}_{r}"
            t0 = time.perf_counter()
            res = run_sweep(spec, out, workers=n, progress=False, plot=False)
            t[n].append(time.perf_counter() - t0)
            assert res.runs_executed == 8 and res.failures == 0, res.failure_messages
            shutil.rmtree(out)
            print(f"  round {r}: {n} worker(s) {t[n][-1]:6.1f} s", flush=True)
    m1, m2 = statistics.median(t[1]), statistics.median(t[2])
    print(f"8 runs: 1 worker {m1:.1f} s, 2 workers {m2:.1f} s (medians of {rounds}): "
          f"speed-up {m1 / m2:.2f}x (target >= 1.7x)")


def part_ksection(rounds: int, tmp: Path) -> None:
    out = {}
    for r in range(rounds):
        for sec in ("1", '"auto"'):
            text = SEARCH.format(recipe=ROOT / "recipes" / "asperity_contact_small.toml",
                                 sections=sec)
            p = tmp / f"s{r}.toml"
            p.write_text(text)
            spec = load_sweep(p)
            o = tmp / f"k{sec.strip(chr(34))}_{r}"
            t0 = time.perf_counter()
            res = run_sweep(spec, o, workers=2, progress=False, plot=False)
            dt = time.perf_counter() - t0
            th = res.thresholds[0]
            out.setdefault(sec, []).append((dt, th["runs"], th["status"], th["bracket_low"],
                                            th["bracket_high"]))
            shutil.rmtree(o)
            print(f"  round {r}: sections={sec}: {dt:6.1f} s, {th['runs']} runs, {th['status']} "
                  f"[{th['bracket_low']}, {th['bracket_high']}] MPa", flush=True)
    b = statistics.median(x[0] for x in out["1"])
    a = statistics.median(x[0] for x in out['"auto"'])
    print(f"one search on 2 workers: bisection {b:.1f} s ({out['1'][0][1]} runs), auto "
          f"k-section {a:.1f} s ({out[chr(34) + 'auto' + chr(34)][0][1]} runs): "
          f"k-section/bisection wall time {a / b:.2f}")


SYNTH = '''
[sweep]
recipe = "{recipe}"
runner = "sweep_synthetic:run"
[threshold]
key = "laws.adhesion.stress"
lo = "0 MPa"
hi = "900 MPa"
tol = "{tol} MPa"
sections = {sections}
'''


def part_ksection_synthetic(rounds: int, tmp: Path, work_s: float = 2.0) -> None:
    """The same comparison with runs of a fixed cost (tests/sweep_synthetic.py, switch at
    400 MPa): the engine's scheduling alone, free of the scene's run-to-run scatter."""
    import os
    sys.path.insert(0, str(ROOT / "tests"))
    os.environ["SWEEP_SYNTHETIC_WORK_S"] = str(work_s)
    for tol in (92, 20):
        t = {}
        for r in range(rounds):
            for sec in ("1", '"auto"'):
                p = tmp / f"syn{tol}_{r}.toml"
                p.write_text(SYNTH.format(recipe=ROOT / "recipes" / "asperity_contact_small.toml",
                                          tol=tol, sections=sec))
                o = tmp / f"syn{tol}_{sec.strip(chr(34))}_{r}"
                t0 = time.perf_counter()
                res = run_sweep(load_sweep(p), o, workers=2, progress=False, plot=False)
                dt = time.perf_counter() - t0
                th = res.thresholds[0]
                t.setdefault(sec, []).append((dt, th["runs"]))
                shutil.rmtree(o)
        b = statistics.median(x[0] for x in t["1"])
        a = statistics.median(x[0] for x in t['"auto"'])
        print(f"synthetic runs of {work_s:g} s, tol {tol} MPa of 900: bisection {b:.1f} s "
              f"({t['1'][0][1]} runs), auto k-section {a:.1f} s ({t[chr(34) + 'auto' + chr(34)][0][1]} "
              f"runs): k-section/bisection wall time {a / b:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", choices=("workers", "ksection", "synthetic", "all"), default="all")
    ap.add_argument("--rounds", type=int, default=2)
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    try:
        if a.part in ("workers", "all"):
            part_workers(a.rounds, tmp)
        if a.part in ("ksection", "all"):
            part_ksection(a.rounds, tmp)
        if a.part in ("synthetic", "all"):
            part_ksection_synthetic(a.rounds, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
