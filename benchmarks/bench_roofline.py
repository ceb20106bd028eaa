"""The elastic step against the bytes it moves: every pass beside its memory twin.

    python benchmarks/bench_roofline.py [--n 40000] [--rounds 7] [--reps 5]

Why the elastic block runs at 0.25-0.4x the bare 6-bond kernel (issue 19's target is 0.35x),
measured rather than guessed: the development VM exposes no hardware counters, so each pass of
the MCA step (the composed serial kernel's own pass functions, called on the live state of
``bench_core``'s block) is timed beside a *memory twin*: a
loop that moves the same data the pass moves and does nothing else,

* the same indirect loads (the pass's own index rows: the pair ends ``PI``, or the CSR
  ``off``/``adj`` of an element's pairs, and as many gathered values per index),
* the same number of contiguous rows of the same length read, read and written, and written
  only, in blocks of ``KBLK`` like the passes' row functions,

on arrays of the state's shapes (the twins write into their own copies, not the state; the
passes themselves run on the live state and change it: a timing of the same operations on
slightly different numbers).  A pass
that takes about its twin's time is bound by its memory traffic; the sum of the twins is then
the cost of the step's data at this machine's bandwidth, and the ratio of the bare kernel's
twins to the MCA step's twins is what a memory-bound kernel of this data layout can reach
against the bare kernel.  The rows each twin moves are listed in ``TWINS`` and were read off the
step template (``mcaframe/kernel/template/passes.py``, ``rows.py``) for the all-bonded elastic
block: uniform elements, equal halves (``EQUAL_HALVES``), pass 5 only at a call's end.

The bare kernel (``bench_core.make_bare``, one fused function) is timed whole, beside the sum
of the twins of its three loops.  Prints, per pass: the pass's time, its twin's, their ratio,
and the bytes the twin streams per element (gathered values counted at 8 B each, write-only rows with the read a write-allocate
cache adds).  Rounds are interleaved; medians.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numba as nb
import numpy as np

_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))

import bench_core as bc  # noqa: E402  (puts the repository and plugins/ on sys.path)
from mcaframe import layout as L  # noqa: E402
from mcaframe.kernel.control import KBLK, KPAD  # noqa: E402


# ---- the twins: data movement only ---------------------------------------------------------
# (on int64 views of float64 rows: the same bytes, and integer reductions and updates, which
# LLVM vectorises without fastmath, so that a twin's time is the traffic's and not its adds')
@nb.njit(fastmath=False, nogil=True)
def _rows(b0, nk, x, R, RW, W):
    """The contiguous rows of one block: read R, read and write RW, write W (on 1-d slices,
    whose indices Numba knows to be >= 0: no wraparound selects)."""
    for k in range(R.shape[0]):
        r = R[k, b0:b0 + nk]
        for q in range(nk):
            x |= r[q]
    for k in range(RW.shape[0]):
        r = RW[k, b0:b0 + nk]
        for q in range(nk):
            r[q] += 1
    for k in range(W.shape[0]):
        r = W[k, b0:b0 + nk]
        for q in range(nk):
            r[q] = q
    return x


@nb.njit(fastmath=False, nogil=True)
def twin_ends(idx, src, R, RW, W):
    """A pair pass: every source row gathered at both ends of every pair (rows 0 and 1 of
    ``idx``), then the rows."""
    n = R.shape[1] if R.shape[0] else (RW.shape[1] if RW.shape[0] else W.shape[1])
    ns = src.shape[0]
    x = 0
    for b0 in range(0, n, KBLK):
        nk = min(b0 + KBLK, n) - b0
        if ns:
            i_ = idx[0, b0:b0 + nk]
            j_ = idx[1, b0:b0 + nk]
            for q in range(nk):
                i = nb.uint64(i_[q])
                j = nb.uint64(j_[q])
                for s in range(ns):
                    x |= src[s, i] ^ src[s, j]
        x = _rows(b0, nk, x, R, RW, W)
    return x


@nb.njit(fastmath=False, nogil=True)
def twin_csr(off, adj, signed, src, R, RW, W):
    """An element pass: every source row gathered at each CSR entry of every element (``adj``
    a row of pair entries; ``signed``: -p-1 names pair p from its second element), then the
    rows; 1 to 3 source rows, or 4 of which rows 2 and 3 are read by the entry's side)."""
    n = off.shape[0] - 1
    ns = src.shape[0]
    x = 0
    for b0 in range(0, n, KBLK):
        nk = min(b0 + KBLK, n) - b0
        for q in range(nk):
            i = nb.uint64(b0 + q)
            for k in range(nb.uint64(off[i]), nb.uint64(off[i + 1])):
                e = adj[k]
                # (branch-free: ~e = -e - 1 where e < 0)
                p = nb.uint64(e ^ (e >> 31)) if signed else nb.uint64(e)
                x |= src[0, p]
                if ns > 1:
                    x |= src[1, p]
                if ns == 3:
                    x |= src[2, p]
                elif ns == 4:
                    # rows 2 and 3 read by the entry's side, as pass 7 reads the torque rows
                    # PMA (first element) or PMB (second)
                    x |= src[2 + (e < 0), p]
        x = _rows(b0, nk, x, R, RW, W)
    return x


