"""The results store of a sweep: ``runs.csv`` and ``thresholds.csv`` (plus ``.parquet`` when
pyarrow is installed), rewritten atomically as each run completes.

One row per run: the point's varied keys (as given and in SI), the threshold key's value, the
run's folder and key (a hash of its resolved recipe), the regime, the fragments, the worn mass,
the broken bonds, the energy residual, the wall time, the status and a message.  One row per
threshold search: the point, the bracket, the status (``converged``, ``open_below``,
``open_above``, ``not_converged``, ``inverted``, ``failed``), the runs it took.

The tables are rebuilt from the rows held in memory, so a file is never half-written (temporary
file + rename); the run folders are the source of truth, and a resumed sweep rebuilds the
tables from the runs it reuses.
"""
from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

__all__ = ["ResultsStore"]

RUN_COLUMNS = ("point", "run_key", "folder", "status", "reused", "label", "regime",
               "regime_detail", "regime_wear_depth", "regime_element_count", "wear_depth_m",
               "junction_wear_coefficient", "fragments", "largest_fragment", "wear_mass_kg",
               "transferred_mass_kg", "broken_bonds", "energy_residual", "friction_force_peak_N",
               "friction_force_mean_N", "adhesion_over_strength", "elements", "steps",
               "wall_time_s", "message")
THRESHOLD_COLUMNS = ("point", "key", "unit", "status", "bound", "bracket_low", "bracket_high",
                     "threshold", "bracket_low_si", "bracket_high_si", "lo", "hi", "tol", "runs",
                     "non_monotonic", "evaluations", "error")


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple, dict)):
        return json.dumps(v)
    return str(v)


class ResultsStore:
    def __init__(self, out: Path, point_columns: list[str]):
        self.out = Path(out)
        self.point_columns = list(point_columns)
        self.runs: dict[str, dict] = {}          # run_key -> row (the latest)
        self.thresholds: dict[int, dict] = {}    # point index -> row
        try:
            import pyarrow  # noqa: F401
            self.parquet = True
        except ImportError:
            self.parquet = False

    def columns(self) -> list[str]:
        return ["point"] + self.point_columns + [c for c in RUN_COLUMNS if c != "point"]

    def add_run(self, row: dict) -> None:
        self.runs[row["run_key"]] = row
        self._write("runs", self.columns(), sorted(self.runs.values(), key=_order))

    def set_threshold(self, index: int, row: dict) -> None:
        self.thresholds[index] = row
        cols = ["point"] + self.point_columns + [c for c in THRESHOLD_COLUMNS if c != "point"]
        self._write("thresholds", cols, [self.thresholds[i] for i in sorted(self.thresholds)])

    def _write(self, name: str, cols: list[str], rows: list[dict]) -> None:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(cols)
        for r in rows:
            w.writerow([_cell(r.get(c)) for c in cols])
        _atomic_write(self.out / f"{name}.csv", buf.getvalue().encode("utf-8"))
        if self.parquet:
            import pyarrow as pa
            import pyarrow.parquet as pq
            table = pa.table({c: _column([r.get(c) for r in rows]) for c in cols})
            sink = pa.BufferOutputStream()
            pq.write_table(table, sink)
            _atomic_write(self.out / f"{name}.parquet", sink.getvalue().to_pybytes())


def _column(vals: list):
    """A column with one type: numbers stay numbers; anything mixed becomes text."""
    kinds = {type(v) for v in vals if v is not None}
    if kinds <= {int, bool} and bool not in kinds:
        return vals
    if kinds <= {int, float}:
        return [None if v is None else float(v) for v in vals]
    if kinds <= {bool}:
        return vals
    return [None if v is None else _cell(v) for v in vals]


def _order(row: dict):
    return (row.get("point", 0), row.get("threshold_value_si") or 0.0, row.get("run_key", ""))
