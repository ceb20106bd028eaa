"""Fracture laws: when a bond breaks (seed eq. 6).

Both use the *element* stress tensors (seed eq. 3) of the two elements, averaged over the pair
(equal elements: the plain mean), because the paper compares the stress intensity of the volume
with sigma_b.  A broken bond becomes an unbonded pair: it keeps interacting by contact, friction
and adhesion.
"""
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
)


@hookimpl
def mcaframe_fracture_laws():
    return [VON_MISES, DRUCKER_PRAGER]