# ---- what each pass moves (read off the step template for the elastic block) --------------
# kind: "ends" (pair pass: gathers at both pair ends) or "csr" (element pass: gathers over the
# CSR entries; adj row 0 = signed pair entries, row 1 = neighbour elements); n: "P" or "N";
# gathered source rows; R, RW, W: numbers of 8-byte rows read, read and written, written only.
TWINS = {
    # kinematics: positions at both ends; normals and length updated; dr, dphi written
    "2 kinematics": dict(kind="ends", n="P", src=2, R=0, RW=3, W=2),
    # mean stress, predictor sweep: dr of every pair of the element; its dsm written (the pass
    # reads an interior element's entries from its int32 row of ell, the twin from the CSR:
    # the same bytes, and the offsets the pass reads for its 6-entry test)
    "3 mean stress, sweep 0": dict(kind="csr", adj=0, n="N", src=1, R=0, RW=0, W=1),
    # corrector sweep: the neighbours' predictors, its own; dsm written, sigma_zz updated
    "3 mean stress, sweep 1": dict(kind="csr", adj=1, n="N", src=1, R=1, RW=1, W=1),
    # pair update (_bonded_rows): dsm and spin at both ends; dr, dphi, nx, ny, r_prev read;
    # sigma, tau, e_a, e_b and the dashpot's two stresses updated; the force and two torques
    # written
    "4 pair update": dict(kind="ends", n="P", src=2, R=5, RW=6, W=4),
    # gather and kick (_element_rows, with the next step's drift): force and torque rows at
    # each entry (fx, fy, and m_a or m_b by the entry's side: 4 rows streamed, 3 values read);
    # prescribed velocities and the skin's reference position read, and the int32 boundary
    # mask (streamed by the twin as an 8-byte row: 4 B per element more than the pass);
    # velocities, spin, old forces and torque, position and angle updated
    "7 gather, kick, drift": dict(kind="csr", adj=0, n="N", src=4, R=5, RW=9, W=0),
}
BARE_TWINS = {
    "drift": dict(kind="rows", n="N", R=3, RW=4, W=0),
    "pairs": dict(kind="ends", n="P", src=2, R=1, RW=0, W=2),
    "gather, kick": dict(kind="csr", adj=0, n="N", src=2, R=1, RW=2, W=2),
}


def twin_bytes(spec, n_el, n_pairs, n_entries):
    """Bytes the twin moves per element: rows (write-only rows twice: the write-allocate read),
    gathered values at 8 B each, index entries at their size (int32 pair ends and CSR entries,
    int64 offsets)."""
    n = n_pairs if spec["n"] == "P" else n_el
    rows = (spec["R"] + 2 * spec["RW"] + 2 * spec["W"]) * 8 * n
    if spec["kind"] == "ends":
        gath = spec["src"] * 2 * 8 * n + 2 * 4 * n
    elif spec["kind"] == "csr":
        # (values read per entry: 3 of 4 rows when two are read by side)
        vals = 3 if spec["src"] == 4 else spec["src"]
        gath = vals * 8 * n_entries + 4 * n_entries + 8 * (n_el + 1)
    else:
        gath = 0
    return (rows + gath) / n_el


