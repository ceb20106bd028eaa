"""Structure pictures: files are valid PNGs, grey level follows plastic strain, periodic bonds."""
from __future__ import annotations


import numpy as np
import pytest
from matplotlib.image import imread

from mcaframe.plots import bond_segments, plot_bonds, plot_evolution, plot_structure
from mcaframe.snapshot import BONDED, UNBONDED

D = 25e-6
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def hex_lattice(nx, ny, d=D, lx=0.0):
    """Rows at y = k d sqrt(3)/2, odd rows shifted d/2; bonds = pairs at distance d."""
    k, i = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
    x = np.stack([i * d + (k % 2) * d / 2, k * d * np.sqrt(3) / 2], -1).reshape(-1, 2)
    dx = x[None, :, :] - x[:, None, :]
    if lx > 0:
        dx[..., 0] -= lx * np.round(dx[..., 0] / lx)
    a, b = np.nonzero(np.triu(np.abs(np.linalg.norm(dx, axis=-1) - d) < 1e-6 * d, 1))
    return x, a.astype(np.int32), b.astype(np.int32)


def is_png(path):
    with open(path, "rb") as fh:
        return fh.read(8) == PNG_MAGIC


def darkness(path):
    img = imread(path)
    gray = img[..., :3].mean(axis=-1) if img.ndim == 3 else img
    return 1.0 - gray              # 0 = white, 1 = black


def test_structure_png_darker_where_strain_larger(tmp_path):
    x, a, b = hex_lattice(30, 12)
    # strain grows left to right; the leftmost elements are light grey, not white
    eps = 0.02 + 0.08 * (x[:, 0] - x[:, 0].min()) / np.ptp(x[:, 0])
    p = tmp_path / "s.png"
    plot_structure(x, D / 2, eps, p, colorbar=False)
    assert is_png(p)
    dk = darkness(p)
    cols = np.flatnonzero(dk.max(axis=0) > 0.05)          # columns the lattice covers
    lo, hi = cols.min(), cols.max()
    w = hi - lo
    left = dk[:, lo + w // 10: lo + 3 * w // 10]
    right = dk[:, lo + 7 * w // 10: lo + 9 * w // 10]
    mask_l, mask_r = left > 0.02, right > 0.02             # ignore the white background
    assert right[mask_r].mean() > left[mask_l].mean() + 0.2
    # column profile increases monotonically on the whole (correlation with position)
    prof = np.array([dk[:, c][dk[:, c] > 0.02].mean() for c in range(lo + 2, hi - 2)])
    assert np.corrcoef(np.arange(prof.size), prof)[0, 1] > 0.9


def test_structure_zero_strain_is_light(tmp_path):
    x, a, b = hex_lattice(20, 10)
    p = tmp_path / "zero.png"
    plot_structure(x, D / 2, np.zeros(len(x)), p, title="no strain", colorbar=True)
    assert is_png(p)
    dk = darkness(p)
    # only the thin grey rims and the colorbar/title ink: the mean is small
    assert dk.mean() < 0.15


def test_structure_vmax_fixes_scale(tmp_path):
    x, a, b = hex_lattice(20, 10)
    eps = np.full(len(x), 0.05)
    p1, p2 = tmp_path / "v1.png", tmp_path / "v2.png"
    plot_structure(x, D / 2, eps, p1, vmax=0.05, colorbar=False, outline=False)
    plot_structure(x, D / 2, eps, p2, vmax=0.5, colorbar=False, outline=False)
    d1, d2 = darkness(p1), darkness(p2)
    assert np.median(d1[d1 > 0.02]) > 0.9                 # eps = vmax: black
    assert np.median(d2[d2 > 0.02]) < 0.3                 # eps = vmax / 10: light grey


def test_bonds_png_and_broken_bonds_fewer_segments(tmp_path):
    x, a, b = hex_lattice(20, 10)
    state = np.full(a.size, BONDED, np.int8)
    p1 = tmp_path / "b1.png"
    plot_bonds(x, a, b, state, p1, title="intact")
    state2 = state.copy()
    state2[::2] = UNBONDED
    p2 = tmp_path / "b2.png"
    plot_bonds(x, a, b, state2, p2, title="half broken")
    assert is_png(p1) and is_png(p2)
    assert darkness(p1).mean() > darkness(p2).mean()
    assert bond_segments(x, a, b, state2).shape == (int((state2 == BONDED).sum()), 2, 2)


def test_periodic_bonds_are_wrapped_not_long():
    nx, ny = 10, 4
    lx = nx * D
    x, a, b = hex_lattice(nx, ny, lx=lx)
    state = np.full(a.size, BONDED, np.int8)
    n_cross = int(np.count_nonzero(np.abs(x[a, 0] - x[b, 0]) > lx / 2))
    assert n_cross > 0
    seg = bond_segments(x, a, b, state, box=(lx, 0.0))
    assert seg.shape[0] == a.size + n_cross               # each crossing bond: two halves
    length = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
    np.testing.assert_allclose(length, D, rtol=1e-9)      # no segment spans the box
    # without the box the crossing bonds would be long
    seg0 = bond_segments(x, a, b, state)
    assert np.linalg.norm(seg0[:, 1] - seg0[:, 0], axis=1).max() > lx / 2


def test_plot_bonds_periodic_writes_png(tmp_path):
    nx, ny = 10, 4
    lx = nx * D
    x, a, b = hex_lattice(nx, ny, lx=lx)
    p = tmp_path / "per.png"
    plot_bonds(x, a, b, np.full(a.size, BONDED, np.int8), p, box=(lx, 0.0))
    assert is_png(p)


def test_evolution_grid(tmp_path):
    x, a, b = hex_lattice(24, 10)
    frames = []
    for k in range(3):
        st = np.full(a.size, BONDED, np.int8)
        st[: k * 40] = UNBONDED
        frames.append(dict(x=x + [k * D, 0.0], radius=D / 2, eps_p=np.full(len(x), 0.01 * k),
                           pi=a, pj=b, state=st, box=None))
    p = tmp_path / "evo.png"
    plot_evolution(frames, p, ["start", "mid-pass", "end"])
    assert is_png(p)
    img = imread(p)
    assert img.shape[1] > img.shape[0]                    # 3 columns, 2 rows of a wide block
    with pytest.raises(ValueError):
        plot_evolution(frames, tmp_path / "bad.png", ["only one label"])
