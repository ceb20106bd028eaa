"""Threshold search (mcaframe.threshold): bisection on the regime label.

The bisection is checked against synthetic regimes with a known switch (the bracket must hold
it, and be no wider than the tolerance after the expected number of runs); the command is
checked end to end on the coarse asperity recipe with a switch it is known to have: the friction
coefficient mu at sigma_0 = 0.95 sigma_b (measured: mu = 0 gives low wear on the coarse mesh,
mu = 0.8 grinding with 6 fragments -- friction ploughs the tips, as the seed paper reports for
mu >= 0.1).
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from mcaframe.errors import UserError
from mcaframe.threshold import bisect_threshold

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("star", [0.123, 0.5, 0.987])
def test_bracket_holds_the_known_switch(star):
    calls = []

    def regime(v):
        calls.append(v)
        return "high" if v > star else "low"

    res = bisect_threshold(regime, 0.0, 1.0, 1e-3)
    a, b = res["bracket"]
    assert a <= star < b
    assert b - a <= 1e-3
    # two ends plus ceil(log2(1 / 1e-3)) = 10 halvings
    assert len(calls) == 2 + math.ceil(math.log2(1.0 / 1e-3))


def test_ends_that_do_not_bracket_are_refused():
    with pytest.raises(UserError, match="do not bracket"):
        bisect_threshold(lambda v: "low", 0.0, 1.0, 0.1)
    with pytest.raises(UserError, match="lo < hi"):
        bisect_threshold(lambda v: "low", 1.0, 0.0, 0.1)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "mcaframe.cli", *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=900)


def test_cli_bisects_mu_on_the_coarse_scene_and_resumes(tmp_path):
    args = ["threshold", "recipes/asperity_contact_small.toml", "--key",
            "laws.friction.coefficient", "--lo", "0", "--hi", "0.8", "--tol", "0.4",
            "--out", str(tmp_path), "--set", "run.parallel=false",
            "--set", 'laws.adhesion.stress="874 MPa"', "--quiet"]
    p = _cli(*args)
    assert p.returncode == 0, p.stderr
    res = json.loads((tmp_path / "threshold.json").read_text())
    a, b = res["bracket"]
    assert b - a <= 0.4
    assert len(res["runs"]) == 3
    by_value = {r["value"]: r["regime"] for r in res["runs"]}
    assert by_value[a] == "low" and by_value[b] == "high"
    # every run is a complete run with its own summary
    for r in res["runs"]:
        assert json.loads((Path(r["folder"]) / "summary.json").read_text())["regime"] == r["regime"]
    # a second call reads the runs instead of repeating them
    mtimes = {r["folder"]: (Path(r["folder"]) / "summary.json").stat().st_mtime for r in res["runs"]}
    p = _cli(*args)
    assert p.returncode == 0, p.stderr
    for folder, t in mtimes.items():
        assert (Path(folder) / "summary.json").stat().st_mtime == t


def test_cli_refuses_a_reversed_bracket_in_one_line(tmp_path):
    p = _cli("threshold", "recipes/asperity_contact_small.toml", "--key", "laws.adhesion.stress",
             "--lo", "0.874 GPa", "--hi", "92 MPa", "--tol", "10 MPa", "--out", str(tmp_path),
             "--quiet")
    assert p.returncode == 2
    assert "lo < hi" in p.stderr and "Traceback" not in p.stderr
    assert not list(tmp_path.iterdir())        # nothing was run


def test_mixed_units_are_expressed_in_the_first_unit():
    from mcaframe.threshold import _convert
    assert _convert(0.874, "GPa", "MPa", "--hi", "0.874 GPa") == pytest.approx(874.0)
    assert _convert(5e8, "", "MPa", "--lo", "5e8") == pytest.approx(500.0)    # bare number: SI
    with pytest.raises(UserError, match="unit"):
        _convert(3.0, "m", "MPa", "--hi", "3 m")
