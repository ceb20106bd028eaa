"""Fracture laws: when a bond breaks (seed eq. 6).

``von_mises`` and ``drucker_prager`` use the *element* stress tensors (seed eq. 3) of the two
elements, averaged over the pair (equal elements: the plain mean), because the paper compares
the stress intensity of the volume with sigma_b.  ``pair_von_mises`` and ``energy`` use the
pair's own half stresses.  A broken bond becomes an unbonded pair: it keeps interacting by
contact, friction and adhesion.
"""
import math

import numba as nb

from mcaframe.hookspecs import hookimpl
from mcaframe.laws import Law, Parameter


@nb.njit(inline="always")
def von_mises_breaks(sa, sb, ta, tb, smi, smj, seqi, seqj, p):
    # no breaking of a pair in compression (sigma_ij + sigma_ji < 0)
    if sa + sb < 0.0:
        return False
    return 0.5 * (seqi + seqj) >= p[0]


VON_MISES = Law(
    family="fracture", name="von_mises",
    doc="""Bond breaks when the pair's von Mises stress intensity reaches sigma_b:
    0.5 (sigma_eq,i + sigma_eq,j) >= sigma_b, and the pair is not in compression
    (sigma_ij + sigma_ji >= 0).  Compressed bonds do not break (seed eq. 6; formalism 6.2).""",
    params=(Parameter("tensile_strength", "Pa", "sigma_b", lo=0.0, lo_open=True,
                      material_key="tensile_strength"),),
    functions={"breaks": von_mises_breaks},
    # 0.5 (seq_i + seq_j) < Q = sigma_b: no break
    quiet_below=lambda p: float(p[0]),
)


@nb.njit(inline="always")
def _half_intensity(s, t, sm):
    # pair-local stress intensity of one half; the normal term counts only in tension
    n = s - sm if s > 0.0 else 0.0
    return math.sqrt(3.0 * (n * n + t * t))


@nb.njit(inline="always")
def pair_von_mises_breaks(sa, sb, ta, tb, smi, smj, seqi, seqj, p):
    return max(_half_intensity(sa, ta, smi), _half_intensity(sb, tb, smj)) >= p[0]


PAIR_VON_MISES = Law(
    family="fracture", name="pair_von_mises",
    doc="""Pair-level von Mises criterion of the MCA formalism (Psakhie et al. 2013, Shilko et al.
    2015 -- the seed paper's refs. 21-22 for eq. 6): each half's stress intensity
    sigma_eq,ij = sqrt(3 [(sigma_ij - sigma_mean,i)^2 + tau_ij^2]), the normal term counted only
    when sigma_ij > 0 (a compressed half breaks by shear only); the bond breaks when the larger of
    the two halves reaches sigma_b.  In uniaxial (also plane-strain plastic) tension it equals the
    element von Mises stress for every pair direction, so the tensile strength is sigma_b; near a
    contact or crack tip it resolves the local stress of the pair, which the element average
    smooths out.""",
    params=(Parameter("tensile_strength", "Pa", "sigma_b", lo=0.0, lo_open=True,
                      material_key="tensile_strength"),),
    functions={"breaks": pair_von_mises_breaks},
    # |s|, |t|, |sm| < Q: |s - sm| < 2 Q, so each half's intensity < sqrt(3 (4 + 1)) Q = sigma_b
    quiet_below=lambda p: float(p[0]) / math.sqrt(15.0),
)


@nb.njit(inline="always")
def dp_breaks(sa, sb, ta, tb, smi, smj, seqi, seqj, p):
    st = p[0]
    a = p[1]
    seq = 0.5 * (seqi + seqj)
    sm = 0.5 * (smi + smj)
    return 0.5 * (a + 1.0) * seq + 1.5 * (a - 1.0) * sm >= a * st


DRUCKER_PRAGER = Law(
    family="fracture", name="drucker_prager",
    doc="""Drucker-Prager: 0.5 (alpha + 1) sigma_eq + 1.5 (alpha - 1) sigma_mean >= sigma_c,
    alpha = sigma_c / sigma_t (pressure-sensitive; uniaxial tension breaks at sigma_t, uniaxial
    compression at sigma_c).  Source: Psakhie et al. 2013; formalism 6.1.""",
    params=(
        Parameter("tensile_strength", "Pa", "sigma_t", lo=0.0, lo_open=True,
                  material_key="tensile_strength"),
        Parameter("strength_ratio", "1", "alpha = sigma_c / sigma_t", default=3.0, lo=1.0),
    ),
    functions={"breaks": dp_breaks},
    # seq, |sm| < Q: 0.5 (a + 1) seq + 1.5 (a - 1) sm < (2 a - 1) Q = a sigma_t (a >= 1)
    quiet_below=lambda p: float(p[1]) * float(p[0]) / (2.0 * float(p[1]) - 1.0),
)


@nb.njit(inline="always")
def energy_breaks(sa, sb, ta, tb, smi, smj, seqi, seqj, p):
    gc, d, E, nu = p[0], p[1], p[2], p[3]
    G = E / (2.0 * (1.0 + nu))
    # no breaking of a pair in compression (sigma_ij + sigma_ji < 0); the normal terms count in
    # tension only, the shear terms always
    if sa + sb < 0.0:
        return False
    na = sa if sa > 0.0 else 0.0
    nb_ = sb if sb > 0.0 else 0.0
    return 0.5 * (na * na + ta * ta + nb_ * nb_ + tb * tb) >= 2.0 * math.sqrt(3.0) * G * gc / d


ENERGY = Law(
    family="fracture", name="energy",
    doc="""Energy criterion with mesh regularisation (crack band: Bazant and Oh, Mater. Struct. 16
    (1983) 155; Hillerborg et al. 1976): a bond breaks when the elastic energy of its two halves
    reaches its share of the fracture energy, 0.5 (sigma_a^2 + tau_a^2 + sigma_b^2 + tau_b^2)
    >= 2 sqrt(3) G G_c / d (normal stresses in tension only; a compressed pair does not break).
    The energy of the two halves, S R (sigma^2 + tau^2) / (4 G) each with S = d h / sqrt(3) and
    R = d / 2, is then G_c d h / 2: the crack area one bond of a close-packed face carries, so
    a crack releases G_c per area for every element size d (the strength scales as d^-1/2).
    Give element_size = the scene's element size.""",
    params=(
        Parameter("fracture_energy", "J/m^2", "G_c, the work per crack area", lo=0.0,
                  lo_open=True),
        Parameter("element_size", "m", "d: the scene's element size (the regularisation length)",
                  lo=0.0, lo_open=True),
        Parameter("youngs_modulus", "Pa", "E (for the shear modulus G = E / (2 (1 + nu)))",
                  lo=0.0, lo_open=True, material_key="youngs_modulus"),
        Parameter("poisson_ratio", "1", "nu", lo=-1.0, hi=0.5, lo_open=True, hi_open=True,
                  material_key="poisson_ratio"),
    ),
    functions={"breaks": energy_breaks},
    # |s|, |t| < Q: 0.5 (na^2 + ta^2 + nb^2 + tb^2) < 2 Q^2 = the threshold 2 sqrt(3) G G_c / d
    quiet_below=lambda p: math.sqrt(math.sqrt(3.0) * float(p[2]) / (2.0 * (1.0 + float(p[3])))
                                    * float(p[0]) / float(p[1])),
)


@hookimpl
def mcaframe_fracture_laws():
    return [VON_MISES, PAIR_VON_MISES, DRUCKER_PRAGER, ENERGY]
