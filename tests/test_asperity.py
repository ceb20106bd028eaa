"""The paper's scene: the wear regime switches with the adhesion stress.

Seed paper, section 2 (and the issue's behaviour to show): with the rail steel and mu = 0,
sigma_0 = 0.1 sigma_b gives slipping (low wear, no separated fragment) and sigma_0 = 0.95 sigma_b
gives grinding or breakaway (fragments).  Both are checked on the default recipe (d = 25 um, the
paper's mesh; about 40 s each, serial).  The coarse recipe (d = 50 um) is checked at the low end
and carries the bookkeeping checks that do not depend on the regime: outputs, energy balance,
reactions.  Measured threshold (README): 0.575-0.6 sigma_b on the default mesh; the coarse mesh
stays low up to 0.95 sigma_b.  Independent checks: the worn mass equals the detached element
count times Omega h rho, and the energy balance closes.
"""
from __future__ import annotations

import csv
import json
import math

import numba
import numpy as np
import pytest

from mcaframe.recipe import load_recipe
from mcaframe.runner import run_recipe

RECIPE = "recipes/asperity_contact_small.toml"
DEFAULT = "recipes/asperity_contact.toml"
SIGMA_B = 920e6


def _components(n, pi, pj):
    """Connected components by breadth-first search (independent of mcaframe's union-find)."""
    nbr = [[] for _ in range(n)]
    for a, b in zip(pi.tolist(), pj.tolist()):
        nbr[a].append(b)
        nbr[b].append(a)
    lab = [-1] * n
    nc = 0
    for s0 in range(n):
        if lab[s0] >= 0:
            continue
        lab[s0] = nc
        todo = [s0]
        while todo:
            a = todo.pop()
            for b in nbr[a]:
                if lab[b] < 0:
                    lab[b] = nc
                    todo.append(b)
        nc += 1
    return np.array(lab)


def _run(tmp_path, sigma0, extra=(), recipe=RECIPE):
    rec = load_recipe(recipe, ["run.parallel=false", f"laws.adhesion.stress={sigma0!r}", *extra])
    out = tmp_path / f"s{int(sigma0 / 1e6)}"
    run_recipe(rec, out, progress=False, quiet=True)
    return json.loads((out / "summary.json").read_text()), out


@pytest.fixture(scope="module")
def low(tmp_path_factory):
    """Coarse recipe, sigma_0 = 0.1 sigma_b."""
    return _run(tmp_path_factory.mktemp("low"), 0.1 * SIGMA_B)


@pytest.fixture(scope="module")
def tenth(tmp_path_factory):
    """Default recipe (the paper's mesh), sigma_0 = 0.1 sigma_b."""
    return _run(tmp_path_factory.mktemp("tenth"), 0.1 * SIGMA_B, recipe=DEFAULT)


@pytest.fixture(scope="module")
def high(tmp_path_factory):
    """Default recipe, sigma_0 = 0.95 sigma_b."""
    return _run(tmp_path_factory.mktemp("high"), 0.95 * SIGMA_B, recipe=DEFAULT,
                extra=['outputs.checkpoint="final.h5"'])


def _assert_low(s):
    assert s["regime"] == "low", s["regime_detail"]
    assert s["fragments"] == 0
    assert s["wear_mass_kg"] == 0.0


def test_weak_adhesion_gives_low_wear_on_the_coarse_mesh(low):
    _assert_low(low[0])


def test_issue_low_case_tenth_of_strength_gives_low_wear(tenth):
    _assert_low(tenth[0])


def test_issue_high_case_strong_adhesion_gives_high_wear(high):
    s, _ = high
    assert s["regime"] == "high", s["regime_detail"]
    assert s["fragments"] >= 1
    assert s["wear_mass_kg"] > 0.0


