"""Speed of the composed MCA step kernel against a bare spring-lattice kernel.

    python benchmarks/bench_core.py [--quick] [--sizes 10000,40000] [--threads 2] [--rounds 5]

Measured, for an elastic hexagonal block (free, small smooth velocity field, damping 0.1 as in
the recipes, 2 mean-stress sweeps; no neighbour rebuild happens during the timing):

* element-steps per second of ``Integrator.advance`` (serial kernel, and the ``prange`` kernel
  on ``--threads`` threads);
* the same for a *bare* 6-bond spring-lattice kernel written below: linear normal springs on
  the same fixed bond list and CSR adjacency, velocity Verlet, no rotations, no many-body term,
  ``@njit(parallel=...)`` with ``prange`` and a per-element CSR gather (no atomics) -- the
  cheapest kernel with the same memory traffic pattern; the ratio MCA / bare says how much the
  MCA physics costs on top of the lattice bookkeeping;
* first-call compile time of a kernel vs the second call (in-process cache of
  ``kernel.compose``), and, in fresh processes, the time to the first step with a cold and with
  a warm on-disk kernel cache (``MCAFRAME_CACHE_DIR``, set to a new temporary folder per run);
* the cost of a law family switched on but never active (plasticity: ``wilkins`` with
  sigma_y = 1e15 Pa; fracture: ``von_mises`` with sigma_b = 1e15 Pa) against ``none``.

Variants are timed interleaved (round-robin) over ``--rounds`` rounds; the table gives the
median.  The machine is shared: the load average is printed with the results.
"""
from __future__ import annotations

import argparse
import math
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time

import numba as nb
import numpy as np

