"""An example mcaframe plugin: the linear-softening cohesive law.

    T(u) = sigma_c (1 - u / delta_c)   for 0 <= u <= delta_c,   0 beyond,
    potential(u) = sigma_c (u - u^2 / (2 delta_c)),   work of separation G_c = sigma_c delta_c / 2

(Hillerborg, Modeer and Petersson, Cem. Concr. Res. 6 (1976) 773; Camacho and Ortiz, Int. J.
Solids Struct. 33 (1996) 2899).  The core evaluates the law at the face separation u of a
close-packed face; a touching pair carries tension up to T(0) = sigma_c, then opens and softens.
"""
import numba as nb

from mcaframe.hookspecs import hookimpl
from mcaframe.laws import Law, Parameter

SCALE = 1.0     # (the plugin-template test edits this line to check that the kernel recompiles)


@nb.njit(inline="always")
def traction(u, p):
    sc, dc = p[0], p[1]
    if u < 0.0 or u > dc:
        return 0.0
    return SCALE * sc * (1.0 - u / dc)


@nb.njit(inline="always")
def potential(u, p):
    sc, dc = p[0], p[1]
    x = min(max(u, 0.0), dc)
    return SCALE * sc * (x - 0.5 * x * x / dc)


LINEAR_SOFTENING = Law(
    family="adhesion", name="linear_softening",
    doc=__doc__.split("\n\n", 1)[1],
    params=(
        Parameter("strength", "Pa", "sigma_c, the traction at contact (the peak)", lo=0.0),
        Parameter("critical_opening", "m", "delta_c, where the traction reaches zero",
                  default=10e-9, lo=0.0, lo_open=True),
    ),
    functions={"traction": traction, "potential": potential},
    range=lambda p: float(p[1]),
    stiffness=lambda p: SCALE * float(p[0] / p[1]),     # max |dT/du| = sigma_c / delta_c
)


@hookimpl
def mcaframe_adhesion_laws():
    return [LINEAR_SOFTENING]