def test_wear_grows_with_adhesion(tenth, high):
    assert tenth[0]["wear_mass_kg"] < high[0]["wear_mass_kg"]
    assert tenth[0]["transferred_mass_kg"] <= high[0]["transferred_mass_kg"]
    assert tenth[0]["broken_bonds"] < high[0]["broken_bonds"]


def test_worn_mass_is_detached_elements_times_cell_mass(high):
    """The fragments and the worn mass, recounted from the final state's bonds by a separate
    search: an element is worn when no bonded path joins it to a base element (group fixed or
    driven) of its own body; a fragment is a component with no base element at all."""
    from mcaframe.recorders.checkpoint import read_checkpoint
    s, out = high
    g, _ = read_checkpoint(out / "final.h5")
    el, pr = g["element_ints"], g["pair_ints"]
    body, group = el["body"], el["group"]
    bonded = pr["state"] == 1
    lab = _components(len(body), pr["pi"][bonded], pr["pj"][bonded])
    base = (group == 1) | (group == 2)
    frag_comps = set(lab.tolist()) - set(lab[base].tolist())
    n_frag = int(np.isin(lab, list(frag_comps)).sum())
    own_base = {(int(c), int(b)) for c, b in zip(lab[base], body[base])}
    n_worn = sum((int(c), int(b)) not in own_base for c, b in zip(lab, body))
    assert s["fragments"] == len(frag_comps) > 0
    assert sum(s["fragment_sizes"]) == n_frag
    d = s["element_size_m"]
    h = s["thickness_m"]
    omega = math.sqrt(3.0) / 2.0 * d * d          # the hexagonal cell of a close-packed disk
    assert s["wear_mass_kg"] == pytest.approx(n_worn * omega * h * 7800.0, rel=1e-12)


