"""Recipes: TOML files that say what to simulate.

Sections::

    [scene]     type = "<scene name>" and the scene's geometry/loading keys (see `mcaframe scenes`)
    [material]  density, youngs_modulus, poisson_ratio, yield_stress, hardening_modulus,
                tensile_strength
    [laws.<family>]  law = "<plugin name>" | "none", plus that law's parameters
    [run]       dt, dt_factor, damping, drag, mean_stress_iterations, parallel, threads, plane,
                preset ("default" | "fast" | "accurate", see PRESETS), quiet_steps (true |
                false: skip the law passes on steps where no law can act; exact),
                precision ("float64" | "mixed": float32 pair state | "float32"), output_every
    [outputs]   mcap, rerun, checkpoint (paths relative to --out), every, every_time, ...
    [plugins]   files = ["my_law.py", ...]: recipe-local plugin files, relative to the recipe
                (loaded like an installed plugin; see docs/plugins.md)

Values may be SI numbers or strings with units ("25 um", "206 GPa").  ``--set a.b=value``
overrides any value by its dotted path; the value is read as TOML (``0.4``, ``"25 um"``, ``true``)
and, failing that, as a plain string.
"""
from __future__ import annotations

import copy
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from .errors import UserError
from .laws import Parameter
from .units import to_si

SECTIONS = ("scene", "material", "laws", "run", "outputs", "analysis",  # [analysis]: read by the scene
            "plugins")
PLUGIN_KEYS = ("files",)
# sections other codes have, whose keys live in [scene] here (geometry and loading are the
# scene's: each scene type documents its keys, ``mcaframe scenes``)
MOVED_TO_SCENE = ("loading", "geometry")

MATERIAL_KEYS = {
    "density": Parameter("density", "kg/m^3", "mass density rho", lo=0.0, lo_open=True),
    "youngs_modulus": Parameter("youngs_modulus", "Pa", "Young's modulus E", lo=0.0, lo_open=True),
    "poisson_ratio": Parameter("poisson_ratio", "1", "Poisson's ratio nu", lo=-1.0, hi=0.5,
                               lo_open=True, hi_open=True),
    "yield_stress": Parameter("yield_stress", "Pa", "initial yield stress sigma_y", lo=0.0, lo_open=True),
    "hardening_modulus": Parameter("hardening_modulus", "Pa", "K_e = d sigma_y / d eps_p", lo=0.0),
    "tensile_strength": Parameter("tensile_strength", "Pa", "bond strength sigma_b", lo=0.0, lo_open=True),
}
MATERIAL_REQUIRED = ("density", "youngs_modulus", "poisson_ratio")

RUN_KEYS = {
    "dt": Parameter("dt", "s", "explicit time step (default: dt_factor d / c_p)", lo=0.0, lo_open=True),
    "dt_factor": Parameter("dt_factor", "1", "time step as a fraction of d / c_p", default=0.25,
                           lo=0.0, hi=0.5, lo_open=True),
    "damping": Parameter("damping", "1", "pair dashpot, fraction of critical at the highest mode",
                         default=0.0, lo=0.0, hi=1.0),
    "drag": Parameter("drag", "1/s", "background drag rate on free elements", default=0.0, lo=0.0),
    "mean_stress_iterations": Parameter("mean_stress_iterations", "1", integer=True,
                                        doc="predictor + corrector sweeps of the mean stress",
                                        default=2, lo=1, hi=50),
    "output_every": Parameter("output_every", "1", integer=True, doc="steps between load-curve rows", default=0, lo=0),
    "threads": Parameter("threads", "1", integer=True, doc="Numba threads (0 = all cores)", default=0, lo=0),
    # limits checked before anything is allocated (runner.check_size / check_steps)
    "max_memory": Parameter("max_memory", "B", "refuse a scene whose memory estimate exceeds this "
                            "(default: the free memory)", lo=0.0, lo_open=True),
    "max_element_steps": Parameter("max_element_steps", "1", "refuse a run longer than this many "
                                   "element-steps (elements x steps; 1e12 is about 17 h at "
                                   "1.6e7 element-steps/s)", default=1e12, lo=0.0, lo_open=True),
}
# precision: the type of the element and pair state: "float64"; "mixed" (float64 elements,
# float32 pairs: the all-bonded pair rows compute in float32, PAIR32 in
# mcaframe/kernel/template/config.py); "float32" (both float32; positions then lose what a step
# moves them, README "float32")
# quiet_steps: skip the element-stress and breaking passes where no law can act (exact up to
# rounding, mcaframe/kernel/template/config.py QUIET); false runs them on every step
RUN_FLAGS = {"parallel": ("auto", True, False), "plane": ("strain", "stress"),
             "precision": ("float64", "mixed", "float32"), "preset": ("default", "fast", "accurate"),
             "quiet_steps": (True, False)}
