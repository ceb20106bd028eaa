"""extxyz and VTU exports read back by readers that share no code with the writers.

The recording: the coarse asperity scene (periodic in x, two bodies, bonds), built but not run
(no kernel compile), written by the MCAP recorder as three frames: the initial state, then two
with moved elements, random fields and bonds removed.  The readers: a plain extended-XYZ parser
written here (and ase.io when installed), and xml.etree for VTU (and meshio when installed).
"""
from __future__ import annotations

import shlex
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from mcaframe.cli import main as cli_main
from mcaframe.recipe import load_recipe
from mcaframe.recorders.base import ELEMENT_FIELDS
from mcaframe.recorders.mcap_recorder import McapRecorder
from mcaframe.recording import read_frames
from mcaframe.runner import build
from mcaframe.snapshot import BONDED, NOT_INTERACT

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    d = tmp_path_factory.mktemp("export")
    recipe = load_recipe(ROOT / "recipes" / "asperity_contact_small.toml", ["run.parallel=false"])
    scene, integ, _ = build(recipe)
    rng = np.random.default_rng(7)
    info = {"recipe": recipe.resolved(), "versions": {}, "thickness": integ.sys.h,
            "density": 7800.0, "dt": integ.dt}
    path = d / "run.mcap"
    with McapRecorder(path, {}, info) as rec:
        snap = integ.snapshot(event="cadence", scalars={"friction_force_N": 0.0})
        rec.write(snap)
        for k in (1, 2):
            s = integ.snapshot(event="cadence", scalars={"friction_force_N": 0.1 * k})
            s.step, s.time = 100 * k, 1e-7 * k
            n = s.n_elements
            s.elements["x"] = s.elements["x"] + rng.normal(0, 1e-6, (n, 2))
            s.elements["v"] = rng.normal(0, 1.0, (n, 2))
            s.elements["eps_p"] = rng.random(n) * 0.1
            s.elements["seq"] = rng.random(n) * 1e9
            s.elements["fragment"] = (rng.random(n) < 0.1).astype(np.int8)
            st = s.pairs["state"].copy()
            bonded = np.flatnonzero(st == BONDED)
            st[rng.choice(bonded, 40 * k, replace=False)] = NOT_INTERACT
            s.pairs["state"] = st
            rec.write(s)
    frames = list(read_frames(path))
    assert len(frames) == 3
    return {"path": path, "frames": frames, "box": integ.sys.box, "h": integ.sys.h}


# --------------------------------------------------------------------------------------------
# extended XYZ
# --------------------------------------------------------------------------------------------
def _parse_extxyz(path: Path) -> list[dict]:
    """A plain reader of the extended XYZ format (the spec: libatoms.github.io/extxyz)."""
    lines = path.read_text().splitlines()
    out, i = [], 0
    while i < len(lines):
        n = int(lines[i])
        info = {}
        for tok in shlex.split(lines[i + 1]):
            k, v = tok.split("=", 1)
            info[k] = v
        props = info["Properties"].split(":")
        cols, c = {}, 0
        rows = [ln.split() for ln in lines[i + 2:i + 2 + n]]
        for name, typ, m in zip(props[0::3], props[1::3], props[2::3]):
            m = int(m)
            raw = [r[c:c + m] for r in rows]
            if typ == "R":
                cols[name] = np.array(raw, dtype=np.float64)
            elif typ == "I":
                cols[name] = np.array(raw, dtype=np.int64)
            else:
                cols[name] = np.array(raw, dtype=object)
            c += m
        out.append({"info": info, "cols": cols})
        i += 2 + n
    return out


def test_extxyz_reads_back(recording, tmp_path):
    out = tmp_path / "run.extxyz"
    assert cli_main(["replay", str(recording["path"]), "--export", "all", "--format", "extxyz",
                     "-o", str(out)]) == 0
    got = _parse_extxyz(out)
    frames = recording["frames"]
    assert len(got) == len(frames)
    Lx = recording["box"][0]
    for g, fr in zip(got, frames):
        info, cols = g["info"], g["cols"]
        lat = np.array(info["Lattice"].split(), float).reshape(3, 3)
        assert lat[0, 0] == pytest.approx(Lx, rel=1e-9) and lat[0, 1] == 0 and lat[0, 2] == 0
        assert lat[2, 2] == pytest.approx(recording["h"], rel=1e-9)
        assert info["pbc"] == "T F F"
        assert int(info["step"]) == fr["step"] and float(info["Time"]) == pytest.approx(fr["time"])
        assert float(info["friction_force_N"]) == pytest.approx(fr["scalars"]["friction_force_N"])
        f = fr["fields"]
        # float32 values written with 9 digits: exact after rounding back to float32
        np.testing.assert_array_equal(cols["pos"][:, 0].astype(np.float32), f["x"])
        np.testing.assert_array_equal(cols["pos"][:, 1].astype(np.float32), f["y"])
        assert not cols["pos"][:, 2].any()
        np.testing.assert_array_equal(cols["velo"][:, 0].astype(np.float32), f["vx"])
        np.testing.assert_array_equal(cols["velo"][:, 1].astype(np.float32), f["vy"])
        for k in ELEMENT_FIELDS:
            if k in ("x", "y", "vx", "vy"):
                continue
            np.testing.assert_array_equal(cols[k][:, 0].astype(np.float32), f[k], err_msg=k)
        # the lattice holds the elements along the non-periodic axis
        y0 = float(info["Origin"].split()[1])
        assert y0 <= f["y"].min() and f["y"].max() <= y0 + lat[1, 1]


