"""Pictures of a recording without the solver: PNGs of chosen frames and a GIF/MP4 movie
(``mcaframe replay FILE --png FRAMES | --movie OUT``).

Every frame of one call is drawn on the same colour range and bounding box (taken over the
frames drawn).  Bonds are drawn by their minimum image along the periodic axes of the scene
(rebuilt from the recipe stored in the file, :func:`mcaframe.recording.recording_box`), so a
bond across a periodic boundary is two short segments at the two sides, not a line across the
picture.
"""
from __future__ import annotations

import math
import pathlib

import numpy as np

from mcaframe.errors import UserError
from mcaframe.recording import Recording, open_recording, parse_frames, recording_box
from mcaframe.snapshot import BONDED

__all__ = ["Renderer", "render_pngs", "render_movie", "check_movie_path", "field_stats"]


class Renderer:
    """Draws one frame: the elements as discs coloured by ``field`` on a fixed colour range and
    bounding box, and the bond network under them, each bond by its minimum image along the
    periodic axes of ``box`` (as :func:`mcaframe.plots.bond_segments`)."""

    def __init__(self, field: str, vmin: float, vmax: float, bbox, *, bonds: bool = True,
                 size_px: int = 800, dpi: int = 100, box=(0.0, 0.0)):
        self.field, self.vmin, self.vmax, self.bbox = field, vmin, vmax, bbox
        self.box = (0.0, 0.0) if box is None else (float(box[0]), float(box[1]))
        self.draw_bonds = bonds
        self.size_px, self.dpi = size_px, dpi

    def render(self, frame: dict) -> np.ndarray:
        """RGB uint8 image (H, W, 3) of one frame."""
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import EllipseCollection, LineCollection
        from matplotlib.figure import Figure

        f = frame["fields"]
        x, y = f["x"].astype(np.float64), f["y"].astype(np.float64)
        r = f["radius"].astype(np.float64) if "radius" in f else np.full(len(x), self._default_r(x, y))
        c = f[self.field].astype(np.float64)
        (x0, x1), (y0, y1) = self.bbox
        # figure shaped after the data: axes w x h inches plus margins and the colour bar
        aspect = min(max((x1 - x0) / max(y1 - y0, 1e-300), 0.25), 6.0)
        w_in = self.size_px / self.dpi
        h_in = w_in / aspect
        left, right, bottom, top = 0.9, 1.3, 0.55, 0.45
        fig_w, fig_h = w_in + left + right, h_in + bottom + top
        fig_w, fig_h = (round(fig_w * self.dpi / 2) * 2 / self.dpi, round(fig_h * self.dpi / 2) * 2 / self.dpi)
        fig = Figure(figsize=(fig_w, fig_h), dpi=self.dpi)
        FigureCanvasAgg(fig)
        ax = fig.add_axes((left / fig_w, bottom / fig_h, w_in / fig_w, h_in / fig_h))
        cax = fig.add_axes(((left + w_in + 0.15) / fig_w, bottom / fig_h, 0.18 / fig_w, h_in / fig_h))
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        segs = self.bond_segments(frame) if self.draw_bonds else None
        if segs is not None and len(segs):
            ax.add_collection(LineCollection(segs, colors="0.55", linewidths=0.3, zorder=1))
        ec = EllipseCollection(2 * r, 2 * r, np.zeros_like(r), units="xy", offsets=np.stack([x, y], 1),
                               offset_transform=ax.transData, cmap="viridis", zorder=2)
        ec.set_array(c)
        ec.set_clim(self.vmin, self.vmax)
        ax.add_collection(ec)
        fig.colorbar(ec, cax=cax, label=self.field)
        ax.set_title(f"frame {frame['index']}   step {frame['step']}   t = {frame['time']:.4g} s",
                     fontsize=10)
        fig.canvas.draw()
        img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
        return img

    def bond_segments(self, frame: dict) -> np.ndarray | None:
        """(S, 2, 2) segments of the frame's bonds as drawn (minimum image along the periodic
        axes; a bond across a boundary is two segments), or None when the frame has none."""
        from mcaframe.plots import bond_segments   # (matplotlib only when something is drawn)

        b = frame.get("bonds")
        if b is None or not len(b):
            return None
        f = frame["fields"]
        xy = np.stack([f["x"].astype(np.float64), f["y"].astype(np.float64)], 1)
        b = np.asarray(b)
        b = b[(b[:, 0] < len(xy)) & (b[:, 1] < len(xy)) & (b.min(axis=1) >= 0)]
        return bond_segments(xy, b[:, 0], b[:, 1], np.full(len(b), BONDED, np.int8), self.box)

    @staticmethod
    def _default_r(x, y):
        span = max(float(np.ptp(x)) if len(x) else 1.0, float(np.ptp(y)) if len(y) else 1.0, 1e-30)
        return 0.5 * span / max(math.sqrt(len(x)), 1.0)


