"""How many threads a run steps with: ``run.parallel = "auto" | true | false``.

Threads pay only where the work per step is large enough to hide the cost of the kernel's
barriers (seven passes, each ending in one), and only where the cores are free: a thread that
waits at a barrier for a core another process holds stalls every other thread of the run.  On
the 2-core development machine, with one competing busy process, the 2-thread kernel took
2.1-3.6x its idle time while the serial one took 1.05x (issue 19; ``benchmarks/bench_threads.py``
measures both for your machine).

``"auto"`` (the default) therefore decides once, before the kernel is compiled:

1. the CPUs this process may use: ``os.sched_getaffinity`` (a container's or SLURM's CPU set),
   capped by ``run.threads`` when that is set and by Numba's thread pool;
2. the CPUs other processes keep busy now: the system's CPU use sampled over
   :data:`PROBE_S` (``psutil``), rounded to whole cores; a core counts as free below
   :data:`BUSY_FRACTION` use;
3. serial when fewer than two CPUs are free, or when the scene has fewer than
   :data:`CROSSOVER_ELEMENTS` elements (below it two threads are not faster than one on an
   idle machine, measured by ``benchmarks/bench_threads.py``), else the parallel kernel on the
   free CPUs;
4. but serial when the parallel kernel is not compiled yet (no disk cache for this law
   combination) and the run is too short to earn its compile back: the stepping time saved,
   ``N steps / SERIAL_RATE x (1 - 1 / (SPEEDUP_PER_THREAD x threads))``, against the parallel
   compile time last measured on this machine (``progress``; 55-90 s on 2 cores) less the
   serial one.  The paper's main job (2958 elements, 66k steps) would save about 9 s, so it
   runs serial (ready to step after the 27 s serial compile instead of the ~90 s parallel one,
   measured cold on 2 idle cores); a run long enough to pay compiles the parallel kernel, and
   every later run finds it cached.  The rule sees one run, not the runs to come: who runs the
   main job many times on an idle machine gains by ``run.parallel = true`` once (later runs:
   32 s of stepping against 40 s serial, 23 s with ``GOMP_SPINCOUNT=300000``).

Waiting threads sleep.  Numba's threading layer here is OpenMP (GNU libgomp), whose threads
spin at a barrier for a while before they sleep.  A spinning thread holds a core that the
thread it waits for may need; on the loaded 2-core machine (load average 4-6) the 2-thread
kernel ran at 0.11-0.63x the serial one with the default policy and 0.81-1.10x with
``OMP_WAIT_POLICY=passive`` (``benchmarks/bench_threads.py --policies``).  On the idle machine
passive costs the 2-thread kernel a third of its speed against the default spin (1.01e7
against 1.58e7 element-steps/s at 3k elements, 1.36e7 against 1.69e7 at 40k; the main job 32 s
against 23 s of stepping); no policy is fast in both cases, and passive is the one that never
collapses.  So
``import mcaframe`` sets ``OMP_WAIT_POLICY=PASSIVE`` unless ``OMP_WAIT_POLICY``,
``GOMP_SPINCOUNT`` or ``KMP_BLOCKTIME`` is already set (a user's choice wins).  It must be set
before the OpenMP runtime starts, i.e. before the first parallel kernel runs.

The decision is made once and never changed during a run: the parallel kernel cuts its loops
into ``4 x threads`` chunks, so the thread count is part of what makes a run reproducible, and
a resumed run must step exactly like the run it continues.  ``true`` and ``false`` force the
choice (``true`` still takes ``run.threads``, 0 = all CPUs).  The summary records the choice
and its reason under ``run.threads`` and ``run.parallel_reason``.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

# below this many elements two threads do not pay on 2 idle cores with waiting threads asleep
# (benchmarks/bench_threads.py, 2026-12-17 18:10, 2 threads / serial): the elastic block 0.64x at
# 1533 elements, 0.82x at 3009, 1.05x at 6090; the main job (all five laws, more work per
# element) 1.27x at 2958 (31.7 s against 40.4 s of stepping).  The crossover depends on the
# laws' work per element; one number for all scenes is a compromise that lets the paper's scene
# take threads and keeps the small recipes (512-768 elements) serial
CROSSOVER_ELEMENTS = 2500
# the one-off compile of the parallel kernel is paid only where the run saves more than it costs:
# element-steps per second of the serial kernel over a whole run of the paper's scene (the main
# job on 2 idle cores, 2026-12-17: 66k steps of 2958 elements in 44.6 s, wear analysis and
# outputs included), and the speed-up per thread of that run (1.27x on 2 threads, above)
SERIAL_RATE = 4.4e6
SPEEDUP_PER_THREAD = 0.64
PROBE_S = 0.2          # how long the CPU use of the machine is sampled
BUSY_FRACTION = 0.5    # a core used more than half by others is not free


WAIT_POLICY_KEYS = ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT", "KMP_BLOCKTIME")


def default_wait_policy() -> None:
    """``OMP_WAIT_POLICY=PASSIVE`` unless the user set a waiting policy (see above)."""
    if not any(k in os.environ for k in WAIT_POLICY_KEYS):
        os.environ["OMP_WAIT_POLICY"] = "PASSIVE"


def wait_policy() -> str:
    """The waiting policy in force, for the run's summary."""
    given = [f"{k}={os.environ[k]}" for k in WAIT_POLICY_KEYS if k in os.environ]
    return ", ".join(given) or "OpenMP default (spin, then sleep)"


