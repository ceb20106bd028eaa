"""Wall time of each pass of the MCA step, measured inside the kernel.

    python benchmarks/bench_pass_timer.py [--recipe recipes/asperity_contact.toml | --block 40000]
                                          [--threads 2 | --serial] [--steps 1000] [--rounds 3]

A copy of the step template (``mcaframe/step.py``) gets a ``clock_gettime(CLOCK_MONOTONIC)``
call (through ctypes) at every ``# ---- k.`` pass marker and at the end of the step; the time
between two markers is added to a slot of an enlarged control vector.  The scene is the
recipe's, advanced to mid-run first, or with ``--block N`` the elastic block of
``bench_core.py`` (about N elements).  Prints microseconds per step for each pass.  The timer
costs about 0.1 us per pass; the copy is compiled in memory (ctypes pointers stop Numba caching
it), so the first round includes no compile but the start does (~10 s serial, ~60 s parallel).

This is how the 25 % gap between the one-thread ``prange`` kernel and the serial kernel was
traced to negative-index wraparound code (``benchmarks/README.md``); unlike
``bench_passes.py`` it leaves the physics of the step unchanged.
"""
from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MCAFRAME_KERNEL_CACHE", "0")

import numba as nb  # noqa: E402
import numpy as np  # noqa: E402

from mcaframe import kernel as K  # noqa: E402
from mcaframe.recipe import load_recipe  # noqa: E402
from mcaframe.runner import build  # noqa: E402

STEP = Path(K.__file__).with_name("step.py")
if not STEP.is_file():
    # the step became one function per pass in mcaframe/kernel/template/ (issue 20); this tool
    # rewrites the single-file template of before, and its figures in benchmarks/README.md were
    # measured on it
    sys.exit(f"{Path(__file__).name}: works on the single-file step template of commit 7e4378f "
             "and earlier (mcaframe/step.py); run it from a checkout of that commit: "
             "git worktree add /tmp/old 7e4378f")
SLOT = 20          # ctrl[SLOT + k] accumulates pass k's seconds (the kernel uses ctrl[:N_CTRL])

_CLOCK = '''
import ctypes as _ct
import numpy as _np
_libc = _ct.CDLL(None)
_cg = _libc.clock_gettime
_cg.argtypes = [_ct.c_int, _ct.c_void_p]
_cg.restype = _ct.c_int


@nb.njit
def _now(tb):
    _cg(1, tb.ctypes.data)      # CLOCK_MONOTONIC
    return tb[0] + tb[1] * 1e-9
'''


def instrumented(src: str) -> str:
    """The template with a timer at every pass marker (see the module docstring)."""
    out, prev = [], None
    for ln in src.splitlines():
        m = re.match(r"^(\s*)# ---- (\d)\.", ln)
        ind = ln[:len(ln) - len(ln.lstrip())]
        if m and m.group(2) == "1":
            out.append(f"{ind}_tl = _now(_tb)")
            prev = 1
        elif m:
            out += [f"{ind}_t = _now(_tb)", f"{ind}ctrl[{SLOT} + {prev}] += _t - _tl",
                    f"{ind}_tl = _t"]
            prev = int(m.group(2))
        elif ln.strip() == "done += 1":
            out += [f"{ind}_t = _now(_tb)", f"{ind}ctrl[{SLOT} + {prev}] += _t - _tl"]
        out.append(ln)
    s = "\n".join(out)
    s = s.replace("import numba as nb\n", "import numba as nb\n" + _CLOCK, 1)
    marker = "    moved = 0\n    for step in range(nsteps):"
    assert marker in s, "step template changed: update bench_pass_timer.instrumented"
    return s.replace(marker, "    moved = 0\n    _tb = _np.zeros(2, _np.int64)\n"
                             "    for step in range(nsteps):", 1)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recipe", default="recipes/asperity_contact.toml")
    ap.add_argument("--block", type=int, default=0,
                    help="time bench_core's elastic block of about N elements instead")
    ap.add_argument("--template", default=str(STEP),
                    help="a modified copy of mcaframe/step.py to time instead (A/B of a change)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--serial", action="store_true")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    par = not args.serial
    if par:
        nb.set_num_threads(args.threads)
    if args.block:
        sys.path.insert(0, str(Path(__file__).parent))
        import bench_core
        it = bench_core.mca_integrator(args.block, {}, par)
        it.advance(10)
        what = "elastic block"
    else:
        rec = load_recipe(args.recipe, [f"run.parallel={'true' if par else 'false'}"])
        scene, it, _ = build(rec)
        scene.observe(it)
        it.advance(scene.total_steps(it) // 2)
        what = args.recipe
    m = it.model
    fams = {f: m.functions(f) for f in ("plasticity", "fracture", "adhesion", "friction")}
    adh = m.laws.get("adhesion")
    secant = bool(adh is not None and adh.options.get("secant"))
    src = K._specialise(instrumented(Path(args.template).read_text()),
                        K._config(fams, True, par, secant, it.uniform, None, False))
    fns = {role: fams[fam][fname] for fam, role, fname in K._ROLES if fams[fam] is not None}
    tmp = Path(tempfile.mkdtemp(prefix="mcaframe-pass-timer-"))
    it.kernel = K._import("pass_timer", tmp / "pass_timer.py", src, {"_LAWS": fns},
                          register=False)
    ctrl = np.zeros(SLOT + 10)
    ctrl[:len(it.ctrl)] = it.ctrl
    it.ctrl = ctrl
    it.advance(5)
    mode = f"{nb.get_num_threads()} threads" if par else "serial"
    print(f"{what}, N = {it.sys.n}, pairs {it.sys.PF.shape[1]}, {mode}; "
          f"us per step, pass 1 is the first step of a call only")
    for _ in range(args.rounds):
        ctrl[SLOT:] = 0.0
        t = time.perf_counter()
        it.advance(args.steps)
        tot = (time.perf_counter() - t) / args.steps * 1e6
        per = "  ".join(f"{k}: {ctrl[SLOT + k] / args.steps * 1e6:6.1f}" for k in range(1, 8))
        print(f"total {tot:6.1f}  |  {per}")


if __name__ == "__main__":
    main()