def test_extxyz_with_ase(recording, tmp_path):
    ase_io = pytest.importorskip("ase.io")
    out = tmp_path / "run.extxyz"
    from mcaframe.export import export_recording
    export_recording(recording["path"], "all", "extxyz", out)
    atoms = ase_io.read(out, ":")
    assert len(atoms) == 3
    fr = recording["frames"][-1]
    np.testing.assert_array_equal(atoms[-1].positions[:, 0].astype(np.float32), fr["fields"]["x"])
    assert list(atoms[-1].pbc) == [True, False, False]
    assert atoms[-1].cell[0, 0] == pytest.approx(recording["box"][0])
    np.testing.assert_array_equal(atoms[-1].arrays["eps_p"].astype(np.float32), fr["fields"]["eps_p"])


# --------------------------------------------------------------------------------------------
# VTU
# --------------------------------------------------------------------------------------------
def _vtu_arrays(path: Path) -> dict:
    root = ET.parse(path).getroot()
    piece = root.find("UnstructuredGrid/Piece")
    out = {"n_points": int(piece.get("NumberOfPoints")), "n_cells": int(piece.get("NumberOfCells"))}
    for sect in ("Points", "Cells", "PointData", "CellData"):
        out[sect] = {}
        for da in piece.find(sect).findall("DataArray"):
            assert da.get("format") == "ascii"
            dt = np.float64 if da.get("type").startswith("Float") else np.int64
            a = np.array(da.text.split(), dtype=dt)
            nc = int(da.get("NumberOfComponents", "1"))
            out[sect][da.get("Name")] = a.reshape(-1, nc) if nc > 1 else a
    return out


def test_vtu_reads_back(recording, tmp_path):
    pvd = tmp_path / "run.pvd"
    assert cli_main(["replay", str(recording["path"]), "--export", "all", "--format", "vtu",
                     "-o", str(pvd)]) == 0
    coll = ET.parse(pvd).getroot().find("Collection")
    sets = coll.findall("DataSet")
    frames = recording["frames"]
    assert len(sets) == len(frames)
    Lx = recording["box"][0]
    for ds, fr in zip(sets, frames):
        assert float(ds.get("timestep")) == pytest.approx(fr["time"])
        v = _vtu_arrays(pvd.parent / ds.get("file"))
        f = fr["fields"]
        n = len(f["x"])
        pts = v["Points"]["Points"]
        np.testing.assert_array_equal(pts[:, 0].astype(np.float32), f["x"])
        np.testing.assert_array_equal(pts[:, 1].astype(np.float32), f["y"])
        np.testing.assert_array_equal(v["PointData"]["velocity"][:, 0].astype(np.float32), f["vx"])
        for k in ELEMENT_FIELDS:
            if k in ("x", "y"):
                continue
            np.testing.assert_array_equal(v["PointData"][k].astype(np.float32), f[k], err_msg=k)
        # cells: N vertices, then one line per bond; connectivity decoded with the offsets
        types, offs, conn = v["Cells"]["types"], v["Cells"]["offsets"], v["Cells"]["connectivity"]
        starts = np.concatenate([[0], offs[:-1]])
        assert (types[:n] == 1).all() and (types[n:] == 3).all()
        lines = [tuple(conn[a:b]) for a, b, t in zip(starts, offs, types) if t == 3]
        want = {tuple(sorted(b)) for b in np.asarray(fr["bonds"]).tolist()}
        assert len(lines) == len(want) and {tuple(sorted(b)) for b in lines} == want
        cross = v["CellData"]["crosses_period"][n:]
        lb = np.array(lines)
        dx = np.abs(f["x"][lb[:, 1]].astype(float) - f["x"][lb[:, 0]].astype(float))
        np.testing.assert_array_equal(cross == 1, dx > 0.5 * Lx)
        assert cross.any()      # the substrates span the period: some bonds cross it


def test_vtu_with_meshio(recording, tmp_path):
    meshio = pytest.importorskip("meshio")
    from mcaframe.export import export_recording
    paths = export_recording(recording["path"], "-1", "vtu", tmp_path / "run.pvd")
    m = meshio.read(paths[1])
    fr = recording["frames"][-1]
    np.testing.assert_array_equal(m.points[:, 0].astype(np.float32), fr["fields"]["x"])
    lines = m.cells_dict["line"]
    assert {tuple(sorted(b)) for b in lines.tolist()} == \
        {tuple(sorted(b)) for b in np.asarray(fr["bonds"]).tolist()}
    np.testing.assert_array_equal(m.point_data["eps_p"].astype(np.float32), fr["fields"]["eps_p"])


def test_export_frame_list_and_errors(recording, tmp_path, capsys):
    out = tmp_path / "two.extxyz"
    assert cli_main(["replay", str(recording["path"]), "--export", "0,-1", "--format", "extxyz",
                     "-o", str(out)]) == 0
    assert [int(g["info"]["step"]) for g in _parse_extxyz(out)] == [0, 200]
    assert "wrote" in capsys.readouterr().out
    assert cli_main(["replay", str(recording["path"]), "--export", "all"]) == 2
    assert "extxyz" in capsys.readouterr().err
