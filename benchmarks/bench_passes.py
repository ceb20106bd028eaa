"""Where the time of one MCA step goes: the marginal cost of each pass of the step kernel.

    python benchmarks/bench_passes.py [--n 10000] [--rounds 5]

For k = 2..7 the step template (``mcaframe/step.py``) is specialised with pass k wrapped in
``for _rep in range(2):`` and compiled in memory (serial, elastic laws); the extra time per step
over the unmodified kernel, interleaved over the rounds, is pass k's cost.  (Pass 1 runs only at
the first step of a call: the later drifts are fused into pass 7.)  A pass run twice computes
different numbers (it applies its increment twice), but the same operations, so its timing is
representative.  Used because the development VM exposes no hardware counters to a profiler.
"""
from __future__ import annotations

import argparse
import os
import re
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MCAFRAME_KERNEL_CACHE", "0")
sys.path.insert(0, str(Path(__file__).parent))
import bench_core as b  # noqa: E402

from mcaframe import kernel as K  # noqa: E402

STEP = Path(K.__file__).with_name("step.py")
if not STEP.is_file():
    # the step became one function per pass in mcaframe/kernel/template/ (issue 20); this tool
    # rewrites the single-file template of before, and its figures in benchmarks/README.md were
    # measured on it
    sys.exit(f"{Path(__file__).name}: works on the single-file step template of commit 7e4378f "
             "and earlier (mcaframe/step.py); run it from a checkout of that commit: "
             "git worktree add /tmp/old 7e4378f")
OFF = {"plasticity": None, "fracture": None, "adhesion": None, "friction": None}


def doubled(src: str, k: int) -> str:
    """The template with pass ``k`` (a ``# ---- k.`` block) run twice per step."""
    out, inside = [], False
    for ln in src.splitlines():
        m = re.match(r"^(\s*)# ---- (\d)\.", ln)
        if m:
            inside = int(m.group(2)) == k
            if inside:
                out.append(m.group(1) + "for _rep in range(2):")
        if inside and ln.strip() == "done += 1":
            inside = False
        out.append("    " + ln if inside and ln.strip() else ln)
    return "\n".join(out)


_TMP = Path(tempfile.mkdtemp(prefix="mcaframe-bench-passes-"))


def compile_kernel(src: str, tag: str):
    """The elastic serial kernel from template text ``src`` (imported from a temporary file)."""
    src = K._specialise(src, K._config(OFF, True, False, False, True, None, False))
    return K._import(f"bench_passes_{tag}", _TMP / f"{tag}.py", src, {"_LAWS": {}}, register=False)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=40)
    args = ap.parse_args(argv)
    src = STEP.read_text()
    kernels = {"as shipped": compile_kernel(src, "base")}
    for k in range(2, 8):
        kernels[f"pass {k}"] = compile_kernel(doubled(src, k), f"pass{k}")
    its = {}
    for name, kern in kernels.items():
        it = b.mca_integrator(args.n, {}, False)
        assert it.uniform
        it.kernel = kern
        it.advance(2)
        its[name] = it
    res = {n: [] for n in its}
    for _ in range(args.rounds):
        for n, it in its.items():
            t = time.perf_counter()
            it.advance(args.steps)
            res[n].append((time.perf_counter() - t) / args.steps / it.sys.n * 1e9)
    base = statistics.median(res["as shipped"])
    print(f"N = {its['as shipped'].sys.n}, serial, elastic, median of {args.rounds} rounds; "
          f"load average {os.getloadavg()[0]:.2f}")
    print(f"as shipped: {base:.0f} ns per element-step")
    for n in res:
        if n != "as shipped":
            print(f"{n}: +{statistics.median(res[n]) - base:.0f} ns")


if __name__ == "__main__":
    main()
