"""Simple shear of a block periodic in x: shear modulus, shear yield stress and shear hardening.

Geometry: ``rows`` close-packed rows of ``columns`` elements, periodic in x (period columns d),
so there is no free surface and the deformation is homogeneous away from the boundary rows.
The ``outer_rows`` lowest rows are held (v = 0, no rotation); the ``outer_rows`` highest rows
are driven at v_x = V, v_y = 0, no rotation (simple shear at constant height), V raised
smoothly over ``ramp_time``; shearing along the close-packed rows.  With ``plastic_velocity``
the speed is raised smoothly (10 % per output row) once the shear strain has passed 1.2 x the
elastic fit range.

Measured from the simulated block:

* shear stress tau = driven reaction f_x / (Lx h);
* engineering shear strain, two ways: gamma = (x displacement of the driven rows) / H, H the
  distance between the centres of the innermost held and driven rows (the brief's definition;
  ``*_boundary`` keys); and gamma_int = the least-squares slope du_x/dy of the interior rows
  (all free rows except the one next to each boundary).  The held and driven rows cannot
  rotate, while the material spins at -gamma/2: the layer next to each boundary row shears
  less than the interior (measured: about half), so gamma < gamma_int; the interior is
  the homogeneous material;
* shear modulus G = slope of tau(gamma_int) in the elastic range (and of tau(gamma));
* engineering plastic shear gamma_p = gamma_int - tau / G;
* shear yield stress: tau where gamma_p reaches the offset sqrt(3) x 5e-4 (equivalent plastic
  strain gamma_p / sqrt 3 = 5e-4, the tension scene's offset);
* shear hardening d tau / d gamma_p: slope over 10 x offset < gamma_p < ``hardening_fit``; also
  with the mean element sigma_xy of the interior instead of the reaction
  (``shear_hardening_element_Pa``).

Expectations (von Mises, isotropic hardening sigma_y(eps_p)): sigma_eq = sqrt(3) tau and
eps_p = gamma_p / sqrt(3), so tau_y = sigma_y / sqrt(3) and d tau / d gamma_p = K_e / 3.

Known finite-strain effects of the MCA pair kinematics (d eps = d r / R, a length-based small
strain): in simple shear the inclined pairs lengthen to second order (mean pair strain about
0.19 gamma^2), so a mean tension builds up at constant height (about 150 MPa at gamma = 0.05 for
steel), and the reaction tau grows a little faster than the element sigma_xy (by about 2 MPa
at gamma = 0.05); the hardening fit range is kept at small gamma_p for that reason.
"""
from __future__ import annotations

import math

import numpy as np

from mcaframe import layout as L
from mcaframe.errors import UserError
from mcaframe.laws import Parameter
from mcaframe.lattice import SQRT3, Rectangle, hex_points
from mcaframe.scenes import Scene

from .common import columns, linear_fit, save_figure

OFFSET = SQRT3 * 5e-4


