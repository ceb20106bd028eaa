"""``run.parallel = "auto"``: threads only where they can pay, decided once, kept on resume.

The policy's contract (mcaframe/threads.py): serial below the measured crossover size, when this
process may use fewer than two CPUs (affinity, ``run.threads``), or when other processes keep
the cores busy; otherwise the parallel kernel on the free CPUs.  The kernels give the same state
serial or parallel (tests/test_energy.py, tests/test_asperity.py), so these tests check the
choice, and that a run records it and that its resume keeps it.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from mcaframe import threads
from mcaframe.errors import UserError
from mcaframe.recipe import load_recipe
from mcaframe.runner import build, run_recipe

ROOT = Path(__file__).resolve().parents[1]
BIG = 10 * threads.CROSSOVER_ELEMENTS


def test_auto_is_serial_below_the_crossover_and_parallel_above_on_free_cores():
    small = threads.choose("auto", 0, threads.CROSSOVER_ELEMENTS - 1, pool=2, busy=0.0, cpus=2)
    big = threads.choose("auto", 0, BIG, pool=2, busy=0.0, cpus=2)
    assert (small.parallel, small.threads) == (False, 1)
    assert (big.parallel, big.threads) == (True, 2)
    assert "below" in small.reason and "auto" in big.reason


@pytest.mark.parametrize("busy, expect", [(0.3, (True, 4)), (1.0, (True, 3)), (2.6, (False, 1)),
                                          (3.2, (False, 1))])
def test_auto_leaves_the_cores_other_processes_keep_busy(busy, expect):
    # 4 CPUs: one busy core leaves 3 threads; with 3 busy only one is free, and one thread on
    # the parallel kernel is the serial kernel with barriers: serial
    c = threads.choose("auto", 0, BIG, pool=8, busy=busy, cpus=4)
    assert (c.parallel, c.threads) == expect


def test_auto_obeys_affinity_thread_limit_and_pool():
    assert threads.choose("auto", 0, BIG, pool=8, busy=0.0, cpus=1).parallel is False
    assert threads.choose("auto", 1, BIG, pool=8, busy=0.0, cpus=8).parallel is False
    assert threads.choose("auto", 3, BIG, pool=8, busy=0.0, cpus=8).threads == 3
    assert threads.choose("auto", 0, BIG, pool=2, busy=0.0, cpus=8).threads == 2


def test_true_and_false_force_the_choice():
    assert threads.choose(True, 0, 10, pool=2, busy=2.0, cpus=2) == \
        threads.ThreadChoice(True, 2, "run.parallel = true: 2 thread(s)")
    assert threads.choose(False, 0, BIG, pool=2, busy=0.0, cpus=2).parallel is False


def test_a_checkpoints_choice_is_taken_only_when_well_formed():
    assert threads.resumed({"parallel": True, "threads": 2}, pool=2).threads == 2
    assert threads.resumed({"parallel": False, "threads": 1}, pool=2).parallel is False
    for bad in (None, [], {"parallel": 1, "threads": 2}, {"parallel": True, "threads": 99},
                {"parallel": True, "threads": "2"}, {"parallel": True}):
        assert threads.resumed(bad, pool=2) is None


def test_the_busy_probe_measures_cores_in_use():
    b = threads.busy_cpus(0.05)
    assert 0.0 <= b <= (os.cpu_count() or 1) + 1e-6


def test_recipe_accepts_auto_and_refuses_other_values(tmp_path):
    r = load_recipe(ROOT / "recipes" / "uniaxial_tension.toml", ['run.parallel="auto"'])
    assert r.run_options()["parallel"] == "auto"
    with pytest.raises(UserError) as e:
        load_recipe(ROOT / "recipes" / "uniaxial_tension.toml", ['run.parallel="sometimes"']
                    ).run_options()
    assert "'auto'" in str(e.value) and "true" in str(e.value) and "sometimes" in str(e.value)


def test_every_shipped_recipe_defaults_to_auto():
    for f in sorted((ROOT / "recipes").glob("*.toml")):
        assert load_recipe(f).run_options()["parallel"] == "auto", f.name


def test_the_summary_records_the_choice_and_a_resume_keeps_it(tmp_path):
    # the tension specimen (512 elements) is below the crossover: auto runs serial, says why,
    # and a checkpoint that says "2 threads" makes the resumed build take the parallel kernel
    r = load_recipe(ROOT / "recipes" / "uniaxial_tension.toml",
                    ["scene.strain=0.0005", 'outputs.checkpoint="ck.h5"'])
    s = run_recipe(r, tmp_path / "a", progress=False, quiet=True)
    assert s["run"]["threads"] == 1 and "below" in s["run"]["parallel_reason"]
    from mcaframe.recorders.checkpoint import read_checkpoint
    _, meta = read_checkpoint(tmp_path / "a" / "ck.h5")
    assert meta["threads"] == {"parallel": False, "threads": 1}
    _, integ, opts = build(r, {"parallel": True, "threads": 1})
    assert opts["parallel"] is True and "continues" in opts["parallel_reason"]


def test_import_sets_a_passive_wait_policy_unless_the_user_chose_one():
    code = "import os, mcaframe; print(os.environ.get('OMP_WAIT_POLICY'))"
    env = {k: v for k, v in os.environ.items() if k not in threads.WAIT_POLICY_KEYS}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == "PASSIVE"
    out = subprocess.run([sys.executable, "-c", code], env={**env, "GOMP_SPINCOUNT": "1000"},
                         capture_output=True, text=True)
    assert out.stdout.strip() == "None"
    out = subprocess.run([sys.executable, "-c", code], env={**env, "OMP_WAIT_POLICY": "ACTIVE"},
                         capture_output=True, text=True)
    assert out.stdout.strip() == "ACTIVE"


def test_a_short_run_does_not_pay_for_the_parallel_compile():
    two = threads.ThreadChoice(True, 2, "auto: 2 threads")
    # the paper's main job: 2958 elements x 66k steps saves ~9 s of stepping on 2 threads,
    # against a parallel compile ~80 s longer than the serial one: serial
    short = threads.earns_its_compile(two, 2958 * 66e3, cached=False, compile_parallel_s=90.0,
                                      compile_serial_s=10.0, serial_cached=False)
    assert short.parallel is False and "not compiled yet" in short.reason
    # 100x longer: ~900 s saved, the compile pays
    long = threads.earns_its_compile(two, 2958 * 66e5, cached=False, compile_parallel_s=90.0,
                                     compile_serial_s=10.0, serial_cached=False)
    assert long is two
    # a cached parallel kernel costs nothing to start: threads
    assert threads.earns_its_compile(two, 1.0, cached=True, compile_parallel_s=90.0,
                                     compile_serial_s=10.0, serial_cached=True) is two
