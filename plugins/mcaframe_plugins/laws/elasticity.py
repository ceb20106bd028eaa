"""Elasticity laws: the pair stress update (the ``normal`` and ``shear`` hooks).

``many_body`` (default; seed eq. 4, Psakhie 2013 / Shilko 2015):
    sigma_ij = 2 G eps_ij + (1 - 2G/(3K)) sigma_mean,   tau_ij = G gamma_ij (engineering gamma),
written incrementally, ``normal(s, de, dsm, G, A, p) = s + (2 G de + A dsm)`` and
``shear(t, dg, G, p) = t + 2 G dg`` (tensorial gamma), with ``options={"mean_stress": True}``:
the core solves each step for the elements' mean-stress increments dsm (pass 3).  The
mean-stress term makes the lattice reproduce isotropic Hooke's law for any Poisson ratio in
(-1, 0.5), beyond the 1/3 limit of pair-spring lattices.

``pair`` (alternative, for comparison): the same update without the mean-stress term
(``mean_stress`` off: dsm = 0 and pass 3 is not compiled), sigma_ij = 2 G eps_ij.  A central +
shear spring lattice: its Poisson ratio is fixed by the lattice, not by the input nu (the
hexagonal lattice of normal and shear springs k_n, k_t has the 2D nu' = (k_n - k_t) /
(3 k_n + k_t) <= 1/3; here k_n = k_t = 2G, so nu' = 0 and E' = 2G whatever the input nu;
measured in ``tests/test_law_swap.py`` and ``tests/test_tension_elastic.py``).
"""
from mcaframe.hookspecs import hookimpl
from mcaframe.kernel.hooke import hooke_normal, hooke_shear
from mcaframe.laws import Law


_FUNCTIONS = {"normal": hooke_normal, "shear": hooke_shear}

MANY_BODY = Law(
    family="elasticity", name="many_body",
    doc="""Many-body pair law (seed eq. 4): sigma_ij = 2 G eps_ij + (1 - 2G/(3K)) sigma_mean,
    tau_ij = G gamma_ij (engineering gamma), incremental; isotropic Hooke's law for any nu.""",
    functions=dict(_FUNCTIONS),
    options={"mean_stress": True},
)
PAIR = Law(
    family="elasticity", name="pair",
    doc="""Pair law without the many-body term: sigma_ij = 2 G eps_ij, tau_ij = 2 G gamma_ij
    (seed eq. 4 with its mean-stress term dropped: a central + shear spring lattice, whose
    Poisson ratio the lattice fixes; source: Griffiths and Mustoe, Int. J. Numer. Meth. Eng. 50
    (2001) 1759).""",
    functions=dict(_FUNCTIONS),
    options={"mean_stress": False},
)


@hookimpl
def mcaframe_elasticity_laws():
    return [MANY_BODY, PAIR]