_ROOT = pathlib.Path(__file__).resolve().parents[1]
for _p in (_ROOT, _ROOT / "plugins"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

from mcaframe import layout as L  # noqa: E402
from mcaframe.integrator import Integrator  # noqa: E402
from mcaframe.lattice import SQRT3, Rectangle, hex_points  # noqa: E402
from mcaframe.model import build_model  # noqa: E402
from mcaframe.system import Material, SceneData, System  # noqa: E402

D = 25e-6
STEEL = Material(7800.0, 206e9, 0.28)
HUGE = 1e15           # a yield stress / strength that is never reached

LAWS = {
    "elastic": {},
    "plast_on": {"plasticity": {"law": "wilkins", "yield_stress": HUGE, "hardening_modulus": 0.0}},
    "frac_on": {"fracture": {"law": "von_mises", "tensile_strength": HUGE}},
}


# --------------------------------------------------------------------------------------------
# the systems
# --------------------------------------------------------------------------------------------
def block(n_target: int, **system_kw) -> System:
    """Square-ish free hexagonal block of about ``n_target`` elements (``system_kw``: System's
    ``dtype`` and ``pair_dtype``)."""
    side = math.sqrt(n_target * 0.5 * SQRT3) * D
    pts = hex_points(Rectangle(0.0, side, 0.0, side), D)
    n = len(pts)
    sc = SceneData(x=pts, d=D, thickness=D, body=np.zeros(n, np.int32), group=np.zeros(n, np.int8),
                   bcmask=np.zeros(n, np.int32), bcv=np.zeros((n, 2)), materials=[STEEL],
                   material=np.zeros(n, np.int32))
    return System(sc, **system_kw)


def excite(sysm: System, amp: float = 0.05):
    E = sysm.E
    x, y = E[L.EX], E[L.EY]
    Lx, Ly = np.ptp(x) + D, np.ptp(y) + D
    E[L.EVX] = amp * np.sin(2 * np.pi * y / Ly)
    E[L.EVY] = amp * np.sin(2 * np.pi * x / Lx)


def mca_integrator(n_target, laws, parallel):
    sysm = block(n_target)
    excite(sysm)
    return Integrator(sysm, build_model(laws, {}), damping=0.1, parallel=parallel)


# --------------------------------------------------------------------------------------------
# the bare spring-lattice kernel (reference)
# --------------------------------------------------------------------------------------------
def make_bare(parallel: bool, dtype=np.float64):
    """The bare kernel; ``dtype=np.float32`` gives it float32 arithmetic throughout (constants
    and accumulators of that type, so nothing is promoted; ``bench_float32.py``)."""
    loop = nb.prange if parallel else range
    half = dtype(0.5)
    zero = dtype(0.0)

    @nb.njit(parallel=parallel, fastmath=False, nogil=True)
    def bare_steps(nsteps, dt, X, V, F, minv, pi, pj, r0, k, PFX, PFY, off, adj):
        N = X.shape[1]
        P = pi.shape[0]
        for _ in range(nsteps):
            for i in loop(N):
                V[0, i] += half * dt * F[0, i] * minv[i]
                V[1, i] += half * dt * F[1, i] * minv[i]
                X[0, i] += dt * V[0, i]
                X[1, i] += dt * V[1, i]
            for p in loop(P):
                i = pi[p]
                j = pj[p]
                dx = X[0, j] - X[0, i]
                dy = X[1, j] - X[1, i]
                r = np.sqrt(dx * dx + dy * dy)
                f = k * (r - r0[p]) / r
                PFX[p] = f * dx
                PFY[p] = f * dy
            for i in loop(N):
                fx = zero
                fy = zero
                for q in range(off[i], off[i + 1]):
                    p = adj[q]
                    if p >= 0:
                        fx += PFX[p]
                        fy += PFY[p]
                    else:
                        p = -p - 1
                        fx -= PFX[p]
                        fy -= PFY[p]
                F[0, i] = fx
                F[1, i] = fy
                V[0, i] += half * dt * fx * minv[i]
                V[1, i] += half * dt * fy * minv[i]
        return nsteps

    return bare_steps


class Bare:
    """The bare lattice on the bonds of an MCA system (same N, P, CSR)."""

    def __init__(self, sysm: System, parallel: bool, dt: float):
        E = sysm.E
        bonded = sysm.PI[L.QSTATE] == 1
        assert bonded.all(), "the benchmark block has bonds only"
        self.X = np.ascontiguousarray(np.stack([E[L.EX], E[L.EY]]))
        self.V = np.ascontiguousarray(np.stack([E[L.EVX], E[L.EVY]]))
        self.F = np.zeros_like(self.X)
        self.minv = 1.0 / E[L.EMASS]
        self.pi = sysm.PI[L.QI].copy()
        self.pj = sysm.PI[L.QJ].copy()
        self.r0 = sysm.PF[L.PRP].copy()
        # normal stiffness of a bond (2 G S / d: same as the MCA pair's, equal halves)
        self.k = STEEL.G * sysm.face_area / D * 2.0
        self.PFX = np.zeros(len(self.pi))
        self.PFY = np.zeros(len(self.pi))
        self.off, self.adj = sysm.off, sysm.adj[0]     # row 0: the signed pair entries
        self.dt = dt
        self.n = sysm.n
        self.kernel = make_bare(parallel)

    def advance(self, nsteps):
        return self.kernel(nsteps, self.dt, self.X, self.V, self.F, self.minv, self.pi, self.pj,
                           self.r0, self.k, self.PFX, self.PFY, self.off, self.adj)


# --------------------------------------------------------------------------------------------
# timing helpers
# --------------------------------------------------------------------------------------------
def rate(obj, n, nsteps):
    t = time.perf_counter()
    obj.advance(nsteps)
    return n * nsteps / (time.perf_counter() - t)


def calibrate(obj, n, target_s):
    """Steps for one timing of about ``target_s`` seconds (after a warm-up)."""
    obj.advance(2)
    t = time.perf_counter()
    obj.advance(10)
    per = (time.perf_counter() - t) / 10
    return max(10, int(target_s / per))


def compile_time(make, n_target=2000):
    """Seconds of the first advance(1) of a fresh kernel, and of the same call again with a new
    Integrator (kernel from the in-process cache)."""
    it = make(n_target)
    t = time.perf_counter()
    it.advance(1)
    first = time.perf_counter() - t
    it2 = make(n_target)
    t = time.perf_counter()
    it2.advance(1)
    second = time.perf_counter() - t
    return first, second


FRESH = textwrap.dedent("""
    import sys, time
    t0 = time.perf_counter()
    sys.path[:0] = [{root!r}, {plugins!r}]
    sys.argv = ["x"]
    import numpy as np
    import bench_core as b
    t1 = time.perf_counter()
    it = b.mca_integrator(500, {{}}, {parallel})
    t2 = time.perf_counter()
    it.advance(1)
    t3 = time.perf_counter()
    print(t1 - t0, t3 - t2)
""")


def fresh_process_first_step(parallel: bool, cache_dir: str):
    """(import s, first-step s) of a fresh process with the kernel cache folder ``cache_dir``."""
    code = FRESH.format(root=str(_ROOT), plugins=str(_ROOT / "plugins"), parallel=parallel)
    env = dict(os.environ, PYTHONPATH=str(_ROOT / "benchmarks"), MCAFRAME_CACHE_DIR=cache_dir)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=600)
    if out.returncode != 0:
        raise RuntimeError(out.stderr)
    imp, first = map(float, out.stdout.split()[-2:])
    return imp, first


