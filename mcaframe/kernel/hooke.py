"""The incremental Hooke update of a pair half, the one home of its two lines.

``hooke_normal`` is a half's normal stress after its strain increment ``de`` and its element's
mean-stress increment ``dsm`` (seed eq. 4, written incrementally: ``2 G de + A dsm``, with
``A = 1 - 2G/(3K)``); ``hooke_shear`` its shear stress after the tensorial shear increment
``dg`` (``2 G dg``, i.e. ``tau = G gamma`` in engineering strain).

Two callers: the bundled elasticity laws (``mcaframe_plugins.laws.elasticity``: ``many_body``
with the mean-stress solve, ``pair`` without it) and the step template, whose default pair
update, when a kernel is composed without an elasticity law, is this one.  The plugins import
it from here, not the core from a plugin.  The kernel hash covers this file.

``2 G`` is written ``G + G``: the same float64 value bit for bit, and of G's own type, so that
with float32 arguments (float32 pair state, ``PAIR32`` in the step template) the update stays in
float32 arithmetic, where a float64 literal would promote it.
"""
import numba as nb


@nb.njit(inline="always")
def hooke_normal(s, de, dsm, G, A, p):
    """A half's normal stress after the strain increment de and the mean-stress increment dsm."""
    return s + ((G + G) * de + A * dsm)


@nb.njit(inline="always")
def hooke_shear(t, dg, G, p):
    """A half's shear stress after the (tensorial) shear strain increment dg."""
    return t + (G + G) * dg
