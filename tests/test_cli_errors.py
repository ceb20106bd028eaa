"""A user's mistake in a recipe or on the command line: ``mcaframe run`` exits with code 2 and
prints one ``error:`` line naming the file and the key, never a traceback, and writes no
results.

The recipes are written here (a small elastic tension job), independent of the shipped ones.
"""
from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap

import pytest

BASE = textwrap.dedent("""\
    [scene]
    type = "tension"
    element_size = "25 um"
    columns = 16
    rows = 6
    strain = 0.0005

    [material]
    density = "7800 kg/m^3"
    youngs_modulus = "206 GPa"
    poisson_ratio = 0.28

    [laws.elasticity]
    law = "many_body"

    [laws.plasticity]
    law = "none"

    [run]
    parallel = false
    dt_factor = 0.25
    """)


def _cmd():
    exe = shutil.which("mcaframe")
    return [exe] if exe else [sys.executable, "-m", "mcaframe.cli"]


def run_cli(args, cwd, timeout=120):
    return subprocess.run(_cmd() + ["run"] + args, capture_output=True, text=True, cwd=cwd,
                          timeout=timeout)


def edit(text, old, new):
    assert old in text, old
    return text.replace(old, new)


# (case id, recipe text, key the message must name)
CASES = [
    ("unknown_law", edit(BASE, 'law = "none"', 'law = "foo"'), "laws.plasticity.law"),
    ("negative_modulus", edit(BASE, '"206 GPa"', '"-206 GPa"'), "material.youngs_modulus"),
    ("nu_half", edit(BASE, "poisson_ratio = 0.28", "poisson_ratio = 0.5"), "material.poisson_ratio"),
    ("nu_above_half", edit(BASE, "poisson_ratio = 0.28", "poisson_ratio = 0.6"),
     "material.poisson_ratio"),
    ("missing_density", edit(BASE, 'density = "7800 kg/m^3"\n', ""), "material.density"),
    ("wrong_unit", edit(BASE, '"206 GPa"', '"206 m"'), "material.youngs_modulus"),
    ("unreadable_quantity", edit(BASE, '"206 GPa"', '"lots"'), "material.youngs_modulus"),
    ("dt_above_limit", edit(BASE, "dt_factor = 0.25", "dt = 1e-6"), "run.dt"),
    ("dt_factor_above_limit", edit(BASE, "dt_factor = 0.25", "dt_factor = 0.7"), "run.dt_factor"),
    ("unknown_scene", edit(BASE, 'type = "tension"', 'type = "nosuch"'), "scene.type"),
    ("unknown_scene_key", edit(BASE, "rows = 6", "rows = 6\nrowz = 3"), "scene.rowz"),
    ("unknown_section", BASE + "\n[bogus]\nx = 1\n", "bogus"),
    ("unknown_material_key", edit(BASE, "poisson_ratio = 0.28", "poisson_ratio = 0.28\ncolour = 1"),
     "material.colour"),
    ("unknown_law_parameter", edit(BASE, 'law = "none"', 'law = "wilkins"\nyield_stres = 1e8'),
     "laws.plasticity.yield_stres"),
    ("plane_value", edit(BASE, "parallel = false", 'parallel = false\nplane = "plain"'), "run.plane"),
    ("infinite_modulus", edit(BASE, '"206 GPa"', "inf"), "material.youngs_modulus"),
    ("infinite_density", edit(BASE, '"7800 kg/m^3"', '"inf kg/m^3"'), "material.density"),
    ("fractional_count", edit(BASE, "rows = 6", "rows = 6.5"), "scene.rows"),
    ("fractional_sweeps", edit(BASE, "dt_factor = 0.25", "dt_factor = 0.25\nmean_stress_iterations = 2.5"),
     "run.mean_stress_iterations"),
    ("parallel_not_bool", edit(BASE, "parallel = false", "parallel = 1"), "run.parallel"),
    ("unknown_outputs_key", BASE + '\n[outputs]\nmcapp = "run.mcap"\n', "outputs.mcapp"),
    ("checkpoint_every_text", BASE + '\n[outputs]\ncheckpoint = "ck.h5"\ncheckpoint_every = "abc"\n',
     "outputs.checkpoint_every"),
]


def check_error(p, must_name):
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    out = p.stdout + p.stderr
    assert "Traceback" not in out, out
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    err = [ln for ln in lines if ln.startswith("error:")]
    assert len(err) == 1, p.stderr
    assert len(lines) == 1, p.stderr                  # nothing else on stderr
    for s in must_name:
        assert s in err[0], (s, err[0])
    return err[0]


