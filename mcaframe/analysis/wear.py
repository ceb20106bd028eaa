"""Wear analysis: connected components of the bond network, fragments, transferred material.

Rules (also in ``docs/wear.md``):

* The **bond graph** has the elements as vertices and the intact pairs (``state == BONDED``) as
  edges.  Its connected components are found by union-find (:func:`bonded_components`).
* The **base** of a body is its elements with group ``FIXED`` or ``DRIVEN``: the outer layers the
  boundary conditions hold.  A component that holds a base element of some body is *anchored*
  to that body.
* A **fragment** (wear particle) is a component with no base element of any body.  Its *owner*
  is the body most of its elements belong to (ties: the lowest body id).  Fragments of more
  than one body cannot form (no bonds are made between bodies), so ownership is only a guard.
* **Worn material of body A** = the elements of A in components that contain no base element
  of A.  Normally that is just A's share of the fragments.  A's elements in a component anchored
  only by *another* body's base ("welded" material) can only appear if bonds form between
  bodies; they are counted as worn, reported separately (``welded_*``), and produce a warning.
* A fragment owned by A is **transferred to B** ("carried by B") when at least one UNBONDED pair
  (contact or adhesive pair) joins one of its elements to an element of a component anchored to
  a body B != A.  With several such bodies, the one with the most contact pairs carries it.
  A fragment touching nothing, only other fragments, or only its own body's anchored material
  is **free debris**.  Contacts are direct only: a fragment stuck to a fragment that is stuck to
  B is free debris (see docs/wear.md).
* **Broken bonds** of a body = initial intra-body bonded pairs - current intra-body bonded
  pairs.  The initial count must be passed in (:func:`count_bonds_per_body` at step 0).
* Areas are per unit thickness [m^2] (sum of element areas Omega_i; Omega = (sqrt(3)/2) d^2 for
  the hexagonal packing); masses are area * thickness * density [kg].
"""
from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass, field
from typing import Mapping

import numba
import numpy as np

from mcaframe.snapshot import BONDED, DRIVEN, FIXED, UNBONDED

from .. import _numba_cache as _nbc

# a read-only package and HOME: Numba's cache goes to a private temporary folder (one warning)
_nbc.install_fallback_locator()

__all__ = [
    "bonded_components",
    "connected_components",
    "count_bonds_per_body",
    "hexagonal_element_area",
    "Fragment",
    "BodyWear",
    "WearReport",
    "analyze_wear",
    "analyze_snapshot",
]


# ---------------------------------------------------------------------------------------------
# Union-find (the only jitted code: arrays in, arrays out)
#
# Kept instead of scipy.sparse.csgraph.connected_components (issue 22): SciPy gives the same
# labels (with the same input checks, and its labels already come in lowest-index order), but is
# slower at every size measured (benchmarks/bench_libraries.py, median of 9 interleaved rounds,
# 4 runs on the shared 2-vCPU VM): 7.6-10x on the default asperity scene (2958 elements, 8496
# bonds: 0.21-0.28 ms here, 1.3-2.5 ms), 2.3-3.1x on a 40k-element lattice, 1.05-1.6x on 640k;
# the whole analyze_wear of the scene 1.9-2.4x (2.2-2.6 ms -> 3.7-6.0 ms, once per load-curve
# row); its first call in a run (numba already started) 0.10-0.13 s against 0.02 s.  See benchmarks/README.md, bench_libraries.py.
# ---------------------------------------------------------------------------------------------
@numba.njit(cache=True, nogil=True)
def _find(parent, i):
    root = i
    while parent[root] != root:
        root = parent[root]
    while parent[i] != root:          # path compression
        nxt = parent[i]
        parent[i] = root
        i = nxt
    return root


@numba.njit(cache=True, nogil=True)
def bonded_components(n, pi, pj, state, bonded):
    """Connected components of the graph whose edges are the pairs with ``state == bonded``.

    Union by size with path compression.  Returns ``(labels, n_components)``: ``labels`` is an
    (n,) int32 array of component ids 0..n_components-1, numbered in order of each component's
    lowest element index (deterministic).
    """
    parent = np.arange(n, dtype=np.int32)
    size = np.ones(n, dtype=np.int32)
    for k in range(pi.shape[0]):
        if state[k] != bonded:
            continue
        a = _find(parent, pi[k])
        b = _find(parent, pj[k])
        if a == b:
            continue
        if size[a] < size[b]:
            a, b = b, a
        parent[b] = a
        size[a] += size[b]
    labels = np.empty(n, dtype=np.int32)
    root_label = np.full(n, -1, dtype=np.int32)
    nc = 0
    for i in range(n):
        r = _find(parent, i)
        if root_label[r] < 0:
            root_label[r] = nc
            nc += 1
        labels[i] = root_label[r]
    return labels, nc