# run.preset: named points of the speed/accuracy trade, numerical knobs only (the element size,
# the velocity and the damping change the model, see docs/wear.md, and are never set by a
# preset).  A preset fills the [run] keys the recipe does not give; a key the recipe gives wins.
# The values were chosen from the elastic tension trade table (benchmarks/bench_tradeoff.py:
# dt 0.4 d/c_p and the predictor only cost 0.68x and 0.90x, dt 0.1 d/c_p and 4 sweeps 2.27x and
# 1.19x).  sweeps/study/tradeoff.toml with benchmarks/tradeoff_scene.py measures them on the
# paper's scene (README, "Speed against accuracy").
PRESETS = {
    "default": {},
    "fast": {"dt_factor": 0.4, "mean_stress_iterations": 1},
    "accurate": {"dt_factor": 0.1, "mean_stress_iterations": 4},
}


@dataclass
class Recipe:
    data: dict
    source: str = "<recipe>"
    overrides: list[str] = field(default_factory=list)

    def __post_init__(self):
        # recipe-local plugin files: loaded before anything resolves a law name.  load_recipe
        # has made their paths absolute, so a recipe rebuilt from a checkpoint finds them
        if "plugins" in self.data:
            self.plugin_files = load_plugin_files(self.data, self.source)

    def where(self, key: str) -> str:
        """The source of the value of a dotted key: ``--set`` when an override set it (or a
        table above it), else the recipe file."""
        for ov in self.overrides or []:
            path = ov.split("=", 1)[0].strip()
            k = ".".join(x.strip() for x in path.split(".") if x.strip())
            if k and (key == k or key.startswith(k + ".")):
                return "--set"
        return self.source

    def section(self, name: str) -> dict:
        v = self.data.get(name, {})
        if not isinstance(v, dict):
            raise UserError("must be a table", file=self.source, key=name, value=v,
                            allowed=f"[{name}] with keys")
        return v

    def quantity(self, section: str, p: Parameter, *, required: bool = False):
        """Read ``[section].p.name`` in SI, check the range, apply the default."""
        tab = self.section(section)
        key = f"{section}.{p.name}"
        if p.name not in tab:
            if p.default is None:
                if required:
                    raise UserError("missing key", file=self.source, key=key,
                                    allowed=f"{p.doc}, a value in {p.allowed()}")
                return None
            return int(p.default) if p.integer else float(p.default)
        raw = tab[p.name]
        src = self.where(key)
        v = to_si(raw, p.unit, source=src, key=key)
        if not p.in_range(v):
            raise UserError("value out of range", file=src, key=key, value=raw,
                            allowed=p.allowed())
        return int(v) if p.integer else v

    def material(self) -> dict[str, float]:
        tab = self.section("material")
        unknown = sorted(set(tab) - set(MATERIAL_KEYS))
        if unknown:
            raise UserError("unknown material key", file=self.source, key=f"material.{unknown[0]}",
                            value=tab[unknown[0]], allowed=", ".join(MATERIAL_KEYS))
        out = {}
        for name, p in MATERIAL_KEYS.items():
            v = self.quantity("material", p, required=name in MATERIAL_REQUIRED)
            if v is not None:
                out[name] = v
        return out

    def run_options(self) -> dict:
        tab = self.section("run")
        unknown = sorted(set(tab) - set(RUN_KEYS) - set(RUN_FLAGS))
        if unknown:
            raise UserError("unknown run key", file=self.source, key=f"run.{unknown[0]}",
                            value=tab[unknown[0]], allowed=", ".join(list(RUN_KEYS) + list(RUN_FLAGS)))
        out = {name: self.quantity("run", p) for name, p in RUN_KEYS.items()}
        defaults = {"parallel": "auto", "plane": "strain", "precision": "float64",
                    "preset": "default", "quiet_steps": True}
        for name, allowed in RUN_FLAGS.items():
            v = tab.get(name, defaults[name])
            # (type check: 1 == True in Python, and TOML spells booleans true / false)
            if not any(type(v) is type(a) and v == a for a in allowed):
                raise UserError("value not allowed", file=self.where(f"run.{name}"),
                                key=f"run.{name}", value=v,
                                allowed=", ".join(str(a).lower() if isinstance(a, bool) else repr(a)
                                                  for a in allowed))
            out[name] = v
        for name, v in PRESETS[out["preset"]].items():
            if name not in tab:                       # the recipe's own value wins
                out[name] = v
        return out

    def given_run_key(self, name: str) -> bool:
        """Whether ``run.<name>`` is set by the recipe or by its ``run.preset``."""
        preset = self.section("run").get("preset", "default")
        return name in self.section("run") or name in PRESETS.get(preset, {})

    def resolved(self) -> dict:
        return copy.deepcopy(self.data)


def read_toml(path: str | Path, what: str = "recipe") -> dict:
    """The table of a TOML file (a recipe, a sweep file), or one UserError naming the file."""
    path = Path(path)
    src = str(path)
    if not path.is_file():
        raise UserError(f"{what} file not found", file=src, allowed=f"a path to a .toml {what}")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise UserError(f"not valid TOML: {e}", file=src) from None
    except UnicodeDecodeError:
        raise UserError("not a text (UTF-8) file", file=src) from None


