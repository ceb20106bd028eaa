"""Sweep files: a base recipe, the keys to vary, and an optional threshold search per point.

::

    [sweep]
    recipe = "../recipes/asperity_contact.toml"     # relative to this file
    set = ["run.parallel=false"]                   # overrides for every run (optional)

    [grid]                                         # one axis per key: the product is the grid
    "laws.friction.coefficient" = [0.0, 0.1]                       # a list
    "material.hardening_modulus" = { start = "0.412 GPa", stop = "41.2 GPa", num = 5,
                                     spacing = "log" }             # or "linear"
    "scene.clearance" = { start = "20 um", stop = "60 um", step = "20 um" }   # a range, ends in
    [[grid.zip]]                                   # keys that vary together: one axis
    "scene.element_size" = ["50 um", "25 um"]
    "scene.thickness" = ["50 um", "25 um"]
    case = ["coarse", "paper mesh"]                # optional labels of the zipped rows
    # "@default" in a list leaves that key at the recipe's value for that point

    [threshold]                                    # optional: bisect a key at every grid point
    key = "laws.adhesion.stress"
    lo = "0 MPa"
    hi = "874 MPa"
    tol = "46 MPa"
    sections = "auto"      # interior points per round: 1 = bisection, 2-3 = k-section; "auto"
    regime = "regime"      # summary field with the "low"/"high" label (optional)

    [plot]                 # optional: the figure (mcaframe.sweep.figures)

Values are SI numbers or strings with units, as in recipes.  Every mistake is a
:class:`~mcaframe.errors.UserError` naming the sweep file, the key and what is allowed.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import UserError

__all__ = ["SweepSpec", "ThresholdSpec", "load_sweep", "override_text", "to_si_number"]

TOP = ("sweep", "grid", "threshold", "plot")
SWEEP_KEYS = ("recipe", "set", "description", "runner", "max_runs_per_point")
THRESHOLD_KEYS = ("key", "lo", "hi", "tol", "sections", "regime", "max_runs")


@dataclass
class ThresholdSpec:
    key: str
    lo: float            # in `unit`
    hi: float
    tol: float
    unit: str            # "" = SI
    sections: int | str = "auto"
    regime_field: str = "regime"
    max_runs: int = 40

    def value_text(self, v: float) -> str:
        return override_text(v, self.unit)


@dataclass
class SweepSpec:
    source: str
    recipe: Path
    fixed: list[str]
    axes: list[list[dict]]            # each axis: a list of {key: (override text, SI number)}
    threshold: ThresholdSpec | None = None
    plot: dict = field(default_factory=dict)
    runner: str = "mcaframe.sweep.worker:run_point"
    description: str = ""

    def points(self) -> list[dict]:
        """The grid: one dict {key: (override text, SI value)} per point, in file order."""
        if not self.axes:
            return [{}]
        out = []
        for combo in itertools.product(*self.axes):
            p = {}
            for part in combo:
                p.update(part)
            out.append(p)
        return out

    @property
    def varied_keys(self) -> list[str]:
        keys = []
        for ax in self.axes:
            for k in ax[0]:
                keys.append(k)
        return keys


def _quantity(raw, where: str, key: str):
    """(magnitude, unit) of a number or a string with units."""
    from ..units import _ureg
    if isinstance(raw, bool) or not isinstance(raw, (int, float, str)):
        raise UserError("must be a number or a string with units", file=where, key=key, value=raw,
                        allowed="e.g. 0.1, 460e6 or '460 MPa'")
    if isinstance(raw, (int, float)):
        return float(raw), ""
    try:
        q = _ureg().Quantity(raw.strip())
    except Exception:
        raise UserError("cannot read this quantity", file=where, key=key, value=raw,
                        allowed="a number or a string with units, e.g. '92 MPa'") from None
    if isinstance(q, (int, float)):
        return float(q), ""
    return float(q.magnitude), format(q.units, "~")


class _PlainStart(Exception):
    pass


def _in_unit(mag: float, unit: str, target: str, where: str, key: str, raw) -> float:
    from ..units import _ureg
    if unit == target:
        return mag
    u = _ureg()
    try:
        if not unit:
            return mag / float(u.Quantity(1.0, target).to_base_units().magnitude)
        q = u.Quantity(mag, unit)
        if not target and not q.dimensionless:
            raise _PlainStart()
        return float(q.to(target).magnitude) if target else float(q.to_base_units().magnitude)
    except _PlainStart:
        # the values go to the recipe as plain numbers, so the unit's dimension would never be
        # checked against the key's (step = "1 m" on a Poisson ratio)
        raise UserError("a range whose start is a plain number takes plain numbers for stop "
                        "and step", file=where, key=key, value=raw,
                        allowed="a plain number, or a unit on start as well "
                                "(start = \"20 um\", step = \"5 um\")") from None
    except Exception:
        raise UserError(f"the unit does not match the other values of this key "
                        f"(needs {target or 'SI'})", file=where, key=key, value=raw,
                        allowed=f"a quantity convertible to {target or 'SI'}") from None


def to_si_number(text_or_num) -> float | None:
    """SI magnitude of a number or a quantity string; None for other values (flags)."""
    from ..units import _ureg
    if isinstance(text_or_num, bool):
        return None
    if isinstance(text_or_num, (int, float)):
        return float(text_or_num)
    try:
        q = _ureg().Quantity(str(text_or_num).strip())
    except Exception:
        return None
    if isinstance(q, (int, float)):
        return float(q)
    try:
        return float(q.to_base_units().magnitude)
    except Exception:
        return None


def override_text(v, unit: str = "") -> str:
    """The TOML text of an override value (``--set key=<this>``)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if unit:
        return f'"{float(v)!r} {unit}"'
    return repr(float(v)) if isinstance(v, float) else repr(v)


