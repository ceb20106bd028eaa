"""Uniaxial tension of a free-sided plane-strain (or plane-stress) specimen.

Geometry: ``rows`` close-packed rows of ``columns`` elements, loaded along the rows (x), so the
free faces are the close-packed top and bottom rows (a smooth face; a zigzag side would add a
rough surface layer).  The ``grip_columns`` outermost elements of every row at each end are the
grips.  Left grip: v_x = 0, y free (a roller, so the grips contract with the specimen and the
stress is uniaxial).  Right grip: v_x = strain_rate * L0 (smooth ramp), y free.  The tables and
results name the loading axis "axial" (yy in the keys, for the diagram) and the transverse one
"lateral".

Measured from the simulated specimen:

* axial strain = change of the distance between the inner grip columns / its initial value;
* lateral strain = change of the distance between the mean y of the top and bottom rows over the
  middle half of the length / its initial value;
* axial stress = reaction of the driven grip / A, with A = (rows - 1/3) (sqrt(3)/2) d h the
  load-bearing cross-section of the lattice.  Derivation: a cut across the rows crosses one
  in-row bond per row and one inter-row bond per gap between rows; in a homogeneous uniaxial
  state an in-row bond carries S sigma and an inter-row bond S sigma / 2 along the axis, so the
  force is S sigma (rows + (rows - 1)/2) = sigma (rows - 1/3) (sqrt 3 / 2) d h.  (The tiling
  area rows (sqrt 3 / 2) d h would read E low by 1/(3 rows).)

Plane strain gives the apparent constants E' = E / (1 - nu^2), nu' = nu / (1 - nu); the summary
reports E and nu recovered from them (nu = nu' / (1 + nu'), E = E' (1 - nu^2)).

With plasticity the loading diagram is the specimen's von Mises stress
sqrt(sigma^2 - sigma sigma_zz + sigma_zz^2) (lateral stress 0; sigma_zz the mean over the gauge)
against its strain, which is what a uniaxial diagram (seed Fig. 1b) is for an isotropic material.
Plane-strain tension with little hardening necks almost at once (Considere: d sigma / d eps <
sigma), and the neck is not in uniaxial stress, so hardening and strength are measured in the
*neck section* (the middle ``section_fraction`` of the length): the von Mises stress of its mean
element stress tensor against its plastic strain measured from its own kinematics -- the Hencky
strain of a least-squares deformation gradient of the element positions, minus the elastic
strain of the mean stress (see :func:`section_plastic_strain`).  The elements' own eps_p is not
used: the test checks that the plastic flow the return map produces is the one the lattice
actually undergoes.
"""
from __future__ import annotations

import math

import numpy as np

from mcaframe.errors import UserError
from mcaframe.laws import Parameter
from mcaframe.lattice import Rectangle, SQRT3
from mcaframe import layout as L
from mcaframe.scenes import Scene

from .common import columns, linear_fit, r_squared, save_figure, slope_stderr  # noqa: F401


