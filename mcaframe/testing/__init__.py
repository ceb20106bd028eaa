"""``mcaframe.testing``: the conformance kit for law plugins.

Run it on your own law with pytest::

    from mcaframe.testing import check_law
    from my_package.my_law import MY_LAW

    def test_my_law_conforms():
        check_law(MY_LAW, values={"work_of_separation": "1 J/m^2"})

``check_law`` raises :class:`LawCheckError` listing every failed check (and returns the
:class:`Report` when all pass).  ``values`` gives the reference parameter set (numbers in SI or
strings with units); parameters not given take their default, or the ``[material]`` value of
their ``material_key`` from ``material`` (default: the seed paper's rail steel).

Two tiers:

* **law checks** call the law's jitted functions directly (about a second): the parameters are
  documented and validated with units and ranges; the law's doc gives an equation and a source;
  the functions are pure (the same result twice, ``p`` left alone); finite at the extremes of
  every parameter's range; zero at rest; symmetric under swapping i and j; conservative
  adhesion (traction = d potential / d u, work of separation = potential(range)); a reported or
  estimated adhesion stiffness that bounds the traction's slope and is honoured by the time
  step; hardening = d yield_stress / d eps_p; a fracture criterion monotone along a loading
  path; ``Model.set_param`` changing the law's output in place; a plasticity or fracture
  law's ``quiet_below`` level refuted on random stress states below it (``quiet.py``).
* **scene checks** (``scenes=True``, the default) run two- and three-element systems through
  the core (one compile of the step kernel for the law, tens of seconds; cached on disk): zero
  force at rest; i-j swap symmetry of the forces; the work of separation and the peak traction
  of an adhesion law through the core; a loading-unloading path (plasticity yields at the
  stated stress and unloads elastically; fracture breaks where its equation says, within one
  step; friction slips at its limit); a ``set_param`` change that takes effect with no
  recompile; and, with ``parallel=True``, serial = parallel (a second, longer compile).

``context`` turns laws of the other families on in the scene kernel, ``{family: (law,
values)}`` with values that keep them out of the way (e.g. a huge yield stress), so that
several laws share one compiled kernel.
"""
from __future__ import annotations

from .checks import (CHECKS, DEFAULT_MATERIAL, CheckResult, LawCheckError, Report,  # noqa: F401
                     check_law)

__all__ = ["check_law", "CheckResult", "Report", "LawCheckError", "CHECKS", "DEFAULT_MATERIAL"]