def load_recipe(path: str | Path, overrides: list[str] | None = None, *,
                base: dict | None = None) -> Recipe:
    """The recipe at ``path`` with ``overrides`` applied.  ``base``: the file's table as read
    before (a sweep reads its base recipe once, so that an edit of the file during the sweep
    cannot mix two recipes into one study); the file is then not read again."""
    path = Path(path)
    src = str(path)
    data = read_toml(path, "recipe") if base is None else copy.deepcopy(base)
    for ov in overrides or []:
        apply_override(data, ov, src)
    _check_sections(data, src)
    _absolute_plugin_files(data, path)
    return Recipe(data, src, list(overrides or []))


def _plugin_files(data: dict, src: str) -> list[str]:
    """``[plugins] files`` checked: a list of strings (paths)."""
    tab = data.get("plugins", {})
    if not isinstance(tab, dict):
        raise UserError("must be a table", file=src, key="plugins", value=tab,
                        allowed='[plugins] files = ["my_law.py"]')
    unknown = sorted(set(tab) - set(PLUGIN_KEYS))
    if unknown:
        raise UserError("unknown plugins key", file=src, key=f"plugins.{unknown[0]}",
                        value=tab[unknown[0]], allowed=", ".join(PLUGIN_KEYS))
    files = tab.get("files", [])
    if isinstance(files, str):
        files = [files]
    if not isinstance(files, list) or not all(isinstance(f, str) and f for f in files):
        raise UserError("must be a list of file paths", file=src, key="plugins.files",
                        value=files, allowed='e.g. files = ["my_law.py"] (relative to the recipe)')
    return files


def _absolute_plugin_files(data: dict, path: Path) -> None:
    if "plugins" not in data:
        return
    files = _plugin_files(data, str(path))
    data["plugins"] = dict(data["plugins"])
    data["plugins"]["files"] = [str((path.parent / f).resolve()) if not Path(f).is_absolute()
                                else f for f in files]


def load_plugin_files(data: dict, src: str) -> list[str]:
    """Load the recipe's ``[plugins] files`` (relative paths against the recipe's folder)."""
    from .registry import load_files
    files = _plugin_files(data, src)
    base = Path(src).parent if Path(src).is_file() else Path.cwd()
    return load_files([f if Path(f).is_absolute() else base / f for f in files],
                      source=src, key="plugins.files")


def _check_sections(data: dict, src: str) -> None:
    for name in sorted(data):
        if name in MOVED_TO_SCENE:
            tab = data[name]
            k = next(iter(tab), None) if isinstance(tab, dict) else None
            raise UserError(f"the {name} keys belong in [scene] (each scene type has its own: "
                            "'mcaframe scenes' lists them)", file=src,
                            key=f"{name}.{k}" if k else name, value=tab.get(k) if k else None,
                            allowed=", ".join(SECTIONS))
        if name not in SECTIONS:
            raise UserError("unknown section", file=src, key=name, allowed=", ".join(SECTIONS))


# No library for --set (issue 22).  The value is parsed by tomllib (stdlib), so it is typed as in
# a recipe file (0.4, 500e6, true, "25 um", [1, 2]; text that is not TOML stays a string); what
# is left is the dotted-path walk, the loop below, with our own error messages.  The libraries
# that would do more do it differently: OmegaConf.from_dotlist types values by YAML rules (null
# and ~ give None, which a TOML recipe cannot hold) and adds PyYAML and an ANTLR runtime;
# dotty-dict, dpath and glom.assign walk a path only (the value would still come from tomllib,
# and their errors would need rewrapping into ours); tomlkit parses the same TOML as tomllib (it
# is for editing TOML files with their layout kept).  None would remove code.  benchmarks/bench_libraries.py checks the
# typing ("override").
def apply_override(data: dict, text: str, source: str = "--set") -> None:
    if "=" not in text:
        raise UserError("an override must look like section.key=value", file="--set", value=text,
                        allowed="e.g. material.poisson_ratio=0.4")
    path, raw = text.split("=", 1)
    keys = [k.strip() for k in path.strip().split(".") if k.strip()]
    if len(keys) < 2:
        raise UserError("an override needs a dotted path", file="--set", key=path, value=text,
                        allowed="section.key=value, e.g. laws.adhesion.stress=500e6")
    if keys[0] not in SECTIONS + MOVED_TO_SCENE:
        raise UserError("unknown section in override", file="--set", key=path, value=text,
                        allowed=", ".join(SECTIONS))
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    node = data
    for k in keys[:-1]:
        nxt = node.setdefault(k, {})
        if not isinstance(nxt, dict):
            raise UserError("cannot set a key inside a value", file="--set", key=path, value=text)
        node = nxt
    node[keys[-1]] = value