class SimpleShear(Scene):
    name = "simple_shear"
    doc = __doc__
    params = (
        Parameter("columns", "1", integer=True, doc="elements per row (period Lx = columns d)", default=8, lo=4, hi=4000),
        Parameter("rows", "1", integer=True, doc="close-packed rows (held and driven rows included)", default=8,
                  lo=3, hi=2000),
        Parameter("outer_rows", "1", integer=True, doc="rows held at the bottom / driven at the top", default=1, lo=1, hi=20),
        Parameter("shear_strain", "1", "final engineering shear strain", default=0.05, lo=0.0,
                  hi=1.0, lo_open=True),
        Parameter("velocity", "m/s", "speed of the driven rows after the ramp", default=0.05,
                  lo=0.0, lo_open=True),
        Parameter("plastic_velocity", "m/s", "speed once past the elastic fit range (default: "
                  "velocity); raised smoothly, 10 % per output row", lo=0.0, lo_open=True),
        Parameter("ramp_time", "s", "smooth velocity ramp (default: 20 shear-wave transits)", lo=0.0),
        Parameter("hardening_fit", "1", "largest plastic shear gamma_p of the hardening fit "
                  "(which starts at 10 x the yield offset)", default=0.03, lo=0.0, lo_open=True),
        Parameter("fit_max_strain", "1", "largest shear strain of the elastic fit (default: 0.6 "
                  "sigma_y / (sqrt 3 G) with plasticity, else all)", lo=0.0, lo_open=True),
    )

    def build(self):
        p = self.p
        d = p["element_size"]
        dy = 0.5 * SQRT3 * d
        nc, nr, no = int(p["columns"]), int(p["rows"]), int(p["outer_rows"])
        if 2 * no + 4 > nr:
            raise UserError("rows must leave at least 4 free rows between the boundary rows",
                            file=self.recipe.source, key="scene.rows", value=nr,
                            allowed=f">= {2 * no + 4} (2 x outer_rows + 4)")
        Lx = nc * d
        pts = hex_points(Rectangle(0.0, Lx, -0.1 * dy, (nr - 1) * dy + 0.1 * dy), d, period_x=Lx)
        row = np.rint(pts[:, 1] / dy).astype(int)
        assert len(pts) == nr * nc
        group = np.zeros(len(pts), np.int8)
        group[row < no] = 1
        group[row >= nr - no] = 2
        sd = self.scene_data([(pts, group)], box=(Lx, 0.0), info={"row": row})
        sd.bcmask[group != 0] = L.BC_X | L.BC_Y | L.BC_ROT
        sd.bcv[group == 2, 0] = p["velocity"]
        self.H = (nr - 2 * no + 1) * dy
        self.area = Lx * p["thickness"]
        self.nr, self.no = nr, no
        m = self.mat()
        self.transit = nr * dy / math.sqrt(m.G / m.density)
        self.ramp = p["ramp_time"] if p.get("ramp_time") is not None else 20 * self.transit
        return sd

    def integrator_options(self):
        return {"ramp_time": self.ramp}

    def total_steps(self, integ):
        t = self.p["shear_strain"] * self.H / self.p["velocity"] + 0.5 * self.ramp
        return int(math.ceil(t / integ.dt))

    def output_every(self, integ, nsteps):
        # a row every 1e-5 of shear strain at the elastic speed (>= 50 rows before yield)
        return max(1, int(1e-5 * self.H / self.p["velocity"] / integ.dt))

    def _fit_cap(self):
        cap = self.p.get("fit_max_strain")
        if cap is None and self.model is not None and self.model.law("plasticity") is not None:
            sy = float(self.model.params["plasticity"][0])
            cap = 0.6 * sy / SQRT3 / self.mat().G
        return cap

    def update_loading(self, integ):
        if not hasattr(self, "last_gamma"):
            return
        v2 = self.p.get("plastic_velocity")
        cap = self._fit_cap() or 0.0
        if v2 and self.last_gamma > 1.2 * cap:
            E = integ.sys.E
            v = E[L.EBCVX, self.drv]
            E[L.EBCVX, self.drv] = np.where(v < v2, np.minimum(v * 1.1, v2), np.maximum(v / 1.1, v2))
        if self.last_gamma >= self.p["shear_strain"]:
            integ.request_stop = True

    def state(self):
        return {"last_gamma": self.last_gamma} if hasattr(self, "last_gamma") else {}

    def load_state(self, state, integ):
        self.attach(integ)
        for k, v in state.items():
            setattr(self, k, float(v))

    def attach(self, integ):
        s = integ.sys
        self.drv = np.where(s.EI[L.IGROUP] == 2)[0]
        row = s.scene.info["row"]
        self.inner = np.where((row >= self.no) & (row < self.nr - self.no))[0]
        self.core = np.where((row > self.no) & (row < self.nr - self.no - 1))[0]
        X = s.scene.x                     # initial positions (also right after a resume)
        self.x0 = X[self.drv, 0].copy()
        self.xc0 = X[self.core, 0].copy()
        yc = X[self.core, 1]
        self.yc = yc - yc.mean()

    def observe(self, integ):
        if not hasattr(self, "drv"):
            self.attach(integ)
        E = integ.sys.E
        r = integ.reactions()
        dx = E[L.EX, self.drv] - self.x0
        gamma = float(dx.mean() / self.H)
        ux = E[L.EX, self.core] - self.xc0
        gint = float((self.yc * (ux - ux.mean())).sum() / (self.yc * self.yc).sum())
        tau = r["driven_fx"] / self.area
        self.last_gamma = gamma
        ins = self.inner
        row = {"step": integ.step, "time_s": integ.t, "shear_strain": gamma,
               "shear_strain_interior": gint,
               "shear_stress_Pa": tau, "shear_stress_fixed_Pa": -r["fixed_fx"] / self.area,
               "normal_stress_yy_Pa": -r["driven_fy"] / self.area,
               "element_sxy_Pa": float(E[L.ESXY, ins].mean()),
               "element_sxy_interior_Pa": float(E[L.ESXY, self.core].mean()),
               "element_sxx_Pa": float(E[L.ESXX, ins].mean()),
               "element_syy_Pa": float(E[L.ESYY, ins].mean()),
               "element_szz_Pa": float(E[L.ESZZ, ins].mean()),
               "eps_p_mean": float(E[L.EEPS, ins].mean()),
               "driven_velocity_m_s": float(E[L.EVX, self.drv].mean()),
               "broken_bonds": int(integ.acc[L.ABROKEN])}
        en = integ.energies()
        row.update({f"energy_{k}_J": v for k, v in en.items()})
        return row

    def summarize(self, integ, rows):
        a = columns(rows)
        g, gi, tau = a["shear_strain"], a["shear_strain_interior"], a["shear_stress_Pa"]
        sel = a["time_s"] > 1.2 * self.ramp
        cap = self._fit_cap()
        if cap is not None:
            sel &= g <= cap
        if sel.sum() < 3:
            sel = g <= (cap if cap is not None else g.max())
            sel[0] = False
        G, _ = linear_fit(gi[sel], tau[sel])
        Gb, _ = linear_fit(g[sel], tau[sel])
        out = {"shear_modulus_Pa": G, "shear_modulus_boundary_Pa": Gb,
               "shear_modulus_input_Pa": self.mat().G,
               "fit_points": int(sel.sum()), "height_m": self.H,
               "max_shear_stress_Pa": float(tau.max()), "final_shear_strain": float(g[-1]),
               "final_shear_strain_interior": float(gi[-1])}
        if integ.model.law("plasticity") is None:
            return out
        law = integ.model.law("plasticity")
        sy = float(integ.model.params["plasticity"][0])
        out["shear_yield_stress_expected_Pa"] = sy / SQRT3
        if law.name == "wilkins":
            out["shear_hardening_expected_Pa"] = float(integ.model.params["plasticity"][1]) / 3.0
        for suffix, gam, GG in (("", gi, G), ("_boundary", g, Gb)):
            gp = gam - tau / GG
            out["plastic_shear_strain" + suffix] = float(gp[-1])
            k = np.where(gp > OFFSET)[0]
            if len(k) and k[0] > 0:
                i = k[0]
                f = (OFFSET - gp[i - 1]) / max(gp[i] - gp[i - 1], 1e-300)
                out["shear_yield_stress" + suffix + "_Pa"] = float(tau[i - 1] + f * (tau[i] - tau[i - 1]))
            hsel = (gp > 10 * OFFSET) & (gp < self.p["hardening_fit"])
            if hsel.sum() >= 3:
                out["shear_hardening" + suffix + "_Pa"], _ = linear_fit(gp[hsel], tau[hsel])
                if suffix == "":
                    out["shear_hardening_element_Pa"], _ = linear_fit(
                        gp[hsel], a["element_sxy_interior_Pa"][hsel])
                    out["hardening_fit_range"] = [float(gp[hsel].min()), float(gp[hsel].max())]
        out["eps_p_mean_final"] = float(a["eps_p_mean"][-1])
        out["eps_p_kinematic_final"] = float(out["plastic_shear_strain"] / SQRT3)
        return out

    def plot(self, rows, summary, out_dir):
        from mcaframe.plots import figure_api as plt   # Figure objects: the caller's backend stays
        a = columns(rows)
        fig, ax = plt.subplots(figsize=(6, 4.2))
        ax.plot(a["shear_strain"] * 100, a["shear_stress_Pa"] / 1e6, label="tau (driven reaction)")
        ax.plot(a["shear_strain"] * 100, a["element_sxy_Pa"] / 1e6, ":", label="mean element sigma_xy")
        if "shear_yield_stress_expected_Pa" in summary:
            ax.axhline(summary["shear_yield_stress_expected_Pa"] / 1e6, color="gray", ls="--", lw=0.8,
                       label="sigma_y / sqrt 3")
        ax.set_xlabel("shear strain gamma [%]")
        ax.set_ylabel("shear stress [MPa]")
        ttl = f"G = {summary['shear_modulus_Pa'] / 1e9:.1f} GPa"
        if summary.get("shear_yield_stress_Pa"):
            ttl += f", tau_y = {summary['shear_yield_stress_Pa'] / 1e6:.1f} MPa"
        if summary.get("shear_hardening_Pa"):
            ttl += f", d tau / d gamma_p = {summary['shear_hardening_Pa'] / 1e6:.0f} MPa"
        ax.set_title(ttl, fontsize=9)
        ax.legend(fontsize=8)
        p = save_figure(fig, out_dir, "shear_curve.png", 110)
        return [str(p)]
