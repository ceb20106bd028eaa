"""The run loop: compile the kernel, step the scene to its end, and at every output row write
the load-curve row, check the guards, update the loading, and hand a snapshot to the writers
that are due (and the checkpoint when due); at a bond break, to the writers whose trigger takes
breaks; at the end, the final frame to every writer and the final checkpoint.

Ctrl-C and SIGTERM stop at the end of the current output row ("interrupted"; a second one at
once; during the compile, at once).  The guard stops a run whose state leaves the physical
bounds ("diverged", :func:`mcaframe.run_guard.divergence`).  Messages go to stderr
(:func:`mcaframe.progress.say`), never to stdout.
"""
from __future__ import annotations

import csv
import logging
import signal
import time
from dataclasses import dataclass

from . import __version__
from . import layout as L
from .errors import RunInterrupted
from .outputs import close_all
from .progress import Progress, compile_kernel, say
from .run_guard import divergence
from .run_resume import write_run_checkpoint

WARNING = logging.WARNING


@dataclass
class RunResult:
    """How a run loop ended: its status ("completed", "interrupted", "diverged"), why it
    diverged, the load-curve rows, the compile and stepping times and the first step."""
    status: str
    diverged: str | None
    rows: list
    compile_time_s: float
    wall_time_s: float
    step0: int


def _start_notice(scene, integ, nsteps, resume, est) -> str:
    what = "continuing" if resume else "running"
    return (f"mcaframe {__version__}: {what} scene '{scene.name}', {integ.sys.n} elements, "
            f"{integ.sys.n_bonded()} bonds, dt = {integ.dt:.3e} s, {nsteps} steps"
            + (f" from step {integ.step}" if resume else "")
            + (f", about {est['bytes'] / 2 ** 20:.0f} MiB" if est else ""))


