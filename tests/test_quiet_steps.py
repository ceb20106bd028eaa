"""Quiet steps: where no law can act, the kernel skips the law passes (issue 19, item 3).

A plasticity or fracture law says below which stress level Q it cannot act
(``Law.quiet_below``); on a step of an all-bonded block whose stresses a bound keeps below Q,
the kernel skips passes 5 and 6 and, while no element has yielded, runs the elastic kernel's
all-bonded rows (``QUIET``, ``QFAST`` in ``mcaframe/kernel/template/config.py``).  Checked:

* each bundled law's level holds on random stress states below it (the conformance check), and
  the check refutes a level set too high;
* the bound's geometry factors equal their values for the close-packed lattice, derived by
  hand, and the bound holds on the stresses the kernel's own pass 5 computes;
* a block with every law on but none acting steps bit for bit as the elastic kernel;
* a tension specimen through yield and fracture: the same results with quiet steps off, up to
  rounding (the two-half and one-half representations of equal stresses), and both kinds of
  step taken.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mcaframe import api
from mcaframe import layout as L
from mcaframe.kernel import C_EQH, C_QKG, C_QKP, C_QKZ, C_QUIET
from mcaframe.laws import LawError
from mcaframe.testing import check_law
from mcaframe_plugins.laws import fracture as F
from mcaframe_plugins.laws import plasticity as P

HUGE = 1e15
ALL_ON = {  # every family on, none acting in a bonded block (as benchmarks/bench_peers.py)
    "plasticity": {"law": "wilkins", "yield_stress": HUGE, "hardening_modulus": 0.0},
    "fracture": {"law": "von_mises", "tensile_strength": HUGE},
    "adhesion": {"law": "dugdale", "stress": 460e6, "range": 1e-9},
    "friction": {"law": "coulomb", "coefficient": 0.3},
}
ENERGY_VALUES = {"fracture_energy": "10 J/m^2", "element_size": "25 um"}


def _excite(system, amp=0.05):
    """A smooth shear-wave velocity field (small strain)."""
    x, y = system.E[L.EX], system.E[L.EY]
    Lx, Ly = np.ptp(x) + 1e-12, np.ptp(y) + 1e-12
    system.E[L.EVX] = amp * np.sin(2 * np.pi * y / Ly)
    system.E[L.EVY] = amp * np.sin(2 * np.pi * x / Lx)


# ---------------------------------------------------------------------------------------------
# the laws' levels
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("law,values", [
    (P.WILKINS, {}), (P.POWER_LAW, {}), (P.DRUCKER_PRAGER, {}),
    (F.VON_MISES, {}), (F.PAIR_VON_MISES, {}), (F.DRUCKER_PRAGER, {}),
    (F.ENERGY, ENERGY_VALUES)], ids=lambda v: getattr(v, "name", ""))
def test_bundled_quiet_levels_hold(law, values):
    r = check_law(law, values, scenes=False, only=("quiet_level",))
    res = r.get("quiet_level")
    assert res.ok and not res.skipped, res


@pytest.mark.parametrize("law,factor", [(P.WILKINS, 1.01), (F.VON_MISES, 1.01),
                                        (F.PAIR_VON_MISES, 1.2), (F.ENERGY, 1.05)],
                         ids=lambda v: getattr(v, "name", str(v)))
def test_a_level_set_too_high_is_refuted(law, factor):
    q = law.quiet_below
    high = dataclasses.replace(law, name=law.name + "_high",
                               quiet_below=lambda p: factor * q(p))
    r = check_law(high, ENERGY_VALUES if law is F.ENERGY else {}, scenes=False,
                  only=("quiet_level",), raise_on_failure=False)
    assert not r.get("quiet_level").ok, r


def test_quiet_below_only_for_plasticity_and_fracture():
    import mcaframe_plugins.laws.friction as Fr
    law = Fr.mcaframe_friction_laws()[0]
    with pytest.raises(LawError, match="quiet_below"):
        dataclasses.replace(law, quiet_below=lambda p: 1.0)


# ---------------------------------------------------------------------------------------------
# the kernel
# ---------------------------------------------------------------------------------------------
def test_bound_factors_and_bound_on_the_kernels_stresses(make_block, make_integrator):
    """The factors of the bound for the close-packed lattice, by hand: R / V times the six face
    areas S = d h / sqrt 3 of an element (R = d / 2, V = sqrt(3)/2 d^2 h) is 2; the mean stress
    (sigma_xx + sigma_yy + sigma_zz) / 3 with sigma_xx + sigma_yy = (R / V) S sum(sigma) =
    sum(sigma) / 3 has the weights w_p = 1/9 per half and w_z = 1/3.  Then, on states of a
    strongly excited block, every element's von Mises and mean stress from pass 5 lies below
    the bound computed from the pair halves."""
    sysm = make_block(14, 12)
    _excite(sysm, amp=2.0)
    laws = {"plasticity": {"law": "wilkins", "yield_stress": HUGE, "hardening_modulus": 0.0}}
    it = make_integrator(sysm, laws, damping=0.1, quiet_steps=True)
    it._set_all_bonded()
    it._set_quiet()
    c = it.ctrl
    assert c[C_QUIET] == HUGE
    assert c[C_QKG] == pytest.approx(2.0, rel=1e-12)
    assert c[C_QKP] == pytest.approx(6.0 / 9.0, rel=1e-12)
    assert c[C_QKZ] == pytest.approx(1.0 / 3.0, rel=1e-12)
    worst = 0.0
    for _ in range(12):
        it.advance(7)            # pass 5 runs on the last step of each call
        E, PF = it.sys.E, it.sys.PF
        S = max(np.abs(PF[L.PSA]).max(), np.abs(PF[L.PSB]).max())
        T = max(np.abs(PF[L.PTA]).max(), np.abs(PF[L.PTB]).max())
        Z = np.abs(E[L.ESZZ]).max()
        B = max(S, T, math.sqrt(1.5) * (2.0 * (S + T / math.sqrt(2.0)) + Z), (6 / 9) * S + Z / 3)
        assert E[L.ESEQ].max() <= B and np.abs(E[L.ESM]).max() <= B
        worst = max(worst, E[L.ESEQ].max() / B)
    assert it.quiet_step_count == 84
    assert worst > 0.05          # the states were not trivially far below the bound


def test_laws_on_but_idle_step_as_the_elastic_kernel(make_block, make_integrator):
    """Every family on, none acting (huge strengths, no unbonded pair): bit-identical to the
    kernel without laws, and every step quiet."""
    runs = {}
    for name, laws in (("elastic", {}), ("all_on", ALL_ON)):
        sysm = make_block(16, 14)
        _excite(sysm)
        it = make_integrator(sysm, laws, damping=0.1, quiet_steps=True)
        it.advance(150)
        runs[name] = it
    a, b = runs["all_on"], runs["elastic"]
    assert a.quiet_step_count == 150
    for f in ("E", "PF"):
        assert np.array_equal(getattr(a.sys, f), getattr(b.sys, f)), f


def test_halves_written_apart_never_take_the_rows_again(make_block, make_integrator):
    """A call without quiet steps (here switched off; in a run, a call with an unbonded pair)
    writes the two halves apart: the equal-halves flag is cleared for good, and the run goes
    on exactly as one without quiet steps."""
    laws = {"plasticity": {"law": "wilkins", "yield_stress": HUGE, "hardening_modulus": 0.0}}
    runs = []
    for first in (False, True):
        sysm = make_block(12, 10)
        _excite(sysm)
        it = make_integrator(sysm, laws, damping=0.1, quiet_steps=True)
        it.quiet_steps = first
        it.advance(20)
        assert (it.ctrl[C_EQH] == 1.0) == first
        it.quiet_steps = True
        it.advance(40)
        runs.append(it)
    off_then_on, on = runs
    assert off_then_on.ctrl[C_EQH] == 0.0 and off_then_on.quiet_step_count == 40
    sysm = make_block(12, 10)
    _excite(sysm)
    off = make_integrator(sysm, laws, damping=0.1, quiet_steps=True)
    off.quiet_steps = False
    off.advance(60)
    for f in ("E", "PF"):
        assert np.array_equal(getattr(off_then_on.sys, f), getattr(off.sys, f)), f
    # (and the run that kept its rows differs from it by rounding only)
    assert np.allclose(on.sys.E[L.EX], off.sys.E[L.EX], rtol=0, atol=1e-15)


def _tension(quiet, strain):
    sim = api.load("recipes/uniaxial_tension.toml",
                   overrides={"scene.strain": strain, "run.parallel": False})
    # (off at run time, in the same kernel: what run.quiet_steps = false does, without a
    # second compile of the tension kernel; test_cli covers the recipe key)
    sim.integrator.quiet_steps = quiet
    sim.run()
    return sim


def test_tension_through_yield_and_fracture_with_and_without_quiet_steps():
    on, off = _tension(True, 0.1), _tension(False, 0.1)
    n_on, n_off = on.integrator.quiet_step_count, off.integrator.quiet_step_count
    assert n_off == 0 and 0 < n_on < on.step
    assert on.step == off.step
    r_on, r_off = on.summary(), off.summary()
    assert r_on["youngs_modulus_Pa"] == pytest.approx(r_off["youngs_modulus_Pa"], rel=1e-9)
    assert r_on["yield_stress_Pa"] == pytest.approx(r_off["yield_stress_Pa"], rel=1e-6)
    # the first yield ended the quiet steps: the plastic strain is the same to rounding
    ep_on, ep_off = on.integrator.sys.E[L.EEPS], off.integrator.sys.E[L.EEPS]
    assert np.allclose(ep_on, ep_off, rtol=1e-6, atol=1e-12 * ep_off.max())
    assert r_on["status"] == r_off["status"]


@pytest.mark.slow
def test_quiet_steps_parallel_equals_serial(make_block, make_integrator):
    """The quiet-step decision and the equal-halves copy on 2 threads: the serial state, bit
    for bit, with steps before and after the first yield."""
    import numba
    laws = {"plasticity": {"law": "wilkins", "yield_stress": "100 MPa",
                           "hardening_modulus": "1200 MPa"},
            "fracture": {"law": "von_mises", "tensile_strength": HUGE}}
    runs = []
    for par in (False, True):
        sysm = make_block(20, 16)
        _excite(sysm, amp=4.0)
        it = make_integrator(sysm, laws, damping=0.1, parallel=par, quiet_steps=True)
        if par:
            numba.set_num_threads(2)
        for _ in range(8):
            it.advance(25)
        runs.append(it)
    ser, par = runs
    assert 0 < ser.quiet_step_count < ser.step
    assert ser.ctrl[C_EQH] == 0.0 and ser.sys.E[L.EEPS].max() > 0.0
    assert par.quiet_step_count == ser.quiet_step_count
    for f in ("E", "PF"):
        assert np.array_equal(getattr(ser.sys, f), getattr(par.sys, f)), f


def test_recipe_key_quiet_steps():
    """``run.quiet_steps``: true (the default) or false; anything else is one clear error."""
    from mcaframe.errors import UserError
    from mcaframe.recipe import load_recipe
    from mcaframe.runner import build
    recipe = "recipes/uniaxial_tension.toml"
    assert build(load_recipe(recipe))[1].quiet_steps is True
    assert build(load_recipe(recipe, ["run.quiet_steps=false"]))[1].quiet_steps is False
    with pytest.raises(UserError, match="run.quiet_steps"):
        load_recipe(recipe, ["run.quiet_steps=\"yes\""]).run_options()
