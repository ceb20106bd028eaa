"""What float32 arithmetic buys, and what it costs in precision: the bare kernel, and the MCA
step's float32 paths.

    python benchmarks/bench_float32.py [--rounds 5] [--n 40000] [--skip-bare] [--skip-mca]

**The MCA step** (``--skip-mca`` leaves it out): the elastic 40k block of ``bench_core.py``
(damping 0.1, 2 sweeps) with each ``run.precision`` (``mcaframe.runner.PRECISIONS``): float64;
"mixed" (float64 elements, float32 pairs); "float32" (both).  With float32 pairs the all-bonded
pair rows compute in float32 (``PAIR32`` in ``mcaframe/kernel/template/config.py``; 8 AVX2
lanes instead of 4), and every pass moves half the pair bytes.  Serial and on 2 threads,
interleaved; then the error of each against float64 after the same ``--error-steps`` steps on a
3k block: the largest velocity, spin, pair-stress and dashpot-stress differences over the
largest float64 value, and the energy-balance residual over the initial kinetic energy.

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
    ap.add_argument("--skip-bare", action="store_true")
    ap.add_argument("--skip-mca", action="store_true")
    ap.add_argument("--error-steps", type=int, default=2000)
    ap.add_argument("--rows", action="store_true",
                    help="also: the pair rows alone in float64 and float32, and the instructions "
                         "of the composed float32 kernel's rows")
    a = ap.parse_args(argv)
    print(f"{time.strftime('%Y-%m-%d %H:%M')}, load average {os.getloadavg()[0]:.2f}, "
          f"{os.cpu_count()} CPUs", flush=True)
    if a.rows:
        rows_alone(a)
    if not a.skip_mca:
        mca(a)
    if not a.skip_bare:
        bare(a)
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


def _mca_block(n, precision, parallel, **kw):
    from mcaframe.integrator import Integrator
    from mcaframe.model import build_model
    from mcaframe.runner import PRECISIONS
    sysm = bc.block(n, **PRECISIONS[precision])
    bc.excite(sysm)
    return Integrator(sysm, build_model({}, {}), damping=0.1, parallel=parallel, **kw)


def _rows_driver(br):
    """A jitted driver that runs the kernel's own row function ``br`` (``_bonded_rows`` of a
    composed kernel) over blocks of KBLK pairs, as pass 4 calls it."""
    from mcaframe.kernel.control import KBLK

    @nb.njit(fastmath=False, error_model="numpy", nogil=True)
    def drive(A, c, el_p):
        P = A.shape[1]
        for b in range(0, P, KBLK):
            e = min(b + KBLK, P)
            br(A[0, b:e], A[1, b:e], A[2, b:e], A[3, b:e], A[4, b:e], A[5, b:e], A[6, b:e],
               A[7, b:e], A[8, b:e], A[9, b:e], A[10, b:e], A[11, b:e], A[12, b:e], A[13, b:e],
               A[14, b:e], A[15, b:e], A[16, b:e], A[17, b:e], A[18, b:e], A[19, b:e],
               c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10], el_p)
    return drive


def rows_alone(a):
    """The kernel's all-bonded pair rows alone (``_bonded_rows`` of the composed elastic kernel
    for float64 and for float32 pairs), over 120k pairs, min of 15; and the vector instructions
    of the float32 one."""
    import re
    os.environ["MCAFRAME_KERNEL_CACHE"] = "0"        # in memory, so that its code can be read
    try:
        rows = {prec: _mca_block(2000, prec, False).kernel.py_func.__globals__["_bonded_rows"]
                for prec in ("float64", "mixed")}
    finally:
        os.environ.pop("MCAFRAME_KERNEL_CACHE")
    rng = np.random.default_rng(0)
    best = {}
    for prec, FT in (("float64", np.float64), ("mixed", np.float32)):
        drive = _rows_driver(rows[prec])
        A = (rng.random((20, 120_000)) * 1e-3).astype(FT)
        c = np.array([1e-9, 0.3, 0.2, 0.5, 4e4, 8e10, 1.25e-5, 1e3, 1e3, 1e-5, 2e-5], FT)
        el_p = np.zeros(0)
        drive(A, c, el_p)
        ts = []
        for _ in range(15):
            t = time.perf_counter()
            drive(A, c, el_p)
            ts.append(time.perf_counter() - t)
        best[prec] = min(ts)
    print(f"\nthe kernel's pair rows alone, 120k pairs: float64 {best['float64'] * 1e6:.0f} us, "
          f"float32 {best['mixed'] * 1e6:.0f} us ({best['float64'] / best['mixed']:.2f}x)")
    br = rows["mixed"]
    asm = br.inspect_asm(br.signatures[0])
    ops = {op: len(re.findall(r"\b" + op + r"\b", asm))
           for op in ("vmulps", "vaddps", "vsubps", "vdivps", "vmulpd", "vaddpd", "vcvtps2pd",
                      "vcvtpd2ps", "vcvtss2sd")}
    print("  _bonded_rows of the float32-pair kernel, instructions in its code: "
          + ", ".join(f"{k} {v}" for k, v in ops.items()))


def mca(a):
    """The MCA elastic block in each precision: speed, then error against float64."""
    from mcaframe import layout as L
    precs = ("float64", "mixed", "float32")
    its = {}
    for par in (False, True):
        for prec in precs:
            it = _mca_block(a.n, prec, par)
            it.advance(2)                                 # compile (or load the disk cache)
            its[(par, prec)] = it
    n = its[(False, "float64")].sys.n
    steps = {k: bc.calibrate(it, n, a.target) for k, it in its.items()}
    res = {k: [] for k in its}
    for _ in range(a.rounds):
        for k, it in its.items():
            nb.set_num_threads(2 if k[0] else 1)
            res[k].append(bc.rate(it, n, steps[k]))
    nb.set_num_threads(int(nb.config.NUMBA_NUM_THREADS))
    print(f"\nMCA elastic block, {n} elements, element-steps/s (median of {a.rounds} / best)")
    for par in (False, True):
        ref = statistics.median(res[(par, "float64")])
        line = [f"  {'2 threads' if par else 'serial':9s}"]
        for prec in precs:
            r = res[(par, prec)]
            line.append(f"{prec} {statistics.median(r):.3e} / {max(r):.3e} "
                        f"({statistics.median(r) / ref:.2f}x)")
        print("  ".join(line), flush=True)
    if a.error_steps <= 0:
        print("\n(--error-steps 0: no error table)")
        return
    errs = {prec: _mca_block(3000, prec, False) for prec in precs}
    # the same states stepped by the general loops, whose arithmetic is float64 throughout:
    # what the storage alone costs
    general = {prec: _mca_block(3000, prec, False, uniform=False) for prec in precs[1:]}
    ke0 = errs["float64"]._ke()
    for it in list(errs.values()) + list(general.values()):
        it.advance(a.error_steps)
    ref = errs["float64"].sys
    print(f"\nerror against float64 after {a.error_steps} steps (3k block, serial): max |diff| /"
          " max |float64|")
    rows = (("vx", "E", L.EVX), ("omega", "E", L.EOM), ("sigma", "PF", L.PSA),
            ("tau", "PF", L.PTA), ("dashpot sigma", "PF", L.PVN))
    for prec, it in errs.items():
        out = [f"  {prec:8s}"]
        for name, arr, row in rows:
            x = getattr(ref, arr)[row]
            y = getattr(it.sys, arr)[row].astype(np.float64)
            out.append(f"{name} {np.abs(x - y).max() / np.abs(x).max():.1e}")
        out.append(f"energy residual / KE0 {it.energies()['balance_residual'] / ke0:+.3e}")
        if prec in general:
            g = general[prec].energies()["balance_residual"] / ke0
            out.append(f"(general loops, float64 arithmetic: {g:+.3e})")
        print("  ".join(out))
    d = float(ref.d)
    print(f"  float32 spacing of a pair length d = {d:.2e} m: {np.spacing(np.float32(d)):.2e} m, "
          f"a strain of {np.spacing(np.float32(d)) / d:.1e}")


def bare(a):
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


if __name__ == "__main__":
    main()
