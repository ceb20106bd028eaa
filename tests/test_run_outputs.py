"""``[outputs]`` parsed once into typed options, each recorder with its own trigger (issue 20
item 5): the table's trigger keys are every recorder's default, a recorder given as a table
(``outputs.rerun = {path = "run.rrd", every = 2000, on_break = false}``) has its own."""
from __future__ import annotations

import logging
from pathlib import Path

import pytest

from mcaframe import cli
from mcaframe.errors import UserError
from mcaframe.outputs import CheckpointSpec, Trigger, parse_outputs
from mcaframe.recipe import load_recipe

ROOT = Path(__file__).resolve().parents[1]
TENSION = ROOT / "recipes" / "uniaxial_tension.toml"
SMALL = ["scene.columns=16", "scene.rows=8", "scene.strain=0.3", "scene.strain_rate='1000 1/s'",
         "scene.plastic_strain_rate='50000 1/s'", "run.parallel=false", "run.output_every=40"]


def _parse(*sets, dt=1e-9, row_steps=40, nsteps=4000):
    return parse_outputs(load_recipe(TENSION, list(sets)), dt=dt, row_steps=row_steps,
                         nsteps=nsteps)


def test_the_table_sets_every_recorders_trigger():
    o = _parse('outputs.mcap="a.mcap"', 'outputs.rerun="a.rrd"', "outputs.every=120",
               "outputs.on_break=false", "outputs.bonds_every=3")
    assert [r.name for r in o.recorders] == ["mcap", "rerun"]
    for r in o.recorders:
        assert r.trigger == Trigger(every_rows=3, on_break=False, break_min_steps=200)
        # the recorders get the table as before (its options are stored in the file)
        assert r.options == {"every": 120, "on_break": False, "bonds_every": 3}
    assert o.checkpoint is None
    assert o.names() == {"summary.json": "summary.json", "load_curve.csv": "load_curve.csv",
                         "outputs.mcap": "a.mcap", "outputs.rerun": "a.rrd"}


def test_defaults_and_time_triggers_and_the_checkpoint():
    o = _parse('outputs.mcap="a.mcap"', 'outputs.checkpoint="ck.h5"')
    assert o.recorders[0].trigger == Trigger(2, True, 200)          # every 2nd row
    assert o.checkpoint == CheckpointSpec("ck.h5", 10)              # a tenth of 4000 steps
    o = _parse('outputs.mcap="a.mcap"', "outputs.every_time='0.2 us'", 'outputs.checkpoint="c.h5"',
               "outputs.checkpoint_every=400")
    assert o.recorders[0].trigger.every_rows == 5                   # 200 steps of 1 ns
    assert o.checkpoint.every_rows == 10 and o.checkpoint.due(10) and not o.checkpoint.due(0)


def test_a_recorder_table_has_its_own_trigger_and_options():
    o = _parse('outputs.mcap="a.mcap"', 'outputs.rerun.path="sub/a.rrd"', "outputs.rerun.every=160",
               "outputs.rerun.on_break=false", "outputs.rerun.color_by='seq'", "outputs.every=40",
               "outputs.break_min_steps=7")
    mcap, rerun = o.recorders
    assert mcap.trigger == Trigger(1, True, 7)
    assert rerun.trigger == Trigger(4, False, 7)                    # its own, the rest inherited
    assert rerun.path == "sub/a.rrd" and rerun.options["color_by"] == "seq"
    assert "color_by" not in mcap.options
    assert o.names()["outputs.rerun"] == "sub/a.rrd"


@pytest.mark.parametrize("sets,key", [
    (["outputs.rerun.every=160"], "outputs.rerun.path"),                       # no path
    (['outputs.rerun.path="a.rrd"', "outputs.rerun.fsync=true"], "outputs.rerun.fsync"),
    (['outputs.rerun.path="a.rrd"', "outputs.rerun.every=0"], "outputs.rerun.every"),
    (['outputs.rerun.path="a.rrd"', "outputs.rerun.every=40",
      "outputs.rerun.every_time='1 us'"], "outputs.rerun.every_time"),
    (['outputs.mcap.path="a.mcap"', 'outputs.mcap.on_break="yes"'], "outputs.mcap.on_break"),
    (['outputs.mcap=5'], "outputs.mcap"),
])
def test_a_recorder_table_is_checked(sets, key):
    with pytest.raises(UserError) as e:
        _parse(*sets)
    assert e.value.key == key, str(e.value)


@pytest.fixture
def _log():
    yield
    lg = logging.getLogger("mcaframe")
    for h in list(lg.handlers):
        lg.removeHandler(h)


def test_each_recorder_writes_on_its_own_trigger(tmp_path, _log):
    pytest.importorskip("rerun")
    from mcaframe.recording import read_frames
    args = ["run", str(TENSION), "--out", str(tmp_path), "--no-progress", "--quiet"]
    for s in SMALL + ['outputs.mcap="run.mcap"', "outputs.every=40", "outputs.break_min_steps=1",
                      'outputs.rerun.path="run.rrd"', "outputs.rerun.every=160",
                      "outputs.rerun.on_break=false"]:
        args += ["--set", s]
    assert cli.main(args) == 0
    rows = (tmp_path / "load_curve.csv").read_text().strip().splitlines()[1:]
    mc = list(read_frames(tmp_path / "run.mcap"))
    rr = list(read_frames(tmp_path / "run.rrd"))

    def cadence(frames):
        return [f["step"] for f in frames if f["event"] == "cadence"]

    steps = [int(r.split(",")[0]) for r in rows] if rows[0].split(",")[0].isdigit() else None
    assert len(cadence(mc)) == len(rows)                   # every row
    assert len(cadence(rr)) == (len(rows) + 3) // 4        # every 4th row: 0, 4, 8, ...
    assert cadence(rr) == cadence(mc)[::4]
    if steps is not None:
        assert cadence(mc) == steps
    assert any(f["event"] == "bond_break" for f in mc)     # the tension specimen breaks
    assert not any(f["event"] == "bond_break" for f in rr)
    assert mc[-1]["event"] == rr[-1]["event"] == "final"


def test_plots_false_writes_no_pictures_and_a_bad_value_is_refused(tmp_path):
    from mcaframe.runner import run_recipe
    assert _parse().plots is True and _parse("outputs.plots=false").plots is False
    with pytest.raises(UserError) as e:
        _parse('outputs.plots="no"')
    assert "outputs.plots" in str(e.value) and "true, false" in str(e.value)
    s = run_recipe(load_recipe(TENSION, ["scene.strain=0.0005", "outputs.plots=false"]),
                   tmp_path / "a", progress=False, quiet=True)
    assert s["status"] == "completed" and s["plots"] == []
    assert not list((tmp_path / "a").glob("*.png"))
