"""The paper's scene: checks of physics that the regime rule does not decide.

* Without adhesion and friction nothing comes loose: sigma_0 = 0, mu = 0 gives no fragment
  (coarse mesh in the default run, the paper's mesh in the slow run).
* Friction alone wears the tips on the paper's mesh: mu = 0.2, sigma_0 = 0 gives fragments
  (seed paper, Fig. 5b and section 3: "the high wear regime may be observed even in the
  limiting case of zero adhesion stress (see curves for mu = 0.1 and 0.2)").  On the coarse mesh
  (d = 50 um) the same setting gives no fragment (14 broken bonds; measured 2026-12-17).
* The worn mass does not decrease as sigma_0 rises (0.1, 0.6, 0.95 sigma_b, slow); between 0.6
  and 0.75 sigma_b it does, by one element (a strict xfail records it).
* The two ploughing overlap readings grind (shed fragments) without adhesion (slow).
* Bookkeeping: the worn mass equals the detached element count times Omega h rho, recounted by
  a separate search; the energy balance closes; reactions balance; outputs are written; the
  summary carries the label under every rule and the quantities to re-classify it.
"""
from __future__ import annotations

import csv
import json
import math

import numba
import numpy as np
import pytest

from mcaframe.analysis import RULES, classify_quantities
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
def frictional(tmp_path_factory):
    """Paper's mesh, sigma_0 = 0, mu = 0.2, with the final state written."""
    return _run(tmp_path_factory.mktemp("fric"), 0.0, recipe=DEFAULT,
                extra=["laws.friction.coefficient=0.2", 'outputs.checkpoint="final.h5"'])


def _no_fragment(s):
    assert s["fragments"] == 0, s["fragment_sizes"]
    assert s["wear_mass_kg"] == 0.0
    assert s["transferred_mass_kg"] == 0.0


def test_no_adhesion_no_friction_no_fragment_coarse(tmp_path):
    s, _ = _run(tmp_path, 0.0, ["laws.friction.coefficient=0.0"])
    _no_fragment(s)


@pytest.mark.slow
def test_no_adhesion_no_friction_no_fragment_paper_mesh(tmp_path):
    s, _ = _run(tmp_path, 0.0, ["laws.friction.coefficient=0.0"], recipe=DEFAULT)
    _no_fragment(s)


@pytest.mark.slow
def test_friction_alone_wears_the_tips(frictional):
    s, _ = frictional
    assert s["fragments"] >= 1
    assert s["wear_mass_kg"] > 0.0


@pytest.mark.slow
def test_worn_mass_does_not_decrease_with_adhesion(tmp_path):
    worn = []
    for f in (0.1, 0.6, 0.95):
        s, _ = _run(tmp_path, f * SIGMA_B, recipe=DEFAULT)
        worn.append(s["wear_mass_kg"])
    assert worn == sorted(worn), worn


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="known (docs/wear.md, 'Measured'): single-element noise; "
                   "2 elements come loose at 0.6 sigma_b, 1 at 0.75 sigma_b (2026-12-17)")
def test_worn_mass_does_not_decrease_between_06_and_075_strength(tmp_path):
    worn = [_run(tmp_path, f * SIGMA_B, recipe=DEFAULT)[0]["wear_mass_kg"] for f in (0.6, 0.75)]
    assert worn[1] >= worn[0], worn


@pytest.mark.slow
@pytest.mark.parametrize("overlap", ["-10.57 um", "14.43 um"])
def test_ploughing_overlap_readings_grind_without_adhesion(tmp_path, overlap):
    """The disk-overlap and the centre-line readings of the paper's "overlap by 2R/sqrt 3"
    (README, "The initial overlap") shed fragments at sigma_0 = 0, mu = 0; the default cell
    reading does not (test above)."""
    s, _ = _run(tmp_path, 0.0, [f'scene.overlap="{overlap}"'], recipe=DEFAULT)
    assert s["fragments"] >= 1
    assert s["wear_mass_kg"] > 0.0


def test_summary_reports_every_rule_and_reclassifies(low):
    s, _ = low
    assert set(s["regime_by_rule"]) == set(RULES)
    rule = s["regime_rule"]["rule"]
    assert s["regime"] == s["regime_by_rule"][rule]["regime"]
    assert s["regime_detail"] == s["regime_by_rule"][rule]["detail"]
    params = {k: v for k, v in s["regime_rule"].items()
              if k not in ("rule", "min_wear_depth_resolved_m")}
    for r in RULES:
        assert s[f"regime_{r}"] == s["regime_by_rule"][r]["regime"]
        assert list(classify_quantities(s["regime_quantities"], r, **params)) == \
            [s["regime_by_rule"][r]["regime"], s["regime_by_rule"][r]["detail"]]
    # the wear depth is the worn area over the tip width
    q = s["regime_quantities"]
    assert s["wear_depth_m"] == pytest.approx(s["wear_area_m2_per_m"] / q["contact_width_m"])
    assert q["contact_width_m"] == pytest.approx(s["geometry"]["top_width_m"])


@pytest.mark.slow
def test_worn_mass_is_detached_elements_times_cell_mass(frictional):
    """The fragments and the worn mass, recounted from the final state's bonds by a separate
    search: an element is worn when no bonded path joins it to a base element (group fixed or
    driven) of its own body; a fragment is a component with no base element at all."""
    from mcaframe.recorders.checkpoint import read_checkpoint
    s, out = frictional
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


@pytest.mark.parametrize("case", ["low", pytest.param("frictional", marks=pytest.mark.slow)])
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


# slow: compiles a kernel variant no default test uses (about 40-110 s cold on 2 cores)
@pytest.mark.slow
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