def make_twin(spec, sysm, rng):
    """The twin's call: its own arrays of the state's shapes (int64 views), the state's own
    index rows."""
    n = sysm.PF.shape[1] if spec["n"] == "P" else sysm.E.shape[1]

    def rows(k):
        return rng.random((k, n)).view(np.int64)

    R, RW, W = rows(spec["R"]), rows(spec["RW"]), rows(spec["W"])
    if spec["kind"] == "csr":
        adj = np.ascontiguousarray(sysm.adj[spec["adj"]])
        signed = spec["adj"] == 0
        width = sysm.PF.shape[1] if signed else sysm.E.shape[1]
        src = rng.random((spec["src"], width)).view(np.int64)
        off = sysm.off
        return lambda: twin_csr(off, adj, signed, src, R, RW, W)
    idx = np.ascontiguousarray(sysm.PI[[L.QI, L.QJ]])
    src = rng.random((spec.get("src", 0), sysm.E.shape[1])).view(np.int64)
    return lambda: twin_ends(idx, src, R, RW, W)


def mca_passes(it):
    """The elastic step's passes as calls of the composed kernel's own pass functions."""
    g = it.kernel.py_func.__globals__
    s = it.sys
    dt = it.dt
    ctrl = it.ctrl
    it._set_all_bonded()
    it._set_quiet()
    allb = bool(g["FASTB"] and ctrl[g["C_ALLB"]] > 0.5)
    assert allb and g["EQUAL_HALVES"] and g["UNIFORM"] and not g["STRESS_EACH_STEP"], \
        "the twins model the all-bonded uniform elastic block"
    P = s.PF.shape[1]
    # (the step's scratch rows, padded as run_steps pads them)
    KT = np.empty((1, 6, KBLK + KPAD))
    KP = np.empty((1, 5, KBLK + KPAD), s.PF.dtype)
    KR = np.empty((2, 0))
    QM = np.zeros((1, 2))
    el_p, pl_p, fr_p, ad_p, fc_p = it.model.param_arrays()
    ms = g["mean_stress"]
    n_iter = int(ctrl[g["C_NITER"]])
    assert n_iter == 2, "the twins model two mean-stress sweeps"
    del P
    return {
        "2 kinematics": lambda: g["kinematics"](s.E, s.PI, s.PF, KT, KR, ctrl, 1),
        # (both sweeps in one call: the pass's own loop; its twin is the sum of the two)
        "3 mean stress, sweeps 0 + 1": lambda: ms(s.E, s.EI, s.PF, s.PI, s.MAT, s.off, s.adj,
                                                 s.ell, ctrl, dt, 1, allb),
        "4 pair update": lambda: g["pair_update"](s.E, s.EI, s.PF, s.PI, s.MAT, KP, KR, QM, ctrl,
                                                  el_p, ad_p, fc_p, s.PS, dt, 1, allb, False),
        "7 gather, kick, drift": lambda: g["gather_kick"](s.E, s.EI, s.PF, s.MAT, s.off, s.adj,
                                                          KT, ctrl, dt, 1.0, 1.0, False, 1),
    }


# steps per call of the whole-step timings (a call also runs pass 1 once, and pass 5 and the
# copy of the halves on its last step: as in bench_peers.py's calls of ~1 s, they are spread
# over the call's steps)
WHOLE = 40