def connected_components(n: int, pi, pj, state) -> tuple[np.ndarray, int]:
    """Components of the intact-bond graph (``state == BONDED``); see :func:`bonded_components`."""
    pi = np.ascontiguousarray(pi, dtype=np.int32)
    pj = np.ascontiguousarray(pj, dtype=np.int32)
    state = np.ascontiguousarray(state, dtype=np.int8)
    if not (pi.shape == pj.shape == state.shape):
        raise ValueError(f"pi, pj, state must have the same length, got {pi.shape}, {pj.shape}, {state.shape}")
    if pi.size and (min(pi.min(), pj.min()) < 0 or max(pi.max(), pj.max()) >= n):
        raise ValueError("pair indices out of range 0..n-1")
    labels, nc = bonded_components(int(n), pi, pj, state, np.int8(BONDED))
    return labels, int(nc)


def count_bonds_per_body(body, pi, pj, state) -> dict[int, int]:
    """Number of BONDED pairs whose two elements belong to the same body, per body id.

    Call it on the initial configuration and pass the result to :func:`analyze_wear` as
    ``initial_bonds_per_body``.
    """
    body = np.asarray(body)
    pi = np.asarray(pi)
    pj = np.asarray(pj)
    m = (np.asarray(state) == BONDED) & (body[pi] == body[pj])
    ids = np.unique(body)
    b = body[pi[m]]
    return {int(k): int(np.count_nonzero(b == k)) for k in ids}


def hexagonal_element_area(d: float) -> float:
    """Element area of the close-packed hexagonal lattice, Omega = (sqrt(3)/2) d^2 [m^2/m]."""
    return 0.5 * np.sqrt(3.0) * d * d


# ---------------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------------
@dataclass
class Fragment:
    """One wear particle (a bonded component with no base element)."""
    label: int                      # component id in WearReport.labels
    owner: int                      # body most of its elements belong to
    n_elements: int
    area: float                     # [m^2 per unit thickness]
    mass: float                     # [kg] for the given thickness
    status: str                     # "transferred" or "free"
    carried_by: int | None          # body it is in contact with (status "transferred")
    n_contacts: int                 # UNBONDED pairs joining it to anchored material of carried_by
    centroid: tuple[float, float]   # [m]; circular mean along periodic axes
    elements_by_body: dict[int, int] = field(default_factory=dict)


@dataclass
class BodyWear:
    """Wear figures of one body."""
    body: int
    n_elements: int
    n_base: int
    worn_elements: int              # elements not connected to the body's own base
    worn_area: float                # [m^2 per unit thickness]
    worn_mass: float                # [kg]
    n_fragments: int                # fragments owned by this body
    fragment_sizes: list[int]       # element counts (of this body) per fragment, descending
    transferred_area: dict[int, float]   # {carrier body: area of this body's fragments it carries}
    transferred_mass: dict[int, float]
    free_debris_area: float
    free_debris_mass: float
    welded_area: float              # guard: material bonded to another body's base only
    welded_mass: float
    initial_bonds: int | None
    current_bonds: int              # BONDED pairs inside this body now
    broken_bonds: int | None        # initial - current (None if initial not given)