def test_outputs_written(low):
    s, out = low
    for f in ("summary.json", "load_curve.csv", "structure.png", "forces.png"):
        assert (out / f).stat().st_size > 0
    with open(out / "load_curve.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {"friction_force_N", "normal_force_N", "sliding_m", "wear_mass_kg"} <= set(rows[0])
    # the pass covers the configured sliding distance
    assert float(rows[-1]["sliding_m"]) == pytest.approx(s["sliding_distance_m"], rel=1e-9)
    for k in ("regime", "wear_mass_kg", "fragments", "broken_bonds", "transferred_mass_kg",
              "friction_force_peak_N", "friction_force_mean_N", "energy"):
        assert k in s


@pytest.mark.parametrize("case", ["low", "high"])
def test_energy_balance_closes(case, request):
    s, _ = request.getfixturevalue(case)
    e = s["energy"]
    # external work = kinetic + elastic + all dissipation channels (independent accumulators)
    assert abs(e["balance_residual"]) < 0.02 * e["external_work"]


def test_momentum_reaction_balance(low):
    """Newton's third law through the bodies: after the pass, with the bodies at rest, the
    tangential reactions on the driven and fixed layers are equal and opposite; during contact
    their time averages balance too (quasi-static, V << c_s)."""
    s, out = low
    with open(out / "load_curve.csv") as fh:
        rows = list(csv.DictReader(fh))
    fd = np.array([float(r["friction_force_N"]) for r in rows])
    ff = np.array([float(r["fixed_fx_N"]) for r in rows])
    peak = np.abs(fd).max()
    assert abs(fd.mean() + ff.mean()) < 0.05 * peak


def test_parallel_kernel_with_all_laws_matches_serial_and_resumes(tmp_path):
    """The main job runs on the parallel kernel with all five families on.  Over a short piece
    of the pass the parallel state equals the serial one to 1e-12 relative (the kernels do the
    same arithmetic per element and per pair; only the energy sums are reduced in another
    order), and a parallel run resumed from a mid-run checkpoint matches the uninterrupted
    parallel run to the same tolerance; so does the parallel kernel on one thread (other
    chunk bounds)."""
    from mcaframe.recorders.checkpoint import read_checkpoint
    base = ['scene.sliding_distance="0.02 mm"', 'outputs.checkpoint="ck.h5"', 'run.output_every=100',
            f"laws.adhesion.stress={0.5 * SIGMA_B!r}"]
    out = {}
    for name, extra in (("serial", ["run.parallel=false"]), ("parallel", ["run.parallel=true"])):
        out[name] = tmp_path / name
        run_recipe(load_recipe(RECIPE, base + extra), out[name], progress=False, quiet=True)
    # the loops run in 4 chunks per thread: one thread cuts them into 4 chunks instead of 8,
    # and the state must be the same, so the chunk bounds cover every element and pair once
    # (a lost or doubled index would show).  One thread runs the chunks in the serial order,
    # so this does not probe races; the 2-thread run above does, by chance only
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        out["one_thread"] = tmp_path / "one_thread"
        run_recipe(load_recipe(RECIPE, base + ["run.parallel=true"]), out["one_thread"],
                   progress=False, quiet=True)
    finally:
        numba.set_num_threads(threads)
    half = tmp_path / "resumed"
    run_recipe(load_recipe(RECIPE, base[1:] + ["run.parallel=true", 'scene.sliding_distance="0.01 mm"']),
               half, progress=False, quiet=True)
    run_recipe(load_recipe(RECIPE, base + ["run.parallel=true"]), half, progress=False, quiet=True,
               resume=half / "ck.h5")
    a, ma = read_checkpoint(out["serial"] / "ck.h5")
    for other in (out["parallel"], out["one_thread"], half):
        b, mb = read_checkpoint(other / "ck.h5")
        assert ma["integrator"]["step"] == mb["integrator"]["step"]
        for grp in ("elements", "pairs"):
            for k in a[grp]:
                x, y = a[grp][k], b[grp][k]
                scale = max(float(np.abs(x).max()), 1e-300)
                assert np.abs(x - y).max() <= 1e-12 * scale, f"{other.name} {grp}/{k}"
        for grp in ("element_ints", "pair_ints"):
            for k in a[grp]:
                np.testing.assert_array_equal(a[grp][k], b[grp][k])


@pytest.mark.slow
def test_threshold_falls_with_hardening(tmp_path):
    """Seed paper, section 2.2: sigma_0* falls with the hardening coefficient K_e, from
    0.7-0.8 sigma_b below K_e = 0.01 E to under 0.3 sigma_b above 0.1 E.  So, by the paper,
    sigma_0 = 0.6 sigma_b is low wear at K_e = 0.8 GPa (0.004 E) and sigma_0 = 0.3 sigma_b is
    high wear at K_e = 20.6 GPa (0.1 E).  (Our model's own bracket, README: > 0.95 sigma_b and
    < 0.1 sigma_b at those K_e; the test takes its probe points from the paper, not from it.)"""
    soft, _ = _run(tmp_path / "soft", 0.6 * SIGMA_B, ['material.hardening_modulus="0.8 GPa"'],
                   recipe=DEFAULT)
    hard, _ = _run(tmp_path / "hard", 0.3 * SIGMA_B, ['material.hardening_modulus="20.6 GPa"'],
                   recipe=DEFAULT)
    assert soft["regime"] == "low", soft["regime_detail"]
    assert hard["regime"] == "high", hard["regime_detail"]


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="known discrepancy (README, 'Hardening K_e'): at low K_e "
                   "our sigma_0* is above 0.95 sigma_b, the paper's is 0.7-0.8 sigma_b")
def test_threshold_at_low_hardening_is_the_papers(tmp_path):
    """Seed paper: at K_e < 0.01 E, sigma_0* = 0.7-0.8 sigma_b, so 0.9 sigma_b is high wear."""
    s, _ = _run(tmp_path / "soft", 0.9 * SIGMA_B, ['material.hardening_modulus="0.8 GPa"'],
                recipe=DEFAULT)
    assert s["regime"] == "high", s["regime_detail"]
