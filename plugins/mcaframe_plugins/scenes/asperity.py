"""Tangential contact of two trapezoid micro-asperities (seed paper, section 2 and Fig. 1a).

Geometry (every value is a ``[scene]`` key; defaults in parentheses, with the reason):

* element size d (25 um) and asperity height D (0.5 mm), from the paper;
* asperity flanks along the lattice's close-packed directions, i.e. a slope of 60 degrees: the
  paper's "regular profile with geometrical characteristics defined by the size of the discrete
  element" -- the only slope on which a hexagonal packing gives a smooth face;
* top width (0.25 mm = 10 d; not given in the paper): a tip a few elements wide, so a junction
  of several bonds forms; base width = top + 2 D / tan 60 = 0.827 mm;
* substrate thickness (0.25 mm = 12 rows incl. the 2 outer rows; the paper leaves it open): thick
  enough that the asperity root is not in the held layer, thin enough for a run of minutes;
* period (2.5 base widths): the upper asperity meets the lower one once, not its periodic image;
* initial overlap: the paper's "overlap by 2R/sqrt(3)", read as the overlap of the two tips'
  element *cells*.  The paper's own geometry is that of the hexagonal cells: its face area
  S0 = 2Rh/sqrt(3) (eq. 1) is a cell face, whose side 2R/sqrt(3) is also how far a cell reaches
  above and below its centre.  Two tip rows whose cells overlap by 2R/sqrt(3) have their centres
  2R/sqrt(3) apart vertically (``overlap = -2R/sqrt 3`` in this key's convention: the signed
  overlap of the tip-row centre lines), so the tip elements interpenetrate by 0.42 d as disks
  and meet with the contact normal 35 degrees above the sliding direction: the least
  interference of the three readings, which fits the paper's "low-angle regime of contact".
  The two other readings plough: the overlap of the disks (``-(2R - 2R/sqrt 3)``, -10.57 um at
  d = 25 um; normal at 25 degrees) and of the tip-row centre lines (``+2R/sqrt 3``: three rows
  interfere) both give high wear from the interference alone, at sigma_0 = 0 (README, "The
  paper's scene");
* loading: the outer 2 rows of the lower substrate are held still; those of the upper one move
  at v_x = V with v_y = 0 (kinematic interference), V = 10 m/s (V / c_s = 0.3 %: quasi-static;
  the paper gives no V), ramped smoothly over ``ramp_time``;
* sliding distance: one full pass -- from a start with the tip edges ``clearance`` (+ 2 d)
  apart to the same distance past each other: 2 (top width + 2 d + clearance).

Results: wear per body (fragments = bonded components attached to neither base, union-find),
transferred material, broken bonds, the regime label under the ``[analysis]`` rule (and under
every rule, ``regime_by_rule``, with the quantities the rules use, ``regime_quantities``;
:mod:`mcaframe.analysis.regime`),
friction force (tangential reaction of the driven layer), energy balance, and pictures like the
paper's Figs. 2-3 (plastic strain in grey, bond network) at the start, mid-pass and end.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from mcaframe import layout as L
from mcaframe.analysis.regime import (DEFAULTS as RULE_DEFAULTS, RULES, classify_quantities,
                                      regime_quantities, rule_floor)
from mcaframe.analysis.wear import analyze_wear
from mcaframe.errors import UserError
from mcaframe.laws import Parameter
from mcaframe.lattice import SQRT3, Rectangle, Trapezoid, cell_area, hex_points
from mcaframe.scenes import Scene

from .common import columns, save_figure, smooth_ramp_disp


# [analysis]: the wear-regime rule (docs/wear.md, "Regime label"); "rule" is a string
ANALYSIS_PARAMS = (
    Parameter("min_wear_depth", "m", "wear_depth rule: floor h_min of the worn + transferred "
              "area per unit contact width (default: min_wear_coefficient pi w_c / 8)",
              lo=0.0, lo_open=True),
    Parameter("min_wear_coefficient", "1", "wear_depth rule: floor as a single-pass wear "
              "coefficient, worn area / (pi w_c^2 / 8), the junction-sized half-disk",
              default=RULE_DEFAULTS["min_wear_coefficient"], lo=0.0, lo_open=True),
    Parameter("min_fragment_elements", "1", integer=True,
              doc="element_count rule: elements a fragment needs to be a wear particle",
              default=RULE_DEFAULTS["min_fragment_elements"], lo=1),
    Parameter("breakaway_fraction", "1", "a fragment of this fraction of the smaller asperity's "
              "area is 'breakaway' (both rules)", default=RULE_DEFAULTS["breakaway_fraction"],
              lo=0.0, hi=1.0, lo_open=True),
    Parameter("slip_broken_per_element", "1", "element_count rule: broken bonds per asperity "
              "element above which low wear is 'damaged-slipping'",
              default=RULE_DEFAULTS["slip_broken_per_element"], lo=0.0),
    Parameter("slip_crack_fraction", "1", "wear_depth rule: crack length (broken bonds x d/sqrt 3) "
              "per contact width from which low wear is 'damaged-slipping'",
              default=RULE_DEFAULTS["slip_crack_fraction"], lo=0.0),
)
ANALYSIS_RULE_DEFAULT = "wear_depth"


class AsperityContact(Scene):
    name = "asperity_contact"
    doc = __doc__
    analysis_params = ANALYSIS_PARAMS
    analysis_rules = (ANALYSIS_RULE_DEFAULT, RULES)
    params = (
        Parameter("height", "m", "asperity height D", default=0.5e-3, lo=0.0, lo_open=True),
        Parameter("top_width", "m", "width of the asperity tip", default=0.25e-3, lo=0.0, lo_open=True),
        Parameter("slope_deg", "degree", "flank slope (60 = close-packed lattice face)",
                  default=60.0, lo=20.0, hi=90.0),
        Parameter("substrate", "m", "substrate thickness below the asperity root (outer rows included)",
                  default=0.25e-3, lo=0.0, lo_open=True),
        Parameter("outer_rows", "1", integer=True, doc="rows of each substrate held by the boundary", default=2, lo=1, hi=10),
        Parameter("period_factor", "1", "period in x / asperity base width", default=2.5, lo=1.5, hi=20.0),
        Parameter("overlap", "m", "signed vertical overlap of the tip-row centre lines (default "
                  "-2R/sqrt 3: the tip cells overlap by 2R/sqrt 3; negative = a gap between the "
                  "centre lines)", lo=-1.0),
        Parameter("velocity", "m/s", "sliding velocity V of the upper outer layer", default=10.0,
                  lo=0.0, lo_open=True),
        Parameter("ramp_time", "s", "smooth velocity ramp duration", default=2e-6, lo=0.0),
        Parameter("clearance", "m", "horizontal tip clearance at start and end of the pass",
                  default=50e-6, lo=0.0),
        Parameter("sliding_distance", "m", "sliding distance (default: one full pass)", lo=0.0, lo_open=True),
        Parameter("wear_every", "1", integer=True, doc="output rows between wear analyses", default=5, lo=1),
        Parameter("scale", "1", "multiplies every length of the scene (element size, thickness, "
                  "height, widths, substrate, overlap, clearance, sliding distance) and the ramp "
                  "time: at a fixed V the run is the same one in scaled units, except for the "
                  "laws' own lengths (the Dugdale range delta): the route to L/delta at fixed "
                  "delta", default=1.0, lo=0.0, lo_open=True),
    )
    # the keys that `scale` multiplies (lengths, and the ramp time: time scales with length at
    # a fixed velocity)
    reads_analysis = True
    SCALED = ("element_size", "thickness", "height", "top_width", "substrate", "overlap",
              "clearance", "sliding_distance", "ramp_time")

    def __init__(self, recipe, material, model=None):
        super().__init__(recipe, material, model)
        s = float(self.p.get("scale") or 1.0)
        if s != 1.0:
            for k in self.SCALED:
                if self.p.get(k) is not None:
                    self.p[k] = self.p[k] * s
        self.analysis = self._read_analysis()

    def _read_analysis(self) -> dict:
        """The ``[analysis]`` keys: the regime rule and its parameters, checked like the others."""
        rc = self.recipe
        tab = rc.section("analysis")
        known = {p.name for p in ANALYSIS_PARAMS} | {"rule"}
        unknown = sorted(set(tab) - known)
        if unknown:
            raise UserError("unknown analysis key", file=rc.source, key=f"analysis.{unknown[0]}",
                            value=tab[unknown[0]], allowed=", ".join(sorted(known)))
        rule = tab.get("rule", ANALYSIS_RULE_DEFAULT)
        if not isinstance(rule, str) or rule not in RULES:
            raise UserError("value not allowed", file=rc.source, key="analysis.rule", value=rule,
                            allowed=", ".join(repr(r) for r in RULES))
        out = {"rule": rule}
        for prm in ANALYSIS_PARAMS:
            out[prm.name] = rc.quantity("analysis", prm)
        return out

    # --- geometry --------------------------------------------------------------------------
    def build(self):
        p = self.p
        d = p["element_size"]
        dy = 0.5 * SQRT3 * d
        D = p["height"]
        if D < 0.5 * dy:
            raise UserError("the asperity is lower than half a row of elements", file=self.recipe.source,
                            key="scene.height", value=self.recipe.section("scene").get("height", D),
                            allowed=f"at least d sqrt(3)/4 = {0.5 * dy:.3g} m for element_size "
                                    f"{d:.3g} m (the height is rounded to whole rows)")
        nrows_asp = max(1, int(round(D / dy)))
        D = nrows_asp * dy
        tan = math.tan(math.radians(p["slope_deg"]))
        top = p["top_width"]
        base = top + 2.0 * D / tan
        Lx = d * max(4, int(math.ceil(p["period_factor"] * base / d)))
        if Lx < base + top + 2 * p["clearance"] + 4 * d:
            Lx = d * int(math.ceil((base + top + 2 * p["clearance"] + 4 * d) / d))
        nsub = max(p["outer_rows"] + 1, int(round(p["substrate"] / dy)))
        # default: cells overlapping by 2R/sqrt3 = centre lines 2R/sqrt3 apart (docstring)
        overlap = p["overlap"] if p.get("overlap") is not None else -d / SQRT3
        # lower body: substrate rows 0..nsub-1, asperity rows nsub..nsub+nrows_asp-1
        y_root = (nsub - 1) * dy
        xc0 = 0.5 * Lx
        eps = 1e-6 * d
        sub0 = Rectangle(-eps, Lx - eps, -eps, y_root + eps)
        asp0 = Trapezoid(xc0, y_root, base, top, D)
        pts0 = hex_points(sub0 | asp0, d, (0.0, 0.0), period_x=Lx)
        y_tip0 = pts0[:, 1].max()
        # upper body: its tip-row centres lie `overlap` below those of the lower tip row
        y_tip1 = y_tip0 - overlap
        shift = top + 2 * d + p["clearance"]     # start: tips `clearance` apart (edges)
        xc1 = (xc0 - shift) % Lx
        y_root1 = y_tip1 + nrows_asp * dy
        # the upper lattice is the lower one mirrored; rows counted downwards from its top
        ytop1 = y_root1 + (nsub - 1) * dy
        sub1 = Rectangle(-eps, Lx - eps, y_root1 - eps, ytop1 + eps)
        asp1 = Trapezoid(xc1, y_root1, base, top, -D)
        # same registry of the tip row relative to the asperity axis as the lower tip row
        reg = (pts0[np.isclose(pts0[:, 1], y_tip0), 0] - xc0).min() % d
        pts1 = hex_points(sub1 | asp1, d, ((xc1 + reg) % d, y_tip1), period_x=Lx)
        g0 = np.zeros(len(pts0), np.int8)
        g0[pts0[:, 1] < (p["outer_rows"] - 0.5) * dy] = 1
        g1 = np.zeros(len(pts1), np.int8)
        g1[pts1[:, 1] > ytop1 - (p["outer_rows"] - 0.5) * dy] = 2
        sd = self.scene_data([(pts0, g0), (pts1, g1)], box=(Lx, 0.0))
        V = p["velocity"]
        held = sd.group != 0
        sd.bcmask[held] = L.BC_X | L.BC_Y | L.BC_ROT
        sd.bcv[sd.group == 2, 0] = V
        # asperity masks (elements above the lower root / below the upper root)
        asp_mask = np.zeros(sd.x.shape[0], bool)
        asp_mask[:len(pts0)] = pts0[:, 1] > y_root + 0.5 * dy
        asp_mask[len(pts0):] = pts1[:, 1] < y_root1 - 0.5 * dy
        self.asp_mask = asp_mask
        n0, n1 = int(asp_mask[:len(pts0)].sum()), int(asp_mask[len(pts0):].sum())
        if n0 == 0 or n1 == 0:
            raise UserError("the asperities hold no element above their roots",
                            file=self.recipe.source, key="scene.element_size",
                            value=self.recipe.section("scene").get("element_size", d),
                            allowed=f"an element size well below the asperity's top width "
                                    f"({top:.3g} m) and height ({D:.3g} m)")
        self.geom = {"period_m": Lx, "base_width_m": base, "top_width_m": top, "height_m": D,
                     "asperity_rows": nrows_asp, "substrate_rows": nsub, "overlap_m": overlap,
                     "tip_gap_y_m": y_tip1 - y_tip0, "start_offset_m": shift}
        dist = p.get("sliding_distance")
        if dist is None:
            dist = 2.0 * shift
        self.sliding_distance = dist
        self.ramp = p["ramp_time"]
        self.omega = cell_area(d)
        return sd

    def integrator_options(self):
        return {"ramp_time": self.ramp}

    def total_steps(self, integ):
        V = self.p["velocity"]
        t = self.sliding_distance / V + 0.5 * self.ramp
        return int(math.ceil(t / integ.dt))

    def output_every(self, integ, nsteps):
        return max(1, nsteps // 300)

    # --- observation -----------------------------------------------------------------------
    def _attach(self, integ):
        s = integ.sys
        self.bonds0 = dict(s.bonds0_by_body)
        self.asp_area = {b: float(self.asp_mask[s.EI[L.IBODY] == b].sum() * self.omega)
                         for b in (0, 1)}
        self.frames = {}
        self.nrow = 0
        self.last_wear = None
        self.mid_t = 0.5 * self.sliding_distance / self.p["velocity"] + 0.5 * self.ramp

    def wear(self, integ):
        s = integ.sys
        E = s.E
        snap = integ.snapshot()
        rep = analyze_wear(snap.elements["x"], snap.elements["body"], snap.elements["group"],
                           snap.pairs["pi"], snap.pairs["pj"], snap.pairs["state"],
                           self.omega, s.h, float(s.MAT[0, L.MRHO]),
                           initial_bonds_per_body=self.bonds0, box=s.box)
        return rep, snap

    def observe(self, integ):
        if not hasattr(self, "bonds0"):
            self._attach(integ)
        r = integ.reactions()
        row = {"step": integ.step, "time_s": integ.t,
               "sliding_m": self._sliding(integ),
               "friction_force_N": r["driven_fx"], "normal_force_N": r["driven_fy"],
               "fixed_fx_N": r["fixed_fx"], "fixed_fy_N": r["fixed_fy"],
               "broken_bonds": int(integ.acc[L.ABROKEN]),
               "eps_p_max": float(integ.sys.E[L.EEPS].max())}
        if self.nrow % int(self.p["wear_every"]) == 0 or self.last_wear is None:
            rep, snap = self.wear(integ)
            self.last_wear = (rep.worn_mass, rep.n_fragments)
            self._keep_frame(integ, snap)
        row["wear_mass_kg"], row["fragments"] = self.last_wear
        en = integ.energies()
        row.update({f"energy_{k}_J": v for k, v in en.items()})
        self.nrow += 1
        return row

    def state(self):
        return {"nrow": getattr(self, "nrow", 0), "last_wear": getattr(self, "last_wear", None)}

    def load_state(self, state, integ):
        self._attach(integ)
        self.nrow = int(state.get("nrow", 0))
        lw = state.get("last_wear")
        self.last_wear = tuple(lw) if lw else None

    def _keep_frame(self, integ, snap):
        t = integ.t
        if "start" not in self.frames:
            self.frames["start"] = snap
        if t >= self.mid_t and "mid-pass" not in self.frames:
            self.frames["mid-pass"] = snap

    def _sliding(self, integ):
        # distance travelled by the driven layer: integral of the ramped velocity
        return smooth_ramp_disp(integ.t, self.ramp, self.p["velocity"])

    # --- results ---------------------------------------------------------------------------
    def summarize(self, integ, rows):
        rep, snap = self.wear(integ)
        self.frames["end"] = snap
        an = dict(self.analysis)
        rule = an.pop("rule")
        w_c = float(self.p["top_width"])            # the contact width: the tips' width
        q = regime_quantities(rep, self.asp_area, contact_width=w_c)
        by_rule = {}
        for r in RULES:
            reg, det = classify_quantities(q, r, **an)
            by_rule[r] = {"regime": reg, "detail": det}
        regime, sub = by_rule[rule]["regime"], by_rule[rule]["detail"]
        h_min = rule_floor(q, an["min_wear_depth"], an["min_wear_coefficient"])
        notes = []
        if rule == "wear_depth" and q["element_wear_depth_m"] >= h_min:
            notes.append(f"the mesh does not resolve the wear-depth floor: one element is a wear "
                         f"depth of {q['element_wear_depth_m']:.3g} m >= h_min = {h_min:.3g} m, so "
                         "the first loose element makes high wear (the element_count rule); "
                         "use a smaller element_size or a larger floor")
        a = {k: np.array([r[k] for r in rows]) for k in ("friction_force_N", "normal_force_N", "sliding_m")}
        f = a["friction_force_N"]
        contact = np.abs(f) > 0.02 * max(np.abs(f).max(), 1e-30)
        h = integ.sys.h
        d = self.p["element_size"]
        out = {
            "regime": regime, "regime_detail": sub,
            "regime_rule": {"rule": rule, **an, "min_wear_depth_resolved_m": h_min},
            "regime_by_rule": by_rule,
            **{f"regime_{r}": by_rule[r]["regime"] for r in RULES},
            "wear_depth_m": q["wear_depth_m"],
            "junction_wear_coefficient": q["junction_wear_coefficient"],
            "regime_quantities": q,
            "wear_mass_kg": rep.worn_mass, "wear_area_m2_per_m": rep.worn_area,
            "fragments": rep.n_fragments,
            "fragment_sizes": [int(x) for x in rep.fragment_sizes],
            "broken_bonds": int(rep.broken_bonds or 0),
            "transferred_mass_kg": float(rep.transferred_mass),
            "free_debris_mass_kg": float(rep.free_debris_mass),
            "friction_force_peak_N": float(np.abs(f).max()),
            "friction_force_mean_N": float(f[contact].mean()) if contact.any() else 0.0,
            "normal_force_peak_N": float(np.abs(a["normal_force_N"]).max()),
            "sliding_distance_m": float(a["sliding_m"][-1]),
            "adhesion_stress_Pa": integ.model.param("adhesion", "stress") if integ.model.law("adhesion")
            and integ.model.law("adhesion").name == "dugdale" else None,
            "geometry": self.geom, "thickness_m": h,
            "per_body": {str(k): {kk: vv for kk, vv in v.items()} for k, v in rep.to_dict()["bodies"].items()},
            "asperity_area_m2_per_m": self.asp_area,
            "element_size_m": d,
        }
        if notes:
            out["warnings"] = notes
            out["regime_rule_note"] = " | ".join(notes)   # survives a runner that rebuilds "warnings"
        sb = self.material.get("tensile_strength")
        if out["adhesion_stress_Pa"] is not None and sb:
            out["adhesion_over_strength"] = out["adhesion_stress_Pa"] / sb
        return out

    def plot(self, rows, summary, out_dir):
        from mcaframe.plots import plot_evolution
        from mcaframe.plots import figure_api as plt   # Figure objects: the caller's backend stays
        out = []
        frames, labels = [], []
        for k in ("start", "mid-pass", "end"):
            if k in self.frames:
                s = self.frames[k]
                frames.append({"x": s.elements["x"], "radius": s.elements["radius"],
                               "eps_p": s.elements["eps_p"], "pi": s.pairs["pi"],
                               "pj": s.pairs["pj"], "state": s.pairs["state"], "box": s.box})
                labels.append(f"{k} (t = {s.time * 1e6:.1f} µs)")
        if frames:
            p = Path(out_dir) / "structure.png"
            plot_evolution(frames, p, labels)
            out.append(str(p))
        a = columns(rows)
        fig, ax = plt.subplots(2, 1, figsize=(6.5, 5), sharex=True)
        ax[0].plot(a["sliding_m"] * 1e3, a["friction_force_N"], label="tangential (friction)")
        ax[0].plot(a["sliding_m"] * 1e3, a["normal_force_N"], label="normal")
        ax[0].set_ylabel("driven-layer reaction [N]")
        ax[0].legend(fontsize=8)
        ttl = f"regime: {summary['regime']} ({summary['regime_detail']}"
        if summary.get("regime_rule"):
            ttl += f"; rule {summary['regime_rule']['rule']}"
        ttl += ")"
        if summary.get("adhesion_stress_Pa") is not None:
            ttl += f", sigma_0 = {summary['adhesion_stress_Pa'] / 1e6:.0f} MPa"
        ax[0].set_title(ttl, fontsize=9)
        ax[1].plot(a["sliding_m"] * 1e3, a["wear_mass_kg"] * 1e9, color="C3")
        ax[1].set_ylabel("worn mass [µg]")
        ax[1].set_xlabel("sliding distance [mm]")
        p = save_figure(fig, out_dir, "forces.png", 120)
        out.append(str(p))
        return out