# --------------------------------------------------------------------------------------------
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 rounds of ~0.4 s per timing")
    ap.add_argument("--sizes", default="10000,40000")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=None)
    ap.add_argument("--no-fresh", action="store_true", help="skip the fresh-process compile runs")
    ap.add_argument("--no-compile", action="store_true", help="skip all compile-time measurements")
    ap.add_argument("--kernels", default="ser,par", help="ser, par or both (ser,par)")
    args = ap.parse_args(argv)
    # a fresh kernel cache folder: the in-process compile times below are real compiles, and
    # the fresh processes then show a cold and a warm disk cache side by side
    os.environ["MCAFRAME_CACHE_DIR"] = tempfile.mkdtemp(prefix="mcaframe-bench-cache-")
    rounds = args.rounds or (3 if args.quick else 5)
    target = 0.4 if args.quick else 1.0
    sizes = [int(s) for s in args.sizes.split(",")]
    nb.set_num_threads(min(args.threads, nb.config.NUMBA_NUM_THREADS))
    thr = nb.get_num_threads()
    print(f"numba {nb.__version__}, {os.cpu_count()} CPUs, {thr} threads for the parallel kernels; "
          f"load average at start {os.getloadavg()[0]:.2f}")

    # ---- compile times ----------------------------------------------------------------------
    kinds = [k.strip() for k in args.kernels.split(",")]
    pars = [p for p, tag in ((False, "ser"), (True, "par")) if tag in kinds]
    comp = {}
    bare_comp = {}
    fresh = {}
    for par in ([] if args.no_compile else pars):
        for name, laws in LAWS.items():
            comp[(name, par)] = compile_time(lambda n, laws=laws, par=par: mca_integrator(n, laws, par))
    for par in ([] if args.no_compile else pars):
        sysm = block(2000)
        b = Bare(sysm, par, 1e-9)
        t = time.perf_counter()
        b.advance(1)
        bare_comp[par] = time.perf_counter() - t
    if not (args.no_fresh or args.no_compile):
        for par in pars:
            fresh[par] = [fresh_process_first_step(par, tempfile.mkdtemp(prefix="mcaframe-cold-")),
                          fresh_process_first_step(par, os.environ["MCAFRAME_CACHE_DIR"])]

    # ---- throughput ---------------------------------------------------------------------------
    variants = {}
    for n in sizes:
        for par in pars:
            tag = "par" if par else "ser"
            for name, laws in LAWS.items():
                it = mca_integrator(n, laws, par)
                variants[(n, tag, name)] = it
            it = variants[(n, tag, "elastic")]
            variants[(n, tag, "bare")] = Bare(block(n), par, it.dt)
    steps = {k: calibrate(v, v.sys.n if isinstance(v, Integrator) else v.n, target)
             for k, v in variants.items()}
    res = {k: [] for k in variants}
    loads = []
    for _ in range(rounds):
        for k, v in variants.items():
            n = v.sys.n if isinstance(v, Integrator) else v.n
            res[k].append(rate(v, n, steps[k]))
        loads.append(os.getloadavg()[0])
    med = {k: statistics.median(v) for k, v in res.items()}
    best = {k: max(v) for k, v in res.items()}
    spread = {k: (max(v) - min(v)) / statistics.median(v) for k, v in res.items()}
    for k, v in variants.items():
        if isinstance(v, Integrator):
            assert np.isfinite(v.sys.E[L.EX]).all()

    # ---- report -------------------------------------------------------------------------------
    print()
    print("throughput [element-steps/s] (median of %d interleaved rounds; spread = (max-min)/median;"
          " best = fastest round)" % rounds)
    print("load average after each round: " + ", ".join(f"{x:.2f}" for x in loads))
    print(f"{'N':>7} {'kernel':>6} {'MCA elastic':>12} {'bare lattice':>13} {'MCA/bare':>9} "
          f"{'plast on/none':>14} {'frac on/none':>13}")
    for n in sizes:
        for tag in [t for t in ("ser", "par") if t in kinds]:
            nn = variants[(n, tag, "elastic")].sys.n
            e, b = med[(n, tag, "elastic")], med[(n, tag, "bare")]
            pl = med[(n, tag, "plast_on")] / e
            fr = med[(n, tag, "frac_on")] / e
            lab = "serial" if tag == "ser" else f"{thr} thr"
            print(f"{nn:>7} {lab:>6} {e:12.3e} {b:13.3e} {e / b:9.3f} {1 / pl:14.3f} {1 / fr:13.3f}"
                  f"   (spread {spread[(n, tag, 'elastic')]:.0%} / {spread[(n, tag, 'bare')]:.0%})")
            eb, bb = best[(n, tag, "elastic")], best[(n, tag, "bare")]
            print(f"{'':>7} {'best':>6} {eb:12.3e} {bb:13.3e} {eb / bb:9.3f} "
                  f"{eb / best[(n, tag, 'plast_on')]:14.3f} {eb / best[(n, tag, 'frac_on')]:13.3f}")
    for n in (sizes if len(pars) == 2 else []):
        nn = variants[(n, "par", "elastic")].sys.n
        sp = med[(n, "par", "elastic")] / med[(n, "ser", "elastic")]
        spb = med[(n, "par", "bare")] / med[(n, "ser", "bare")]
        print(f"parallel speed-up at N = {nn}: MCA {sp:.2f}x, bare {spb:.2f}x on {thr} threads")
        if best[(n, "par", "bare")] < 1.2 * best[(n, "ser", "bare")]:
            print(f"  WARNING: the bare kernel did not scale on {thr} threads at N = {nn}: other "
                  "processes hold the cores, and OpenMP threads that spin at the ~10 barriers of "
                  "each step then wait for a descheduled thread -- the parallel numbers above "
                  "measure the machine's load, not the kernels.  Rerun on an idle machine.")
    print("  (plast/frac columns: time per step with the family on (never active) / off)")
    print()
    if comp:
        print("compile: first advance(1) of a new kernel / second (in-process cache) [s]")
    for par in (pars if comp else []):
        for name in LAWS:
            f, s = comp[(name, par)]
            print(f"  {'parallel' if par else 'serial':>8} {name:>9}: {f:7.2f} / {s:.4f}")
        print(f"  {'parallel' if par else 'serial':>8} {'bare':>9}: {bare_comp[par]:7.2f}")
    if fresh:
        print("fresh process: import [s] / first step [s]; cold disk cache (compiles), then warm "
              "disk cache (loads the kernel compiled above)")
        for par, runs in fresh.items():
            print(f"  {'parallel' if par else 'serial':>8}: " +
                  ", ".join(f"{a:.2f} / {b:.2f}" for a, b in runs))
    try:
        print(f"numba threading layer: {nb.threading_layer()}")
    except ValueError:
        pass
    print(f"load average at end {os.getloadavg()[0]:.2f}")
    return med


if __name__ == "__main__":
    main()
