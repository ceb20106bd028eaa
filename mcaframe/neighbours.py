"""Neighbour search (k-d tree; honours periodic x and y) and the per-element CSR adjacency.

Both run when the neighbour list is rebuilt (Verlet skin criterion), not every step.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np
from scipy.spatial import cKDTree

from . import _numba_cache as _nbc

# a read-only package and HOME: Numba's cache goes to a private temporary folder (one warning)
_nbc.install_fallback_locator()


def find_pairs(x, y, rc, Lx, Ly):
    """All pairs (i < j) with centre distance < rc, minimum image in x (Lx > 0) and y (Ly > 0).

    Returns (pi, pj, r) sorted by (pi, pj): int32, int32, float64.

    SciPy's k-d tree finds the candidates (periodic through its ``boxsize``, 0 for a free
    direction); the distances and the cut are then computed here, exactly as before, as
    ``dx = x_j - x_i`` reduced to the minimum image and ``dx^2 + dy^2 < rc^2``, so the pair set
    and the distances are those of the cell-list search this replaces, bit for bit.  The tree
    is compiled C; the Numba cell list it replaces took 13-19 s to compile on a fresh machine,
    half of the main job's cold start, for a search that runs only at neighbour rebuilds."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    ok = np.isfinite(x) & np.isfinite(y) & (np.abs(x) < 1e150) & (np.abs(y) < 1e150)
    if not ok.all():
        # a diverged run: the elements that left the numbers pair with nothing (the tree
        # refuses them), and the integrator reports the state as non-finite after its call
        keep = np.flatnonzero(ok)
        pi, pj, r = find_pairs(x[keep], y[keep], rc, Lx, Ly)
        return keep[pi].astype(np.int32), keep[pj].astype(np.int32), r
    n = x.shape[0]
    if n < 2:
        e = np.zeros(0, np.int32)
        return e, e.copy(), np.zeros(0)
    periodic = Lx > 0.0 or Ly > 0.0
    pts = np.empty((n, 2))
    pts[:, 0] = _wrap(x, Lx)
    pts[:, 1] = _wrap(y, Ly)
    tree = cKDTree(pts, boxsize=[max(Lx, 0.0), max(Ly, 0.0)] if periodic else None)
    # (a margin on the radius: the tree's own rounding must not drop a pair the exact cut keeps)
    cand = tree.query_pairs(rc * (1.0 + 1e-9), output_type="ndarray")
    pi = cand[:, 0].astype(np.int64)
    pj = cand[:, 1].astype(np.int64)
    swap = pi > pj
    pi[swap], pj[swap] = pj[swap], pi[swap]
    dx = x[pj] - x[pi]
    dy = y[pj] - y[pi]
    if Lx > 0.0:
        dx -= Lx * np.floor(dx / Lx + 0.5)
    if Ly > 0.0:
        dy -= Ly * np.floor(dy / Ly + 0.5)
    d2 = dx * dx + dy * dy
    keep = d2 < rc * rc
    pi, pj, d2 = pi[keep], pj[keep], d2[keep]
    o = np.argsort(pi * n + pj, kind="stable")
    return pi[o].astype(np.int32), pj[o].astype(np.int32), np.sqrt(d2[o])


def _wrap(v, L):
    """Coordinates into [0, L) for a periodic direction (the tree's requirement), else as
    given."""
    if not L > 0.0:
        return v
    w = v - L * np.floor(v / L)
    w[(w >= L) | (w < 0.0)] = 0.0      # (rounding at the edges: the same image)
    return w


@nb.njit(cache=True)
def build_csr(n, pi, pj):
    """Per-element adjacency into the pair list: ``adj[0, off[i]:off[i+1]]`` holds ``p`` where
    ``i`` is half *a* of pair ``p`` and ``-p-1`` where it is half *b* (gather, no atomics), and
    ``adj[1, k]`` the element at the other end of that pair."""
    P = pi.shape[0]
    cnt = np.zeros(n + 1, np.int64)
    for p in range(P):
        cnt[pi[p] + 1] += 1
        cnt[pj[p] + 1] += 1
    for i in range(n):
        cnt[i + 1] += cnt[i]
    off = cnt.copy()
    fill = cnt[:-1].copy()
    adj = np.empty((2, 2 * P), np.int32)
    for p in range(P):
        a = pi[p]
        b = pj[p]
        adj[0, fill[a]] = p
        adj[1, fill[a]] = b
        fill[a] += 1
        adj[0, fill[b]] = -p - 1
        adj[1, fill[b]] = a
        fill[b] += 1
    return off, adj


def build_ell(off, adj, nc):
    """The CSR adjacency of the elements with exactly ``nc`` entries (the interior of a
    close-packed body) as fixed-width rows (the ELLPACK layout), element-major:
    ``ell[0, i, k]`` the pair of element i's k-th CSR entry (its sign dropped) and
    ``ell[1, i, k]`` the element at its other end, in CSR order.  The mean-stress pass reads
    an interior element's ``nc`` entries as one contiguous row of a constant length, without
    the sign decoding of the CSR: measured on the 40k elastic block, the pass (two sweeps) in
    0.8x its time from the CSR, serial, bit-identical.  (The same rows in the force gather of
    pass 7 made that pass 1.3x slower, so it keeps the CSR.)  An element with fewer or more
    entries gets pair 0 and itself, valid indices the pass never reads (it takes those
    elements from the CSR).  48 bytes per element.  NumPy, not Numba: it runs at neighbour
    rebuilds only, and a Numba function here cost every cold start its compile."""
    n = off.shape[0] - 1
    ell = np.empty((2, n, nc), np.int32)
    ell[0] = 0
    ell[1] = np.arange(n, dtype=np.int32)[:, None]
    full = np.flatnonzero(np.diff(off) == nc)
    if full.size:
        k = off[full][:, None] + np.arange(nc)
        p = adj[0][k]
        ell[0, full] = np.where(p >= 0, p, -p - 1)
        ell[1, full] = adj[1][k]
    return ell
