"""Where threads pay, and what a busy core does to them: the data behind ``run.parallel = "auto"``.

    python benchmarks/bench_threads.py [--sizes 750,1500,3000,6000,12000] [--rounds 3]
                                       [--busy]

For an elastic hexagonal block (``bench_core.block``) of each size, element-steps per second of
the serial kernel and of the ``prange`` kernel on 2 threads, interleaved over ``--rounds``
rounds (medians).  The ratio parallel / serial says where threads start to pay on this machine;
``mcaframe.threads.CROSSOVER_ELEMENTS`` is set from it.

``--policies`` runs the block measurement in fresh processes under each OpenMP waiting policy
(the GNU default, spin 300000 then sleep; spin 10000; passive, which ``import mcaframe`` sets
unless the user set one), interleaved over ``--rounds``, and prints 2 threads / serial per
policy and the policy's 2-thread rate over passive's.

``--busy`` repeats every measurement with one competing busy process (a Python loop pinned to
nothing, i.e. free to take any core), measured in the same round right after the idle one, and
prints busy / idle for serial, 2 threads and ``auto`` (what ``mcaframe.threads.choose`` picks
with the busy process running).

The machine is shared: the load average is printed with the results.
"""
from __future__ import annotations

import argparse
import os
import pathlib
import statistics
import subprocess
import sys
import time

import numba as nb