@dataclass
class WearReport:
    """Result of :func:`analyze_wear`.  ``to_dict()`` gives JSON-friendly values."""
    n_elements: int
    n_components: int
    element_area: float             # mean element area Omega [m^2 per unit thickness]
    thickness: float                # [m]
    bodies: dict[int, BodyWear]
    fragments: list[Fragment]       # sorted by size, largest first
    worn_area: float
    worn_mass: float
    n_fragments: int
    fragment_sizes: list[int]       # descending
    transferred_area: float
    transferred_mass: float
    free_debris_area: float
    free_debris_mass: float
    welded_area: float
    broken_bonds: int | None
    inter_body_bonds: int           # guard: bonded pairs between different bodies (should be 0)
    mixed_components: int           # guard: components holding several bodies (should be 0)
    warnings: list[str] = field(default_factory=list)
    labels: np.ndarray | None = field(default=None, repr=False)   # (N,) component of each element
    is_fragment_element: np.ndarray | None = field(default=None, repr=False)  # (N,) bool

    @property
    def largest_fragment_elements(self) -> int:
        return self.fragment_sizes[0] if self.fragment_sizes else 0

    @property
    def largest_fragment_area(self) -> float:
        return self.fragments[0].area if self.fragments else 0.0

    def to_dict(self) -> dict:
        """Plain Python values only (int/float/str/list/dict with str keys); arrays left out."""
        def conv(v):
            if isinstance(v, dict):
                return {str(k): conv(x) for k, x in v.items()}
            if isinstance(v, (list, tuple)):
                return [conv(x) for x in v]
            if isinstance(v, np.generic):
                return v.item()
            return v

        out = {}
        for k, v in self.__dict__.items():
            if k in ("labels", "is_fragment_element"):
                continue
            if k == "bodies":
                v = {b: asdict(bw) for b, bw in v.items()}
            elif k == "fragments":
                v = [asdict(f) for f in v]
            out[k] = conv(v)
        out["largest_fragment_elements"] = self.largest_fragment_elements
        out["largest_fragment_area"] = float(self.largest_fragment_area)
        return out


# ---------------------------------------------------------------------------------------------
# Analysis
# ---------------------------------------------------------------------------------------------
def _per_element(value, body, name) -> np.ndarray:
    """Scalar, (N,) array or {body: value} mapping -> (N,) float64."""
    n = body.shape[0]
    if isinstance(value, Mapping):
        out = np.empty(n, dtype=np.float64)
        for b in np.unique(body):
            if int(b) not in value:
                raise ValueError(f"{name}: no value for body {int(b)}")
            out[body == b] = float(value[int(b)])
        return out
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        return np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name}: expected a scalar, a per-body mapping or shape ({n},), got {arr.shape}")
    return arr


def _centroids(x, labels_f, nf, box):
    """Centroid of each of nf groups (labels_f in 0..nf-1); circular mean on periodic axes."""
    cen = np.zeros((nf, 2))
    if nf == 0:
        return cen
    cnt = np.bincount(labels_f, minlength=nf).astype(np.float64)
    for ax in range(2):
        L = float(box[ax]) if box is not None else 0.0
        if L > 0.0:
            ang = 2.0 * np.pi * x[:, ax] / L
            c = np.bincount(labels_f, np.cos(ang), minlength=nf)
            s = np.bincount(labels_f, np.sin(ang), minlength=nf)
            cen[:, ax] = np.mod(np.arctan2(s, c), 2.0 * np.pi) * L / (2.0 * np.pi)
        else:
            cen[:, ax] = np.bincount(labels_f, x[:, ax], minlength=nf) / cnt
    return cen


