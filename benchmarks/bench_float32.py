"""What float32 arithmetic could buy at most, and what it costs in precision: the bare kernel.

    python benchmarks/bench_float32.py [--rounds 5] [--n 40000]

The bare 6-bond spring kernel of ``bench_core.py`` (``make_bare(parallel, dtype)``; the ceiling
of any MCA step on this lattice) in float64 and in float32 *arithmetic* (every array, constant
and accumulator float32, so no promotion), serial and on 2 threads, interleaved over ``--rounds`` rounds: the ratio f32 / f64
is the most a float32 path of the MCA step could gain, since the MCA step does more arithmetic
per byte than the bare kernel.

Precision: positions of the paper's scene lie up to about 1.5 mm from the origin, where the
float32 spacing is about 1.2e-10 m; a step at V = 10 m/s and dt = 0.25 d / c_p moves the sliding
layer by about 1e-8 m.  The script prints that ratio (the rounding of one step's displacement)
and, on the bare lattice, the drift of the total energy over the timed steps in each precision.
"""
from __future__ import annotations

import argparse
import os
import pathlib
import statistics
import sys
import time

import numba as nb
import numpy as np

_HERE = pathlib.Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))

import bench_core as bc  # noqa: E402


class Bare32(bc.Bare):
    def __init__(self, sysm, parallel, dt):
        super().__init__(sysm, parallel, dt)
        f = np.float32
        for name in ("X", "V", "F", "minv", "r0", "PFX", "PFY"):
            setattr(self, name, getattr(self, name).astype(f))
        self.k = f(self.k)
        self.dt = f(self.dt)
        self.kernel = bc.make_bare(parallel, np.float32)


def energy(b) -> float:
    """Kinetic + spring energy of the bare lattice, in float64."""
    X = b.X.astype(np.float64)
    V = b.V.astype(np.float64)
    m = 1.0 / b.minv.astype(np.float64)
    dx = X[0, b.pj] - X[0, b.pi]
    dy = X[1, b.pj] - X[1, b.pi]
    r = np.hypot(dx, dy)
    return float(0.5 * (m * (V ** 2).sum(axis=0)).sum()
                 + 0.5 * float(b.k) * ((r - b.r0.astype(np.float64)) ** 2).sum())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--n", type=int, default=40000)
    ap.add_argument("--target", type=float, default=1.0, help="seconds per timing")
    a = ap.parse_args(argv)
    print(f"{time.strftime('%Y-%m-%d %H:%M')}, load average {os.getloadavg()[0]:.2f}, "
          f"{os.cpu_count()} CPUs", flush=True)
    sysm = bc.block(a.n)
    bc.excite(sysm)
    dt = bc.mca_integrator(500, {}, False).dt          # the MCA default dt (0.25 d / c_p)
    kern = {}
    for par in (False, True):
        for prec, cls in (("f64", bc.Bare), ("f32", Bare32)):
            b = cls(sysm, par, dt)
            b.advance(2)                                   # compile
            kern[(par, prec)] = b
    e0 = {k: energy(b) for k, b in kern.items()}
    res = {k: [] for k in kern}
    steps = {k: bc.calibrate(b, sysm.n, a.target) for k, b in kern.items()}
    for _ in range(a.rounds):
        for k, b in kern.items():
            nb.set_num_threads(2 if k[0] else 1)
            res[k].append(bc.rate(b, sysm.n, steps[k]))
    nb.set_num_threads(int(nb.config.NUMBA_NUM_THREADS))
    print(f"\nbare 6-bond kernel, {sysm.n} elements, element-steps/s (median of {a.rounds})")
    for par in (False, True):
        f64 = statistics.median(res[(par, "f64")])
        f32 = statistics.median(res[(par, "f32")])
        print(f"  {'2 threads' if par else 'serial':9s}  float64 {f64:.3e}  float32 {f32:.3e}  "
              f"f32/f64 {f32 / f64:.2f}")
    for k, b in kern.items():
        e1 = energy(b)
        print(f"  energy drift {k[1]} {'par' if k[0] else 'ser'}: {(e1 - e0[k]) / e0[k]:+.2e} "
              f"over {sum(steps[k] for _ in range(a.rounds)) + 2} steps")
    ulp = float(np.spacing(np.float32(1.5e-3)))
    step = 10.0 * dt
    print(f"\nfloat32 spacing at 1.5 mm: {ulp:.2e} m; one step of the sliding layer at 10 m/s: "
          f"{step:.2e} m; rounding of one step's displacement: {ulp / step:.1%}")
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
