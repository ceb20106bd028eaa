"""The wear-regime rules on synthetic configurations (no simulation).

Each configuration is built by hand: two close-packed blocks (body 0 below, body 1 above), each
held by its outer row; material is "worn" by cutting the bonds around a region given in metres
(a half-disk at the surface, a layer, a crack line).  The expected worn area is the number of
element centres inside the region times the hexagonal cell area, counted here, never taken from
the code under test.  The ``wear_depth`` rule must give the same label and nearly the same wear
depth when the same physical configuration is meshed at d and d/2; the ``element_count`` rule
is shown not to.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from mcaframe.analysis import (DEFAULTS, analyze_wear, classify_quantities, classify_regime,
                               count_bonds_per_body, regime_quantities, rule_floor)
from mcaframe.snapshot import BONDED, DRIVEN, FIXED, FREE, UNBONDED

H = 1e-3
RHO = 7800.0
LX, LY = 1.0e-3, 0.4e-3          # block size [m]
W = 0.25e-3                      # contact width [m]


def cell(d):
    return math.sqrt(3.0) / 2.0 * d * d       # hexagonal cell of a close-packed disk


def two_blocks(d):
    """Bodies 0 (y in [0, LY]) and 1 (above, with a gap of one row), element size d.
    Bonds: pairs at distance d within a body (brute force).  Base: the outer row of each."""
    dy = d * math.sqrt(3.0) / 2.0
    nx, ny = int(round(LX / d)), int(round(LY / dy)) + 1
    k, i = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
    x0 = np.stack([i * d + (k % 2) * d / 2, k * dy], -1).reshape(-1, 2)
    x1 = x0 + [0.0, (ny + 1) * dy]
    x = np.concatenate([x0, x1])
    body = np.r_[np.zeros(len(x0), np.int32), np.ones(len(x1), np.int32)]
    pi, pj = [], []
    for b in (0, 1):
        idx = np.flatnonzero(body == b)
        # nearest neighbours at distance d: the pairs within 1.01 d, then exactly d
        pr = cKDTree(x[idx]).query_pairs(1.01 * d, output_type="ndarray")
        r = np.linalg.norm(x[idx][pr[:, 0]] - x[idx][pr[:, 1]], axis=1)
        a, c = pr[np.abs(r - d) < 1e-6 * d].T
        pi.append(idx[a])
        pj.append(idx[c])
    pi = np.concatenate(pi).astype(np.int32)
    pj = np.concatenate(pj).astype(np.int32)
    group = np.full(len(x), FREE, np.int8)
    group[(body == 0) & (x[:, 1] < 0.5 * dy)] = FIXED
    group[(body == 1) & (x[:, 1] > x1[:, 1].max() - 0.5 * dy)] = DRIVEN
    init = count_bonds_per_body(body, pi, pj, np.full(pi.size, BONDED, np.int8))
    asp = {b: float(((body == b) & (group == FREE)).sum() * cell(d)) for b in (0, 1)}
    top0 = x0[:, 1].max()
    return dict(x=x, body=body, group=group, pi=pi, pj=pj, init=init, asp=asp, d=d, top0=top0)


def detach(cfg, inside):
    """Cut every bond of body 0 that joins an element inside the region to one outside."""
    x, pi, pj, body = cfg["x"], cfg["pi"], cfg["pj"], cfg["body"]
    m = inside(x) & (body == 0)
    cut = m[pi] != m[pj]
    return np.where(cut, UNBONDED, BONDED).astype(np.int8), int(m.sum())


def report(cfg, state):
    return analyze_wear(cfg["x"], cfg["body"], cfg["group"], cfg["pi"], cfg["pj"], state,
                        cell(cfg["d"]), H, RHO, cfg["init"])


def half_disk(cfg, r, xc=0.5 * LX):
    """Elements of the half-disk of radius r centred on the surface, which lies half a row
    spacing above the top row's centres (the cells' edge)."""
    surf = cfg["top0"] + 0.25 * math.sqrt(3.0) * cfg["d"]
    return lambda x: np.hypot(x[:, 0] - xc, x[:, 1] - surf) < r


def label(cfg, state, rule="wear_depth", **kw):
    return classify_regime(report(cfg, state), cfg["asp"], rule=rule, contact_width=W, **kw)


@pytest.fixture(scope="module")
def coarse():
    return two_blocks(25e-6)


@pytest.fixture(scope="module")
def fine():
    return two_blocks(12.5e-6)


# ---------------------------------------------------------------------------------------------
# each rule, each sub-label
# ---------------------------------------------------------------------------------------------
def test_intact_contact_is_slipping_under_both_rules(coarse):
    state = np.full(coarse["pi"].size, BONDED, np.int8)
    for rule in ("wear_depth", "element_count"):
        assert label(coarse, state, rule) == ("low", "slipping")


def test_floor_of_the_wear_depth_rule(coarse):
    """The floor is the worn area per contact width: with n loose elements the wear depth is
    n Omega / w; a floor just below it is high wear, just above it low."""
    state, n = detach(coarse, half_disk(coarse, 60e-6))
    assert n >= 3
    h = n * cell(coarse["d"]) / W
    rep = report(coarse, state)
    q = regime_quantities(rep, coarse["asp"], W)
    assert q["wear_depth_m"] == pytest.approx(h, rel=1e-12)
    assert label(coarse, state, min_wear_depth=0.99 * h) == ("high", "grinding")
    assert label(coarse, state, min_wear_depth=1.01 * h) == ("low", "damaged-slipping")
    # the default floor is a wear coefficient: k_min pi w / 8
    assert rule_floor(q) == pytest.approx(DEFAULTS["min_wear_coefficient"] * math.pi * W / 8.0)
    k = n * cell(coarse["d"]) / (math.pi * W * W / 8.0)
    assert q["junction_wear_coefficient"] == pytest.approx(k, rel=1e-12)
    assert label(coarse, state, min_wear_coefficient=0.99 * k)[0] == "high"
    assert label(coarse, state, min_wear_coefficient=1.01 * k)[0] == "low"


def test_a_crack_without_separation_is_damaged_slipping(coarse):
    """A vertical crack of physical depth c below the surface (bonds crossing the line cut,
    nothing detached): low wear, damaged when the crack is long against the contact."""
    x, pi, pj, body = coarse["x"], coarse["pi"], coarse["pj"], coarse["body"]
    xc, top = 0.5 * LX + 0.3 * coarse["d"], coarse["top0"]

    def crack(c):
        lo = np.minimum(x[pi, 1], x[pj, 1])
        cross = ((x[pi, 0] - xc) * (x[pj, 0] - xc) < 0) & (body[pi] == 0) & (lo > top - c)
        return np.where(cross, UNBONDED, BONDED).astype(np.int8)

    long_ = crack(100e-6)
    rep = report(coarse, long_)
    assert rep.n_fragments == 0 and rep.worn_area == 0.0
    assert label(coarse, long_) == ("low", "damaged-slipping")
    # with a tolerance above its length it is plain slipping
    assert label(coarse, long_, slip_crack_fraction=10.0) == ("low", "slipping")


def test_many_small_particles_are_grinding_one_big_piece_is_breakaway(coarse):
    # grinding: a surface layer of 3 rows over twice the contact width comes off in bits of
    # single elements (all its bonds cut)
    x, body = coarse["x"], coarse["body"]
    top, d = coarse["top0"], coarse["d"]
    layer = ((body == 0) & (x[:, 1] > top - 2.5 * d * math.sqrt(3) / 2)
             & (np.abs(x[:, 0] - 0.5 * LX) < W))
    cut = layer[coarse["pi"]] | layer[coarse["pj"]]
    state = np.where(cut, UNBONDED, BONDED).astype(np.int8)
    rep = report(coarse, state)
    assert max(rep.fragment_sizes) == 1 and rep.n_fragments == int(layer.sum())
    assert label(coarse, state) == ("high", "grinding")
    assert label(coarse, state, rule="element_count") == ("high", "grinding")
    # breakaway: body 0 cut above its base rows, more than half its asperity comes off
    state, n = detach(coarse, lambda x: x[:, 1] > 2.5 * d * math.sqrt(3) / 2)
    assert n * cell(d) >= 0.5 * coarse["asp"][0]
    for rule in ("wear_depth", "element_count"):
        assert label(coarse, state, rule) == ("high", "breakaway")


def test_breakaway_is_high_whatever_the_floor(coarse):
    d = coarse["d"]
    state, _ = detach(coarse, lambda x: x[:, 1] > 2.5 * d * math.sqrt(3) / 2)
    assert label(coarse, state, min_wear_depth=1.0) == ("high", "breakaway")


# ---------------------------------------------------------------------------------------------
# mesh objectivity: the same physical configuration at d and d/2
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("r, expect", [(20e-6, "low"), (80e-6, "high")])
def test_wear_depth_rule_is_mesh_objective(coarse, fine, r, expect):
    """A half-disk of radius r torn out of the surface: its worn area converges to pi r^2 / 2
    under refinement, so the wear depth and the label agree between d = 25 and 12.5 um.  The
    default floor is 9.8 um at w = 250 um (a half-disk of r = 39.5 um); r = 20 um gives a
    quarter of it, r = 80 um four times it."""
    labels, depths = [], []
    for cfg in (coarse, fine):
        state, n = detach(cfg, half_disk(cfg, r))
        assert n > 0
        rep = report(cfg, state)
        q = regime_quantities(rep, cfg["asp"], W)
        depths.append(q["wear_depth_m"])
        labels.append(classify_quantities(q)[0])
    exact = 0.5 * math.pi * r * r / W
    assert depths[1] == pytest.approx(exact, rel=0.25)
    assert depths[0] == pytest.approx(depths[1], rel=0.35)
    assert labels == [expect, expect]


def test_element_count_rule_changes_meaning_with_the_mesh(coarse, fine):
    """With min_fragment_elements = 4 the same torn-out half-disk (r = 26 um, about 1060 um^2:
    1 element of 25 um, 7 of 12.5 um) is high wear at d = 12.5 um but not at d = 25 um: what
    the old rule counts depends on d.  The wear-depth rule gives one label (low) at both."""
    old, new = [], []
    for cfg in (coarse, fine):
        state, n = detach(cfg, half_disk(cfg, 26e-6))
        old.append(label(cfg, state, "element_count", min_fragment_elements=4)[0])
        new.append(label(cfg, state)[0])
    assert old == ["low", "high"]
    assert new == ["low", "low"]


def test_crack_length_is_mesh_objective(coarse, fine):
    """The same vertical crack, 100 um deep, counted as broken bonds x cell face (d/sqrt 3):
    within 15 % at d and d/2."""
    lengths = []
    for cfg in (coarse, fine):
        x, pi, pj, body = cfg["x"], cfg["pi"], cfg["pj"], cfg["body"]
        xc, top = 0.5 * LX + 0.3 * cfg["d"], cfg["top0"]
        lo = np.minimum(x[pi, 1], x[pj, 1])
        cross = ((x[pi, 0] - xc) * (x[pj, 0] - xc) < 0) & (body[pi] == 0) & (lo > top - 100e-6)
        state = np.where(cross, UNBONDED, BONDED).astype(np.int8)
        q = regime_quantities(report(cfg, state), cfg["asp"], W)
        lengths.append(q["crack_length_by_body_m"]["0"])
    assert lengths[0] == pytest.approx(lengths[1], rel=0.15)
    assert lengths[1] == pytest.approx(100e-6, rel=0.4)    # the zig-zag path along cell faces


# ---------------------------------------------------------------------------------------------
# re-classifying stored quantities
# ---------------------------------------------------------------------------------------------
def test_quantities_round_trip_json_and_reclassify(coarse):
    state, _ = detach(coarse, half_disk(coarse, 60e-6))
    rep = report(coarse, state)
    q = json.loads(json.dumps(regime_quantities(rep, coarse["asp"], W)))
    for rule in ("wear_depth", "element_count"):
        for kw in ({}, {"min_wear_depth": 1e-6}, {"min_fragment_elements": 3}):
            assert classify_quantities(q, rule, **kw) == label(coarse, state, rule, **kw)


def test_bad_rule_and_missing_width_are_refused(coarse):
    state = np.full(coarse["pi"].size, BONDED, np.int8)
    rep = report(coarse, state)
    with pytest.raises(ValueError):
        classify_regime(rep, coarse["asp"], rule="nonsense", contact_width=W)
    with pytest.raises(ValueError):
        classify_regime(rep, coarse["asp"], rule="wear_depth")       # no contact width
    with pytest.raises(TypeError):
        classify_regime(rep, coarse["asp"], contact_width=W, min_wear=1.0)


@pytest.mark.parametrize("recipe", ["pulloff.toml", "sliding.toml", "simple_shear.toml"])
def test_scenes_without_a_regime_refuse_an_analysis_section(recipe):
    """A scene with no wear-regime rule must not silently ignore [analysis] keys."""
    from pathlib import Path
    from mcaframe.errors import UserError
    from mcaframe.recipe import load_recipe
    from mcaframe.runner import build
    root = Path(__file__).resolve().parents[1] / "recipes"
    with pytest.raises(UserError, match=r"analysis\.rule"):
        build(load_recipe(root / recipe, ['analysis.rule="element_count"']))