def analyze_wear(x, body, group, pi, pj, state, element_area, thickness, density,
                 initial_bonds_per_body: Mapping[int, int] | None = None,
                 box: tuple[float, float] | None = None) -> WearReport:
    """Fragments, worn/transferred material and broken bonds of a configuration.

    Parameters
    ----------
    x : (N, 2) float   element centres [m] (used for fragment centroids only)
    body : (N,) int    body id of each element
    group : (N,) int   0 free, 1 fixed, 2 driven; fixed and driven elements are the *base*
    pi, pj, state : (P,)  pair list and pair states (NOT_INTERACT / BONDED / UNBONDED)
    element_area : Omega [m^2 per unit thickness]: scalar, (N,) array or {body: Omega}
    thickness : h [m]
    density : rho [kg/m^3]: scalar, (N,) array or {body: rho}
    initial_bonds_per_body : {body: intra-body bonded pairs at the start}
        (from :func:`count_bonds_per_body`); without it broken bonds are reported as None.
    box : (Lx, Ly) periodic lengths, 0 = not periodic (for the centroids only)
    """
    x = np.asarray(x, dtype=np.float64)
    body = np.ascontiguousarray(body, dtype=np.int64)
    group = np.asarray(group)
    pi = np.ascontiguousarray(pi, dtype=np.int32)
    pj = np.ascontiguousarray(pj, dtype=np.int32)
    state = np.ascontiguousarray(state, dtype=np.int8)
    n = body.shape[0]
    if x.shape != (n, 2) or group.shape != (n,):
        raise ValueError(f"x must be ({n}, 2) and group ({n},), got {x.shape}, {group.shape}")
    thickness = float(thickness)
    area_e = _per_element(element_area, body, "element_area")
    mass_e = area_e * thickness * _per_element(density, body, "density")
    notes: list[str] = []

    labels, nc = connected_components(n, pi, pj, state)
    body_ids, bidx = np.unique(body, return_inverse=True)        # bidx: (N,) 0..nb-1
    nb = body_ids.shape[0]
    is_base = (group == FIXED) | (group == DRIVEN)

    # component x body tables
    comp_body_n = np.bincount(labels * nb + bidx, minlength=nc * nb).reshape(nc, nb)
    comp_base_n = np.bincount(labels[is_base] * nb + bidx[is_base], minlength=nc * nb).reshape(nc, nb)
    comp_n = comp_body_n.sum(axis=1)
    anchored = comp_base_n.sum(axis=1) > 0                        # (nc,)
    is_frag_comp = ~anchored
    # anchoring body of each anchored component: the body with most base elements in it
    anchor_b = np.where(anchored, np.argmax(comp_base_n, axis=1), -1)
    owner_b = np.argmax(comp_body_n, axis=1)                      # majority body (ties: lowest)

    mixed = int(np.count_nonzero((comp_body_n > 0).sum(axis=1) > 1))
    bonded = state == BONDED
    inter = int(np.count_nonzero(bonded & (body[pi] != body[pj])))
    if inter or mixed:
        notes.append(f"{inter} bonded pairs join different bodies and {mixed} components hold "
                     "several bodies; bodies are not expected to bond (no welding)")

    # ---- worn elements: not connected to their own body's base
    own_base = comp_base_n[labels, bidx] > 0
    worn = ~own_base
    frag_el = is_frag_comp[labels]
    welded = worn & ~frag_el
    if welded.any():
        notes.append(f"{int(welded.sum())} elements are bonded to another body's base only (welded)")

    # ---- fragments
    frag_comps = np.flatnonzero(is_frag_comp)
    nf = frag_comps.shape[0]
    fmap = np.full(nc, -1, dtype=np.int64)
    fmap[frag_comps] = np.arange(nf)

    # contacts of fragments with anchored material of other bodies (both pair orientations)
    unb = np.flatnonzero(state == UNBONDED)
    contact = np.zeros((nf, nb), dtype=np.int64)
    if nf and unb.size:
        for a, c in ((pi[unb], pj[unb]), (pj[unb], pi[unb])):
            la, lc = labels[a], labels[c]
            m = is_frag_comp[la] & anchored[lc]
            if m.any():
                f = fmap[la[m]]
                carrier = anchor_b[lc[m]]
                m2 = carrier != owner_b[la[m]]
                np.add.at(contact, (f[m2], carrier[m2]), 1)
    carried = contact.max(axis=1) > 0 if nf else np.zeros(0, bool)
    carrier_of = np.argmax(contact, axis=1) if nf else np.zeros(0, np.int64)

    felem = np.flatnonzero(frag_el)
    fl = fmap[labels[felem]]                                     # fragment index of each
    key = fl * nb + bidx[felem]
    fb_area = np.bincount(key, area_e[felem], minlength=nf * nb).reshape(nf, nb)
    fb_mass = np.bincount(key, mass_e[felem], minlength=nf * nb).reshape(nf, nb)
    f_area = fb_area.sum(axis=1)
    f_mass = fb_mass.sum(axis=1)
    cen = _centroids(x[felem], fl, nf, box)

    fragments = []
    for k in range(nf):
        c = frag_comps[k]
        comp = {int(body_ids[b]): int(comp_body_n[c, b]) for b in np.flatnonzero(comp_body_n[c])}
        fragments.append(Fragment(
            label=int(c), owner=int(body_ids[owner_b[c]]), n_elements=int(comp_n[c]),
            area=float(f_area[k]), mass=float(f_mass[k]),
            status="transferred" if carried[k] else "free",
            carried_by=int(body_ids[carrier_of[k]]) if carried[k] else None,
            n_contacts=int(contact[k, carrier_of[k]]) if carried[k] else 0,
            centroid=(float(cen[k, 0]), float(cen[k, 1])), elements_by_body=comp))
    order = sorted(range(nf), key=lambda k: (-fragments[k].n_elements, fragments[k].label))
    fragments = [fragments[k] for k in order]

    # ---- per body
    cur_bonds = count_bonds_per_body(body, pi, pj, state)
    bodies: dict[int, BodyWear] = {}
    for b in range(nb):
        bid = int(body_ids[b])
        mb = bidx == b
        w = worn & mb
        wl = welded & mb
        mine = np.flatnonzero(comp_body_n[frag_comps, b] > 0)    # fragment indices
        sizes = sorted((int(v) for v in comp_body_n[frag_comps[mine], b]), reverse=True)
        t_area: dict[int, float] = {}
        t_mass: dict[int, float] = {}
        free_a = free_m = 0.0
        for k in mine:
            a_, m_ = float(fb_area[k, b]), float(fb_mass[k, b])
            if carried[k] and carrier_of[k] != b:
                cb = int(body_ids[carrier_of[k]])
                t_area[cb] = t_area.get(cb, 0.0) + a_
                t_mass[cb] = t_mass.get(cb, 0.0) + m_
            else:
                free_a += a_
                free_m += m_
        init = None if initial_bonds_per_body is None else int(initial_bonds_per_body.get(bid, 0))
        cur = cur_bonds.get(bid, 0)
        bodies[bid] = BodyWear(
            body=bid, n_elements=int(mb.sum()), n_base=int((is_base & mb).sum()),
            worn_elements=int(w.sum()), worn_area=float(area_e[w].sum()),
            worn_mass=float(mass_e[w].sum()),
            n_fragments=int(np.count_nonzero(owner_b[frag_comps] == b)), fragment_sizes=sizes,
            transferred_area=t_area, transferred_mass=t_mass,
            free_debris_area=free_a, free_debris_mass=free_m,
            welded_area=float(area_e[wl].sum()), welded_mass=float(mass_e[wl].sum()),
            initial_bonds=init, current_bonds=int(cur),
            broken_bonds=None if init is None else init - int(cur))
    if initial_bonds_per_body is not None:
        extra = set(int(k) for k in initial_bonds_per_body) - set(bodies)
        if extra:
            notes.append(f"initial_bonds_per_body names bodies not present: {sorted(extra)}")

    for msg in notes:
        warnings.warn(msg, RuntimeWarning, stacklevel=2)

    tr_area = sum(sum(bw.transferred_area.values()) for bw in bodies.values())
    tr_mass = sum(sum(bw.transferred_mass.values()) for bw in bodies.values())
    return WearReport(
        n_elements=int(n), n_components=int(nc), element_area=float(area_e.mean()) if n else 0.0,
        thickness=thickness, bodies=bodies, fragments=fragments,
        worn_area=float(area_e[worn].sum()), worn_mass=float(mass_e[worn].sum()),
        n_fragments=int(nf), fragment_sizes=[f.n_elements for f in fragments],
        transferred_area=float(tr_area), transferred_mass=float(tr_mass),
        free_debris_area=float(sum(bw.free_debris_area for bw in bodies.values())),
        free_debris_mass=float(sum(bw.free_debris_mass for bw in bodies.values())),
        welded_area=float(area_e[welded].sum()),
        broken_bonds=(None if initial_bonds_per_body is None
                      else int(sum(bw.broken_bonds for bw in bodies.values()))),
        inter_body_bonds=inter, mixed_components=mixed, warnings=notes,
        labels=labels, is_fragment_element=frag_el)


def analyze_snapshot(snap, element_area, thickness, density,
                     initial_bonds_per_body: Mapping[int, int] | None = None) -> WearReport:
    """:func:`analyze_wear` on a :class:`mcaframe.snapshot.Snapshot`."""
    e, p = snap.elements, snap.pairs
    return analyze_wear(e["x"], e["body"], e["group"], p["pi"], p["pj"], p["state"],
                        element_area, thickness, density,
                        initial_bonds_per_body=initial_bonds_per_body, box=snap.box)
