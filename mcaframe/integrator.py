"""The MCA integrator: time step selection, the step loop, energies and reactions.

``Integrator`` owns a :class:`~mcaframe.system.System` and a :class:`~mcaframe.model.Model` (the
composed laws).  Python runs here only between kernel calls (neighbour rebuilds, output cadence);
each kernel call advances many steps in compiled code.

Time step: the undamped hexagonal MCA lattice with rotations is stable up to about
``0.5 d / c_p`` (measured, see ``tests/test_stability.py``; ``c_p`` the plane-strain P-wave speed),
and the uniform spin mode needs ``dt < d / (2 sqrt 2 c_s)`` (lower for nu < 0); a pair dashpot
zeta lowers both by ``sqrt(1 + zeta^2) - zeta``.  The default is ``dt = 0.25 d / c_p``; a time
step above the limit is refused.

Damping (both optional, default off):

* ``damping`` = zeta, a Kelvin-Voigt dashpot on every bonded or touching pair with relaxation
  time ``zeta d / c_p``: the highest lattice mode (angular frequency ~ 2 c_p / d) is damped at
  about ``zeta`` of critical, long waves hardly at all.  Physical meaning: internal friction
  (viscosity ``eta = zeta (K + 4G/3) d / c_p``).
* ``drag`` = a background viscous drag rate [1/s] on every free element (``F -= m * drag * v``),
  used to relax quasi-static tests; it is not a material property.
"""
from __future__ import annotations

import math
import time as _time
from typing import Callable

import numba as nb
import numpy as np

from . import layout as L
from .errors import UnstableTimeStep
from .kernel import (C_ADH_INTER, C_ALLB, C_DRAG, C_EQH, C_LX, C_LY, C_NCH, C_NITER, C_NQUIET, C_PMOD,
                     C_QKG, C_QKP, C_QKZ, C_QUIET, C_RAMP, C_SKIN2, C_STOP_BREAK, C_TVISC, FACE,
                     N_CTRL)
from .snapshot import Snapshot

DT_LIMIT = 0.5      # stable up to 0.5 d/c_p (hexagonal packing, with rotations)
DT_DEFAULT = 0.25   # default safety factor


