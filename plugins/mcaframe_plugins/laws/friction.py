"""Friction laws: the tangential limit of touching unbonded pairs.

The core's contact rules are described in ``adhesion.py``: a touching unbonded pair carries at
most the friction limit in shear; open pairs carry no tangential force.
"""
import numba as nb

from mcaframe.hookspecs import hookimpl
from mcaframe.laws import Law, Parameter


@nb.njit(inline="always")
def coulomb_limit(sig, tau, p):
    return p[0] * max(0.0, -sig)


COULOMB = Law(
    family="friction", name="coulomb",
    doc="""Coulomb dry friction: |tau| <= mu max(0, -sigma) on touching unbonded pairs; mu = 0
    gives no tangential force (seed section 1, item 5).""",
    params=(Parameter("coefficient", "1", "friction coefficient mu", default=0.0, lo=0.0),),
    functions={"limit": coulomb_limit},
)


@hookimpl
def mcaframe_friction_laws():
    return [COULOMB]