def field_stats(rec: Recording, field: str, stride: int = 1):
    lo, hi = math.inf, -math.inf
    bx = [math.inf, -math.inf, math.inf, -math.inf]
    n = 0
    for fr in rec.frames():
        n += 1
        if fr["index"] % stride:
            continue
        f = fr["fields"]
        if field not in f:
            raise UserError("unknown field", key="--field", value=field, allowed=", ".join(sorted(f)))
        v = f[field][np.isfinite(f[field])]
        if v.size:
            lo, hi = min(lo, float(v.min())), max(hi, float(v.max()))
        r = f["radius"] if "radius" in f else 0.0
        if len(f["x"]):
            bx = [min(bx[0], float(np.min(f["x"] - r))), max(bx[1], float(np.max(f["x"] + r))),
                  min(bx[2], float(np.min(f["y"] - r))), max(bx[3], float(np.max(f["y"] + r)))]
    if not math.isfinite(lo):
        lo, hi = 0.0, 1.0
    if hi <= lo:
        hi = lo + (abs(lo) * 1e-6 or 1.0)
    if not math.isfinite(bx[0]):
        bx = [0.0, 1.0, 0.0, 1.0]
    pad = 0.03 * max(bx[1] - bx[0], bx[3] - bx[2], 1e-30)
    return n, lo, hi, ((bx[0] - pad, bx[1] + pad), (bx[2] - pad, bx[3] + pad))


def render_pngs(path, frames: str = "0,-1", field: str = "eps_p", outdir=None, bonds: bool = True) -> list[pathlib.Path]:
    """Render the chosen frames of a recording to PNG files; returns their paths."""
    import imageio.v3 as iio

    rec = open_recording(path)
    n, lo, hi, bbox = field_stats(rec, field)
    if n == 0:
        raise UserError("the recording has no readable frame to render", file=str(rec.path))
    want = set(parse_frames(frames, n))
    outdir = pathlib.Path(outdir) if outdir else rec.path.parent
    outdir.mkdir(parents=True, exist_ok=True)
    ren = Renderer(field, lo, hi, bbox, bonds=bonds, box=recording_box(rec, warn=False))
    written = []
    for fr in rec.frames():
        if fr["index"] in want:
            p = outdir / f"{rec.path.stem}_frame{fr['index']:05d}.png"
            iio.imwrite(p, ren.render(fr))
            written.append(p)
    return written


def check_movie_path(out: pathlib.Path) -> str:
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise UserError("unsupported movie format", key="--movie", value=str(out), allowed=".gif or .mp4")
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise UserError("writing .mp4 needs the 'imageio-ffmpeg' package, which is not installed "
                            "(pip install imageio-ffmpeg); or write a GIF instead: --movie "
                            f"{out.with_suffix('.gif').name}", key="--movie", value=str(out)) from None
    return suffix


def render_movie(path, out, field: str = "eps_p", fps: float = 10.0, stride: int = 1,
                 bonds: bool = True) -> int:
    """Render every ``stride``-th frame into ``out`` (.gif, or .mp4 with imageio-ffmpeg);
    returns the number of frames written."""
    import imageio.v2 as iio2

    out = pathlib.Path(out)
    suffix = check_movie_path(out)
    if not (fps > 0):
        raise UserError("frames per second must be positive", key="--fps", value=fps)
    if stride < 1:
        raise UserError("stride must be >= 1", key="--stride", value=stride)
    rec = open_recording(path)
    n, lo, hi, bbox = field_stats(rec, field, stride)
    if n == 0:
        raise UserError("the recording has no readable frame to render", file=str(rec.path))
    ren = Renderer(field, lo, hi, bbox, bonds=bonds, size_px=600,
                   box=recording_box(rec, warn=False))
    out.parent.mkdir(parents=True, exist_ok=True)
    count = 0
    if suffix == ".gif":
        writer = iio2.get_writer(out, mode="I", duration=1000.0 / fps, loop=0)
    else:
        writer = iio2.get_writer(out, mode="I", fps=fps, macro_block_size=1)
    with writer:
        for fr in rec.frames():
            if fr["index"] % stride == 0:
                writer.append_data(ren.render(fr))
                count += 1
    return count
