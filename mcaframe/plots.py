"""Structure pictures in the style of the seed paper's Figs. 2-3 (PNG).

* :func:`plot_structure` -- elements as filled circles, grey level = plastic strain intensity
  (white = 0, black = ``vmax``), seed Fig. 2a/3a;
* :func:`plot_bonds` -- element centres as dots, bonded pairs as segments, seed Fig. 2b/3b;
* :func:`plot_evolution` -- rows (plastic strain, bonds) x columns (frames), all panels at one
  scale, broken bonds in red.

Figures are built with :class:`matplotlib.figure.Figure` and the Agg canvas directly, so importing
this module neither selects nor changes the pyplot backend, and no pyplot state is kept.
Circles are drawn in data units (``EllipseCollection(units="xy")``), so touching elements touch
at any zoom.  (Load-curve plots live elsewhere.)
"""
from __future__ import annotations

import os
from typing import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection, LineCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure

from mcaframe.snapshot import BONDED

__all__ = ["plot_structure", "plot_bonds", "plot_evolution", "bond_segments", "figure_api"]

_CMAP = "gray_r"          # 0 -> white, vmax -> black
_PANEL_W_IN = 6.0         # width of one panel [inch]
_DPI = 150
_OUTLINE = "0.55"         # thin grey rim, so unstrained (white) elements stay visible
_OUTLINE_LW = 0.15        # [pt]
_INTACT = "0.6"           # intact bonds in the evolution figure: thin, mid grey
_BROKEN = "#d62728"       # bonds broken since the first frame: red


# ---------------------------------------------------------------------------------------------
# Geometry helpers
# ---------------------------------------------------------------------------------------------
def _box(box) -> tuple[float, float]:
    if box is None:
        return 0.0, 0.0
    return float(box[0]), float(box[1])


def bond_segments(x, pi, pj, state, box=None) -> np.ndarray:
    """(S, 2, 2) segments of the bonded pairs, minimum image along periodic axes.

    A bond whose ends lie on the two sides of a periodic boundary (|dx| > L/2) is drawn as two
    half-visible segments: from x_i to x_i + d and from x_j to x_j - d, where d is the minimum
    image of x_j - x_i; the parts outside the domain are clipped by the axes limits.  Bonds
    that do not cross give one segment each.
    """
    x = np.asarray(x, dtype=np.float64)
    m = np.asarray(state) == BONDED
    a = x[np.asarray(pi)[m]]
    b = x[np.asarray(pj)[m]]
    d = b - a
    crossing = np.zeros(a.shape[0], dtype=bool)
    for ax, L in enumerate(_box(box)):
        if L > 0.0:
            wrap = np.abs(d[:, ax]) > 0.5 * L
            d[:, ax] -= L * np.round(d[:, ax] / L)
            crossing |= wrap
    seg = np.stack([a, a + d], axis=1)
    if crossing.any():
        extra = np.stack([b[crossing], b[crossing] - d[crossing]], axis=1)
        seg = np.concatenate([seg, extra], axis=0)
    return seg


def _limits(x, radius, box):
    """Axes limits: the elements' extent, or [0, L] along a periodic axis when all x lie in it."""
    r = np.broadcast_to(np.asarray(radius, dtype=np.float64), (x.shape[0],))
    lo = (x - r[:, None]).min(axis=0) if x.size else np.zeros(2)
    hi = (x + r[:, None]).max(axis=0) if x.size else np.ones(2)
    for ax, L in enumerate(_box(box)):
        if L > 0.0 and x.size and x[:, ax].min() >= 0.0 and x[:, ax].max() <= L:
            lo[ax], hi[ax] = 0.0, L
    span = np.maximum(hi - lo, 1e-300)
    pad = 0.01 * span
    return (lo[0] - pad[0], hi[0] + pad[0]), (lo[1] - pad[1], hi[1] + pad[1])


def _setup_axes(ax, x, radius, box, title, limits=None):
    xl, yl = _limits(x, radius, box) if limits is None else limits
    ax.set_xlim(*xl)
    ax.set_ylim(*yl)
    ax.set_aspect("equal")
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=9)


def _aspect(x, radius, box) -> float:
    xl, yl = _limits(np.asarray(x, dtype=np.float64), radius, box)
    return max(0.05, min(20.0, (yl[1] - yl[0]) / (xl[1] - xl[0])))


# ---------------------------------------------------------------------------------------------
# Drawing onto axes
# ---------------------------------------------------------------------------------------------
def _draw_structure(ax, x, radius, eps_p, box, title, vmax, outline=True, limits=None):
    x = np.asarray(x, dtype=np.float64)
    eps = np.asarray(eps_p, dtype=np.float64)
    dia = 2.0 * np.broadcast_to(np.asarray(radius, dtype=np.float64), (x.shape[0],))
    if vmax is None:
        vmax = float(eps.max()) if eps.size else 0.0
    if not vmax > 0.0:
        vmax = 1.0                    # all-zero strain: everything white
    coll = EllipseCollection(dia, dia, np.zeros_like(dia), units="xy", offsets=x,
                             offset_transform=ax.transData, cmap=_CMAP,
                             norm=Normalize(vmin=0.0, vmax=vmax),
                             edgecolors=_OUTLINE if outline else "none",
                             linewidths=_OUTLINE_LW if outline else 0.0)
    coll.set_array(eps)
    ax.add_collection(coll)
    _setup_axes(ax, x, radius, box, title, limits)
    return coll