class Tension(Scene):
    name = "tension"
    doc = __doc__
    stops_early = "when the specimen separates"
    params = (
        Parameter("columns", "1", integer=True, doc="elements per row (grips included; the loading axis)", default=48,
                  lo=8, hi=4000),
        Parameter("rows", "1", integer=True, doc="number of rows (the width)", default=24, lo=3, hi=2000),
        Parameter("grip_columns", "1", integer=True, doc="elements of each row held by each grip", default=2, lo=1, hi=20),
        Parameter("strain", "1", "final axial strain", default=0.002, lo=0.0, hi=1.0, lo_open=True),
        Parameter("strain_rate", "1/s", "axial strain rate after the ramp", default=500.0,
                  lo=0.0, lo_open=True),
        Parameter("plastic_strain_rate", "1/s", "strain rate once the elastic fit range is passed "
                  "(default: strain_rate); raised smoothly, 10 % per output row", lo=0.0, lo_open=True),
        Parameter("ramp_transits", "1", "velocity ramp duration in P-wave transit times of the specimen",
                  default=5.0, lo=0.0),
        Parameter("section_fraction", "1", "length fraction of the neck section", default=0.25,
                  lo=0.05, hi=1.0),
        Parameter("hardening_fit_max", "1", "largest section plastic strain in the hardening fit",
                  default=0.05, lo=0.0, lo_open=True),
        Parameter("fit_max_strain", "1", "largest strain used for the elastic fit (default: all, or "
                  "0.8 of the yield strain with plasticity)", lo=0.0, lo_open=True),
    )

    def __init__(self, recipe, material, model=None):
        super().__init__(recipe, material, model)
        tab = recipe.section("analysis")
        if tab:
            k = sorted(tab)[0]
            raise UserError("the tension scene has no [analysis] keys", file=recipe.source,
                            key=f"analysis.{k}", value=tab[k],
                            allowed="no [analysis] section (its keys belong to the asperity_contact scene)")
        self._check_strength_above_yield()

    def _check_strength_above_yield(self):
        """Refuse sigma_b < sigma_y up front: the bonds would break before the material yields,
        and no yield stress, hardening or strength could be read from the diagram."""
        m = self.model
        if m is None or m.law("plasticity") is None or m.law("fracture") is None:
            return
        try:
            sy = m.param("plasticity", "yield_stress")
            sb = m.param("fracture", "tensile_strength")
        except KeyError:
            return
        if sb < sy:
            frac = self.recipe.section("laws").get("fracture", {})
            if isinstance(frac, dict) and "tensile_strength" in frac:
                key, raw = "laws.fracture.tensile_strength", frac["tensile_strength"]
            else:
                key = "material.tensile_strength"
                raw = self.recipe.section("material").get("tensile_strength", sb)
            raise UserError("the tensile strength is below the yield stress", file=self.recipe.source,
                            key=key, value=raw,
                            allowed=f"a value >= the yield stress sigma_y = {sy:.6g} Pa (the bonds "
                                    "would break before the material yields; for an elastic-brittle "
                                    "specimen set laws.plasticity.law = \"none\")")

    def build(self):
        d = self.p["element_size"]
        nc, nr = int(self.p["columns"]), int(self.p["rows"])
        dy = 0.5 * SQRT3 * d
        pts = self._points(nc, nr, d)
        row = np.rint(pts[:, 1] / dy).astype(int)
        col = np.rint((pts[:, 0] - 0.5 * d * (row % 2)) / d).astype(int)
        g = int(self.p["grip_columns"])
        group = np.zeros(len(pts), np.int8)
        group[col < g] = 1
        group[col >= nc - g] = 2
        sd = self.scene_data([(pts, group)], info={"row": row, "col": col})
        L0 = (nc - 1 - 2 * (g - 1)) * d
        v = self.p["strain_rate"] * L0
        sd.bcmask[group == 1] = L.BC_X
        sd.bcmask[group == 2] = L.BC_X
        sd.bcv[group == 2, 0] = v
        self.L0 = L0
        self.width = (nr - 1.0 / 3.0) * dy
        self.nc, self.nr, self.g = nc, nr, g
        return sd

    @staticmethod
    def _points(nc, nr, d):
        dy = 0.5 * SQRT3 * d
        out = []
        for r in range(nr):
            x0 = 0.5 * d * (r % 2)
            for c in range(nc):
                out.append((x0 + c * d, r * dy))
        return np.array(out)

    def integrator_options(self):
        m = self.mat()
        transit = (self.nc * self.p["element_size"]) / m.p_wave_speed()
        self.ramp = self.p["ramp_transits"] * transit
        return {"ramp_time": self.ramp}

    def _fit_cap(self):
        cap = self.p.get("fit_max_strain")
        if cap is None and self.model is not None and self.model.law("plasticity") is not None \
                and self.material.get("yield_stress"):
            cap = 0.8 * self.material["yield_stress"] / self.material["youngs_modulus"]
        return cap

    def total_steps(self, integ):
        # displacement with the ramp: v (t - tr/2) for t > tr; with a faster plastic rate the
        # run ends when the strain is reached (see update_loading), this is the upper bound
        t = self.p["strain"] / self.p["strain_rate"] + 0.5 * self.ramp
        return int(math.ceil(t / integ.dt))

    def output_every(self, integ, nsteps):
        # a row every 2e-5 of strain at the elastic rate (>= 100 rows in the elastic range)
        return max(1, int(2e-5 / self.p["strain_rate"] / integ.dt))

    def state(self):
        return {k: getattr(self, k) for k in ("last_strain", "last_stress", "max_stress")
                if hasattr(self, k)}

    def load_state(self, state, integ):
        for k, v in state.items():
            setattr(self, k, float(v))

    def update_loading(self, integ):
        r2 = self.p.get("plastic_strain_rate")
        if not hasattr(self, "last_strain"):
            return
        cap = self._fit_cap()
        if cap is None:               # no plastic range: the whole run is the elastic fit
            cap = self.p["strain"]
        if r2 and self.last_strain > 1.2 * cap:
            E = integ.sys.E
            drv = E[L.EBCVX] != 0.0
            v2 = r2 * self.L0
            v = E[L.EBCVX, drv]
            E[L.EBCVX, drv] = np.where(v < v2, np.minimum(v * 1.1, v2), np.maximum(v / 1.1, v2))
        if self.last_strain >= self.p["strain"]:
            integ.request_stop = True
        # separated: the grip force has dropped to nothing after bonds broke
        if integ.acc[L.ABROKEN] > 0 and abs(self.last_stress) < 0.02 * self.max_stress:
            integ.request_stop = True

    def attach(self, integ):
        E = integ.sys.E
        row, col = integ.sys.scene.info["row"], integ.sys.scene.info["col"]
        g = self.g
        self.bot = np.where(col == g - 1)[0]           # inner column of the fixed grip
        self.top = np.where(col == self.nc - g)[0]     # inner column of the driven grip
        mid = (col >= self.nc // 4) & (col < self.nc - self.nc // 4)
        self.left = np.where(mid & (row == 0))[0]
        self.right = np.where(mid & (row == self.nr - 1))[0]
        self.gauge = np.where(mid)[0]
        f = self.p["section_fraction"]
        lo_c, hi_c = self.nc * (0.5 - 0.5 * f), self.nc * (0.5 + 0.5 * f)
        self.section = np.where((col >= lo_c) & (col < hi_c))[0]
        self.sec_top = np.where((col >= lo_c) & (col < hi_c) & (row == self.nr - 1))[0]
        self.sec_bot = np.where((col >= lo_c) & (col < hi_c) & (row == 0))[0]
        X = integ.sys.scene.x          # initial positions (also right after a resume)
        X0 = X[self.section]
        self.sec_X0 = X0 - X0.mean(axis=0)
        self.len0 = X[self.top, 0].mean() - X[self.bot, 0].mean()
        self.wid0 = X[self.right, 1].mean() - X[self.left, 1].mean()

    def observe(self, integ):
        if not hasattr(self, "bot"):
            self.attach(integ)
        E = integ.sys.E
        ln = E[L.EX, self.top].mean() - E[L.EX, self.bot].mean()
        wd = E[L.EY, self.right].mean() - E[L.EY, self.left].mean()
        r = integ.reactions()
        h = integ.sys.h
        syy = r["driven_fx"] / (self.width * h)
        szz = float(E[L.ESZZ, self.gauge].mean())
        seq = math.sqrt(max(syy * syy - syy * szz + szz * szz, 0.0))
        X = np.stack([E[L.EX, self.section], E[L.EY, self.section]], axis=1)
        Fg, *_ = np.linalg.lstsq(self.sec_X0, X - X.mean(axis=0), rcond=None)
        e_ax, e_lat = Fg[0, 0] - 1.0, Fg[1, 1] - 1.0
        s_true = r["driven_fx"] / (self.width * (1.0 + e_lat) * h)
        sec = self.section
        sig = np.array([[E[L.ESXX, sec].mean(), E[L.ESXY, sec].mean(), 0.0],
                        [E[L.ESXY, sec].mean(), E[L.ESYY, sec].mean(), 0.0],
                        [0.0, 0.0, E[L.ESZZ, sec].mean()]])
        dev = sig - np.trace(sig) / 3.0 * np.eye(3)
        seq_true = math.sqrt(1.5 * (dev * dev).sum())
        ep_sec = section_plastic_strain(Fg.T, sig, self.mat())
        en = integ.energies()
        self.last_strain = ln / self.len0 - 1.0
        self.last_stress = syy
        self.max_stress = max(getattr(self, "max_stress", 0.0), abs(syy))
        row = {
            "step": integ.step, "time_s": integ.t,
            "strain_yy": ln / self.len0 - 1.0, "strain_xx": wd / self.wid0 - 1.0,
            "grip_velocity_m_s": float(np.abs(E[L.EVX, self.top]).mean()),
            "stress_yy_Pa": syy, "stress_yy_fixed_Pa": -r["fixed_fx"] / (self.width * h),
            "sigma_zz_Pa": szz, "von_mises_Pa": seq,
            "section_strain_ax": e_ax, "section_strain_lat": e_lat,
            "section_true_stress_Pa": s_true, "section_von_mises_Pa": seq_true,
            "section_plastic_strain": ep_sec,
            "eps_p_mean": float(E[L.EEPS, self.gauge].mean()),
            "eps_p_max": float(E[L.EEPS].max()),
            "broken_bonds": int(integ.acc[L.ABROKEN]),
        }
        row.update({f"energy_{k}_J": v for k, v in en.items()})
        return row

    def summarize(self, integ, rows):
        a = columns(rows)
        t = a["time_s"]
        sel = t > 1.5 * self.ramp
        cap = self._fit_cap()
        plast = integ.model.law("plasticity") is not None
        if cap is not None:
            sel &= a["strain_yy"] <= cap
        if sel.sum() < 3:
            sel = t > self.ramp
        out = {}
        warn: list[str] = []
        ex, sy_, lat = a["strain_yy"][sel], a["stress_yy_Pa"][sel], -a["strain_xx"][sel]
        Ea, ia = linear_fit(ex, sy_)
        nua, ib = linear_fit(ex, lat)
        if integ.sys.plane == "strain":
            nu = nua / (1.0 + nua)
            E = Ea * (1.0 - nu * nu)
        else:
            nu, E = nua, Ea
        E_in, nu_in = self.material["youngs_modulus"], self.material["poisson_ratio"]
        fit = {"youngs_modulus_Pa": E, "poisson_ratio": nu,
               "apparent_modulus_Pa": Ea, "apparent_poisson_ratio": nua,
               "r2_stress": r_squared(ex, sy_, Ea, ia), "r2_lateral": r_squared(ex, lat, nua, ib),
               "lateral_slope_stderr": slope_stderr(ex, lat, nua, ib),
               "strain_range": [float(ex.min()), float(ex.max())] if ex.size else [0.0, 0.0],
               "time_range_s": [float(t[sel].min()), float(t[sel].max())] if ex.size else [0.0, 0.0],
               "points": int(sel.sum())}
        problems = elastic_fit_problems(fit, plane=integ.sys.plane)
        fit["ok"] = not problems
        out["elastic_fit"] = fit
        out.update({"youngs_modulus_input_Pa": E_in, "poisson_ratio_input": nu_in,
                    "fit_points": int(sel.sum())})
        if problems:
            # not presented as a result: the plain keys are None, the numbers stay in elastic_fit
            out.update({"youngs_modulus_Pa": None, "poisson_ratio": None,
                        "apparent_modulus_Pa": None, "apparent_poisson_ratio": None})
            warn.append("elastic fit refused (values withheld; the raw fit is in elastic_fit): "
                        + "; ".join(problems))
            # the run's headline result is E and nu: without them it is not 'completed'
            out["unverified_reason"] = ("the elastic fit failed its checks, so E and nu are "
                                        "withheld: " + "; ".join(problems))
        else:
            out.update({k: fit[k] for k in ("youngs_modulus_Pa", "poisson_ratio",
                                            "apparent_modulus_Pa", "apparent_poisson_ratio")})
            dev = []
            if abs(E / E_in - 1.0) > E_TOLERANCE:
                dev.append(f"E = {E:.4g} Pa is {E / E_in - 1.0:+.1%} off the input {E_in:.4g} Pa")
            if abs(nu - nu_in) > NU_TOLERANCE:
                dev.append(f"nu = {nu:.4f} is {nu - nu_in:+.4f} off the input {nu_in:.4g}")
            fit["matches_input"] = not dev
            if dev:
                warn.append("the specimen does not reproduce the input elastic constants ("
                            + "; ".join(dev) + f"; tolerance {E_TOLERANCE:.0%} in E, "
                            f"{NU_TOLERANCE} in nu): the lattice does not represent this material")
        if plast:
            # the yield intercept, K_e and the strength do not use the fitted E (the section's
            # plastic strain uses the input constants); the offset reading uses the fitted Ea
            pl = fit_plastic(a, E, self.material, Ea, self.p["hardening_fit_max"])
            warn.extend(pl.pop("warnings", []))
            if problems:
                # the section's plastic strain subtracts the elastic strain of the input
                # constants, which this specimen does not reproduce: withheld as well
                out["plastic_fit"] = pl
                pl = {k: None for k in ("yield_stress_Pa", "hardening_modulus_Pa",
                                        "ultimate_stress_Pa")}
                warn.append("plastic readings withheld too (they are in plastic_fit): they rest "
                            "on the elastic constants the fit could not establish")
            out.update(pl)
        if warn:
            out["warnings"] = warn
            # (the note repeats the warnings: it survives a runner that rebuilds "warnings")
            out["fit_note"] = ("this run's fit did not pass its checks -- do not use the withheld "
                               "or flagged values as results: " + " | ".join(warn))
        return out

    def plot(self, rows, summary, out_dir):
        from mcaframe.plots import figure_api as plt   # Figure objects: the caller's backend stays
        a = columns(rows)
        fig, ax = plt.subplots(figsize=(6, 4.2))
        ax.plot(a["strain_yy"] * 100, a["stress_yy_Pa"] / 1e6, label="axial stress (grip reaction)")
        ax.plot(a["strain_yy"] * 100, a["von_mises_Pa"] / 1e6, label="von Mises stress (specimen)")
        m = self.material
        eps = np.linspace(0, max(a["strain_yy"].max(), 1e-9), 200)
        E = m["youngs_modulus"]
        ax.plot(eps * 100, E / (1 - m["poisson_ratio"] ** 2) * eps / 1e6 if "yield_stress" not in m
                else np.minimum(E * eps, np.inf) / 1e6, "k:", lw=0.8, label="input E (elastic line)")
        for key, lab, st in (("yield_stress", "input sigma_y", "--"), ("tensile_strength", "input sigma_b", "-.")):
            if key in m:
                ax.axhline(m[key] / 1e6, color="gray", ls=st, lw=0.8, label=lab)
        if "yield_stress" in m and "hardening_modulus" in m and "section_plastic_strain" in a:
            ep = np.linspace(0, a["section_plastic_strain"].max(), 100)
            ax2 = ax.twiny()
            ax2.plot(ep * 100, (m["yield_stress"] + m["hardening_modulus"] * ep) / 1e6, color="gray",
                     lw=0.8, ls="--")
            ax2.plot(a["section_plastic_strain"] * 100, a["section_von_mises_Pa"] / 1e6, color="C2",
                     lw=1.0, label="neck section: von Mises vs plastic strain")
            ax2.set_xlabel("neck-section plastic strain [%] (green; grey dashed: input sigma_y + K_e eps_p)",
                           fontsize=7)
            ax2.legend(fontsize=7, loc="upper left")
        ax.set_ylim(0, max(a["von_mises_Pa"].max(), a["stress_yy_Pa"].max()) / 1e6 * 1.15 + 1e-9)
        ax.set_xlabel("strain [%]")
        ax.set_ylabel("stress [MPa]")
        if summary.get("youngs_modulus_Pa") is None:
            ttl = "elastic fit refused (see summary warnings)"
        else:
            ttl = f"E = {summary['youngs_modulus_Pa']/1e9:.1f} GPa, nu = {summary['poisson_ratio']:.3f}"
        if summary.get("yield_stress_Pa") is not None:
            ttl += f"\nsigma_y = {summary['yield_stress_Pa']/1e6:.0f} MPa"
            if summary.get("hardening_modulus_Pa") is not None:
                ttl += f", K_e = {summary['hardening_modulus_Pa']/1e6:.0f} MPa"
            if summary.get("ultimate_stress_Pa"):
                ttl += f", sigma_b = {summary['ultimate_stress_Pa']/1e6:.0f} MPa"
        ax.set_title(ttl, fontsize=9)
        ax.legend(fontsize=7, loc="lower right")
        p = save_figure(fig, out_dir, "load_curve.png", 120)
        return [str(p)]


def section_plastic_strain(F: np.ndarray, sig: np.ndarray, mat) -> float:
    """Equivalent plastic strain of a section from its kinematics: the Hencky strain
    ln sqrt(F^T F) of the 2x2 deformation gradient minus the elastic strain of its mean stress
    (3D Hooke), with isochoric plastic flow (plane strain: total eps_zz = 0)."""
    C = F.T @ F
    w, V = np.linalg.eigh(C)
    H2 = (V * (0.5 * np.log(np.maximum(w, 1e-300)))) @ V.T
    Em, nu = mat.youngs_modulus, mat.poisson_ratio
    el = ((1.0 + nu) * sig - nu * np.trace(sig) * np.eye(3)) / Em
    ep = np.zeros((3, 3))
    ep[:2, :2] = H2 - el[:2, :2]
    ep[2, 2] = -el[2, 2]
    ep -= np.trace(ep) / 3.0 * np.eye(3)      # plastic flow is isochoric
    return float(math.sqrt(2.0 / 3.0 * (ep * ep).sum()))


# the elastic fit is refused below these (a linear elastic diagram is straight to ~1e-6 in
# R^2; the lateral line is judged by the standard error of its slope nu', because a lattice
# with nu ~ 0 (the pair law) has a flat lateral line whose R^2 means nothing) and flagged beyond
# these deviations from the input
R2_STRESS_MIN = 0.999
LATERAL_SLOPE_SE_MAX = 0.005
MIN_FIT_POINTS = 5
E_TOLERANCE = 0.10
NU_TOLERANCE = 0.05


def elastic_fit_problems(fit: dict, plane: str = "strain") -> list[str]:
    """Why an elastic fit (``elastic_fit`` of the summary) cannot be vouched for; [] if it can."""
    out = []
    n = fit["points"]
    if n < MIN_FIT_POINTS:
        out.append(f"only {n} load-curve rows in the elastic fit range (at least {MIN_FIT_POINTS})")
    r2 = fit["r2_stress"]
    if not (r2 >= R2_STRESS_MIN):          # also NaN
        out.append(f"the stress-strain line does not hold: R^2 = {r2:.6g} < {R2_STRESS_MIN} over "
                   f"strain {fit['strain_range'][0]:.3g} to {fit['strain_range'][1]:.3g} ({n} rows)")
    se = fit.get("lateral_slope_stderr", float("nan"))
    if not (se <= LATERAL_SLOPE_SE_MAX):
        out.append(f"the lateral-axial strain line does not hold: its slope has a standard error "
                   f"of {se:.3g} > {LATERAL_SLOPE_SE_MAX} (R^2 {fit.get('r2_lateral', float('nan')):.6g})")
    E, nu = fit["youngs_modulus_Pa"], fit["poisson_ratio"]
    if not (math.isfinite(E) and E > 0):
        out.append(f"E = {E:.4g} Pa is not positive")
    if not (math.isfinite(nu) and -1.0 < nu < 0.5):
        out.append(f"nu = {nu:.4g} is outside (-1, 0.5)")
    return out


def fit_plastic(a: dict, E: float, material: dict, Ea: float, fit_max: float = 0.05) -> dict:
    """Yield stress, hardening modulus and ultimate stress from the simulated loading diagram.

    * hardening: slope of the neck section's von Mises stress against its kinematic plastic
      strain over 0.01 < eps_p < ``hardening_fit_max`` (default 0.05, the small-strain range
      of the MCA pair kinematics d eps = d r / R) -- this is K_e in eps_p
      (d sigma_y / d eps_p), not the tangent modulus E K_e / (E + K_e).  The slope up to 0.8 of
      the plastic strain at the first broken bond is reported too
      (``hardening_modulus_large_strain_Pa``): there the small-strain pair kinematics make the
      elements accumulate a few per cent more plastic strain than the lattice's finite strain;
    * yield (``yield_stress_Pa``): the intercept at eps_p = 0 of that hardening line, sigma_y of
      sigma_eq = sigma_y + K_e eps_p.  The first yield is a transition, not a point: the section's
      elements yield one after the other, in plane strain sigma_zz moves from nu sigma to
      sigma / 2, and the grip rate is raised there; an offset reading inside it is high by
      a few MPa whatever sigma_y is, so by a larger fraction the lower sigma_y / E
      (+4.0 % at sigma_y / E = 0.00175).  The offset reading is kept as
      ``yield_stress_offset_Pa``: the specimen's von Mises stress where its diagram leaves the
      elastic line by a strain offset of 5e-4.  Without a hardening line (fewer than 3 rows
      with eps_p > 0.002 before the first broken bond) the offset reading is reported, with a
      warning;
    * ultimate: the largest von Mises true stress of the neck section (the stress at which the
      material breaks).
    """
    out = {}
    warn = []
    eps, sig, seq = a["strain_yy"], a["stress_yy_Pa"], a["von_mises_Pa"]
    pre = a["broken_bonds"] == 0
    off = eps - sig / Ea
    k = np.where((off > 5e-4) & pre)[0]
    y_off = None
    if len(k):
        i = k[0]
        f = (5e-4 - off[i - 1]) / max(off[i] - off[i - 1], 1e-300) if i > 0 else 1.0
        y_off = float(seq[i - 1] + f * (seq[i] - seq[i - 1])) if i > 0 else float(seq[i])
        out["yield_stress_offset_Pa"] = y_off
    ep, sq = a["section_plastic_strain"], a["section_von_mises_Pa"]
    epm = ep[pre].max() if pre.any() else 0.0
    sel = pre & (ep > 0.01) & (ep < min(fit_max, 0.8 * epm))
    intercept = None
    if sel.sum() >= 3:
        out["hardening_modulus_Pa"], intercept = linear_fit(ep[sel], sq[sel])
        out["hardening_fit_range"] = [float(ep[sel].min()), float(ep[sel].max())]
        out["hardening_fit_r2"] = r_squared(ep[sel], sq[sel], out["hardening_modulus_Pa"], intercept)
    else:
        sel = pre & (ep > 0.002) & (ep < 0.8 * epm)
        if sel.sum() >= 3:
            kk, intercept = linear_fit(ep[sel], sq[sel])
            out["hardening_fit_range"] = [float(ep[sel].min()), float(ep[sel].max())]
            out["hardening_fit_r2"] = r_squared(ep[sel], sq[sel], kk, intercept)
            warn.append(f"the specimen broke before eps_p = 0.01 in the neck section: yield and "
                        f"hardening read from eps_p = {out['hardening_fit_range'][0]:.3g} to "
                        f"{out['hardening_fit_range'][1]:.3g} (no hardening_modulus_Pa reported)")
    if intercept is not None:
        out["yield_stress_Pa"] = float(intercept)
        out["yield_method"] = "intercept of the neck-section hardening line at eps_p = 0"
    elif y_off is not None:
        out["yield_stress_Pa"] = y_off
        out["yield_method"] = "offset 5e-4 of the specimen diagram (no hardening line)"
        warn.append("no hardening line in the neck section: the yield stress is the offset "
                    "reading, high by a few MPa (see fit_plastic)")
    sel = pre & (ep > 0.01) & (ep < 0.8 * epm)
    if sel.sum() >= 3:
        out["hardening_modulus_large_strain_Pa"], _ = linear_fit(ep[sel], sq[sel])
        out["hardening_large_strain_range"] = [float(ep[sel].min()), float(ep[sel].max())]
    out["ultimate_stress_Pa"] = float(sq.max())
    out["ultimate_engineering_stress_Pa"] = float(sig.max())
    out["fractured"] = bool(a["broken_bonds"][-1] > 0)
    if warn:
        out["warnings"] = warn
    return out
