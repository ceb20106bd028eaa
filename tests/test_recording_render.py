"""The replay renderer on a periodic scene: bonds by their minimum image (issue 20), as
``plots.bond_segments`` draws them, so that a bond across the period is two short segments at
the two sides of the picture, not a line across it."""
from __future__ import annotations

import pathlib

import numpy as np
import pytest

from mcaframe.recorders.mcap_recorder import McapRecorder
from mcaframe.recording import open_recording, recording_box
from mcaframe.render import Renderer, field_stats, render_pngs
from mcaframe.snapshot import BONDED, Snapshot

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _periodic_recording(tmp_path):
    """A one-frame MCAP recording of the simple-shear block (periodic in x, Lx = 8 d) whose
    stored recipe rebuilds that box; bonds join each element to its neighbours within 1.1 d,
    by the minimum image, so those of the first and the last column cross the period."""
    from mcaframe.model import build_model
    from mcaframe.recipe import load_recipe
    from mcaframe.registry import scenes

    r = load_recipe(ROOT / "recipes" / "simple_shear.toml", [])
    material = r.material()
    model = build_model(r.section("laws"), material, source=r.source)
    sd = scenes()[r.section("scene")["type"]](r, material, model).build()
    Lx = float(sd.box[0])
    assert Lx > 0 and float(sd.box[1]) == 0.0
    x = np.asarray(sd.x, np.float64)
    n = len(x)
    d = x[None, :, :] - x[:, None, :]
    d[..., 0] -= Lx * np.round(d[..., 0] / Lx)
    dist = np.hypot(d[..., 0], d[..., 1])
    i, j = np.nonzero(np.triu((dist > 0) & (dist < 1.1 * sd.d)))
    assert (np.abs(x[j, 0] - x[i, 0]) > 0.5 * Lx).any()      # some bonds cross the period
    el = {"x": x, "v": np.zeros((n, 2)), "theta": np.zeros(n), "omega": np.zeros(n),
          "radius": np.full(n, 0.5 * sd.d), "eps_p": np.linspace(0.0, 1e-3, n),
          "seq": np.zeros(n), "sm": np.zeros(n), "body": np.zeros(n, np.int32)}
    pairs = {"pi": i.astype(np.int32), "pj": j.astype(np.int32),
             "state": np.full(len(i), BONDED, np.int8)}
    path = tmp_path / "shear.mcap"
    rec = McapRecorder(path, {}, {"recipe": r.resolved(), "thickness": sd.thickness})
    rec.write(Snapshot(step=0, time=0.0, elements=el, pairs=pairs, box=sd.box, event="final"))
    rec.close()
    return path, Lx, float(sd.d)


def test_renderer_draws_bonds_by_the_minimum_image(tmp_path):
    path, Lx, d = _periodic_recording(tmp_path)
    rec = open_recording(path)
    assert recording_box(rec) == pytest.approx((Lx, 0.0))
    frame = next(iter(rec.frames()))
    _, lo, hi, bbox = field_stats(rec, "eps_p")

    def longest(box):
        segs = Renderer("eps_p", lo, hi, bbox, box=box).bond_segments(frame)
        return float(np.hypot(*(segs[:, 1] - segs[:, 0]).T).max()), len(segs)

    # without the box, the crossing bonds span the picture; with it, none is longer than a bond
    assert longest((0.0, 0.0))[0] > 0.5 * Lx
    n_min, n_segs = longest((Lx, 0.0))
    assert n_min < 1.2 * d
    assert n_segs > len(frame["bonds"])         # a crossing bond is drawn at both sides

    # render_pngs takes the box from the recording: the picture is the minimum-image one
    png, = render_pngs(path, "0", outdir=tmp_path / "png")
    import imageio.v3 as iio
    img = iio.imread(png)
    ref = Renderer("eps_p", lo, hi, bbox, box=(Lx, 0.0)).render(frame)
    wrong = Renderer("eps_p", lo, hi, bbox, box=(0.0, 0.0)).render(frame)
    assert img.shape == ref.shape and np.array_equal(img[..., :3], ref)
    assert not np.array_equal(ref, wrong)