def run_loop(recipe, scene, integ, nsteps: int, every: int, outputs, writers, rows: list,
             folder, *, progress: bool, quiet: bool, resume, guard: bool, est,
             done: bool = False) -> RunResult:
    """Run the scene's steps from ``integ``'s state into ``folder`` (see the module doc).
    ``rows`` are the load-curve rows so far (a continued run's); ``done``: nothing is left to
    step (the final checkpoint of a completed run)."""
    out = folder.path
    if not quiet:
        say(_start_notice(scene, integ, nsteps, resume, est))
    status = "completed"
    diverged = None
    phase = "compile"
    stop_sig = None
    ck = outputs.checkpoint

    def on_signal(signum, frame):
        # Ctrl-C or SIGTERM (what batch schedulers send before they kill): during the kernel
        # compile, stop at once; during the run, the first one stops it at the end of the
        # current output row (a few ms), so that the final checkpoint lies on the row grid and
        # a resumed run is the uninterrupted one; a second one interrupts at once
        nonlocal status, stop_sig
        name = "SIGTERM" if signum == signal.SIGTERM else "Ctrl-C"
        if phase == "compile" or stop_sig is not None:
            raise KeyboardInterrupt(name)
        stop_sig = name
        status = "interrupted"
        integ.request_stop = True
        say(f"interrupted ({name}): stopping at the end of this output row, then writing the "
            f"results ({name} again to stop at once)", WARNING)

    old_handlers = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            old_handlers[sig] = signal.signal(sig, on_signal)
        except ValueError:     # not the main thread: Ctrl-C stays KeyboardInterrupt
            pass

    def restore_signals():
        for sig, h in old_handlers.items():
            try:
                signal.signal(sig, h)
            except (ValueError, TypeError):
                pass
        old_handlers.clear()

    try:
        t_c = compile_kernel(integ, quiet)    # says so before a compile, and its time after
    except KeyboardInterrupt:
        restore_signals()
        close_all(writers)
        folder.interrupted_before_start()
        raise RunInterrupted("interrupted during the kernel compile; nothing was computed"
                             + ("" if folder.created else f" (the folder {out} says so)")) from None
    except BaseException:
        restore_signals()
        close_all(writers)
        folder.abandon()
        raise
    phase = "run"
    fcsv = open(out / "load_curve.csv", "w", newline="", encoding="utf-8")
    folder.add("load_curve.csv")
    writer = None
    prog = Progress(integ.sys.n, progress and not quiet, stops_early=scene.stops_early)
    t_run = time.perf_counter()
    step0 = integ.step
    nrow = 0                      # the output rows of this process (the triggers count them)

    def write_row(row):
        nonlocal writer
        if writer is None:
            writer = csv.DictWriter(fcsv, fieldnames=list(row))
            writer.writeheader()
        writer.writerow(row)

    for r in rows:
        write_row(r)
    fcsv.flush()

    def record(it, event, row, due):
        if due:
            snap = it.snapshot(event=event, scalars=row)   # one copy of the state for all
            for w in due:
                w.write(snap)

    def observe(it):
        nonlocal status, diverged, nrow
        row = scene.observe(it)
        rows.append(row)
        write_row(row)
        fcsv.flush()
        if stop_sig is not None:
            it.request_stop = True      # (a signal between two kernel calls)
        if guard and diverged is None:
            # (the energies of the row when the scene wrote them all: not computed twice)
            en = {k[7:-2]: v for k, v in row.items() if k.startswith("energy_") and k.endswith("_J")}
            why = divergence(it, en if {"balance_residual", "external_work", "kinetic",
                                        "elastic"} <= set(en) else None)
            if why is not None:
                diverged = f"{why}, at step {it.step} (t = {it.t:.4e} s)"
                status = "diverged"
                it.request_stop = True
                say(f"diverged: {diverged}; stopping and writing the partial results", WARNING)
                return
        scene.update_loading(it)
        k, nrow = nrow, nrow + 1
        record(it, "cadence", row, [w for w in writers if w.row_due(k)])
        if ck is not None and ck.due(k):
            write_run_checkpoint(out / ck.path, recipe, scene, integ, rows=rows,
                                 run_id=folder.run_id, status="running")
            folder.add(ck.path)

    def on_break(it):
        due = [w for w in writers if w.break_due(it.step)]
        if due:
            record(it, "bond_break", break_scalars(scene, it, rows[-1] if rows else {}), due)

    integ.on_break = on_break if any(w.trigger.on_break for w in writers) else None
    try:
        if not rows or resume is None:
            observe(integ)
        if status == "completed" and stop_sig is None and not done:
            integ.run(nsteps - integ.step, every=every, callback=observe,
                      progress=lambda d, t, e: prog(d, t, e))
        if stop_sig is not None:
            status = "interrupted"
    except KeyboardInterrupt:
        status = "interrupted"
        say("interrupted: writing the results computed so far", WARNING)
    except FloatingPointError as e:
        status = "diverged"
        diverged = f"{e}"
        say(f"diverged: {diverged}; writing the partial results", WARNING)
    finally:
        restore_signals()
        fcsv.close()
        if writers and rows:
            try:
                record(integ, "final", rows[-1], writers)
            except Exception as e:
                say(f"warning: final frame: {e}", WARNING)
        close_all(writers)        # a recorder failing to close must not lose the results
    if ck is not None and status != "diverged":
        # (a diverged state is not worth continuing: the last periodic checkpoint stays)
        write_run_checkpoint(out / ck.path, recipe, scene, integ, rows=rows,
                             run_id=folder.run_id, status=status)
        folder.add(ck.path)
    return RunResult(status, diverged, rows, t_c, time.perf_counter() - t_run, step0)


def break_scalars(scene, integ, last_row: dict) -> dict:
    """The scalars of a bond-break frame: the last output row's, with what changes between rows
    brought to the break's step (step, time, broken bonds, energies, and a scene's sliding
    distance or other time-like values when the scene can give them without side effects)."""
    row = dict(last_row)
    row["step"] = integ.step
    if "time_s" in row or not last_row:
        row["time_s"] = integ.t
    if "broken_bonds" in row or not last_row:
        row["broken_bonds"] = int(integ.acc[L.ABROKEN])
    if any(k.startswith("energy_") for k in row):
        for k, v in integ.energies().items():
            if f"energy_{k}_J" in row:
                row[f"energy_{k}_J"] = v
    sl = getattr(scene, "_sliding", None)
    if "sliding_m" in row and callable(sl):
        try:
            row["sliding_m"] = float(sl(integ))
        except Exception:
            pass
    if last_row:
        row["row_step"] = last_row.get("step")     # the step the scene's other values are of
    return row