DEFAULT = "@default"      # in a list: leave this key at the recipe's value for that point


def _values(raw, where: str, key: str) -> list:
    """The values of one grid key as (override text, SI number or None); the override text is
    None for ``"@default"`` (the key is not set at that point)."""
    if isinstance(raw, list):
        if not raw:
            raise UserError("an empty list of values", file=where, key=f"grid.{key}", value=raw,
                            allowed="one or more values")
        out = []
        for v in raw:
            if isinstance(v, (dict, list)):
                raise UserError("a list of plain values is expected", file=where,
                                key=f"grid.{key}", value=v, allowed="numbers, strings, booleans")
            out.append((None, None) if v == DEFAULT else (override_text(v), to_si_number(v)))
        return out
    if isinstance(raw, dict):
        allowed = {"start", "stop", "num", "step", "spacing"}
        bad = sorted(set(raw) - allowed)
        if bad:
            raise UserError("unknown range key", file=where, key=f"grid.{key}.{bad[0]}",
                            allowed=", ".join(sorted(allowed)))
        for need in ("start", "stop"):
            if need not in raw:
                raise UserError("missing range key", file=where, key=f"grid.{key}.{need}",
                                allowed="start, stop and one of num, step")
        a, unit = _quantity(raw["start"], where, f"grid.{key}.start")
        bm, bu = _quantity(raw["stop"], where, f"grid.{key}.stop")
        b = _in_unit(bm, bu, unit, where, f"grid.{key}.stop", raw["stop"])
        spacing = raw.get("spacing", "linear")
        if spacing not in ("linear", "log"):
            raise UserError("unknown spacing", file=where, key=f"grid.{key}.spacing",
                            value=spacing, allowed="'linear', 'log'")
        if ("num" in raw) == ("step" in raw):
            raise UserError("give exactly one of num and step", file=where, key=f"grid.{key}",
                            value=raw, allowed="{start, stop, num} or {start, stop, step}")
        if "num" in raw:
            n = raw["num"]
            if isinstance(n, bool) or not isinstance(n, int) or n < 1:
                raise UserError("must be a whole number >= 1", file=where,
                                key=f"grid.{key}.num", value=n, allowed="an integer >= 1")
            if n > 100000:                # (before making them: 1e8 values took minutes)
                raise UserError("the range has too many values", file=where,
                                key=f"grid.{key}.num", value=n, allowed="at most 100000")
            if spacing == "log":
                if not (a > 0 and b > 0):
                    raise UserError("a log range needs positive ends", file=where,
                                    key=f"grid.{key}", value=raw, allowed="start > 0, stop > 0")
                vals = [a * (b / a) ** (i / (n - 1)) if n > 1 else a for i in range(n)]
            else:
                vals = [a + (b - a) * i / (n - 1) if n > 1 else a for i in range(n)]
        else:
            if spacing == "log":
                raise UserError("a log range takes num, not step", file=where,
                                key=f"grid.{key}.step", allowed="num")
            sm, su = _quantity(raw["step"], where, f"grid.{key}.step")
            s = _in_unit(sm, su, unit, where, f"grid.{key}.step", raw["step"])
            if not s > 0 or not b >= a:
                raise UserError("a range needs step > 0 and stop >= start", file=where,
                                key=f"grid.{key}", value=raw, allowed="step > 0, stop >= start")
            n = int(math.floor((b - a) / s * (1 + 1e-12))) + 1
            if n > 100000:
                raise UserError("the range has too many values", file=where, key=f"grid.{key}",
                                value=n, allowed="at most 100000")
            vals = [a + i * s for i in range(n)]
        # 6 significant digits: the labels and the folders read 0.732651 GPa, not
        # 0.7326511169360361 GPa, and a linear range has no 0.30000000000000004
        vals = [float(f"{v:.6g}") for v in vals]
        return [(override_text(v, unit), to_si_number(f"{v!r} {unit}" if unit else v))
                for v in vals]
    if isinstance(raw, (int, float, str, bool)):
        return [(override_text(raw), to_si_number(raw))]
    raise UserError("cannot read these values", file=where, key=f"grid.{key}", value=raw,
                    allowed="a list, a range table {start, stop, num|step, spacing}, or a value")


