"""The von Mises radial return (Wilkins), the one home of its equations.

``radial_return`` solves ``seq - 3 G dep = sigma_y(ep + dep) + shift`` for the plastic strain
increment ``dep`` of an element whose trial von Mises stress ``seq`` lies above the yield stress:
one linear step, then three Newton refinements (exact in the first for linear hardening), never
negative (formalism section 5; Wilkins 1964).  ``yield_fn(ep, p)`` and ``hard_fn(ep, p)`` are
the law's yield stress and its slope d sigma_y / d eps_p; ``shift`` adds a pressure term
(Drucker-Prager) at fixed mean stress.

Two callers: the plasticity plugins (``mcaframe_plugins.laws.plasticity``) and the step
template's default return map for a law that gives only ``yield_stress`` and ``hardening``.
The plugins import it from here, not the core from a plugin.  The kernel hash covers this file.
"""
import numba as nb


@nb.njit(inline="always")
def radial_return(seq, shift, ep, G, p, yield_fn, hard_fn):
    """Returns (yielded, seq_new, dep)."""
    sy = yield_fn(ep, p) + shift
    if not seq > sy:
        return False, seq, 0.0
    dep = (seq - sy) / (3.0 * G + hard_fn(ep, p))
    for _ in range(3):
        f = seq - 3.0 * G * dep - (yield_fn(ep + dep, p) + shift)
        dep += f / (3.0 * G + hard_fn(ep + dep, p))
    if dep < 0.0:
        dep = 0.0
    return True, seq - 3.0 * G * dep, dep