class Integrator:
    def __init__(self, system, model, *, dt: float | None = None, dt_factor: float = DT_DEFAULT,
                 damping: float = 0.0, drag: float = 0.0, ramp_time: float = 0.0,
                 mean_stress_iterations: int = 2, parallel: bool = False,
                 stop_on_break: bool = False, source: str = "", dt_key: str = "run.dt",
                 uniform: bool | None = None, quiet_steps: bool = True):
        self.sys = system
        self.model = model
        # the quiet steps of an all-bonded block (QUIET in mcaframe/kernel/template/config.py):
        # exact, so on by default; off (False) runs passes 5 and 6 on every step, for A/B checks
        self.quiet_steps = bool(quiet_steps)
        mat = system.scene.materials
        cp = max(m.p_wave_speed(system.plane) for m in mat)
        self.cp = cp
        # stability: the P-wave limit of the hexagonal lattice, the uniform-spin mode
        # (dt < d / (2 sqrt 2 c_s), lower than 0.5 d/c_p for nu < 0), and the pair dashpot
        # (explicit viscous damping zeta shrinks the limit by sqrt(1 + zeta^2) - zeta)
        cs = max(math.sqrt(m.G / m.density) for m in mat)
        zeta = float(damping)
        # the dashpot's damping ratio grows with frequency: zeta at omega ~ 2 c_p / d (P mode),
        # 2 sqrt2 zeta c_s / c_p at the spin mode omega = 4 sqrt2 c_s / d
        zs = 2.0 * math.sqrt(2.0) * zeta * cs / cp
        self.dt_crit = min(DT_LIMIT * system.d / cp * (math.sqrt(1.0 + zeta * zeta) - zeta),
                           system.d / (2.0 * math.sqrt(2.0) * cs) * (math.sqrt(1.0 + zs * zs) - zs))
        if dt is None:
            lim = self.dt_crit * cp / system.d
            if not (0.0 < dt_factor <= lim):
                raise UnstableTimeStep(f"time-step factor above the stability limit {lim:.3f} d/c_p "
                                       f"(damping {zeta:g}, nu as given)",
                                       file=source, key="run.dt_factor", value=dt_factor,
                                       allowed=f"0 < dt_factor <= {lim:.3f}")
            dt = dt_factor * system.d / cp
        elif dt > self.dt_crit or dt <= 0.0:
            raise UnstableTimeStep(
                f"time step {dt:.3e} s is above the stability limit {self.dt_crit:.3e} s "
                f"(= {self.dt_crit * cp / system.d:.3f} d/c_p with d = {system.d:.3e} m, "
                f"c_p = {cp:.1f} m/s, damping {zeta:g})",
                file=source, key=dt_key, value=dt, allowed=f"0 < dt <= {self.dt_crit:.3e} s")
        self._check_adhesion_stiffness(system, model, dt, source)
        self.dt = float(dt)
        self.t = 0.0
        self.step = 0
        # one material and one element size (so one mass, one inertia and one face area): the
        # kernel's constant-coefficient path
        # (``uniform=False`` asks for the general path even then: the conformance kit, whose
        # two-element scenes test a law, not the core's paths, and whose kernel compiles in
        # 12-14 s instead of 16-18 s that way; tests/test_kernel_variants.py checks that the
        # paths agree)
        E = system.E
        self.uniform = bool(uniform is not False and system.n > 0
                            and np.all(system.EI[L.IMAT] == 0)
                            and all(np.all(E[f] == E[f, 0]) for f in (L.ERAD, L.EMASS, L.EJ))
                            and np.all(system.PF[L.PAREA]
                                       == system.PF.dtype.type(system.face_area)))
        # quiet steps (QUIET in mcaframe/kernel/template/config.py) are compiled for a block
        # whose pairs are all bonded at the start (a specimen, a body before contact); a scene
        # of bodies in contact does without them and their compile time
        self.quiet_steps = self.quiet_steps and bool(np.all(system.PI[L.QSTATE] == 1))
        one_body = system.n > 0 and bool(np.all(system.EI[L.IBODY] == system.EI[L.IBODY, 0]))
        # (the kernel's variant flags, for model.kernel; also for the serial twin of a
        # parallel run, runner._earns_its_compile)
        self.kernel_options = dict(uniform=self.uniform, quiet=self.quiet_steps,
                                   quiet_rows=self.quiet_steps and one_body,
                                   pair32=system.PF.dtype == np.float32)
        self.kernel = model.kernel(parallel=parallel, **self.kernel_options)
        el_vars, pair_vars, _ = model.state_layout()
        system.set_law_state(el_vars, pair_vars)
        system.adh_range = model.adhesion_range()
        system.skin = max(system.skin, 0.1 * system.d)
        ctrl = np.zeros(N_CTRL)
        ctrl[C_LX], ctrl[C_LY] = system.box
        ctrl[C_RAMP] = ramp_time
        ctrl[C_NITER] = mean_stress_iterations
        ctrl[C_TVISC] = damping * system.d / cp
        ctrl[C_SKIN2] = (0.5 * system.skin) ** 2
        ctrl[C_ADH_INTER] = 1.0 if model.adhesion_interbody_only else 0.0
        ctrl[C_DRAG] = drag
        ctrl[C_PMOD] = max(m.p_wave_modulus(system.plane) for m in mat)
        ctrl[C_STOP_BREAK] = 1.0 if stop_on_break else 0.0
        self.ctrl = ctrl
        # the two halves of every pair carry equal stresses (QFAST in the step template)
        ctrl[C_EQH] = 1.0 if self._halves_equal() else 0.0
        self.acc = np.zeros(len(L.ACC_FIELDS))
        self.on_break: Callable[["Integrator"], None] | None = None
        self.ke_presc0 = self._ke(prescribed=True)
        self._ke0 = self._ke()
        if model.adhesion_range() > 0.0:
            system.rebuild()

    @staticmethod
    def _check_adhesion_stiffness(system, model, dt, source):
        """A stiff attractive law (Lennard-Jones with a sub-nm equilibrium gap) is a spring of
        stiffness S k FACE between two elements (FACE = 2/sqrt 3, the opening per pair gap the
        kernel's adhesion law sees, mcaframe.kernel.control); explicit integration needs
        dt < 2 / omega, omega = sqrt(2 S k FACE / m).  Refuse a time step above 80 % of that."""
        law = model.law("adhesion")
        if law is None or law.stiffness is None:
            return
        k = float(law.stiffness(model.params["adhesion"])) * FACE * system.face_area
        m = float(system.E[L.EMASS].min())
        if k <= 0:
            return
        lim = 1.6 / math.sqrt(2.0 * k / m)      # 80 % of the velocity-Verlet limit omega dt = 2
        if dt > lim:
            raise UnstableTimeStep(
                f"the {law.name} adhesion law is too stiff for this time step: dt = {dt:.3e} s, "
                f"stable below {lim:.3e} s for its traction slope {k / system.face_area:.3e} Pa/m",
                file=source, key="laws.adhesion", value=law.name,
                allowed="a smaller run.dt / run.dt_factor, or a larger equilibrium_gap")

    # ---------------------------------------------------------------------------------------
    def advance(self, nsteps: int) -> int:
        """Advance exactly ``nsteps`` steps (rebuilding the neighbour list as needed).  Returns
        the number of bonds broken meanwhile."""
        s = self.sys
        b0 = self.acc[L.ABROKEN]
        left = int(nsteps)
        self._set_chunks()
        while left > 0:
            nb0 = self.acc[L.ABROKEN]
            self._set_all_bonded()
            self._set_quiet()
            done = self.kernel(left, self.dt, self.step, s.E, s.EI, s.PF, s.PI, s.off, s.adj,
                               s.ell, s.MAT, self.ctrl, *self.model.param_arrays(), s.ES, s.PS,
                               self.acc)
            self.step += done
            self.t = self.step * self.dt
            left -= done
            if self.on_break is not None and self.acc[L.ABROKEN] > nb0:
                self.on_break(self)
            if self._moved():
                s.rebuild()
        if not np.isfinite(s.E[L.EX]).all():
            raise FloatingPointError(f"the state became non-finite by step {self.step}")
        return int(self.acc[L.ABROKEN] - b0)

    def _set_all_bonded(self) -> None:
        # every pair bonded: the kernel may take its branch-free loops for this call (FASTB in
        # mcaframe/kernel/template/config.py; the pairs change only at rebuilds, between calls, or when a bond breaks,
        # which needs a fracture law, and with one those loops are not compiled)
        self.ctrl[C_ALLB] = 1.0 if bool((self.sys.PI[L.QSTATE] == 1).all()) else 0.0

    def _halves_equal(self) -> bool:
        PF = self.sys.PF
        return bool(np.array_equal(PF[L.PSA], PF[L.PSB]) and np.array_equal(PF[L.PTA], PF[L.PTB]))

    def _set_quiet(self) -> None:
        """The quiet-step slots of ``ctrl`` for the coming call: the laws' level Q when every
        pair is bonded (else 0: no quiet steps), and the geometry factors of the stress bound
        (mcaframe/kernel/template/config.py, QUIET)."""
        c = self.ctrl
        c[C_QUIET] = 0.0
        if not self.quiet_steps or c[C_ALLB] < 0.5:
            return
        q = self.model.quiet_level()
        s = self.sys
        if q is None or not q > 0.0 or s.E.shape[1] == 0:
            return
        if getattr(self, "_quiet_topology", None) != s.topology:
            # the factors follow the pair list (and the elements' sizes and materials, fixed in
            # a run): once per neighbour rebuild, not per call (2 ms at 40k elements)
            E, EI, PF, PI, MAT = s.E, s.EI, s.PF, s.PI, s.MAT
            n = E.shape[1]
            mi = EI[L.IMAT]
            i, j = PI[L.QI], PI[L.QJ]
            area = np.bincount(i, PF[L.PAREA], n) + np.bincount(j, PF[L.PAREA], n)
            deg = np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
            rv = E[L.ERAD] * MAT[mi, L.MRHO] / E[L.EMASS]     # R_i / V_i, as pass 5
            self._quiet_factors = (float(np.max(rv * area)),
                                   float(np.max(np.abs(MAT[mi, L.MWP]) * deg)),
                                   float(np.max(np.abs(MAT[mi, L.MWZ]))))
            self._quiet_topology = s.topology
        c[C_QKG], c[C_QKP], c[C_QKZ] = self._quiet_factors
        c[C_QUIET] = q

    @property
    def quiet_step_count(self) -> int:
        """The steps so far on which the kernel skipped passes 5 and 6 (quiet steps)."""
        return int(self.ctrl[C_NQUIET])

    def _set_chunks(self) -> None:
        # the parallel kernel cuts each loop into 4 contiguous chunks per thread (the passes of
        # mcaframe/kernel/template/passes.py)
        self.ctrl[C_NCH] = 4 * nb.get_num_threads()

    def compile(self) -> float:
        """Compile the kernel now (a zero-step call); returns the seconds it took (about 0 when
        this combination of laws was already compiled in this process)."""
        s = self.sys
        self._set_chunks()
        self._set_all_bonded()
        self._set_quiet()
        t0 = _time.perf_counter()
        self.kernel(0, self.dt, self.step, s.E, s.EI, s.PF, s.PI, s.off, s.adj, s.ell, s.MAT,
                    self.ctrl, *self.model.param_arrays(), s.ES, s.PS,
                    self.acc)
        return _time.perf_counter() - t0

    # --- checkpoint state ---------------------------------------------------------------------
    def state(self) -> tuple[dict, dict]:
        """Everything needed to continue the run: (groups of named arrays, JSON metadata)."""
        s = self.sys
        groups = {
            "elements": {n: s.E[k].copy() for k, n in enumerate(L.E_FIELDS)},
            "element_ints": {n: s.EI[k].copy() for k, n in enumerate(L.EI_FIELDS)},
            "pairs": {n: s.PF[k].copy() for k, n in enumerate(L.P_FIELDS)},
            "pair_ints": {n: s.PI[k].copy() for k, n in enumerate(L.PI_FIELDS)},
            "integrator": {"acc": self.acc.copy(), "ctrl": self.ctrl.copy()},
            "law_params": {f: np.asarray(v).copy() for f, v in self.model.params.items()},
        }
        if s.ES.shape[0]:
            groups["law_state_elements"] = {n: s.ES[k].copy() for k, n in enumerate(s.es_names)}
        if s.PS.shape[0]:
            groups["law_state_pairs"] = {n: s.PS[k].copy() for k, n in enumerate(s.ps_names)}
        meta = {"step": int(self.step), "dt": self.dt, "ke_presc0": self.ke_presc0,
                "ke0": self._ke0, "n": s.n,
                "acc_fields": list(L.ACC_FIELDS), "laws": self.model.describe()}
        return groups, meta

    def load_state(self, groups: dict, meta: dict, source: str = "checkpoint"):
        """Continue from a checkpoint's state.  Everything is checked before the state is
        touched: the shapes of the arrays, the element and material indices (the kernel does not
        check bounds), and the stored time step against the stability limit of this material
        (a damaged or crafted checkpoint gives a UserError, never a run that blows up)."""
        from .errors import UserError
        s = self.sys

        def bad(what):
            return UserError(f"damaged checkpoint: {what}", file=source,
                             allowed="a checkpoint written by 'mcaframe run' for this recipe")

        try:
            if int(meta["n"]) != s.n:
                raise UserError("checkpoint does not match the recipe's scene", file=source,
                                value=f"{meta['n']} elements, the recipe builds {s.n}")
            E = np.stack([groups["elements"][n] for n in L.E_FIELDS]).astype(s.dtype)
            EI = np.stack([groups["element_ints"][n] for n in L.EI_FIELDS]).astype(np.int32)
            PF = np.stack([groups["pairs"][n] for n in L.P_FIELDS]).astype(s.pair_dtype)
            PI = np.stack([groups["pair_ints"][n] for n in L.PI_FIELDS]).astype(np.int32)
            acc = np.asarray(groups["integrator"]["acc"], np.float64)
            saved = np.asarray(groups["integrator"]["ctrl"], np.float64)
            dt, step = float(meta["dt"]), int(meta["step"])
            ke_presc0, ke0 = float(meta["ke_presc0"]), float(meta["ke0"])
        except KeyError as e:
            raise UserError(f"checkpoint lacks the field {e}", file=source,
                            allowed="a checkpoint written by this version of mcaframe") from None
        except (ValueError, TypeError) as e:
            raise bad(f"arrays or values of the wrong shape or type ({e})") from None
        if E.shape != (len(L.E_FIELDS), s.n) or EI.shape != (len(L.EI_FIELDS), s.n):
            raise bad(f"element arrays of shape {E.shape[1:]}, the scene has {s.n} elements")
        if PF.ndim != 2 or PI.shape != (len(L.PI_FIELDS), PF.shape[1]):
            raise bad("pair arrays of different lengths")
        if acc.shape != self.acc.shape or saved.ndim != 1 or not 0 < len(saved) <= N_CTRL:
            raise bad("integrator arrays of the wrong length")
        nmat = len(s.scene.materials)
        if s.n and ((PI[L.QI] < 0).any() or (PI[L.QI] >= s.n).any()
                    or (PI[L.QJ] < 0).any() or (PI[L.QJ] >= s.n).any()):
            raise bad("pair element indices out of range")
        if s.n and ((EI[L.IMAT] < 0).any() or (EI[L.IMAT] >= nmat).any()):
            raise bad("element material indices out of range")
        if step < 0:
            raise bad(f"negative step number {step}")
        if not (math.isfinite(dt) and 0.0 < dt <= self.dt_crit):
            raise bad(f"stored time step {dt!r} s is not within the stability limit "
                      f"0 < dt <= {self.dt_crit:.3e} s of this material")
        try:
            self._check_adhesion_stiffness(s, self.model, dt, source)
        except UserError as e:
            raise bad(f"stored time step {dt!r} s: {e}") from None
        params = {}
        for f, v in groups.get("law_params", {}).items():
            v = np.asarray(v, np.float64)
            if f not in self.model.params or v.shape != np.shape(self.model.params[f]):
                raise UserError(f"the checkpoint's {f} parameters (shape {v.shape}) do not fit "
                                "the recipe's laws", file=source,
                                allowed="the recipe the checkpoint was written with")
            params[f] = v.copy()
        ES = self._law_state(groups, "law_state_elements", s.es_names, s.n, bad, source)
        PS = self._law_state(groups, "law_state_pairs", s.ps_names, PF.shape[1], bad, source)
        s.E, s.EI = np.ascontiguousarray(E), np.ascontiguousarray(EI)
        s.ES, s.PS = ES, PS
        s.PF, s.PI = np.ascontiguousarray(PF), np.ascontiguousarray(PI)
        s._csr()
        self.acc[:] = acc
        n = min(len(saved), N_CTRL)     # (checkpoints from before C_NCH have one entry less)
        self.ctrl[:n] = saved[:n]
        # the equal-halves flag (QFAST) as the run left it, and never where the stored halves
        # differ (a checkpoint from before the flag, or a crafted one)
        eq = self._halves_equal()
        self.ctrl[C_EQH] = 1.0 if eq and (n <= C_EQH or saved[C_EQH] > 0.5) else 0.0
        self.model.params.update(params)
        self.dt = dt
        self.step = step
        self.t = self.step * self.dt
        self.ke_presc0, self._ke0 = ke_presc0, ke0

    @staticmethod
    def _law_state(groups, gname, names, n, bad, source):
        """The law-state rows ``names`` of checkpoint group ``gname``, each of length n."""
        from .errors import UserError
        g = groups.get(gname, {})
        if set(g) != set(names):
            raise UserError(f"the checkpoint's law state {sorted(g)} does not fit the recipe's "
                            f"laws, which keep {list(names)}", file=source, key=gname,
                            allowed="the recipe the checkpoint was written with")
        try:
            rows = [np.asarray(g[k], np.float64) for k in names]
        except (ValueError, TypeError) as e:
            raise bad(f"law state of the wrong type ({e})") from None
        if any(r.shape != (n,) for r in rows):
            raise bad(f"law state rows of the wrong length (expected {n})")
        return np.ascontiguousarray(np.stack(rows)) if rows else np.zeros((0, n))

    def _moved(self) -> bool:
        E = self.sys.E
        dx = E[L.EX] - E[L.EX0]
        dy = E[L.EY] - E[L.EY0]
        Lx, Ly = self.sys.box
        if Lx > 0:
            dx -= Lx * np.floor(dx / Lx + 0.5)
        if Ly > 0:
            dy -= Ly * np.floor(dy / Ly + 0.5)
        return bool((dx * dx + dy * dy).max() > self.ctrl[C_SKIN2])

    def run(self, nsteps: int, every: int = 0, callback: Callable[["Integrator"], None] | None = None,
            progress: Callable[[int, int, float], None] | None = None):
        """Run ``nsteps`` steps, calling ``callback(self)`` at every step number that is a
        multiple of ``every`` (counted from step 0, so a run continued from any step calls it
        where the uninterrupted run did) and at the end."""
        t0 = _time.perf_counter()
        chunk = every if every > 0 else nsteps
        done = 0
        self.request_stop = False
        while done < nsteps and not self.request_stop:
            k = min(chunk - self.step % chunk if every > 0 else chunk, nsteps - done)
            self.advance(k)
            done += k
            if callback is not None:
                callback(self)
            if progress is not None:
                progress(done, nsteps, _time.perf_counter() - t0)

    # --- observables ------------------------------------------------------------------------
    def _ke(self, prescribed: bool | None = None) -> float:
        E, EI = self.sys.E, self.sys.EI
        ke = 0.5 * E[L.EMASS] * (E[L.EVX] ** 2 + E[L.EVY] ** 2) + 0.5 * E[L.EJ] * E[L.EOM] ** 2
        if prescribed is None:
            return float(ke.sum())
        m = EI[L.IBC] != 0
        return float(ke[m].sum() if prescribed else ke[~m].sum())

    def elastic_energy(self) -> float:
        """Stored elastic energy of the many-body law (the potential of the pair forces).

        With d sigma_ij = 2G d eps_ij + A d sigma_m, d sigma_zz = zz d sigma_m and
        sigma_m = w_p sum_j sigma_ij + w_z sigma_zz, the work of the pair stresses on an element's
        own half strains, S R sum_j (sigma_ij d eps_ij + tau_ij d gamma_ij), is the differential of

            U_i = S R / (4 G) [ sum_j (sigma_ij^2 + (q_ij / R) tau_ij^2) - (A / w_p) sigma_m^2
                                + (w_z / w_p) sigma_zz^2 ]

        (the shear work is done over the lever arm q_ij = R (1 + eps_ij))

        (exact for any number of neighbours; for homogeneous strain it equals the continuum
        Omega h sigma:eps / 2).  Unlike the element-tensor energy it also holds for surface
        elements, so the energy balance closes."""
        s = self.sys
        E, EI, MAT, PF, PI = s.E, s.EI, s.MAT, s.PF, s.PI
        live = (PI[L.QSTATE] == 1) | (PI[L.QSTATE] == 2)
        i, j = PI[L.QI, live], PI[L.QJ, live]
        q = np.zeros(s.n)
        np.add.at(q, i, PF[L.PSA, live] ** 2 + (1.0 + PF[L.PEA, live]) * PF[L.PTA, live] ** 2)
        np.add.at(q, j, PF[L.PSB, live] ** 2 + (1.0 + PF[L.PEB, live]) * PF[L.PTB, live] ** 2)
        mat = EI[L.IMAT]
        G, A, wp, wz = MAT[mat, L.MG], MAT[mat, L.MA], MAT[mat, L.MWP], MAT[mat, L.MWZ]
        sm, szz = E[L.ESM], E[L.ESZZ]
        many = self.model.mean_stress
        corr = (-(A / wp) * sm ** 2 + (wz / wp) * szz ** 2) if many else 0.0
        return float((E[L.ERAD] * s.face_area / (4.0 * G) * (q + corr)).sum())

    def energies(self) -> dict[str, float]:
        a = self.acc
        ke = self._ke()
        ke_p = self._ke(prescribed=True)
        el = self.elastic_energy()
        out = {
            "kinetic": ke,
            "elastic": el,
            "plastic_dissipation": float(a[L.APLAS]),
            "fracture_energy": float(a[L.AFRAC]),
            "adhesion_work": float(a[L.AADH]),
            "friction_dissipation": float(a[L.AFRIC]),
            "contact_dissipation": float(a[L.ACONT]),
            "damping_dissipation": float(a[L.ADAMP]),
            "adhesion_release": float(a[L.AREL]),
            "internal_work": float(a[L.AWINT]),
            "external_work": float(a[L.AWEXT]) + ke_p - self.ke_presc0,
        }
        parts = (el + ke - self._ke0 + out["plastic_dissipation"] + out["fracture_energy"]
                 + out["adhesion_work"] + out["friction_dissipation"] + out["contact_dissipation"]
                 + out["damping_dissipation"] + out["adhesion_release"])
        out["balance_residual"] = out["external_work"] - parts
        return out

    def reactions(self) -> dict[str, float]:
        a = self.acc
        return {"fixed_fx": float(a[L.ARXF]), "fixed_fy": float(a[L.ARYF]),
                "driven_fx": float(a[L.ARXD]), "driven_fy": float(a[L.ARYD])}

    def snapshot(self, event: str = "cadence", scalars: dict | None = None) -> Snapshot:
        E, EI, PF, PI = self.sys.E, self.sys.EI, self.sys.PF, self.sys.PI
        el = {
            "x": np.stack([E[L.EX], E[L.EY]], axis=1).copy(),
            "v": np.stack([E[L.EVX], E[L.EVY]], axis=1).copy(),
            "theta": E[L.ETH].copy(), "omega": E[L.EOM].copy(), "radius": E[L.ERAD].copy(),
            "body": EI[L.IBODY].copy(), "group": EI[L.IGROUP].astype(np.int8),
            "material": EI[L.IMAT].copy(),
            "stress": np.stack([E[L.ESXX], E[L.ESYY], E[L.ESXY]], axis=1).copy(),
            "szz": E[L.ESZZ].copy(), "sm": E[L.ESM].copy(), "seq": E[L.ESEQ].copy(),
            "eps_p": E[L.EEPS].copy(),
        }
        state = PI[L.QSTATE].astype(np.int8).copy()
        far = (state == 2) & (PI[L.QSUB] == L.OPEN) & (PF[L.PGAP] > self.model.adhesion_range())
        state[far] = 0
        pairs = {"pi": PI[L.QI].copy(), "pj": PI[L.QJ].copy(), "state": state}
        s = self.sys
        for k, n in enumerate(s.es_names):           # law state, by family.name
            el[n] = s.ES[k].copy()
        for k, n in enumerate(s.ps_names):
            pairs[n] = s.PS[k].copy()
        return Snapshot(step=self.step, time=self.t, elements=el, pairs=pairs,
                        scalars=dict(scalars or {}), box=self.sys.box, event=event)