def _check_key(key: str, where: str, section: str):
    from ..recipe import SECTIONS
    parts = key.split(".")
    if len(parts) < 2 or parts[0] not in SECTIONS or not all(parts):
        raise UserError("a recipe key is a dotted path", file=where, key=f"{section}.{key}",
                        allowed=f"section.key with a section in {', '.join(SECTIONS)}, e.g. "
                                "laws.adhesion.stress")


def _only(tab: dict, known, src: str, prefix: str, what: str) -> None:
    bad = sorted(set(tab) - set(known))
    if bad:
        raise UserError(f"unknown {what}", file=src, key=f"{prefix}{bad[0]}",
                        allowed=", ".join(known))


def load_sweep(path: str | Path, extra_set: list[str] | None = None) -> SweepSpec:
    from ..recipe import read_toml
    path = Path(path)
    src = str(path)
    data = read_toml(path, "sweep")
    _only(data, TOP, src, "", "section")
    sw = data.get("sweep")
    if not isinstance(sw, dict) or "recipe" not in sw:
        raise UserError("missing key", file=src, key="sweep.recipe",
                        allowed="the base recipe, a path relative to the sweep file")
    _only(sw, SWEEP_KEYS, src, "sweep.", "sweep key")
    if not isinstance(sw["recipe"], str):
        raise UserError("must be a path", file=src, key="sweep.recipe", value=sw["recipe"],
                        allowed="a path relative to the sweep file")
    recipe = (path.parent / sw["recipe"]).resolve()
    if not recipe.is_file():
        raise UserError("the base recipe is not there", file=src, key="sweep.recipe",
                        value=sw["recipe"], allowed=f"an existing recipe file (looked for {recipe})")
    fixed = sw.get("set", [])
    if isinstance(fixed, dict):
        fixed = [f"{k}={override_text(v)}" for k, v in fixed.items()]
    if not isinstance(fixed, list) or not all(isinstance(s, str) and "=" in s for s in fixed):
        raise UserError("must be a list of 'key=value' strings or a table", file=src,
                        key="sweep.set", value=sw.get("set"),
                        allowed="e.g. [\"run.parallel=false\"] or {\"run.parallel\" = false}")
    fixed = list(fixed) + list(extra_set or [])
    axes: list[list[dict]] = []
    grid = data.get("grid", {})
    if not isinstance(grid, dict):
        raise UserError("must be a table", file=src, key="grid", allowed="[grid] with keys")
    for key, raw in grid.items():
        if key == "zip":
            groups = raw if isinstance(raw, list) else [raw]
            for gi, g in enumerate(groups):
                if not isinstance(g, dict) or not g:
                    raise UserError("a zip group is a table of keys with lists of equal length",
                                    file=src, key=f"grid.zip[{gi}]", value=g)
                cols = {}
                for k, v in g.items():
                    if k == "case":           # a label column of the zipped rows, not a key
                        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
                            raise UserError("case labels are a list of strings", file=src,
                                            key="grid.zip.case", value=v)
                        cols[k] = [(override_text(x), None) for x in v]
                        continue
                    _check_key(k, src, "grid.zip")
                    if not isinstance(v, list):
                        raise UserError("a zipped key takes a list", file=src,
                                        key=f"grid.zip.{k}", value=v, allowed="a list of values")
                    cols[k] = _values(v, src, k)
                lens = {len(c) for c in cols.values()}
                if len(lens) != 1:
                    raise UserError("zipped lists must have equal lengths", file=src,
                                    key=f"grid.zip[{gi}]",
                                    value={k: len(c) for k, c in cols.items()},
                                    allowed="lists of the same length")
                n = lens.pop()
                axes.append([{k: cols[k][i] for k in cols} for i in range(n)])
            continue
        _check_key(key, src, "grid")
        axes.append([{key: v} for v in _values(raw, src, key)])
    seen = set()
    for ax in axes:
        for k in ax[0]:
            if k in seen:
                raise UserError("a key is varied twice", file=src, key=f"grid.{k}",
                                allowed="each key in one axis only")
            seen.add(k)
    th = None
    if "threshold" in data:
        th = _threshold(data["threshold"], src)
        if th.key in seen:
            raise UserError("the threshold key is also a grid key", file=src,
                            key=f"threshold.key", value=th.key,
                            allowed="a key not in [grid]")
    n_points = 1
    for ax in axes:
        n_points *= len(ax)
    if n_points > 100000:
        raise UserError("the grid has too many points", file=src, key="grid", value=n_points,
                        allowed="at most 100000")
    plot = data.get("plot", {})
    if not isinstance(plot, dict):
        raise UserError("must be a table", file=src, key="plot", allowed="[plot] with keys")
    runner = sw.get("runner", "mcaframe.sweep.worker:run_point")
    if not isinstance(runner, str) or ":" not in runner:
        raise UserError("must be 'module:function'", file=src, key="sweep.runner", value=runner,
                        allowed="an importable 'module:function'")
    spec = SweepSpec(source=src, recipe=recipe, fixed=fixed, axes=axes, threshold=th,
                     plot=plot, runner=runner, description=str(sw.get("description", "")))
    _check_values(spec)
    return spec