_ROOT = pathlib.Path(__file__).resolve().parents[1]
for _p in (_ROOT, _ROOT / "plugins", _ROOT / "benchmarks"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

from bench_core import calibrate, excite, mca_integrator  # noqa: E402

from mcaframe import threads  # noqa: E402

BUSY = "import time\nt=time.time()\nwhile time.time()-t < 3600: pass\n"


class Busy:
    """One competing busy process while the ``with`` block runs."""

    def __enter__(self):
        self.p = subprocess.Popen([sys.executable, "-c", BUSY])
        time.sleep(0.5)
        return self

    def __exit__(self, *a):
        self.p.kill()
        self.p.wait()
        time.sleep(0.3)


def block_rate(integ, n, target_s=1.0) -> float:
    steps = calibrate(integ, n, target_s)
    t = time.perf_counter()
    integ.advance(steps)
    return n * steps / (time.perf_counter() - t)


def blocks(sizes, rounds, busy):
    pool = nb.config.NUMBA_NUM_THREADS
    two = min(2, pool)
    res = {}
    integs = {}
    for n in sizes:
        for par in (False, True):
            integ = mca_integrator(n, {}, par)
            excite(integ.sys)
            nb.set_num_threads(two)
            integ.advance(1)          # compile / load
            integs[(n, par)] = integ
    for r in range(rounds):
        for n in sizes:
            for par in (False, True):
                integ = integs[(n, par)]
                nb.set_num_threads(two if par else 1)
                res.setdefault((n, par, "idle"), []).append(block_rate(integ, integ.sys.n))
                if busy:
                    with Busy():
                        res.setdefault((n, par, "busy"), []).append(block_rate(integ, integ.sys.n))
                        if par:
                            c = threads.choose("auto", 0, integ.sys.n)
                            res.setdefault((n, "auto", "busy"), []).append(c.parallel)
        print(f"  round {r + 1}/{rounds} done (load {os.getloadavg()[0]:.2f})", file=sys.stderr)
    nb.set_num_threads(two)
    print(f"\nelastic block, element-steps/s (median of {rounds}), {two} threads; "
          f"load average {os.getloadavg()}")
    head = f"{'elements':>9} {'serial':>10} {'2 threads':>10} {'2thr/serial':>12}"
    if busy:
        head += f" {'serial busy/idle':>17} {'2thr busy/idle':>15} {'auto picks (busy)':>18}"
    print(head)
    for n in sizes:
        integ = integs[(n, False)]
        s = statistics.median(res[(n, False, "idle")])
        p = statistics.median(res[(n, True, "idle")])
        line = f"{integ.sys.n:>9} {s:>10.3e} {p:>10.3e} {p / s:>12.2f}"
        if busy:
            sb = statistics.median(res[(n, False, "busy")])
            pb = statistics.median(res[(n, True, "busy")])
            picks = res[(n, "auto", "busy")]
            pick = "parallel" if all(picks) else "serial" if not any(picks) else "mixed"
            line += f" {s / sb:>17.2f} {p / pb:>15.2f} {pick:>18}"
        print(line)
    print("(busy/idle: time with one competing busy process over the idle time; target <= 2)")
    return {f"{integs[(n, False)].sys.n}": {"serial": statistics.median(res[(n, False, "idle")]),
                                            "parallel": statistics.median(res[(n, True, "idle")])}
            for n in sizes}


POLICIES = {"spin 300000 (GNU default)": {"GOMP_SPINCOUNT": "300000"},
            "spin 10000": {"GOMP_SPINCOUNT": "10000"},
            "spin 3000": {"GOMP_SPINCOUNT": "3000"},
            "spin 1000": {"GOMP_SPINCOUNT": "1000"},
            "passive (mcaframe default)": {"OMP_WAIT_POLICY": "PASSIVE"}}


def policies(sizes, rounds, busy):
    import json
    res = {}
    for r in range(rounds):
        for name, env in POLICIES.items():
            e = {k: v for k, v in os.environ.items() if k not in threads.WAIT_POLICY_KEYS}
            e.update(env)
            cmd = [sys.executable, __file__, "--sizes", ",".join(map(str, sizes)), "--rounds", "1",
                   "--json"]
            ctx = Busy() if busy else _Null()
            with ctx:
                out = subprocess.run(cmd, env=e, capture_output=True, text=True, check=True).stdout
            data = json.loads(out.strip().splitlines()[-1])
            for n, d in data.items():
                res.setdefault((name, n), []).append(d)
        print(f"  round {r + 1}/{rounds} done (load {os.getloadavg()[0]:.2f})", file=sys.stderr)
    print(f"\nOpenMP waiting policy{' (one competing busy process)' if busy else ''}, medians of "
          f"{rounds} rounds; load average {os.getloadavg()}")
    print(f"{'policy':>28} {'elements':>9} {'serial':>10} {'2 threads':>10} {'2thr/serial':>12} "
          f"{'2thr/passive 2thr':>18}")
    ns = sorted({n for (_, n) in res}, key=int)
    for n in ns:
        ref = statistics.median(d["parallel"] for d in res[("passive (mcaframe default)", n)])
        for name in POLICIES:
            s_ = statistics.median(d["serial"] for d in res[(name, n)])
            p_ = statistics.median(d["parallel"] for d in res[(name, n)])
            print(f"{name:>28} {n:>9} {s_:>10.3e} {p_:>10.3e} {p_ / s_:>12.2f} {p_ / ref:>18.2f}")


class _Null:
    def __enter__(self):
        return self

    def __exit__(self, *a):
        pass


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="750,1500,3000,6000,12000")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--busy", action="store_true")
    ap.add_argument("--policies", action="store_true")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    sizes = [int(s) for s in a.sizes.split(",")]
    if a.json:
        import contextlib
        import io
        import json
        with contextlib.redirect_stdout(io.StringIO()):
            data = blocks(sizes, a.rounds, False)
        print(json.dumps(data))
        return
    if a.policies:
        policies(sizes, a.rounds, a.busy)
        return
    print(f"mcaframe.threads: CPUs available {threads.available_cpus()}, Numba pool "
          f"{nb.config.NUMBA_NUM_THREADS}, threading layer {nb.config.THREADING_LAYER}, "
          f"CROSSOVER_ELEMENTS {threads.CROSSOVER_ELEMENTS}")
    blocks(sizes, a.rounds, a.busy)


if __name__ == "__main__":
    main()
