"""Plasticity laws: von Mises yield with isotropic hardening (seed eq. 5).

The core applies the adapted Wilkins radial return (formalism section 5): if the element's von
Mises stress exceeds sigma_y(eps_p), it solves ``seq - 3 G d_eps_p = sigma_y(eps_p + d_eps_p)`` and
scales the deviatoric part of every pair half of the element, and sigma_zz, by
``M = sigma_y / seq``.  ``eps_p`` is the accumulated plastic strain intensity (equivalent plastic
strain).  A law only gives sigma_y(eps_p) and its slope.
"""
import numba as nb

from mcaframe.hookspecs import hookimpl
from mcaframe.laws import Law, Parameter, StateVar

EPS_P = StateVar("eps_p", "element", "accumulated plastic strain intensity")


@nb.njit(inline="always")
def linear_yield(ep, p):
    return p[0] + p[1] * ep


@nb.njit(inline="always")
def linear_slope(ep, p):
    return p[1]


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
    functions={"yield_stress": linear_yield, "hardening": linear_slope},
    state=(EPS_P,),
)


@nb.njit(inline="always")
def power_yield(ep, p):
    return p[0] * (1.0 + ep / p[2]) ** p[1]


@nb.njit(inline="always")
def power_slope(ep, p):
    return p[0] * p[1] / p[2] * (1.0 + ep / p[2]) ** (p[1] - 1.0)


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
    functions={"yield_stress": power_yield, "hardening": power_slope},
    state=(EPS_P,),
)


@hookimpl
def mcaframe_plasticity_laws():
    return [WILKINS, POWER_LAW]