def _check_values(spec: SweepSpec) -> None:
    """Every grid value (and the threshold's ends), each set alone on the base recipe, read and
    range-checked as a run would check it, before any run starts: a value out of range is a
    mistake in the sweep file (exit 2, naming it), not a failed run after the others have run.
    (The scenes are not built: only the recipe, the laws and the scene keys are read.)"""
    from ..recipe import load_recipe
    from ..model import build_model
    from ..registry import scenes

    def check(overrides: list[str], key: str, shown):
        try:
            r = load_recipe(spec.recipe, list(spec.fixed) + overrides)
            material = r.material()
            r.run_options()
            model = build_model(r.section("laws"), material, source=r.source)
            stype = r.section("scene").get("type")
            cls = scenes().get(stype) if isinstance(stype, str) else None
            if cls is not None:
                cls(r, material, model)
        except UserError as e:
            if e.key and e.key != key:
                return                    # another key's mistake: the run reports it
            text = str(e)
            mark = f"key '{e.key}': "
            why = text[text.index(mark) + len(mark):] if mark in text else text
            raise UserError(f"a value the runs would refuse ({shown}): {why}", file=spec.source,
                            key=f"grid.{key}" if key != (th.key if th else None) else
                            f"threshold.{key}") from None

    th = spec.threshold
    for ax in spec.axes:
        for entry in ax:
            for k, (txt, _si) in entry.items():
                if txt is not None and k != "case":
                    check([f"{k}={txt}"], k, txt.strip('"'))
    if th is not None:
        for v in (th.lo, th.hi):
            check([f"{th.key}={th.value_text(v)}"], th.key, th.value_text(v).strip('"'))


def _threshold(t, src: str) -> ThresholdSpec:
    if not isinstance(t, dict):
        raise UserError("must be a table", file=src, key="threshold",
                        allowed="[threshold] with key, lo, hi, tol")
    _only(t, THRESHOLD_KEYS, src, "threshold.", "threshold key")
    for need in ("key", "lo", "hi", "tol"):
        if need not in t:
            raise UserError("missing key", file=src, key=f"threshold.{need}",
                            allowed="key, lo, hi and tol")
    if not isinstance(t["key"], str):
        raise UserError("must be a dotted recipe key", file=src, key="threshold.key",
                        value=t["key"], allowed="e.g. laws.adhesion.stress")
    _check_key(t["key"], src, "threshold")
    lo, u = _quantity(t["lo"], src, "threshold.lo")
    hm, hu = _quantity(t["hi"], src, "threshold.hi")
    hi = _in_unit(hm, hu, u, src, "threshold.hi", t["hi"])
    tm, tu = _quantity(t["tol"], src, "threshold.tol")
    tol = _in_unit(tm, tu, u, src, "threshold.tol", t["tol"])
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise UserError("the bracket must satisfy lo < hi", file=src, key="threshold.hi",
                        value=t["hi"], allowed=f"a value above lo = {t['lo']!r}")
    if not tol > 0:
        raise UserError("the tolerance must be positive", file=src, key="threshold.tol",
                        value=t["tol"], allowed="> 0")
    sec = t.get("sections", "auto")
    if sec != "auto" and (isinstance(sec, bool) or not isinstance(sec, int) or not 1 <= sec <= 8):
        raise UserError("interior points per round", file=src, key="threshold.sections",
                        value=sec, allowed="'auto' or an integer 1-8 (1 = bisection)")
    reg = t.get("regime", "regime")
    if not isinstance(reg, str) or not reg:
        raise UserError("must be a summary field name", file=src, key="threshold.regime",
                        value=reg, allowed="e.g. 'regime'")
    mr = t.get("max_runs", 40)
    if isinstance(mr, bool) or not isinstance(mr, int) or mr < 2:
        raise UserError("must be a whole number >= 2", file=src, key="threshold.max_runs",
                        value=mr, allowed="an integer >= 2")
    return ThresholdSpec(key=t["key"], lo=lo, hi=hi, tol=tol, unit=u, sections=sec,
                         regime_field=reg, max_runs=mr)