@pytest.mark.parametrize("case,text,key", CASES, ids=[c[0] for c in CASES])
def test_bad_recipe(tmp_path, case, text, key):
    recipe = tmp_path / f"{case}.toml"
    recipe.write_text(text)
    out = tmp_path / "out"
    p = run_cli([str(recipe), "--out", str(out), "--no-progress"], cwd=tmp_path)
    check_error(p, [str(recipe), f"'{key}'"])
    assert not (out / "summary.json").exists()


def test_base_recipe_is_valid(tmp_path):
    """Control: the unedited recipe runs (so each failure above is due to its one edit)."""
    recipe = tmp_path / "ok.toml"
    recipe.write_text(BASE)
    p = run_cli([str(recipe), "--out", str(tmp_path / "out"), "--no-progress", "--quiet"],
                cwd=tmp_path, timeout=300)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "out" / "summary.json").is_file()


def test_malformed_toml(tmp_path):
    recipe = tmp_path / "bad.toml"
    recipe.write_text(BASE + "\n[run\nx = = 1\n")
    p = run_cli([str(recipe), "--out", str(tmp_path / "out")], cwd=tmp_path)
    line = check_error(p, [str(recipe)])
    assert "TOML" in line
    assert "line" in line                            # says where


def test_missing_recipe_file(tmp_path):
    missing = tmp_path / "nothere.toml"
    p = run_cli([str(missing), "--out", str(tmp_path / "out")], cwd=tmp_path)
    check_error(p, [str(missing), "not found"])


@pytest.mark.parametrize("override,named", [
    ("foo", ["--set", "'foo'"]),                                   # no '='
    ("material.poisson_ratio", ["--set", "material.poisson_ratio"]),
    ("poisson_ratio=0.3", ["--set", "poisson_ratio"]),             # no dotted path
    ("nosection.key=1", ["--set", "nosection.key"]),               # unknown section
])
def test_bad_set_syntax(tmp_path, override, named):
    recipe = tmp_path / "ok.toml"
    recipe.write_text(BASE)
    p = run_cli([str(recipe), "--out", str(tmp_path / "out"), "--set", override], cwd=tmp_path)
    check_error(p, named)


def test_bad_value_through_set_names_the_key(tmp_path):
    recipe = tmp_path / "ok.toml"
    recipe.write_text(BASE)
    p = run_cli([str(recipe), "--out", str(tmp_path / "out"), "--set",
                 "material.poisson_ratio=0.7"], cwd=tmp_path)
    # (issue 18: a value given by --set names --set, not the recipe file)
    check_error(p, ["--set", "'material.poisson_ratio'", "0.7"])


def test_out_is_a_file(tmp_path):
    recipe = tmp_path / "ok.toml"
    recipe.write_text(BASE)
    f = tmp_path / "afile"
    f.write_text("x")
    p = run_cli([str(recipe), "--out", str(f)], cwd=tmp_path)
    check_error(p, ["'--out'", str(f)])


def test_outputs_mistake_is_reported_before_the_compile_and_leaves_no_file(tmp_path):
    """A wrong recorder option stops the run before the kernel compiles, and the recording
    opened before it is removed (no empty file left)."""
    recipe = tmp_path / "rec.toml"
    recipe.write_text(BASE + '\n[outputs]\nmcap = "run.mcap"\nrerun = "run.rrd"\ncolormap = "nosuch"\n')
    out = tmp_path / "out"
    p = run_cli([str(recipe), "--out", str(out)], cwd=tmp_path)
    check_error(p, ["'outputs.colormap'"])
    assert "compiled" not in p.stdout + p.stderr
    assert not (out / "run.mcap").exists() and not (out / "run.rrd").exists()


def test_angle_with_a_unit_is_read_in_degrees():
    """slope_deg = "60 deg" is 60 degrees (it was read as 60 deg in radians, 1.05, and refused);
    "1500 deg" is out of range, not wrapped."""
    from mcaframe.errors import UserError
    from mcaframe.recipe import load_recipe
    from mcaframe.runner import build
    from pathlib import Path
    rec = Path(__file__).resolve().parents[1] / "recipes" / "asperity_contact_small.toml"
    a, _, _ = build(load_recipe(rec, ['scene.slope_deg="60 deg"']))
    b, _, _ = build(load_recipe(rec, ["scene.slope_deg=60"]))
    assert a.p["slope_deg"] == b.p["slope_deg"] == 60.0
    with pytest.raises(UserError, match="slope_deg"):
        build(load_recipe(rec, ['scene.slope_deg="1500 deg"']))

