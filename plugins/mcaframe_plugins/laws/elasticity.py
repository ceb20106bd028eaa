"""Elasticity laws.

``many_body`` (default; seed eq. 4, Psakhie 2013 / Shilko 2015):
    sigma_ij = 2 G eps_ij + (1 - 2G/(3K)) sigma_mean,   tau_ij = G gamma_ij (engineering gamma),
written incrementally; the mean-stress term makes the lattice reproduce isotropic Hooke's law for
any Poisson ratio in (-1, 0.5), beyond the 1/3 limit of pair-spring lattices.

``pair`` (alternative, for comparison): the same lattice without the mean-stress term,
sigma_ij = 2 G eps_ij.  A pair-spring lattice: its Poisson ratio is fixed by the lattice, not by
the input nu.
"""
from mcaframe.hookspecs import hookimpl
from mcaframe.laws import Law

MANY_BODY = Law(
    family="elasticity", name="many_body",
    doc="""Many-body pair law (seed eq. 4): sigma_ij = 2 G eps_ij + (1 - 2G/(3K)) sigma_mean,
    tau_ij = G gamma_ij (engineering gamma), incremental; isotropic Hooke's law for any nu.""",
    options={"many_body": True},
)
PAIR = Law(
    family="elasticity", name="pair",
    doc="""Pair law without the many-body term: sigma_ij = 2 G eps_ij, tau_ij = 2 G gamma_ij
    (seed eq. 4 with its mean-stress term dropped: a central + shear spring lattice, whose
    Poisson ratio the lattice fixes; source: Griffiths and Mustoe, Int. J. Numer. Meth. Eng. 50
    (2001) 1759).""",
    options={"many_body": False},
)


@hookimpl
def mcaframe_elasticity_laws():
    return [MANY_BODY, PAIR]
