"""What a checkpoint carries besides the integrator's state, so that a continued run is the
uninterrupted one: the load-curve rows so far and the scene's kept snapshots; and the check that
the rows beside a checkpoint are its own (:func:`resume_rows`)."""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from . import __version__
from .errors import UserError
from .snapshot import Snapshot


def frames_to_groups(scene) -> tuple[dict, list]:
    """The snapshots a scene keeps for its pictures (``scene.frames``: label -> Snapshot, e.g.
    the asperity scene's "start" and "mid-pass"), as checkpoint groups: a continued run draws
    them as the uninterrupted run does, not the resume state under both labels."""
    frames = getattr(scene, "frames", None)
    groups, meta = {}, []
    if not isinstance(frames, dict):
        return groups, meta
    for k, (label, snap) in enumerate(frames.items()):
        if not isinstance(snap, Snapshot) or label == "end":
            continue
        g = {}
        for part, d in (("e", snap.elements), ("p", snap.pairs)):
            for name, arr in d.items():
                a = np.asarray(arr)
                if a.dtype.kind in "biuf" and "/" not in name:
                    g[f"{part}.{name}"] = a.astype(np.int8) if a.dtype.kind == "b" else a
        gname = f"scene_frame_{k}"
        groups[gname] = g
        meta.append({"label": label, "group": gname, "step": int(snap.step), "time": float(snap.time),
                     "box": [float(b) for b in snap.box], "event": snap.event})
    return groups, meta


def frames_from_groups(scene, groups: dict, meta) -> None:
    if not meta or not isinstance(getattr(scene, "frames", None), dict):
        return
    for m in meta:
        g = groups.get(m.get("group"))
        if not g:
            continue
        el = {k[2:]: v for k, v in g.items() if k.startswith("e.")}
        pr = {k[2:]: v for k, v in g.items() if k.startswith("p.")}
        scene.frames[m["label"]] = Snapshot(step=int(m["step"]), time=float(m["time"]), elements=el,
                                            pairs=pr, box=tuple(m.get("box", (0.0, 0.0))),
                                            event=m.get("event", "cadence"))


def rows_from_groups(groups: dict) -> list[dict] | None:
    """The load-curve rows a checkpoint carries (None for a checkpoint written without them)."""
    g = groups.get("load_curve")
    if not g:
        return None
    cols = list(g)
    n = len(g[cols[0]])
    rows = []
    for k in range(n):
        rows.append({c: (int(g[c][k]) if g[c].dtype.kind in "iu" else float(g[c][k])) for c in cols})
    return rows


def rows_to_group(rows: list[dict]) -> dict | None:
    if not rows:
        return None
    cols = list(rows[0])
    out = {}
    for c in cols:
        vals = [r.get(c) for r in rows]
        if "/" in c or not c or any(isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating))
                                    for v in vals):
            return None        # (rows that are not plain numbers: the CSV beside it is used)
        ints = all(isinstance(v, (int, np.integer)) for v in vals)
        out[c] = np.asarray(vals, np.int64 if ints else np.float64)
    return out


def _same(a, b) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        fa, fb = float(a), float(b)
        return fa == fb or (math.isnan(fa) and math.isnan(fb))
    return a == b


def resume_rows(ck_rows, ck_meta, resume, out: Path, step: int, force: bool) -> list[dict]:
    """The load-curve rows up to the checkpoint's step, for a continued run.

    The checkpoint carries its own rows, so a run continued into any folder has the whole load
    curve.  A load curve already in ``--out`` must be the one the checkpoint belongs to (same
    rows up to its step): a checkpoint of another run is refused, since continuing it would mix
    the two runs' rows (unless ``force``)."""
    here = out / "load_curve.csv"
    csv_rows = _read_rows(here, step) if here.is_file() else []
    if ck_rows is not None:
        if csv_rows and not force:
            bad = None
            if len(csv_rows) != len(ck_rows):
                bad = f"{len(csv_rows)} rows up to step {step} there, {len(ck_rows)} in the checkpoint"
            else:
                for a, b in zip(csv_rows, ck_rows):
                    if set(a) != set(b) or not all(_same(a[k], b[k]) for k in a):
                        bad = f"the row of step {b.get('step')} differs"
                        break
            if bad:
                raise UserError(f"the checkpoint does not belong to the load curve in the output "
                                f"folder ({bad}): it is another run's", file=str(resume),
                                key="--out", value=str(out),
                                allowed="the checkpoint of the run in this folder, or a new --out "
                                        "(--force continues it here and rewrites the load curve)")
        return ck_rows
    # a checkpoint written without rows: the load curve in --out, else the one beside it
    src = here if here.is_file() else Path(resume).parent / "load_curve.csv"
    rows = _read_rows(src, step) if src.is_file() else []
    if rows and rows[-1].get("step") != step and not force:
        raise UserError(f"the checkpoint (step {step}) does not belong to the load curve "
                        f"{src} (its last row up to that step is step {rows[-1].get('step')})",
                        file=str(resume), allowed="the checkpoint of the run whose rows are beside it")
    return rows


def _read_rows(path: Path, upto_step: int) -> list[dict]:
    """Rows of an earlier load_curve.csv up to ``upto_step`` (for a resumed run)."""
    if not path.is_file():
        return []
    out = []
    with open(path, newline="", encoding="utf-8") as f:
        for r in csv.DictReader(f):
            try:
                # whole numbers (step, counts) stay integers, as the uninterrupted run wrote them
                row = {k: int(v) if v.lstrip("-").isdigit() else float(v) for k, v in r.items()}
            except (TypeError, ValueError, AttributeError):
                continue
            if row.get("step", 0) <= upto_step:
                out.append(row)
    return out


def write_run_checkpoint(path: Path, recipe, scene, integ, *, rows: list | None = None,
                         run_id: str | None = None, status: str | None = None) -> None:
    """Write the run's checkpoint; with ``rows``, the load-curve rows so far go with it (group
    ``load_curve``), so that a run continued from it into any folder has its whole load curve,
    and a resume can check that the rows beside a checkpoint are its own."""
    from .recorders.checkpoint import write_checkpoint
    groups, meta = integ.state()
    g = rows_to_group(rows) if rows else None
    if g is not None:
        groups["load_curve"] = g
    extra = {"run_id": run_id} if run_id else {}
    choice = getattr(integ, "thread_choice", None)
    if choice is not None:
        extra["threads"] = {"parallel": choice.parallel, "threads": choice.threads}
    if status:
        extra["run_status"] = status      # "running" (periodic), or how the run ended (final)
    fg, fmeta = frames_to_groups(scene)
    if fmeta:
        groups.update(fg)
        extra["scene_frames"] = fmeta
    write_checkpoint(path, groups, {"integrator": meta, "recipe": recipe.resolved(),
                                    "scene": scene.state(), "mcaframe": __version__, **extra})
