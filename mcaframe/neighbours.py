"""Cell-list neighbour search (honours periodic x and y) and the per-element CSR adjacency.

Both run when the neighbour list is rebuilt (Verlet skin criterion), not every step.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from . import _numba_cache as _nbc

# a read-only package and HOME: Numba's cache goes to a private temporary folder (one warning)
_nbc.install_fallback_locator()


@nb.njit(cache=True)
def find_pairs(x, y, rc, Lx, Ly):
    """All pairs (i < j) with centre distance < rc, minimum image in x (Lx > 0) and y (Ly > 0).

    Returns (pi, pj, r) sorted by (pi, pj)."""
    n = x.shape[0]
    xmin = x.min()
    ymin = y.min()
    xmax = x.max()
    ymax = y.max()
    if Lx > 0.0:
        xmin = 0.0
        xmax = Lx
    if Ly > 0.0:
        ymin = 0.0
        ymax = Ly
    ncx = max(1, int((xmax - xmin) / rc))
    ncy = max(1, int((ymax - ymin) / rc))
    if Lx > 0.0 and ncx < 3:
        ncx = 1
    if Ly > 0.0 and ncy < 3:
        ncy = 1
    cwx = (xmax - xmin) / ncx if ncx > 0 else rc
    cwy = (ymax - ymin) / ncy if ncy > 0 else rc
    if cwx <= 0.0:
        cwx = rc
    if cwy <= 0.0:
        cwy = rc
    cell = np.empty(n, np.int64)
    for i in range(n):
        xi = x[i] - xmin
        yi = y[i] - ymin
        if Lx > 0.0:
            xi = xi - Lx * math.floor(xi / Lx)
        if Ly > 0.0:
            yi = yi - Ly * math.floor(yi / Ly)
        cx = min(max(int(xi / cwx), 0), ncx - 1)
        cy = min(max(int(yi / cwy), 0), ncy - 1)
        cell[i] = cy * ncx + cx
    order = np.argsort(cell)
    ncell = ncx * ncy
    start = np.zeros(ncell + 1, np.int64)
    for i in range(n):
        start[cell[i] + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    cap = 16 * n + 16
    pi = np.empty(cap, np.int32)
    pj = np.empty(cap, np.int32)
    rr = np.empty(cap, np.float64)
    m = 0
    rc2 = rc * rc
    for cy in range(ncy):
        for cx in range(ncx):
            c = cy * ncx + cx
            for oy in range(-1, 2):
                ny_ = cy + oy
                if Ly > 0.0:
                    ny_ = ny_ % ncy
                elif ny_ < 0 or ny_ >= ncy:
                    continue
                for ox in range(-1, 2):
                    nx_ = cx + ox
                    if Lx > 0.0:
                        nx_ = nx_ % ncx
                    elif nx_ < 0 or nx_ >= ncx:
                        continue
                    c2 = ny_ * ncx + nx_
                    if c2 < c:
                        continue
                    # avoid visiting the same neighbour cell twice when the grid is tiny
                    dup = False
                    for oy2 in range(-1, 2):
                        for ox2 in range(-1, 2):
                            if oy2 * 3 + ox2 >= oy * 3 + ox:
                                continue
                            a = cy + oy2
                            b = cx + ox2
                            if Ly > 0.0:
                                a = a % ncy
                            elif a < 0 or a >= ncy:
                                continue        # a cell outside the grid was never visited
                            if Lx > 0.0:
                                b = b % ncx
                            elif b < 0 or b >= ncx:
                                continue
                            if a * ncx + b == c2:
                                dup = True
                    if dup:
                        continue
                    for ka in range(start[c], start[c + 1]):
                        i = order[ka]
                        kb0 = start[c2]
                        for kb in range(kb0, start[c2 + 1]):
                            j = order[kb]
                            if c2 == c and j <= i:
                                continue
                            dx = x[j] - x[i]
                            dy = y[j] - y[i]
                            if Lx > 0.0:
                                dx -= Lx * math.floor(dx / Lx + 0.5)
                            if Ly > 0.0:
                                dy -= Ly * math.floor(dy / Ly + 0.5)
                            d2 = dx * dx + dy * dy
                            if d2 < rc2:
                                if m >= cap:
                                    cap2 = 2 * cap
                                    pi2 = np.empty(cap2, np.int32)
                                    pj2 = np.empty(cap2, np.int32)
                                    rr2 = np.empty(cap2, np.float64)
                                    pi2[:m] = pi[:m]
                                    pj2[:m] = pj[:m]
                                    rr2[:m] = rr[:m]
                                    pi, pj, rr, cap = pi2, pj2, rr2, cap2
                                a_ = min(i, j)
                                b_ = max(i, j)
                                pi[m] = a_
                                pj[m] = b_
                                rr[m] = math.sqrt(d2)
                                m += 1
    pi = pi[:m]
    pj = pj[:m]
    rr = rr[:m]
    key = pi.astype(np.int64) * n + pj.astype(np.int64)
    o = np.argsort(key, kind="mergesort")
    return pi[o], pj[o], rr[o]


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