def median_us(fn, reps):
    t = time.perf_counter()
    for _ in range(reps):
        fn()
    return (time.perf_counter() - t) / reps * 1e6


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=40000)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--reps", type=int, default=5, help="calls per timing")
    a = ap.parse_args(argv)
    rng = np.random.default_rng(1)

    it = bc.mca_integrator(a.n, bc.LAWS["elastic"], False)
    it.advance(5)
    s = it.sys
    N, P = s.E.shape[1], s.PF.shape[1]
    n_entries = int(s.off[-1])
    bare = bc.Bare(bc.block(a.n), False, it.dt)
    bare.advance(5)

    calls = {}
    for k, fn in mca_passes(it).items():
        calls[("mca", k)] = fn
    for k, spec in TWINS.items():
        calls[("mca twin", k)] = make_twin(spec, s, rng)
    calls[("mca", "whole step (run_steps)")] = lambda: it.advance(WHOLE)
    calls[("bare", "whole step")] = lambda: bare.advance(WHOLE)
    for k, spec in BARE_TWINS.items():
        calls[("bare twin", k)] = make_twin(spec, s, rng)

    for fn in calls.values():          # compile and warm
        fn()
    T = {k: [] for k in calls}
    loads = []
    for r in range(a.rounds):
        for k, fn in calls.items():
            T[k].append(median_us(fn, a.reps))
        loads.append(os.getloadavg()[0])
    med = {k: statistics.median(v) for k, v in T.items()}
    med[("mca", "whole step (run_steps)")] /= WHOLE
    med[("bare", "whole step")] /= WHOLE

    def us_per_el(x):
        return x / N * 1e3          # ns per element

    print(f"block: N = {N} elements, P = {P} pairs, {n_entries} CSR entries; serial; "
          f"{a.rounds} interleaved rounds of {a.reps} calls; load average (1 min) "
          f"{min(loads):.2f}-{max(loads):.2f} on {os.cpu_count()} CPUs")
    print(f"\n{'pass':32s} {'time':>9s} {'twin':>9s} {'time/twin':>10s} {'twin B/elt':>11s} "
          f"{'twin GB/s':>10s}")
    tot = {"mca": [0.0, 0.0, 0.0], "bare": [0.0, 0.0, 0.0]}

    def row(label, t_pass, t_twin, nbytes, who):
        tot[who][0] += t_pass if t_pass is not None else 0.0
        tot[who][1] += t_twin
        tot[who][2] += nbytes
        tp = f"{t_pass:7.0f} us" if t_pass is not None else " " * 10
        rt = f"{t_pass / t_twin:10.2f}" if t_pass is not None else " " * 10
        print(f"{label:32s} {tp} {t_twin:7.0f} us {rt} {nbytes:11.0f} "
              f"{nbytes * N / t_twin / 1e3:10.1f}")

    print("MCA elastic step (composed serial kernel)")
    for k in ("2 kinematics",):
        row(k, med[("mca", k)], med[("mca twin", k)], twin_bytes(TWINS[k], N, P, n_entries), "mca")
    t3 = med[("mca twin", "3 mean stress, sweep 0")] + med[("mca twin", "3 mean stress, sweep 1")]
    b3 = (twin_bytes(TWINS["3 mean stress, sweep 0"], N, P, n_entries)
          + twin_bytes(TWINS["3 mean stress, sweep 1"], N, P, n_entries))
    row("3 mean stress (2 sweeps)", med[("mca", "3 mean stress, sweeps 0 + 1")], t3, b3, "mca")
    for k in ("4 pair update", "7 gather, kick, drift"):
        row(k, med[("mca", k)], med[("mca twin", k)], twin_bytes(TWINS[k], N, P, n_entries), "mca")
    print("bare 6-bond kernel (bench_core; one fused function: its loops are timed together,"
          " as the whole step)")
    for k in BARE_TWINS:
        row(k, None, med[("bare twin", k)], twin_bytes(BARE_TWINS[k], N, P, n_entries), "bare")
    m_sum, m_twin, m_bytes = tot["mca"]
    _, b_twin, b_bytes = tot["bare"]
    m_step = med[("mca", "whole step (run_steps)")]
    b_step = med[("bare", "whole step")]
    b_sum = b_step
    print(f"\n{'':32s} {'passes':>9s} {'twins':>9s} {'step':>9s} {'B/elt':>8s}")
    print(f"{'MCA elastic':32s} {m_sum:6.0f} us {m_twin:6.0f} us {m_step:6.0f} us {m_bytes:8.0f}")
    print(f"{'bare':32s} {b_sum:6.0f} us {b_twin:6.0f} us {b_step:6.0f} us {b_bytes:8.0f}")
    print(f"  ns per element-step: MCA {us_per_el(m_step):.1f}, bare {us_per_el(b_step):.1f}")
    print("\nelastic / bare, per element-step (issue 19's target: >= 0.35):")
    print(f"  measured, whole steps                      {b_step / m_step:.3f}")
    print(f"  measured, bare step / sum of the MCA passes {b_step / m_sum:.3f}")
    print(f"  the twins' (memory traffic only)           {b_twin / m_twin:.3f}")
    print(f"  bytes moved (bare / MCA)                   {b_bytes / m_bytes:.3f}")
    print(f"  the MCA passes take {m_sum / m_twin:.2f}x their twins; the bare step "
          f"{b_step / b_twin:.2f}x its twins")


if __name__ == "__main__":
    main()