def _draw_bonds(ax, x, radius, pi, pj, state, box, title, broken=None, limits=None):
    """The bond network.  With ``broken`` ((B, 2) element pairs whose bond broke since the
    first frame), the intact network is drawn thin and grey and the broken bonds thick and red,
    each with a red dot at its middle, so that single broken bonds show on a fine mesh."""
    x = np.asarray(x, dtype=np.float64)
    seg = bond_segments(x, pi, pj, state, box)
    if broken is None:
        ax.add_collection(LineCollection(seg, colors="k", linewidths=0.4, antialiased=True))
        ax.plot(x[:, 0], x[:, 1], linestyle="none", marker="o", markersize=0.8, color="k",
                markeredgewidth=0.0)
    else:
        ax.add_collection(LineCollection(seg, colors=_INTACT, linewidths=0.25, antialiased=True))
        ax.plot(x[:, 0], x[:, 1], linestyle="none", marker="o", markersize=0.6, color="0.35",
                markeredgewidth=0.0)
        b = np.asarray(broken, dtype=np.int64).reshape(-1, 2)
        if len(b):
            bs = bond_segments(x, b[:, 0], b[:, 1], np.full(len(b), BONDED), box)
            ax.add_collection(LineCollection(bs, colors=_BROKEN, linewidths=1.2, zorder=3))
            mid = 0.5 * (bs[:, 0] + bs[:, 1])
            ax.plot(mid[:, 0], mid[:, 1], linestyle="none", marker="o", markersize=2.5,
                    color=_BROKEN, markeredgewidth=0.0, zorder=4)
        if title is None:
            title = f"{len(b)} bond{'s' if len(b) != 1 else ''} broken since the first frame (red)"
    _setup_axes(ax, x, radius, box, title, limits)


def _bond_keys(pi, pj, state) -> set:
    m = np.asarray(state) == BONDED
    a, b = np.asarray(pi)[m].astype(np.int64), np.asarray(pj)[m].astype(np.int64)
    return set(zip(np.minimum(a, b).tolist(), np.maximum(a, b).tolist()))


def _shared_limits(frames):
    """One pair of axis limits covering every frame (so all panels are at one scale)."""
    lims = [_limits(np.asarray(f["x"], dtype=np.float64), f["radius"], f.get("box")) for f in frames]
    xl = (min(l[0][0] for l in lims), max(l[0][1] for l in lims))
    yl = (min(l[1][0] for l in lims), max(l[1][1] for l in lims))
    return xl, yl


def _save(fig, path, tight=False):
    path = os.fspath(path)
    d = os.path.dirname(path)
    if d:
        os.makedirs(d, exist_ok=True)
    FigureCanvasAgg(fig)
    if tight:
        fig.savefig(path, format="png", dpi=_DPI, bbox_inches="tight", pad_inches=0.05)
    else:
        fig.savefig(path, format="png", dpi=_DPI)


# ---------------------------------------------------------------------------------------------
# Public
# ---------------------------------------------------------------------------------------------
def plot_structure(x, radius, eps_p, path, box=None, title=None, vmax=None, colorbar=True,
                   outline=True):
    """Elements as filled circles, grey level by plastic strain intensity (seed Fig. 2a/3a).

    x (N,2) [m], radius scalar or (N,) [m], eps_p (N,) [-].  White = 0, black = ``vmax``
    (default: the largest ``eps_p``; pass a common ``vmax`` to compare frames).  ``box`` =
    (Lx, Ly) periodic lengths (0 = not periodic): a periodic axis is shown as [0, L].
    ``outline`` draws a thin grey rim round each element so unstrained (white) material
    stays visible on the white background.  Writes a PNG to ``path`` and returns ``path``.
    """
    x = np.asarray(x, dtype=np.float64)
    fig = Figure(figsize=(_PANEL_W_IN + (1.0 if colorbar else 0.0),
                          _PANEL_W_IN * _aspect(x, radius, box) + (0.4 if title else 0.1)))
    ax = fig.add_subplot(1, 1, 1)
    coll = _draw_structure(ax, x, radius, eps_p, box, title, vmax, outline)
    if colorbar:
        fig.colorbar(coll, ax=ax, shrink=0.8, label="plastic strain intensity")
    fig.subplots_adjust(left=0.02, right=0.85 if colorbar else 0.98, bottom=0.02,
                        top=0.92 if title else 0.98)
    _save(fig, path, tight=True)
    return path


