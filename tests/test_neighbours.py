"""The pair search against brute force, in boxes from under one cut-off to several wide.

Written for the cell-list search, whose grids under three cells wide visited some neighbour
cells through more than one offset (and once dropped the pair of two elements one diameter
apart: the grid was 1 x 2 cells); the k-d tree that replaced it must pass the same cases.
"""
from __future__ import annotations

import numpy as np
import pytest

from mcaframe.neighbours import find_pairs


def _brute(x, y, rc, Lx, Ly):
    out = set()
    for i in range(len(x)):
        for j in range(i + 1, len(x)):
            dx, dy = x[j] - x[i], y[j] - y[i]
            if Lx > 0:
                dx -= Lx * np.floor(dx / Lx + 0.5)
            if Ly > 0:
                dy -= Ly * np.floor(dy / Ly + 0.5)
            if dx * dx + dy * dy < rc * rc:
                out.add((i, j))
    return out


def test_two_elements_one_diameter_apart_are_a_pair():
    d = 25e-6
    for x, y in (([0.0, d], [0.0, 0.0]), ([0.0, 0.0], [0.0, d]), ([0.0, 0.5 * d], [0.0, 0.87 * d])):
        pi, pj, r = find_pairs(np.array(x), np.array(y), 1.2 * d, 0.0, 0.0)
        assert list(zip(pi, pj)) == [(0, 1)]
        assert r[0] == pytest.approx(np.hypot(x[1] - x[0], y[1] - y[0]))


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("Lx, Ly", [(0.0, 0.0), (4.0, 0.0), (0.0, 4.0), (4.0, 4.0)])
def test_every_pair_within_the_cutoff_once(seed, Lx, Ly):
    rng = np.random.default_rng(seed)
    # boxes from under one cell to several cells wide in each direction
    w, h = rng.uniform(0.3, 4.0, 2)
    if Lx:
        w = Lx
    if Ly:
        h = Ly
    n = int(rng.integers(2, 40))
    x, y = rng.uniform(0, w, n), rng.uniform(0, h, n)
    pi, pj, r = find_pairs(x, y, 1.0, Lx, Ly)
    got = list(zip(pi.tolist(), pj.tolist()))
    assert len(got) == len(set(got))
    assert set(got) == _brute(x, y, 1.0, Lx, Ly)


@pytest.mark.parametrize("bad", [np.nan, np.inf, 1e300])
def test_a_diverged_element_pairs_with_nothing(bad):
    """A diverged run's positions (NaN, inf, absurd) must not stop the search: those elements
    pair with nothing, the rest as brute force (the integrator then reports the state)."""
    rng = np.random.default_rng(3)
    x, y = rng.uniform(0, 3, 30), rng.uniform(0, 3, 30)
    x[[4, 17]] = bad
    pi, pj, r = find_pairs(x, y, 1.0, 0.0, 0.0)
    got = set(zip(pi.tolist(), pj.tolist()))
    assert not any(4 in p or 17 in p for p in got)
    ok = [i for i in range(30) if i not in (4, 17)]
    ref = {(ok[a], ok[b]) for a, b in _brute(x[ok], y[ok], 1.0, 0.0, 0.0)}
    assert got == ref
