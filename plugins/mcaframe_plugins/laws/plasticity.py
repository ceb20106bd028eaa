"""Plasticity laws: the element return map (the ``return_map`` hook).

The core computes each element's trial stress (seed eq. 3), its von Mises stress ``seq`` and
mean stress ``sm`` (tension positive), and calls the law's
``return_map(seq, sm, eps_p, G, dt, st, i, p) -> (yielded, seq_new, d_eps_p)``.  When
``yielded``, it scales the deviatoric part of every pair half of the element, and sigma_zz, by
``M = seq_new / seq`` (formalism section 5), adds ``d_eps_p`` to the element's accumulated
plastic strain intensity ``eps_p`` and books the plastic dissipation.  The flow is deviatoric
(the mean stress is kept): von Mises flow, and for Drucker-Prager a zero dilation angle.

``wilkins`` and ``power_law`` (seed eq. 5): von Mises yield with isotropic hardening, the adapted
Wilkins radial return: ``seq - 3 G d_eps_p = sigma_y(eps_p + d_eps_p)`` (Newton refinement for
nonlinear hardening).

``drucker_prager``: pressure-dependent yield, ``seq = sigma_y(eps_p) + alpha P`` with the
pressure ``P = -sm``; linear hardening; the same radial return at fixed P (non-associated flow
with zero dilatancy, Abaqus' linear Drucker-Prager with psi = 0; Drucker and Prager, Q. Appl.
Math. 10 (1952) 157).  In uniaxial stress it yields at ``sigma_y / (1 + alpha/3)`` in tension
and ``sigma_y / (1 - alpha/3)`` in compression.
"""
import math

import numba as nb

from mcaframe.hookspecs import hookimpl
from mcaframe.kernel.return_map import radial_return  # noqa: F401  (also for plugin authors)
from mcaframe.laws import Law, Parameter, StateVar

EPS_P = StateVar("eps_p", "element", "accumulated plastic strain intensity")


@nb.njit(inline="always")
def linear_yield(ep, p):
    return p[0] + p[1] * ep


@nb.njit(inline="always")
def linear_slope(ep, p):
    return p[1]


@nb.njit(inline="always")
def linear_return(seq, sm, ep, G, dt, st, i, p):
    return radial_return(seq, 0.0, ep, G, p, linear_yield, linear_slope)


WILKINS = Law(
    family="plasticity", name="wilkins",
    doc="""Linear hardening: sigma_y(eps_p) = sigma_y0 + K_e * eps_p.

    K_e (``hardening_modulus``) is the slope of the yield stress against the *plastic* strain
    intensity; the tangent modulus of the uniaxial diagram is E K_e / (E + K_e) (for steel,
    1193 MPa for K_e = 1200 MPa).  Source: seed paper section 2 (sigma_y = 600 MPa,
    K_e ~ 1200 MPa for rail steel); Wilkins 1964.""",
    params=(
        Parameter("yield_stress", "Pa", "initial yield stress sigma_y0", lo=0.0, lo_open=True,
                  material_key="yield_stress"),
        Parameter("hardening_modulus", "Pa", "K_e = d sigma_y / d eps_p", lo=0.0,
                  material_key="hardening_modulus", default=0.0),
    ),
    functions={"yield_stress": linear_yield, "hardening": linear_slope,
               "return_map": linear_return},
    state=(EPS_P,),
    # K_e >= 0: sigma_y(eps_p) >= sigma_y0, and the return yields only for seq > sigma_y
    quiet_below=lambda p: float(p[0]),
)


@nb.njit(inline="always")
def power_yield(ep, p):
    return p[0] * (1.0 + ep / p[2]) ** p[1]


@nb.njit(inline="always")
def power_slope(ep, p):
    return p[0] * p[1] / p[2] * (1.0 + ep / p[2]) ** (p[1] - 1.0)


