"""Sliding of a block on a substrate: the friction law measured as T / N of the whole interface.

Geometry: two bodies, each a block of close-packed rows, periodic in x (period ``columns`` d:
an infinite flat interface, every column alike).  Lower body (substrate): ``substrate_rows``
rows; upper body (block): ``block_rows`` rows.  Both faces at the interface are close-packed
rows, *stacked in register*: each element of the block's bottom row sits directly above one
element of the substrate's top row, at distance d, so the inter-body pairs start TOUCHING and
their axes are normal to the interface (the diagonal neighbours are 1.41 d away: no contact).

Why in register: if the block's bottom row sat in the grooves of the substrate's top row (the
close-packed continuation of the lattice, as in the ``pulloff`` scene), every inter-body pair
would be inclined at +-60 degrees; sliding by u would shorten one pair of each column by u/2
and lengthen the other -- the rows are interlocked, and the tangential force would be set by
the climbing geometry (tan 30 deg + ...) rather than by the friction law.  With the pair axes
normal to the interface the pair normal stress is the contact pressure and the pair shear is
the interface shear, so T / N of the interface is the friction coefficient of the law.

Loading (velocities only, as the core prescribes): the ``outer_rows`` lowest rows of the
substrate are held (v = 0, no rotation); the ``outer_rows`` highest rows of the block are
driven with v following a smooth displacement programme (the velocity of each output interval
is the mean of du/dt over it):

1. press: u_y goes smoothly (1 - cos) from 0 to -interference over ``press_time``; the
   interference is ``pressure`` H / M (H the distance between the held and driven rows, M the
   P-wave modulus: uniaxial strain of the bulk); the in-register interface (one pair per
   column) is more compliant than the bulk, so the normal stress reached is somewhat lower
   (0.79 ``pressure`` with the default blocks); then u_y stays fixed: a prescribed
   interference, and the normal force N is steady (it is measured, not assumed);
2. after ``hold_time``, v_x rises smoothly (1 - cos) to ``velocity`` over ``ramp_time`` and
   stays there until the driven rows have moved ``sliding_distance``.

Measured: T = driven reaction f_x, N = -(driven reaction f_y) (compressive positive),
their ratio, and the means over the steady part (the last ``steady_fraction`` of the sliding
distance; the first part is the elastic shear of the blocks before the interface slips, which
takes mu N H / (G Lx h) of driven displacement).  The interface slip (mean x of the block's
bottom row minus that of the substrate's top row) and the resulting tilt of the pair axes
(slip / d) are reported: a tilted pair pushes along its axis and lowers T by about N slip / d,
so the default sliding distance keeps slip / d well below 1 % of mu.
"""
from __future__ import annotations

import math

import numpy as np

from mcaframe import layout as L
from mcaframe.errors import UserError
from mcaframe.laws import Parameter
from mcaframe.lattice import SQRT3, Rectangle, hex_points
from mcaframe.scenes import Scene

from .common import columns, save_figure, smooth_ramp_disp


