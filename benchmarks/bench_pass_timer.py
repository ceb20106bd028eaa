"""Wall time of each pass of the MCA step, measured inside the kernel, serial and on threads.

    python benchmarks/bench_pass_timer.py [--block 40000 | --recipe recipes/asperity_contact.toml]
                                          [--threads 1,2] [--steps 400] [--rounds 5]

The scene's own composed kernel (the module its integrator runs, with its laws and switches) is
copied, and in the copy's ``run_steps`` every call of a pass (``drift``, ``kinematics``,
``mean_stress``, ``pair_update``, ``element_stress``, ``scale_break``, ``gather_kick``, and the
per-call helpers) is wrapped in two ``clock_gettime(CLOCK_MONOTONIC)`` calls (through ctypes),
whose difference is added to a slot of an enlarged control vector.  The passes themselves are
not changed, so the step computes what it computes in a run.  The scene is the recipe's,
advanced to the middle of its run first, or with ``--block N`` the elastic block of
``bench_core.py`` (about N elements).  ``--threads 1,2``: the serial kernel (1) and the
parallel one on 2 threads, each its own integrator on the same scene, timed in interleaved
rounds.  Prints, per pass, microseconds per step (median over the rounds) and, with more than
one thread count, the speed-up of each pass.

The timer costs about 0.1 us per pass call.  The copy is compiled in memory (ctypes pointers
stop Numba caching it): the start takes a fresh compile, ~30 s serial and ~90 s parallel on 2
cores.  (The tool of this name before the step became one function per pass, issue 20,
instrumented the single-file template of commit 7e4378f; that is how the 25 % gap between the
one-thread ``prange`` kernel and the serial kernel was traced to negative-index wraparound
code, benchmarks/README.md.)
"""
from __future__ import annotations

import argparse
import ast
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numba as nb
import numpy as np

_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))

import bench_core  # noqa: E402,F401  (puts the repository and plugins/ on sys.path)
from mcaframe import kernel as K  # noqa: E402

# the calls of run_steps that are timed, in the order they are printed
PASSES = ("drift", "kinematics", "mean_stress", "pair_update", "_quiet_bound", "copy_halves",
          "element_stress", "scale_break", "gather_kick", "reactions")

_CLOCK = '''
import ctypes as _ct
_libc = _ct.CDLL(None)
_cg = _libc.clock_gettime
_cg.argtypes = [_ct.c_int, _ct.c_void_p]
_cg.restype = _ct.c_int


@nb.njit
def _now(tb):
    _cg(1, tb.ctypes.data)      # CLOCK_MONOTONIC
    return tb[0] + tb[1] * 1e-9
'''


def instrumented(src: str, slot0: int) -> str:
    """``src`` (a composed kernel module) with a timer around every call of PASSES in
    ``run_steps``; pass k's seconds accumulate in ``ctrl[slot0 + k]``."""
    tree = ast.parse(src)
    fn = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "run_steps")
    spans = []                       # (first line, last line, pass index), 1-based lines
    for node in ast.walk(fn):
        if not isinstance(node, (ast.Expr, ast.Assign)):
            continue
        call = node.value
        if isinstance(call, ast.Call) and isinstance(call.func, ast.Name) \
                and call.func.id in PASSES:
            spans.append((node.lineno, node.end_lineno, PASSES.index(call.func.id)))
    if not spans:
        raise SystemExit("bench_pass_timer: no pass calls found in run_steps (template changed?)")
    lines = src.splitlines()
    for first, last, k in sorted(spans, reverse=True):
        ind = lines[first - 1][:len(lines[first - 1]) - len(lines[first - 1].lstrip())]
        lines.insert(last, f"{ind}ctrl[{slot0 + k}] += _now(_tb) - _t0_")
        lines.insert(first - 1, f"{ind}_t0_ = _now(_tb)")
    # the timer's buffer, allocated once per call, as the first statement of run_steps
    body0 = fn.body[1] if isinstance(fn.body[0], ast.Expr) else fn.body[0]   # after docstring
    n_ins = sum(2 for s in spans if s[0] < body0.lineno)
    ln = body0.lineno - 1 + n_ins
    ind = lines[ln][:len(lines[ln]) - len(lines[ln].lstrip())]
    lines.insert(ln, f"{ind}_tb = np.zeros(2, np.int64)")
    out = "\n".join(lines) + "\n"
    marker = "import numba as nb\n"
    if marker not in out:
        raise SystemExit("bench_pass_timer: the kernel module does not import numba as nb")
    return out.replace(marker, marker + _CLOCK, 1)


