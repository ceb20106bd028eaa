"""The simulated system: element and pair state arrays, bonds and the neighbour list.

Built from a :class:`SceneData` (positions, bodies, groups, boundary conditions, materials).
Initial bonds join lattice neighbours of the same body (distance ``< d (1 + bond_tol)``); there are
never bonds between different bodies, so the asperity interface starts unbonded.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import layout as L
from .lattice import cell_area, face_area
from .neighbours import build_csr, build_ell, find_pairs


@dataclass
class Material:
    """Isotropic elastic constants and density (SI)."""
    density: float
    youngs_modulus: float
    poisson_ratio: float

    @property
    def G(self) -> float:
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))

    @property
    def K(self) -> float:
        return self.youngs_modulus / (3.0 * (1.0 - 2.0 * self.poisson_ratio))

    def p_wave_modulus(self, plane: str = "strain") -> float:
        """K + 4G/3 (plane strain); E / (1 - nu^2) (plane stress)."""
        if plane == "stress":
            return self.youngs_modulus / (1.0 - self.poisson_ratio ** 2)
        return self.K + 4.0 * self.G / 3.0

    def p_wave_speed(self, plane: str = "strain") -> float:
        return math.sqrt(self.p_wave_modulus(plane) / self.density)

    def row(self, plane: str = "strain") -> np.ndarray:
        """Material-table row (layout.M_FIELDS) for the many-body law.

        Plane strain: ``A = 1 - 2G/(3K)``, ``Km = K``, sigma_zz += A dsm, sigma_mean the 3D mean.
        Plane stress: ``K2 = E / (2 (1 - nu))``, ``A = 1 - G/K2``, ``Km = K2``, sigma_zz = 0,
        sigma_mean the 2D mean (formalism section 3.2)."""
        G, K = self.G, self.K
        r = np.zeros(len(L.M_FIELDS))
        r[L.MRHO] = self.density
        r[L.MG] = G
        r[L.MK] = K
        r[L.ME] = self.youngs_modulus
        r[L.MNU] = self.poisson_ratio
        if plane == "stress":
            K2 = self.youngs_modulus / (2.0 * (1.0 - self.poisson_ratio))
            r[L.MA] = 1.0 - G / K2
            r[L.MKM] = K2
            r[L.MZZ] = 0.0
            r[L.MWP] = 1.0 / L.NC
            r[L.MWZ] = 0.0
        else:
            r[L.MA] = 1.0 - 2.0 * G / (3.0 * K)
            r[L.MKM] = K
            r[L.MZZ] = r[L.MA]
            r[L.MWP] = 2.0 / (3.0 * L.NC)
            r[L.MWZ] = 1.0 / 3.0
        return r


@dataclass
class SceneData:
    """Geometry and boundary conditions of a scene, before any law is attached."""
    x: np.ndarray                 # (N, 2) positions
    d: float                      # element size (diameter) [m]
    thickness: float              # out-of-plane thickness h [m]
    body: np.ndarray              # (N,) int32
    group: np.ndarray             # (N,) int8: 0 free, 1 fixed, 2 driven
    bcmask: np.ndarray            # (N,) int32: layout.BC_X | BC_Y | BC_ROT
    bcv: np.ndarray               # (N, 2) prescribed velocity (multiplied by the ramp)
    materials: list[Material]
    material: np.ndarray          # (N,) int32
    box: tuple[float, float] = (0.0, 0.0)   # periodic lengths (0 = open)
    bond_tol: float = 0.02
    info: dict = field(default_factory=dict)  # scene-specific masks/values for its analysis


class System:
    """State arrays (structure of arrays) plus the neighbour list."""

    def __init__(self, scene: SceneData, plane: str = "strain", dtype=np.float64,
                 pair_dtype=None):
        self.scene = scene
        n = scene.x.shape[0]
        if n == 0:
            raise ValueError("scene has no elements")
        self.n = n
        self.d = scene.d
        self.h = scene.thickness
        self.box = (float(scene.box[0]), float(scene.box[1]))
        self.plane = plane
        self.MAT = np.array([m.row(plane) for m in scene.materials])
        # the element state's type, and the pair state's (by default the same; run.precision
        # "mixed": float64 elements, float32 pairs, see PAIR32 in the step template)
        self.dtype = np.dtype(dtype)
        self.pair_dtype = np.dtype(dtype if pair_dtype is None else pair_dtype)
        E = np.zeros((len(L.E_FIELDS), n))
        R = 0.5 * scene.d
        mat = np.asarray(scene.material, np.int32)
        rho = self.MAT[mat, L.MRHO]
        vol = cell_area(scene.d) * scene.thickness
        E[L.EX], E[L.EY] = scene.x[:, 0], scene.x[:, 1]
        if self.box[0] > 0:
            E[L.EX] = np.mod(E[L.EX], self.box[0])
        if self.box[1] > 0:
            E[L.EY] = np.mod(E[L.EY], self.box[1])
        E[L.EMASS] = rho * vol
        E[L.EJ] = 0.5 * E[L.EMASS] * R * R          # equivalent disk (seed section 1, item 2)
        E[L.ERAD] = R
        E[L.EBCVX], E[L.EBCVY] = scene.bcv[:, 0], scene.bcv[:, 1]
        E[L.EMSC] = 1.0
        EI = np.zeros((len(L.EI_FIELDS), n), np.int32)
        EI[L.IBODY] = scene.body
        EI[L.IGROUP] = scene.group
        EI[L.IMAT] = mat
        EI[L.IBC] = scene.bcmask
        self.E, self.EI = E.astype(self.dtype), EI
        self.face_area = face_area(scene.d, scene.thickness)
        self.cell_volume = vol
        self.skin = 0.5 * scene.d   # < sqrt(3) - 1 - bond_tol: no second neighbours in the list
        self.adh_range = 0.0
        self._initial_pairs()
        self.set_law_state((), ())

    def set_law_state(self, element_vars, pair_vars) -> None:
        """Allocate the law state (float64 rows ``ES[k, element]``, ``PS[k, pair]``), every
        entry at its variable's initial value; ``*_vars``: ``(family, StateVar)`` in row order
        (:meth:`Model.state_layout`)."""
        self.es_names = tuple(f"{f}.{v.name}" for f, v in element_vars)
        self.ps_names = tuple(f"{f}.{v.name}" for f, v in pair_vars)
        es0 = np.array([float(v.initial) for _, v in element_vars], np.float64)
        self.ps_init = np.array([float(v.initial) for _, v in pair_vars], np.float64)
        self.ES = np.ascontiguousarray(np.repeat(es0[:, None], self.n, axis=1))
        self.PS = np.ascontiguousarray(np.repeat(self.ps_init[:, None], self.PF.shape[1], axis=1))

    # ---------------------------------------------------------------------------------------
    def search_radius(self) -> float:
        return self.d * (1.0 + self.scene.bond_tol) + self.skin + self.adh_range

    def _initial_pairs(self):
        E = self.E
        rc = self.search_radius()
        pi, pj, r = find_pairs(E[L.EX].copy(), E[L.EY].copy(), rc, *self.box)
        same = self.EI[L.IBODY, pi] == self.EI[L.IBODY, pj]
        bonded = same & (r < self.d * (1.0 + self.scene.bond_tol))
        P = pi.shape[0]
        PF = np.zeros((len(L.P_FIELDS), P))
        PI = np.zeros((len(L.PI_FIELDS), P), np.int32)
        PI[L.QI], PI[L.QJ] = pi, pj
        PI[L.QSTATE] = np.where(bonded, 1, 2)
        gap = r - self.d
        touching = ~bonded & (gap <= 1e-9 * self.d)
        PI[L.QSUB] = np.where(bonded | touching, L.TOUCHING, L.OPEN)
        PF[L.PGAP] = np.where(bonded | touching, 0.0, gap)
        self._set_geometry(PF, pi, pj, r)
        PF[L.PAREA] = self.face_area
        self.PF, self.PI = PF.astype(self.pair_dtype), PI
        self.nbond0 = int(bonded.sum())
        bb = self.EI[L.IBODY, pi[bonded]]
        self.bonds0_by_body = {int(k): int(v) for k, v in zip(*np.unique(bb, return_counts=True))}
        for k in np.unique(self.EI[L.IBODY]):
            self.bonds0_by_body.setdefault(int(k), 0)
        np.add.at(self.EI[L.INB0], pi[bonded], 1)
        np.add.at(self.EI[L.INB0], pj[bonded], 1)
        self._csr()
        self.E[L.EX0], self.E[L.EY0] = self.E[L.EX], self.E[L.EY]

    def _set_geometry(self, PF, pi, pj, r, cols=None):
        E = self.E
        dx = E[L.EX, pj] - E[L.EX, pi]
        dy = E[L.EY, pj] - E[L.EY, pi]
        if self.box[0] > 0:
            dx -= self.box[0] * np.floor(dx / self.box[0] + 0.5)
        if self.box[1] > 0:
            dy -= self.box[1] * np.floor(dy / self.box[1] + 0.5)
        sl = slice(None) if cols is None else cols
        PF[L.PRP, sl] = r
        PF[L.PNX, sl] = dx / r
        PF[L.PNY, sl] = dy / r

    def _csr(self):
        self.off, self.adj = build_csr(self.n, self.PI[L.QI].copy(), self.PI[L.QJ].copy())
        # (the interior elements' entries as fixed-width rows, for the mean-stress pass)
        self.ell = build_ell(self.off, self.adj, L.NC)
        # every change of the pair list passes here (first search, rebuild, checkpoint): its
        # count keys what is derived from the topology (Integrator._set_quiet's factors)
        self.topology = getattr(self, "topology", 0) + 1

    def rebuild(self):
        """Verlet-list rebuild: keep every pair that carries state (bonded, touching, or open
        within range), add new candidate pairs as unbonded/open with the gap measured from the
        free-surface positions, drop open pairs out of range."""
        E, PF, PI = self.E, self.PF, self.PI
        rc = self.search_radius()
        n = self.n
        if not (np.isfinite(E[L.EX]).all() and np.isfinite(E[L.EY]).all()):
            raise FloatingPointError("element positions became non-finite")
        ext = max(np.ptp(E[L.EX]), np.ptp(E[L.EY]))
        ext0 = max(np.ptp(self.scene.x[:, 0]), np.ptp(self.scene.x[:, 1]), self.d)
        if ext > 1000.0 * ext0:
            raise FloatingPointError(f"the system blew up: it spans {ext:.3e} m, "
                                     f"{ext / ext0:.0f} x its initial size")
        ci, cj, cr = find_pairs(E[L.EX].copy(), E[L.EY].copy(), rc, *self.box)
        old_key = PI[L.QI].astype(np.int64) * n + PI[L.QJ]
        new_key = ci.astype(np.int64) * n + cj
        keep = (PI[L.QSTATE] == 1) | ((PI[L.QSTATE] == 2) & (PI[L.QSUB] == L.TOUCHING))
        keep |= np.isin(old_key, new_key, assume_unique=True)
        add = ~np.isin(new_key, old_key, assume_unique=True)
        ai, aj, ar = ci[add], cj[add], cr[add]
        PFn = np.zeros((PF.shape[0], ai.shape[0]), PF.dtype)
        PIn = np.zeros((PI.shape[0], ai.shape[0]), np.int32)
        PIn[L.QI], PIn[L.QJ] = ai, aj
        PIn[L.QSTATE] = 2
        R = E[L.ERAD]
        qfi = R[ai] * (1.0 + E[L.EEFREE, ai])
        qfj = R[aj] * (1.0 + E[L.EEFREE, aj])
        gap = ar - (qfi + qfj)
        PIn[L.QSUB] = np.where(gap > 0.0, L.OPEN, L.TOUCHING)
        PFn[L.PGAP] = np.maximum(gap, 0.0)
        PFn[L.PEA] = E[L.EEFREE, ai]
        PFn[L.PEB] = E[L.EEFREE, aj]
        PFn[L.PAREA] = self.face_area
        self._set_geometry(PFn, ai, aj, ar)
        PF = np.concatenate([PF[:, keep], PFn], axis=1)
        PI = np.concatenate([PI[:, keep], PIn], axis=1)
        key = PI[L.QI].astype(np.int64) * n + PI[L.QJ]
        o = np.argsort(key, kind="mergesort")
        self.PF = np.ascontiguousarray(PF[:, o])
        self.PI = np.ascontiguousarray(PI[:, o])
        if self.PS.shape[0]:
            # law pair state follows its pairs; new pairs start at the initial values
            new = np.repeat(self.ps_init[:, None], ai.shape[0], axis=1)
            self.PS = np.ascontiguousarray(np.concatenate([self.PS[:, keep], new], axis=1)[:, o])
        else:
            self.PS = np.zeros((0, self.PF.shape[1]))
        self._csr()
        E[L.EX0], E[L.EY0] = E[L.EX], E[L.EY]

    # ---------------------------------------------------------------------------------------
    def n_bonded(self) -> int:
        return int((self.PI[L.QSTATE] == 1).sum())