@dataclass(frozen=True)
class ThreadChoice:
    parallel: bool
    threads: int
    reason: str


def available_cpus() -> int:
    """CPUs this process may run on (its affinity set), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):         # not Linux
        return max(1, os.cpu_count() or 1)


def busy_cpus(probe_s: float = PROBE_S) -> float:
    """Cores that other processes keep busy now (the machine's CPU use over ``probe_s``, in
    cores).  0 when it cannot be measured."""
    try:
        import psutil                         # a dependency of dask.distributed
        per = psutil.cpu_percent(interval=probe_s, percpu=True)
    except Exception:                         # no psutil, no /proc: assume idle
        return 0.0
    return float(sum(p / 100.0 for p in per))


def choose(parallel, threads: int, n_elements: int, pool: int | None = None,
           busy: float | None = None, cpus: int | None = None) -> ThreadChoice:
    """The thread choice for a run of ``n_elements`` with ``run.parallel = parallel`` and
    ``run.threads = threads`` (0: as many as allowed).  ``pool`` is Numba's thread pool size,
    ``busy`` the busy cores and ``cpus`` the affinity size (measured when not given)."""
    if pool is None:
        import numba
        pool = int(numba.config.NUMBA_NUM_THREADS)
    cpus = available_cpus() if cpus is None else int(cpus)
    limit = max(1, min(cpus, pool, int(threads) if threads else cpus))
    if parallel is False:
        return ThreadChoice(False, 1, "run.parallel = false")
    if parallel is True:
        return ThreadChoice(True, limit, f"run.parallel = true: {limit} thread(s)")
    if limit < 2:
        why = "run.threads = 1" if threads == 1 else f"{cpus} CPU(s) available to this process"
        return ThreadChoice(False, 1, f"auto: serial ({why})")
    if n_elements < CROSSOVER_ELEMENTS:
        return ThreadChoice(False, 1, f"auto: serial ({n_elements} elements, below the "
                                      f"{CROSSOVER_ELEMENTS} where threads pay)")
    busy = busy_cpus() if busy is None else float(busy)
    taken = int(busy // 1 + (1 if busy % 1 > BUSY_FRACTION else 0))
    free = min(limit, max(0, cpus - taken))
    if free < 2:
        return ThreadChoice(False, 1, f"auto: serial ({busy:.1f} of {cpus} CPUs busy with "
                                      f"other work; threads would wait at every barrier)")
    return ThreadChoice(True, free, f"auto: {free} threads ({n_elements} elements, "
                                    f"{busy:.1f} of {cpus} CPUs busy)")


def resumed(saved, pool: int | None = None) -> ThreadChoice | None:
    """The choice a checkpoint recorded (``{"parallel": bool, "threads": int}``), for the run
    that continues it; None when there is none or it is not well formed (a checkpoint is a
    stranger's file: only a bool and a thread count within the pool are taken)."""
    if not isinstance(saved, dict):
        return None
    par, n = saved.get("parallel"), saved.get("threads")
    if type(par) is not bool or type(n) is not int:
        return None
    if pool is None:
        import numba
        pool = int(numba.config.NUMBA_NUM_THREADS)
    if not par:
        return ThreadChoice(False, 1, "as the run it continues: serial")
    if not 1 <= n <= pool:
        return None
    return ThreadChoice(True, n, f"as the run it continues: {n} thread(s)")


def earns_its_compile(choice: ThreadChoice, element_steps: float, cached: bool | None,
                      compile_parallel_s: float, compile_serial_s: float,
                      serial_cached: bool | None) -> ThreadChoice:
    """Rule 4 above: ``choice`` (parallel) kept, or serial with the reason."""
    if not choice.parallel or cached:
        return choice
    saved = element_steps / SERIAL_RATE * (1.0 - 1.0 / (SPEEDUP_PER_THREAD * choice.threads))
    extra = compile_parallel_s - (0.0 if serial_cached else compile_serial_s)
    if saved >= extra:
        return choice
    return ThreadChoice(False, 1, f"auto: serial (the parallel kernel is not compiled yet; "
                                  f"{choice.threads} threads would save about {saved:.0f} s of "
                                  f"stepping, its compile costs about {extra:.0f} s more; "
                                  f"run.parallel = true compiles it once, and later runs find "
                                  f"it cached)")