class Sliding(Scene):
    name = "sliding"
    doc = __doc__
    params = (
        Parameter("columns", "1", integer=True, doc="elements per row (period Lx = columns d)", default=8, lo=4, hi=4000),
        Parameter("substrate_rows", "1", integer=True, doc="close-packed rows of the substrate (held rows included)",
                  default=6, lo=2, hi=2000),
        Parameter("block_rows", "1", integer=True, doc="close-packed rows of the sliding block (driven rows included)",
                  default=6, lo=2, hi=2000),
        Parameter("outer_rows", "1", integer=True, doc="rows held (substrate) / driven (block)", default=1, lo=1, hi=20),
        Parameter("pressure", "Pa", "target normal stress, sets the interference", default=20e6,
                  lo=0.0, lo_open=True),
        Parameter("velocity", "m/s", "sliding velocity V (default: 0.002 pressure / (rho c_s))",
                  lo=0.0, lo_open=True),
        Parameter("sliding_distance", "m", "driven displacement in x (default: 2.5 max(mu, 0.04) "
                  "pressure H / G, i.e. 2.5 x the elastic shear of the blocks before slip)",
                  lo=0.0, lo_open=True),
        Parameter("press_time", "s", "duration of the press (default: 20 P-wave transits)", lo=0.0,
                  lo_open=True),
        Parameter("hold_time", "s", "rest between press and sliding (default: 10 transits)", lo=0.0),
        Parameter("ramp_time", "s", "smooth rise of the sliding velocity (default: 20 transits)", lo=0.0),
        Parameter("steady_fraction", "1", "last fraction of the sliding distance used for the means",
                  default=0.4, lo=0.05, hi=1.0),
        Parameter("output_interval", "s", "time between load-curve rows and velocity updates "
                  "(default: 1/4 transit)", lo=0.0, lo_open=True),
    )

    def build(self):
        p = self.p
        d = p["element_size"]
        dy = 0.5 * SQRT3 * d
        nc = int(p["columns"])
        ns, nb, no = int(p["substrate_rows"]), int(p["block_rows"]), int(p["outer_rows"])
        for key, n in (("substrate_rows", ns), ("block_rows", nb)):
            if no >= n:
                raise UserError("outer_rows must be fewer than the rows of each body",
                                file=self.recipe.source, key="scene.outer_rows", value=no,
                                allowed=f"1 .. {n - 1} ({key} = {n})")
        Lx = nc * d
        eps = 0.1 * dy
        lo = hex_points(Rectangle(0.0, Lx, -eps, (ns - 1) * dy + eps), d, period_x=Lx)
        y_top = (ns - 1) * dy
        # block: its bottom row directly above the substrate's top row (same x), distance d
        x_top = lo[np.isclose(lo[:, 1], y_top), 0].min()
        y_b = y_top + d
        up = hex_points(Rectangle(0.0, Lx, y_b - eps, y_b + (nb - 1) * dy + eps), d,
                        origin=(x_top, y_b), period_x=Lx)
        assert len(lo) == ns * nc and len(up) == nb * nc
        rlo = np.rint(lo[:, 1] / dy).astype(int)
        rup = np.rint((up[:, 1] - y_b) / dy).astype(int)
        g0 = np.where(rlo < no, 1, 0).astype(np.int8)
        g1 = np.where(rup >= nb - no, 2, 0).astype(np.int8)
        sd = self.scene_data([(lo, g0), (up, g1)], box=(Lx, 0.0),
                             info={"row": np.concatenate([rlo, ns + rup])})
        sd.bcmask[sd.group != 0] = L.BC_X | L.BC_Y | L.BC_ROT
        self.ns, self.nb, self.nc, self.d = ns, nb, nc, d
        self.area = Lx * p["thickness"]
        m = self.mat()
        self.H = (ns - no) * dy + (nb - no) * dy + (d - dy)   # held-row to driven-row centres
        self.transit = (ns * dy + nb * dy) / m.p_wave_speed()
        return sd

    def integrator_options(self):
        return {"ramp_time": 0.0}     # the scene prescribes the whole velocity programme

    # --- loading programme ------------------------------------------------------------------
    def _mu(self, integ):
        law = integ.model.law("friction")
        return 0.0 if law is None else float(integ.model.params["friction"][0])

    def _setup(self, integ):
        p = self.p
        m = self.mat()
        M = m.p_wave_modulus(integ.sys.plane)
        self.interference = p["pressure"] * self.H / M
        self.tp = p.get("press_time") or 20 * self.transit
        self.th = p["hold_time"] if p.get("hold_time") is not None else 10 * self.transit
        self.tr = p["ramp_time"] if p.get("ramp_time") is not None else 20 * self.transit
        cs = math.sqrt(m.G / m.density)
        self.V = p.get("velocity") or 0.002 * p["pressure"] / (m.density * cs)
        self.dist = p.get("sliding_distance") or \
            2.5 * max(self._mu(integ), 0.04) * p["pressure"] * self.H / m.G
        self.t_slide = self.tp + self.th

    def disp(self, t):
        """Prescribed (u_x, u_y) of the driven rows at time t."""
        if t < self.tp:
            uy = -self.interference * 0.5 * (1.0 - math.cos(math.pi * t / self.tp))
        else:
            uy = -self.interference
        ux = smooth_ramp_disp(t - self.t_slide, self.tr, self.V)
        return ux, uy

    def total_steps(self, integ):
        self._setup(integ)
        t = self.t_slide + self.dist / self.V + 0.5 * self.tr
        return int(math.ceil(t / integ.dt))

    def output_every(self, integ, nsteps):
        dti = self.p.get("output_interval") or 0.25 * self.transit
        self._every = max(1, int(round(dti / integ.dt)))
        return self._every

    def update_loading(self, integ):
        if self._t_prev is not None and integ.t > self._t_prev:
            self._every = max(1, int(round((integ.t - self._t_prev) / integ.dt)))
        self._t_prev = integ.t
        t0, t1 = integ.t, integ.t + self._every * integ.dt
        (x0, y0), (x1, y1) = self.disp(t0), self.disp(t1)
        E = integ.sys.E
        E[L.EBCVX, self.drv] = (x1 - x0) / (t1 - t0)
        E[L.EBCVY, self.drv] = (y1 - y0) / (t1 - t0)
        if self.disp(integ.t)[0] >= self.dist:
            integ.request_stop = True

    def load_state(self, state, integ):
        self.attach(integ)

    # --- observation ------------------------------------------------------------------------
    def attach(self, integ):
        s = integ.sys
        if not hasattr(self, "V"):
            self._setup(integ)
        row = s.scene.info["row"]
        self.drv = np.where(s.EI[L.IGROUP] == 2)[0]
        self.face_lo = np.where(row == self.ns - 1)[0]
        self.face_up = np.where(row == self.ns)[0]
        X = s.scene.x                     # initial positions (also right after a resume)
        self.y0_drv = X[self.drv, 1].mean()
        self.xf0 = X[self.face_up, 0].mean() - X[self.face_lo, 0].mean()
        self._t_prev = None
        if not hasattr(self, "_every"):
            self._every = 1

    def observe(self, integ):
        if not hasattr(self, "drv"):
            self.attach(integ)
        E = integ.sys.E
        r = integ.reactions()
        T, N = r["driven_fx"], -r["driven_fy"]
        ux, uy = self.disp(integ.t)
        slip = E[L.EX, self.face_up].mean() - E[L.EX, self.face_lo].mean() - self.xf0
        row = {"step": integ.step, "time_s": integ.t, "sliding_m": ux,
               "normal_displacement_m": float(E[L.EY, self.drv].mean() - self.y0_drv),
               "interface_slip_m": float(slip),
               "tangential_force_N": T, "normal_force_N": N,
               "shear_stress_Pa": T / self.area, "normal_stress_Pa": N / self.area,
               "friction_ratio": T / N if N > 0 else 0.0,
               "fixed_fx_N": r["fixed_fx"], "fixed_fy_N": r["fixed_fy"]}
        en = integ.energies()
        row.update({f"energy_{k}_J": v for k, v in en.items()})
        return row

    def summarize(self, integ, rows):
        a = columns(rows)
        s0 = a["sliding_m"]
        steady = s0 >= (1.0 - self.p["steady_fraction"]) * self.dist
        if steady.sum() < 3:
            steady = s0 >= 0.5 * s0.max()
        T = float(a["tangential_force_N"][steady].mean())
        N = float(a["normal_force_N"][steady].mean())
        mu = self._mu(integ)
        out = {
            "interface_area_m2": self.area,
            "tangential_force_N": T, "normal_force_N": N,
            "tangential_force_std_N": float(a["tangential_force_N"][steady].std()),
            "normal_force_std_N": float(a["normal_force_N"][steady].std()),
            "friction_ratio": T / N if N > 0 else None,
            "friction_coefficient_input": mu,
            "friction_force_expected_N": mu * N,
            "normal_stress_Pa": N / self.area, "shear_stress_Pa": T / self.area,
            "interference_m": self.interference, "sliding_velocity_m_s": self.V,
            "sliding_distance_m": float(s0[-1]),
            "interface_slip_m": float(a["interface_slip_m"][-1]),
            "pair_tilt_max": float(np.abs(a["interface_slip_m"]).max() / self.d),
            "steady_rows": int(steady.sum()),
        }
        return out

    def plot(self, rows, summary, out_dir):
        from mcaframe.plots import figure_api as plt   # Figure objects: the caller's backend stays
        a = columns(rows)
        fig, ax = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
        ax[0].plot(a["time_s"] * 1e6, a["tangential_force_N"], label="T (tangential)")
        ax[0].plot(a["time_s"] * 1e6, a["normal_force_N"], label="N (normal)")
        ax[0].set_ylabel("driven-row reaction [N]")
        ax[0].legend(fontsize=8)
        ax[1].plot(a["time_s"] * 1e6, a["friction_ratio"])
        ax[1].axhline(summary["friction_coefficient_input"], color="gray", ls="--", lw=0.8)
        ax[1].set_ylabel("T / N")
        ax[1].set_xlabel("time [µs]")
        ax[0].set_title(f"T/N = {summary['friction_ratio'] or 0:.4f} (input mu = "
                        f"{summary['friction_coefficient_input']:g})", fontsize=9)
        p = save_figure(fig, out_dir, "sliding.png", 110)
        return [str(p)]