def plot_bonds(x, pi, pj, state, path, box=None, title=None, radius=None):
    """Element centres as dots and bonded pairs as segments (seed Fig. 2b/3b).

    Bonds across a periodic boundary (box[k] > 0) are drawn by minimum image, as two halves
    clipped at the domain edges, never as a long segment across the picture.  ``radius`` only
    pads the limits.  Writes a PNG to ``path`` and returns ``path``.
    """
    x = np.asarray(x, dtype=np.float64)
    r = 0.0 if radius is None else radius
    fig = Figure(figsize=(_PANEL_W_IN, _PANEL_W_IN * _aspect(x, r, box) + (0.4 if title else 0.1)))
    ax = fig.add_subplot(1, 1, 1)
    _draw_bonds(ax, x, r, pi, pj, state, box, title)
    fig.subplots_adjust(left=0.02, right=0.98, bottom=0.02, top=0.92 if title else 0.98)
    _save(fig, path, tight=True)
    return path


def plot_evolution(frames: Sequence[dict], path, labels: Sequence[str] | None = None, vmax=None):
    """One figure: row 1 plastic strain, row 2 bonds; one column per frame (e.g. start/mid/end).

    Each frame is a dict with keys x, radius, eps_p, pi, pj, state, box (box may be None).
    The grey scale is shared by all frames (``vmax`` = the largest eps_p of all frames unless
    given), so darker means more plastic strain across the whole row, and so are the axis
    limits, so that all panels are at one scale.  The bond row shows the intact network thin and
    grey and the bonds broken since the first frame in red.  ``labels`` title the columns.
    Writes a PNG to ``path`` and returns ``path``.
    """
    if not frames:
        raise ValueError("plot_evolution needs at least one frame")
    if labels is not None and len(labels) != len(frames):
        raise ValueError(f"{len(labels)} labels for {len(frames)} frames")
    fig = evolution_figure(frames, labels, vmax)
    _save(fig, path)
    return path


def evolution_figure(frames: Sequence[dict], labels: Sequence[str] | None = None, vmax=None) -> Figure:
    """The :func:`plot_evolution` figure (a :class:`~matplotlib.figure.Figure`, not saved).

    All panels share one pair of axis limits, the union over the frames, so they are at one
    scale.  The bond row draws the intact network thin and grey and, from the second frame on,
    the bonds broken since the first frame in red (pairs matched by their element indices)."""
    if not frames:
        raise ValueError("plot_evolution needs at least one frame")
    if labels is not None and len(labels) != len(frames):
        raise ValueError(f"{len(labels)} labels for {len(frames)} frames")
    if vmax is None:
        vmax = max((float(np.max(f["eps_p"])) if np.size(f["eps_p"]) else 0.0) for f in frames)
    limits = _shared_limits(frames)
    asp = max(0.05, min(20.0, (limits[1][1] - limits[1][0]) / (limits[0][1] - limits[0][0])))
    nc = len(frames)
    w = 4.0
    fig = Figure(figsize=(w * nc + 0.8, 2 * w * asp + 0.8))
    coll = None
    first = _bond_keys(frames[0]["pi"], frames[0]["pj"], frames[0]["state"])
    for c, f in enumerate(frames):
        box = f.get("box")
        title = labels[c] if labels is not None else None
        ax = fig.add_subplot(2, nc, c + 1)
        coll = _draw_structure(ax, f["x"], f["radius"], f["eps_p"], box, title, vmax, limits=limits)
        ax = fig.add_subplot(2, nc, nc + c + 1)
        broken = sorted(first - _bond_keys(f["pi"], f["pj"], f["state"]))
        _draw_bonds(ax, f["x"], f["radius"], f["pi"], f["pj"], f["state"], box, None,
                    broken=np.array(broken, dtype=np.int64).reshape(-1, 2), limits=limits)
    fig.subplots_adjust(left=0.02, right=0.9, bottom=0.02, top=0.94, wspace=0.05, hspace=0.08)
    cax = fig.add_axes([0.92, 0.55, 0.015, 0.35])
    fig.colorbar(coll, cax=cax, label="plastic strain intensity")
    FigureCanvasAgg(fig)
    return fig


# ---------------------------------------------------------------------------------------------
# For the scenes' load-curve plots: the two pyplot calls they use, on Figure objects
# ---------------------------------------------------------------------------------------------
class _FigureAPI:
    """``subplots`` and ``close`` as in pyplot, but on :class:`~matplotlib.figure.Figure`
    objects with an Agg canvas: no backend is selected or switched, no figure is registered
    with pyplot, and nothing pops up in a notebook or a GUI session.  The scenes' ``plot()``
    methods use it as ``from mcaframe.plots import figure_api as plt``."""

    @staticmethod
    def subplots(nrows: int = 1, ncols: int = 1, *, figsize=None, dpi=None, **kw):
        fig = Figure(figsize=figsize, dpi=dpi)
        FigureCanvasAgg(fig)
        return fig, fig.subplots(nrows, ncols, **kw)

    @staticmethod
    def close(fig=None) -> None:
        """Nothing to close: the figure is garbage once the caller drops it."""


figure_api = _FigureAPI()