@nb.njit(inline="always")
def power_return(seq, sm, ep, G, dt, st, i, p):
    return radial_return(seq, 0.0, ep, G, p, power_yield, power_slope)


POWER_LAW = Law(
    family="plasticity", name="power_law",
    doc="""Swift power-law hardening: sigma_y(eps_p) = sigma_y0 (1 + eps_p / eps_0)^n.

    Initial slope sigma_y0 n / eps_0.  Source: Swift, J. Mech. Phys. Solids 1 (1952) 1.""",
    params=(
        Parameter("yield_stress", "Pa", "initial yield stress sigma_y0", lo=0.0, lo_open=True,
                  material_key="yield_stress"),
        Parameter("exponent", "1", "hardening exponent n", default=0.2, lo=0.0, hi=1.0),
        Parameter("reference_strain", "1", "eps_0", default=0.01, lo=0.0, lo_open=True),
    ),
    functions={"yield_stress": power_yield, "hardening": power_slope,
               "return_map": power_return},
    state=(EPS_P,),
    # n >= 0, eps_0 > 0: (1 + eps_p / eps_0)^n >= 1, so sigma_y(eps_p) >= sigma_y0
    quiet_below=lambda p: float(p[0]),
)


@nb.njit(inline="always")
def dp_yield_at(ep, sm, p):
    """The Drucker-Prager yield stress at mean stress sm (tension positive), never below 0."""
    return max(p[0] + p[1] * ep - p[2] * sm, 0.0)


@nb.njit(inline="always")
def dp_return(seq, sm, ep, G, dt, st, i, p):
    shift = -p[2] * sm                         # alpha P, P = -sm
    if linear_yield(ep, p) + shift <= 0.0:
        # beyond the apex of the cone (a hydrostatic tension above sigma_y / alpha): no
        # deviatoric stress is carried
        return seq > 0.0, 0.0, seq / (3.0 * G)
    return radial_return(seq, shift, ep, G, p, linear_yield, linear_slope)


DRUCKER_PRAGER = Law(
    family="plasticity", name="drucker_prager",
    doc="""Drucker-Prager pressure-dependent yield: sigma_eq = sigma_y0 + K_e eps_p + alpha P.

    P = -sigma_mean is the pressure (compression positive), alpha = tan(beta) the friction
    angle of the cone in the meridional (P, sigma_eq) plane; flow is deviatoric (zero dilation
    angle, non-associated), so the return is radial at fixed P, with linear hardening.
    Uniaxial stress yields at sigma_y0 / (1 + alpha/3) in tension and sigma_y0 / (1 - alpha/3)
    in compression.  Source: Drucker and Prager, Q. Appl. Math. 10 (1952) 157; the linear
    Drucker-Prager model with psi = 0 as in the Abaqus theory manual, section 4.4.2.""",
    params=(
        Parameter("yield_stress", "Pa", "sigma_y0, the yield stress at zero pressure", lo=0.0,
                  lo_open=True, material_key="yield_stress"),
        Parameter("hardening_modulus", "Pa", "K_e = d sigma_y / d eps_p", lo=0.0,
                  material_key="hardening_modulus", default=0.0),
        Parameter("alpha", "1", "pressure sensitivity tan(beta) = d sigma_eq / d P", default=0.3,
                  lo=0.0, hi=3.0, hi_open=True),
    ),
    functions={"yield_stress": linear_yield, "hardening": linear_slope,
               "return_map": dp_return, "yield_at": dp_yield_at},
    state=(EPS_P,),
    # |seq|, |sm| < Q = sigma_y0 / (1 + alpha): the yield stress sigma_y0 + K_e eps_p - alpha sm
    # > sigma_y0 - alpha Q = Q > seq, and the apex (alpha sm >= sigma_y0) is out of reach
    quiet_below=lambda p: float(p[0]) / (1.0 + float(p[2])),
)


@hookimpl
def mcaframe_plasticity_laws():
    return [WILKINS, POWER_LAW, DRUCKER_PRAGER]
