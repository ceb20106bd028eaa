"""Wear analysis: union-find components, fragments, transferred material, regime labels.

The regime tests here are those of the ``element_count`` rule (the rule before 2026-12-17); the
``wear_depth`` rule and the mesh objectivity of both are in ``tests/test_regime_rule.py``.

Expected values come from hand-built graphs or from geometry (which side of a cut line an
element lies on, how many lattice bonds a line crosses), never from the code under test.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from mcaframe.analysis import (analyze_wear, classify_regime, connected_components,
                               count_bonds_per_body, hexagonal_element_area)
from mcaframe.snapshot import BONDED, DRIVEN, FIXED, FREE, NOT_INTERACT, UNBONDED

D = 25e-6                          # element size [m] (seed paper)
# the hexagonal Voronoi cell of a close-packed disk: a hexagon of inradius d/2,
# area 2 sqrt(3) (d/2)^2 = (sqrt(3)/2) d^2 (written out, not taken from the code)
OMEGA = np.sqrt(3.0) / 2.0 * D * D
H = 1e-3                           # thickness [m]
RHO = 7800.0                       # [kg/m^3]


# ---------------------------------------------------------------------------------------------
# helpers (independent of the code under test)
# ---------------------------------------------------------------------------------------------
def hex_block(nx, ny, d=D, x0=0.0, y0=0.0, lx=0.0):
    """Close-packed block: rows at y = k d sqrt(3)/2, odd rows shifted by d/2.

    Bonds = all pairs at distance d (minimum image along x when lx > 0), by brute force.
    """
    k, i = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
    x = np.stack([x0 + i * d + (k % 2) * d / 2, y0 + k * d * np.sqrt(3) / 2], -1).reshape(-1, 2)
    dx = x[None, :, :] - x[:, None, :]
    if lx > 0:
        dx[..., 0] -= lx * np.round(dx[..., 0] / lx)
    r = np.linalg.norm(dx, axis=-1)
    a, b = np.nonzero(np.triu(np.abs(r - d) < 1e-6 * d, 1))
    return x, a.astype(np.int32), b.astype(np.int32)


def crosses_y(x, a, b, yc):
    return (x[a, 1] - yc) * (x[b, 1] - yc) < 0


def crosses_x(x, a, b, xc):
    """Bond crosses the vertical line x = xc (non-periodic geometry of the segment)."""
    return (x[a, 0] - xc) * (x[b, 0] - xc) < 0


# ---------------------------------------------------------------------------------------------
# union-find on hand-built graphs
# ---------------------------------------------------------------------------------------------
def two_bodies_with_island():
    """Body 0: elements 0..5, base {0,1}; body 1: elements 6..11, base {10,11}.

    Body 0 chain 0-1-2-3-4-5 with bond 3-4 broken (island {4, 5}); body 1 chain intact.
    """
    n = 12
    body = np.array([0] * 6 + [1] * 6, np.int32)
    group = np.full(n, FREE, np.int8)
    group[[0, 1]] = FIXED
    group[[10, 11]] = DRIVEN
    pi = np.array([0, 1, 2, 3, 4, 6, 7, 8, 9, 10], np.int32)
    pj = np.array([1, 2, 3, 4, 5, 7, 8, 9, 10, 11], np.int32)
    state = np.full(pi.size, BONDED, np.int8)
    state[3] = UNBONDED            # 3-4 cracked but touching: island {4, 5}
    x = np.stack([np.arange(n) * D, np.zeros(n)], 1)
    return x, body, group, pi, pj, state


def test_union_find_hand_graph():
    x, body, group, pi, pj, state = two_bodies_with_island()
    labels, nc = connected_components(body.size, pi, pj, state)
    assert nc == 3
    assert len(set(labels[[0, 1, 2, 3]])) == 1
    assert labels[4] == labels[5] != labels[0]
    assert len(set(labels[6:])) == 1 and labels[6] not in (labels[0], labels[4])


def test_union_find_isolated_and_not_interact():
    # 5 elements, pairs in all states; only BONDED pairs join
    pi = np.array([0, 1, 2, 3], np.int32)
    pj = np.array([1, 2, 3, 4], np.int32)
    state = np.array([BONDED, NOT_INTERACT, BONDED, UNBONDED], np.int8)
    labels, nc = connected_components(5, pi, pj, state)
    assert nc == 3
    assert labels[0] == labels[1] and labels[2] == labels[3] and labels[4] not in labels[:4]
    # no pairs at all: every element its own component
    labels, nc = connected_components(4, np.zeros(0, np.int32), np.zeros(0, np.int32),
                                      np.zeros(0, np.int8))
    assert nc == 4 and sorted(labels) == [0, 1, 2, 3]


def test_one_fragment_area_mass_and_broken_bonds():
    x, body, group, pi, pj, state = two_bodies_with_island()
    init = {0: 5, 1: 5}            # all chain bonds were intact at the start
    rep = analyze_wear(x, body, group, pi, pj, state, OMEGA, H, RHO, init)
    assert rep.n_fragments == 1 and rep.fragment_sizes == [2]
    assert rep.worn_area == pytest.approx(2 * OMEGA)
    assert rep.worn_mass == pytest.approx(2 * OMEGA * H * RHO)
    b0, b1 = rep.bodies[0], rep.bodies[1]
    assert b0.n_fragments == 1 and b0.fragment_sizes == [2] and b0.worn_elements == 2
    assert b1.n_fragments == 0 and b1.worn_area == 0.0
    assert b0.broken_bonds == 1 and b1.broken_bonds == 0 and rep.broken_bonds == 1
    # the island only touches its own body (UNBONDED 3-4): free debris
    f = rep.fragments[0]
    assert f.owner == 0 and f.status == "free" and f.carried_by is None
    assert rep.free_debris_area == pytest.approx(2 * OMEGA) and rep.transferred_area == 0.0
    assert f.centroid[0] == pytest.approx(4.5 * D)
    # to_dict is JSON-serialisable and round-trips the figures
    d = json.loads(json.dumps(rep.to_dict()))
    assert d["n_fragments"] == 1 and d["bodies"]["0"]["broken_bonds"] == 1
    assert d["worn_mass"] == pytest.approx(2 * OMEGA * H * RHO)


def test_count_bonds_per_body_ignores_inter_body_and_unbonded():
    body = np.array([0, 0, 1, 1], np.int32)
    pi = np.array([0, 1, 2, 0], np.int32)
    pj = np.array([1, 2, 3, 3], np.int32)
    state = np.array([BONDED, BONDED, BONDED, UNBONDED], np.int8)
    assert count_bonds_per_body(body, pi, pj, state) == {0: 1, 1: 1}


# ---------------------------------------------------------------------------------------------
# real hexagonal lattice, geometric cuts
# ---------------------------------------------------------------------------------------------
def test_hex_lattice_bond_count():
    nx, ny = 12, 9
    x, a, b = hex_block(nx, ny)
    # horizontal: ny (nx-1); between two adjacent rows: 2 nx - 1
    assert a.size == ny * (nx - 1) + (ny - 1) * (2 * nx - 1)


def test_hex_lattice_horizontal_cut_detaches_top():
    nx, ny, k0 = 14, 10, 6         # cut between rows k0 and k0+1
    x, a, b = hex_block(nx, ny)
    body = np.zeros(len(x), np.int32)
    group = np.full(len(x), FREE, np.int8)
    group[:nx] = FIXED                                 # bottom row = base
    init = count_bonds_per_body(body, a, b, np.full(a.size, BONDED, np.int8))
    yc = (k0 + 0.5) * D * np.sqrt(3) / 2
    state = np.where(crosses_y(x, a, b, yc), UNBONDED, BONDED).astype(np.int8)
    rep = analyze_wear(x, body, group, a, b, state, OMEGA, H, RHO, init)
    n_top = nx * (ny - k0 - 1)
    assert rep.n_fragments == 1 and rep.fragment_sizes == [n_top]
    assert rep.broken_bonds == 2 * nx - 1              # bonds between two full rows
    assert rep.worn_area == pytest.approx(n_top * OMEGA)
    # the detached top is identified as exactly the elements above the line
    top = x[:, 1] > yc
    assert np.array_equal(rep.is_fragment_element, top)


def test_hex_lattice_vertical_cut_no_fragment_when_both_sides_have_base():
    nx, ny = 14, 10
    x, a, b = hex_block(nx, ny)
    body = np.zeros(len(x), np.int32)
    group = np.full(len(x), FREE, np.int8)
    group[:nx] = FIXED
    init = count_bonds_per_body(body, a, b, np.full(a.size, BONDED, np.int8))
    xc = 6.3 * D                                       # not through any element centre
    state = np.where(crosses_x(x, a, b, xc), UNBONDED, BONDED).astype(np.int8)
    rep = analyze_wear(x, body, group, a, b, state, OMEGA, H, RHO, init)
    assert rep.n_fragments == 0 and rep.worn_area == 0.0 and rep.n_components == 2
    # one horizontal bond per row, one diagonal per pair of rows (zig-zag)
    assert rep.broken_bonds == ny + (ny - 1)


def test_hex_lattice_circular_island():
    nx, ny = 20, 16
    x, a, b = hex_block(nx, ny)
    body = np.zeros(len(x), np.int32)
    group = np.full(len(x), FREE, np.int8)
    group[:nx] = FIXED
    c = np.array([9.7 * D, 8.1 * D])
    rc = 3.3 * D
    inside = np.linalg.norm(x - c, axis=1) < rc
    cut = inside[a] != inside[b]
    state = np.where(cut, UNBONDED, BONDED).astype(np.int8)
    init = {0: a.size}
    rep = analyze_wear(x, body, group, a, b, state, OMEGA, H, RHO, init)
    assert rep.n_fragments == 1 and rep.fragment_sizes == [int(inside.sum())]
    assert rep.broken_bonds == int(cut.sum())
    assert np.array_equal(rep.is_fragment_element, inside)
    # touching only its own body: free debris
    assert rep.fragments[0].status == "free"
    assert rep.fragments[0].centroid == pytest.approx(tuple(x[inside].mean(axis=0)))


def test_periodic_wrap_bonds_keep_one_component():
    nx, ny = 12, 6
    lx = nx * D
    x, a, b = hex_block(nx, ny, lx=lx)
    # periodic hex lattice: 3 bonds per element, minus the missing row above the top
    assert a.size == 3 * nx * ny - 2 * nx
    body = np.zeros(len(x), np.int32)
    group = np.full(len(x), FREE, np.int8)
    group[(x[:, 1] == 0.0) & (x[:, 0] < 5.5 * D)] = FIXED   # base only on the left
    # cut a vertical line in the interior: the right part still holds on through the wrap bonds
    xc = 6.3 * D
    interior = crosses_x(x, a, b, xc) & (np.abs(x[a, 0] - x[b, 0]) < lx / 2)
    state = np.where(interior, UNBONDED, BONDED).astype(np.int8)
    rep = analyze_wear(x, body, group, a, b, state, OMEGA, H, RHO, box=(lx, 0.0))
    assert rep.n_components == 1 and rep.n_fragments == 0 and rep.worn_area == 0.0
    # cutting the wrap bonds as well separates the right part, a fragment
    wrap = np.abs(x[a, 0] - x[b, 0]) > lx / 2
    state2 = np.where(interior | wrap, UNBONDED, BONDED).astype(np.int8)
    rep2 = analyze_wear(x, body, group, a, b, state2, OMEGA, H, RHO, box=(lx, 0.0))
    right = x[:, 0] > xc
    assert rep2.n_fragments == 1 and rep2.fragment_sizes == [int(right.sum())]


def test_periodic_centroid_of_fragment_across_boundary():
    # a 2-element fragment straddling x = 0 of a periodic box has its centroid at the boundary
    lx = 10 * D
    x = np.array([[0.2 * D, 0.0], [lx - 0.2 * D, 0.0], [5 * D, 0.0]])
    body = np.zeros(3, np.int32)
    group = np.array([FREE, FREE, FIXED], np.int8)
    rep = analyze_wear(x, body, group, np.array([0], np.int32), np.array([1], np.int32),
                       np.array([BONDED], np.int8), OMEGA, H, RHO, box=(lx, 0.0))
    cx = rep.fragments[0].centroid[0]
    assert min(cx, lx - cx) == pytest.approx(0.0, abs=1e-12)


# ---------------------------------------------------------------------------------------------
# transferred vs free debris
# ---------------------------------------------------------------------------------------------
def test_transferred_and_free_debris():
    # body 0: base 0, chain 0-1 ; fragments: {2,3} (touches body 1 base part), {4} (touches
    #   only body 0), {5} (touches nothing), {6} (touches only fragment {9} of body 1)
    # body 1: base 7, chain 7-8 ; fragment {9}
    n = 10
    body = np.array([0, 0, 0, 0, 0, 0, 0, 1, 1, 1], np.int32)
    group = np.full(n, FREE, np.int8)
    group[0] = FIXED
    group[7] = DRIVEN
    pairs = [(0, 1, BONDED), (2, 3, BONDED), (7, 8, BONDED),
             (3, 8, UNBONDED),       # fragment {2,3} of body 0 adheres to body 1
             (2, 8, UNBONDED),       # second contact with the same carrier
             (4, 1, UNBONDED),       # fragment {4} rests on its own body
             (6, 9, UNBONDED),       # fragment on fragment: not carried
             (5, 8, NOT_INTERACT)]   # not a contact
    pi = np.array([p[0] for p in pairs], np.int32)
    pj = np.array([p[1] for p in pairs], np.int32)
    state = np.array([p[2] for p in pairs], np.int8)
    x = np.stack([np.arange(n) * D, np.zeros(n)], 1)
    rep = analyze_wear(x, body, group, pi, pj, state, OMEGA, H, RHO)
    by_el = {tuple(sorted(np.flatnonzero(rep.labels == f.label))): f for f in rep.fragments}
    assert set(by_el) == {(2, 3), (4,), (5,), (6,), (9,)}
    f23 = by_el[(2, 3)]
    assert f23.status == "transferred" and f23.carried_by == 1 and f23.n_contacts == 2
    for key in [(4,), (5,), (6,), (9,)]:
        assert by_el[key].status == "free" and by_el[key].carried_by is None
    b0 = rep.bodies[0]
    assert b0.transferred_area == {1: pytest.approx(2 * OMEGA)}
    assert b0.transferred_mass == {1: pytest.approx(2 * OMEGA * H * RHO)}
    assert b0.free_debris_area == pytest.approx(3 * OMEGA)
    assert rep.bodies[1].free_debris_area == pytest.approx(OMEGA)
    assert rep.transferred_area == pytest.approx(2 * OMEGA)
    assert rep.worn_area == pytest.approx(6 * OMEGA)
    assert b0.fragment_sizes == [2, 1, 1, 1] and rep.fragment_sizes[0] == 2
    assert b0.broken_bonds is None     # initial counts not given
    json.dumps(rep.to_dict())


def test_welded_guard_warns_and_counts_worn():
    # element 2 of body 0 bonded only to body 1's base element 3: cannot happen, but guarded
    body = np.array([0, 0, 0, 1], np.int32)
    group = np.array([FIXED, FREE, FREE, FIXED], np.int8)
    pi = np.array([0, 2], np.int32)
    pj = np.array([1, 3], np.int32)
    state = np.array([BONDED, BONDED], np.int8)
    x = np.zeros((4, 2))
    with pytest.warns(RuntimeWarning):
        rep = analyze_wear(x, body, group, pi, pj, state, OMEGA, H, RHO)
    assert rep.inter_body_bonds == 1 and rep.mixed_components == 1
    assert rep.n_fragments == 0
    assert rep.bodies[0].welded_area == pytest.approx(OMEGA)
    assert rep.bodies[0].worn_area == pytest.approx(OMEGA)


# ---------------------------------------------------------------------------------------------
# regime labels
# ---------------------------------------------------------------------------------------------
def test_hexagonal_element_area_tiles_the_plane():
    """The cell area times the number density of a close-packed lattice is 1: a rectangle of
    nx columns (spacing d) by ny rows (spacing d sqrt(3)/2) holds nx ny cells."""
    nx, ny = 40, 30
    area = (nx * D) * (ny * D * np.sqrt(3.0) / 2.0)
    assert nx * ny * hexagonal_element_area(D) == pytest.approx(area, rel=1e-12)


def two_asperities(nx=16, ny=10, gap_rows=0):
    """Two hex blocks (bodies 0, 1), each with one base row; asperity = everything else."""
    x0, a0, b0 = hex_block(nx, ny)
    x1, a1, b1 = hex_block(nx, ny, y0=(ny + gap_rows) * D)
    n0 = len(x0)
    x = np.concatenate([x0, x1])
    a = np.concatenate([a0, a1 + n0])
    b = np.concatenate([b0, b1 + n0])
    body = np.r_[np.zeros(n0, np.int32), np.ones(len(x1), np.int32)]
    group = np.full(len(x), FREE, np.int8)
    group[:nx] = FIXED                               # bottom row of body 0
    group[len(x) - nx:] = DRIVEN                     # top row of body 1
    init = count_bonds_per_body(body, a, b, np.full(a.size, BONDED, np.int8))
    asp = {0: (n0 - nx) * OMEGA, 1: (len(x1) - nx) * OMEGA}
    return x, body, group, a, b, init, asp


def test_regime_low_slipping_no_fragments():
    x, body, group, a, b, init, asp = two_asperities()
    state = np.full(a.size, BONDED, np.int8)
    rep = analyze_wear(x, body, group, a, b, state, OMEGA, H, RHO, init)
    assert classify_regime(rep, asp, rule="element_count") == ("low", "slipping")


def test_regime_low_damaged_slipping():
    x, body, group, a, b, init, asp = two_asperities()
    # crack the surface of body 0 without detaching anything: break the horizontal bonds of
    # its top row (the row stays bonded to the row below)
    ny = 10
    ytop = (ny - 1) * D * np.sqrt(3) / 2
    top_h = np.flatnonzero((body[a] == 0) & (np.abs(x[a, 1] - ytop) < 1e-9)
                           & (np.abs(x[b, 1] - ytop) < 1e-9))
    state = np.full(a.size, BONDED, np.int8)
    state[top_h] = UNBONDED
    rep = analyze_wear(x, body, group, a, b, state, OMEGA, H, RHO, init)
    assert rep.n_fragments == 0 and rep.bodies[0].broken_bonds == top_h.size
    n_asp = asp[0] / OMEGA
    assert top_h.size > 0.01 * n_asp
    assert classify_regime(rep, asp, rule="element_count") == ("low", "damaged-slipping")
    # with a tolerance above the damage ratio it is plain slipping
    assert classify_regime(rep, asp, rule="element_count", slip_broken_per_element=1.0) == ("low", "slipping")


def test_regime_high_grinding_small_fragments():
    x, body, group, a, b, init, asp = two_asperities()
    # detach three single surface elements of body 0 (all their bonds cut)
    n0 = int((body == 0).sum())
    picks = [n0 - 2, n0 - 6, n0 - 10]
    cut = np.isin(a, picks) | np.isin(b, picks)
    state = np.where(cut, UNBONDED, BONDED).astype(np.int8)
    rep = analyze_wear(x, body, group, a, b, state, OMEGA, H, RHO, init)
    assert rep.fragment_sizes == [1, 1, 1]
    assert classify_regime(rep, asp, rule="element_count") == ("high", "grinding")
    # single elements ignored when wear particles must have >= 2 elements
    assert classify_regime(rep, asp, rule="element_count", min_fragment_elements=2)[0] == "low"


def test_regime_high_breakaway_half_asperity():
    nx, ny = 16, 10
    x, body, group, a, b, init, asp = two_asperities(nx, ny)
    # cut body 1 along a horizontal line so that its lower 5 of 9 asperity rows detach
    k0 = 5                         # rows 0..4 of body 1 detach (55 % of its asperity)
    yc = ny * D + (k0 - 0.5) * D * np.sqrt(3) / 2     # body 1 rows start at y0 = ny d
    in1 = (body[a] == 1) & (body[b] == 1)
    state = np.where(in1 & crosses_y(x, a, b, yc), UNBONDED, BONDED).astype(np.int8)
    rep = analyze_wear(x, body, group, a, b, state, OMEGA, H, RHO, init)
    assert rep.fragment_sizes == [k0 * nx]
    assert k0 * nx * OMEGA >= 0.5 * min(asp.values())
    assert classify_regime(rep, asp, rule="element_count") == ("high", "breakaway")
    # the detached half touches body 0? (no UNBONDED pair given) -> free
    assert rep.fragments[0].status == "free"


def test_regime_boundary_is_a_ratio():
    # element_count rule: the same configuration with every length scaled (element size and
    # asperity together) gives the same label.  (Refining the mesh at a fixed geometry does not:
    # tests/test_regime_rule.py.)
    for d_scale in (1.0, 1e3):
        x, body, group, a, b, init, asp = two_asperities()
        n0 = int((body == 0).sum())
        picks = [n0 - 2, n0 - 6]
        cut = np.isin(a, picks) | np.isin(b, picks)
        state = np.where(cut, UNBONDED, BONDED).astype(np.int8)
        om = OMEGA * d_scale ** 2
        rep = analyze_wear(x * d_scale, body, group, a, b, state, om, H, RHO, init)
        asp_s = {k: v * d_scale ** 2 for k, v in asp.items()}
        assert classify_regime(rep, asp_s, rule="element_count") == ("high", "grinding")


def test_regime_needs_broken_bonds_in_low_branch():
    x, body, group, a, b, init, asp = two_asperities()
    rep = analyze_wear(x, body, group, a, b, np.full(a.size, BONDED, np.int8), OMEGA, H, RHO)
    with pytest.raises(ValueError):
        classify_regime(rep, asp, rule="element_count")
