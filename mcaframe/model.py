"""The model: the laws a scene uses, their resolved parameters, and the composed kernel.

Parameters are plain float64 arrays handed to the kernel at run time, so changing sigma_0, mu or
K_e between runs reuses the compiled kernel (no recompilation in a sweep).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import kernel as _kernel
from .errors import UserError
from .laws import FAMILIES, QUIET_FAMILIES, Law
from .registry import laws as _laws, resolve as _resolve
from .units import to_si

_EMPTY = np.zeros(1)
KERNEL_ORDER = ("elasticity", "plasticity", "fracture", "adhesion", "friction")


@dataclass
class Model:
    laws: dict[str, Law | None]
    params: dict[str, np.ndarray] = field(default_factory=dict)
    adhesion_interbody_only: bool = False

    def law(self, family: str) -> Law | None:
        return self.laws.get(family)

    def functions(self, family: str):
        law = self.laws.get(family)
        return None if law is None else law.functions

    @property
    def mean_stress(self) -> bool:
        """The elasticity law asks for the many-body mean-stress increments (its option
        ``mean_stress``; no elasticity law: the template's many-body update)."""
        el = self.laws.get("elasticity")
        if el is None:
            return True
        # ("many_body" is the option's name before the elasticity hook, kept for old plugins)
        return bool(el.options.get("mean_stress", el.options.get("many_body", False)))

    def kernel(self, parallel: bool = False, uniform: bool = False, quiet: bool = False,
               quiet_rows: bool = False, pair32: bool = False):
        """The composed step kernel; ``quiet``: with quiet steps where the laws allow them
        (every plasticity and fracture law gives ``quiet_below``), ``quiet_rows``: and the
        all-bonded rows on them; ``pair32``: for float32 pair state, whose all-bonded rows
        compute in float32 (see :func:`mcaframe.kernel.compose`)."""
        adh = self.laws.get("adhesion")
        # (normalised, so that no two keys name the same kernel: quiet steps skip the passes of
        # plasticity, fracture and adhesion laws, and the rows need one of the first two and one
        # material and element size)
        lawful = [self.laws.get(f) is not None for f in ("plasticity", "fracture", "adhesion")]
        quiet = bool(quiet and any(lawful) and self.quiet_level() is not None)
        quiet_rows = bool(quiet and quiet_rows and uniform and any(lawful[:2]))
        return _kernel.compose(self.functions("plasticity"), self.functions("fracture"),
                               self.functions("adhesion"), self.functions("friction"),
                               elasticity=self.functions("elasticity"),
                               mean_stress=self.mean_stress, parallel=parallel,
                               adhesion_secant=bool(adh is not None and adh.options.get("secant")),
                               uniform=uniform, state_rows=self.state_layout()[2],
                               quiet=quiet, quiet_rows=quiet_rows, pair32=bool(pair32))

    def quiet_level(self) -> float | None:
        """The stress level [Pa] below which none of the scene's plasticity and fracture laws
        acts (the smallest of their ``Law.quiet_below``; inf when neither family is on), or
        None when one of them does not say (then the kernel has no quiet steps).  A runtime
        value: it follows the law parameters of the run."""
        q = math.inf
        for fam in QUIET_FAMILIES:
            law = self.laws.get(fam)
            if law is None:
                continue
            if law.quiet_below is None:
                return None
            q = min(q, float(law.quiet_below(np.asarray(self.params[fam], dtype=float))))
        return q

    def param_arrays(self):
        """The parameter arrays in the kernel's order (elasticity, plasticity, fracture,
        adhesion, friction)."""
        return tuple(self.params.get(f, _EMPTY) for f in KERNEL_ORDER)

    def state_layout(self):
        """The law state the core allocates: (element variables, pair variables, rows), the
        variables as ``(family, StateVar)`` in row order, ``rows`` as ``(family, where, first,
        end)`` for :func:`mcaframe.kernel.compose`.  Laws without state add nothing."""
        el: list = []
        pr: list = []
        rows = []
        for fam in FAMILIES:
            law = self.laws.get(fam)
            if law is None:
                continue
            for where, lst in (("element", el), ("pair", pr)):
                own = law.own_state(where)
                if own:
                    rows.append((fam, where, len(lst), len(lst) + len(own)))
                    lst.extend((fam, v) for v in own)
        return el, pr, tuple(rows)

    def adhesion_range(self) -> float:
        law = self.laws.get("adhesion")
        if law is None:
            return 0.0
        return float(law.range(self.params["adhesion"]))

    def param(self, family: str, name: str) -> float:
        law = self.laws[family]
        for k, p in enumerate(law.params):
            if p.name == name:
                return float(self.params[family][k])
        raise KeyError(name)

    def set_param(self, family: str, name: str, value: float):
        """Change a parameter in place (no recompilation)."""
        law = self.laws[family]
        for k, p in enumerate(law.params):
            if p.name == name:
                if not p.in_range(value):
                    raise UserError("parameter out of range", key=f"laws.{family}.{name}",
                                    value=value, allowed=p.allowed())
                self.params[family][k] = value
                return
        raise KeyError(name)

    def describe(self) -> dict:
        out = {}
        for fam in FAMILIES:
            law = self.laws.get(fam)
            if law is None:
                out[fam] = {"law": "none"}
                continue
            d = {"law": law.recorded_name}
            for k, p in enumerate(law.params):
                d[p.name] = float(self.params[fam][k])
            out[fam] = d
        return out


def build_model(laws_table: dict, material: dict, *, source: str = "") -> Model:
    """Resolve ``[laws.<family>]`` tables (``law = "<name>"`` + parameters) into a Model.

    Missing families default to the paper's elasticity and ``none`` for the others."""
    laws_table = dict(laws_table or {})
    unknown = set(laws_table) - set(FAMILIES) - {"adhesion_pairs"}
    if unknown:
        k = sorted(unknown)[0]
        raise UserError("unknown law family", file=source, key=f"laws.{k}", value=k,
                        allowed=", ".join(FAMILIES))
    chosen: dict[str, Law | None] = {}
    params: dict[str, np.ndarray] = {}
    for fam in FAMILIES:
        tab = laws_table.get(fam, {})
        if isinstance(tab, str):
            tab = {"law": tab}
        if not isinstance(tab, dict):
            raise UserError("a law family must be a table with a 'law' key", file=source,
                            key=f"laws.{fam}", value=tab, allowed='[laws.' + fam + '] law = "..."')
        name = tab.get("law", "many_body" if fam == "elasticity" else "none")
        if name == "none":
            if fam == "elasticity":
                raise UserError("elasticity cannot be switched off", file=source,
                                key="laws.elasticity.law", value=name,
                                allowed=", ".join(sorted(_laws(fam))))
            chosen[fam] = None
            continue
        law = _resolve(fam, name, source=source)
        chosen[fam] = law
        params[fam] = resolve_params(law, tab, material, source=source)
    inter = laws_table.get("adhesion_pairs", "all")
    if inter not in ("all", "interbody"):
        raise UserError("unknown adhesion pair selection", file=source, key="laws.adhesion_pairs",
                        value=inter, allowed="all, interbody")
    return Model(chosen, params, adhesion_interbody_only=(inter == "interbody"))


def resolve_params(law: Law, tab: dict, material: dict | None = None, *, source: str = "") -> np.ndarray:
    """The parameter array of ``law`` from a ``[laws.<family>]`` table (``law`` key and the
    parameters, values with or without units), ``[material]`` and the defaults; every value is
    checked against its range, and an unknown or missing key is one UserError."""
    fam, name = law.family, law.name
    material = material or {}
    known = {p.name for p in law.params} | {"law"}
    extra = sorted(set(tab) - known)
    if extra:
        raise UserError(f"unknown parameter for {fam} law '{name}'", file=source,
                        key=f"laws.{fam}.{extra[0]}", value=tab[extra[0]],
                        allowed=", ".join(sorted(known - {"law"})) or "no parameters")
    vals = []
    for p in law.params:
        if p.name in tab:
            raw, key = tab[p.name], f"laws.{fam}.{p.name}"
        elif p.material_key and p.material_key in material:
            raw, key = material[p.material_key], f"material.{p.material_key}"
        elif p.default is not None:
            raw, key = p.default, f"laws.{fam}.{p.name}"
        else:
            where = f"laws.{fam}.{p.name}" + (f" or material.{p.material_key}" if p.material_key else "")
            raise UserError(f"missing parameter of {fam} law '{name}'", file=source, key=where,
                            allowed=f"a value in {p.allowed()}")
        v = to_si(raw, p.unit, source=source, key=key)
        if not p.in_range(v):
            raise UserError("parameter out of range", file=source, key=key, value=raw,
                            allowed=p.allowed())
        vals.append(v)
    return np.array(vals if vals else [0.0], dtype=np.float64)