def timed_integrator(make, threads: int, tmp: Path):
    """An integrator from ``make(parallel)`` whose kernel is the instrumented copy of its own."""
    par = threads > 1
    nb.set_num_threads(threads if par else 1)
    it = make(par)
    it.advance(2)
    g = it.kernel.py_func.__globals__
    slot0 = len(it.ctrl)
    src = instrumented(Path(g["__file__"]).read_text(), slot0)
    it.kernel = K._import(f"pass_timer_{threads}_{os.getpid()}", tmp / f"pass_timer_{threads}.py",
                          src, {"_LAWS": g.get("_LAWS", {})}, register=False)
    ctrl = np.zeros(slot0 + len(PASSES))
    ctrl[:slot0] = it.ctrl
    it.ctrl = ctrl
    t = time.perf_counter()
    it.advance(2)
    print(f"  {threads} thread(s): instrumented kernel compiled in {time.perf_counter() - t:.0f} s",
          flush=True)
    return it, slot0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recipe", default="recipes/asperity_contact.toml")
    ap.add_argument("--block", type=int, default=0,
                    help="time bench_core's elastic block of about N elements instead")
    ap.add_argument("--threads", default="1,2", help="thread counts (1: the serial kernel)")
    ap.add_argument("--steps", type=int, default=400, help="steps per timing")
    ap.add_argument("--rounds", type=int, default=5)
    a = ap.parse_args(argv)
    counts = [int(x) for x in a.threads.split(",")]
    if a.block:
        what = f"elastic block (bench_core, about {a.block} elements)"

        def make(par):
            return bench_core.mca_integrator(a.block, bench_core.LAWS["elastic"], par)
    else:
        from mcaframe.recipe import load_recipe
        from mcaframe.runner import build
        what = a.recipe

        def make(par):
            rec = load_recipe(a.recipe, [f"run.parallel={'true' if par else 'false'}"])
            scene, it, _ = build(rec)
            scene.observe(it)
            it.advance(scene.total_steps(it) // 2)
            return it
    tmp = Path(tempfile.mkdtemp(prefix="mcaframe-pass-timer-"))
    print(f"{what}: compiling the instrumented kernels", flush=True)
    its = {c: timed_integrator(make, c, tmp) for c in counts}
    T = {c: {k: [] for k in range(len(PASSES))} for c in counts}
    tot = {c: [] for c in counts}
    for _ in range(a.rounds):
        for c, (it, slot0) in its.items():
            nb.set_num_threads(c if c > 1 else 1)
            it.ctrl[slot0:] = 0.0
            t = time.perf_counter()
            it.advance(a.steps)
            tot[c].append((time.perf_counter() - t) / a.steps * 1e6)
            for k in range(len(PASSES)):
                T[c][k].append(it.ctrl[slot0 + k] / a.steps * 1e6)
    it0 = its[counts[0]][0]
    print(f"N = {it0.sys.n} elements, {it0.sys.PF.shape[1]} pairs; us per step, median of "
          f"{a.rounds} interleaved rounds of {a.steps} steps; load average "
          f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    print(f"{'pass':16s}" + "".join(f"{f'{c} thr':>10s}" for c in counts)
          + ("   speed-up" if len(counts) > 1 else ""))
    med = {c: {k: statistics.median(T[c][k]) for k in T[c]} for c in counts}
    for k, name in enumerate(PASSES):
        if all(med[c][k] == 0.0 for c in counts):
            continue
        row = f"{name:16s}" + "".join(f"{med[c][k]:10.1f}" for c in counts)
        if len(counts) > 1 and med[counts[-1]][k] > 0:
            row += f"   {med[counts[0]][k] / med[counts[-1]][k]:.2f}"
        print(row)
    rest = {c: statistics.median(tot[c]) - sum(med[c].values()) for c in counts}
    print(f"{'(outside)':16s}" + "".join(f"{rest[c]:10.1f}" for c in counts))
    row = f"{'whole step':16s}" + "".join(f"{statistics.median(tot[c]):10.1f}" for c in counts)
    if len(counts) > 1:
        row += f"   {statistics.median(tot[counts[0]]) / statistics.median(tot[counts[-1]]):.2f}"
    print(row)


if __name__ == "__main__":
    main()
