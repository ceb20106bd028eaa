"""Defects found by the adversarial audit (docs/adversarial.md, benchmarks/adversarial_audit.py):
each test states the promise of issue 18 for its case -- a mistake in the input exits 2 with one
``error:`` line naming the key, no traceback, nothing written; a run ends with a correct result
or says it is not one -- not what the code happens to print.
"""
from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PULLOFF = (ROOT / "recipes/pulloff.toml").read_text()


def mcaframe(args, cwd, timeout=300):
    return subprocess.run([sys.executable, "-m", "mcaframe", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=timeout)


def files(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def assert_input_error(r, key: str, tmp: Path, before: dict, out: Path):
    """Exit 2, one line naming the key, no traceback, nothing written or changed."""
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2, r.stderr[-2000:]
    assert "Traceback" not in r.stderr
    assert len(lines) == 1 and lines[0].startswith("error:"), lines
    assert f"'{key}'" in lines[0], lines[0]
    assert not out.exists(), "an --out folder was left behind"
    assert files(tmp) == before


def _run_recipe(tmp: Path, text: str, *extra):
    rp = tmp / "recipe.toml"
    rp.write_text(text)
    (tmp / "mine.txt").write_text("the user's\n")
    before = files(tmp)
    out = tmp / "out"
    r = mcaframe(["run", str(rp), "--out", str(out), "--set", "run.parallel=false",
                  "--set", "outputs.plots=false", *extra], tmp)
    return r, before, out


# --- malformed inputs ------------------------------------------------------------------------
@pytest.mark.parametrize("value", ['["pulloff"]', "{ name = 'pulloff' }"])
def test_scene_type_not_a_string(tmp_path, value):
    """scene.type = [..] or {..} was a TypeError traceback (unhashable) in the size estimate."""
    r, before, out = _run_recipe(tmp_path, PULLOFF.replace('type = "pulloff"', f"type = {value}"))
    assert_input_error(r, "scene.type", tmp_path, before, out)


@pytest.mark.parametrize("value", ['"1,5 GPa"', '"206.0.1 GPa"', '"2 103 GPa"', '"GPa"',
                                   "'\"206 GPa'", '"250 GPa - 44 GPa"'])
def test_quantity_that_is_not_one_number_and_units(tmp_path, value):
    """pint read these silently as another value: "1,5 GPa" as 15 GPa, "206.0.1 GPa" as 20.6 GPa,
    "2 103 GPa" as 206 GPa, "GPa" as 1 GPa, a stray quote as nothing, an expression as its
    value.  A quantity is one number and its units."""
    r, before, out = _run_recipe(tmp_path, PULLOFF.replace('"206 GPa"', value))
    assert_input_error(r, "material.youngs_modulus", tmp_path, before, out)


def test_quantity_with_a_stray_quote_from_the_shell(tmp_path):
    """--set material.youngs_modulus='"206 GPa' (a quote lost in the shell) ran at 206 GPa."""
    r, before, out = _run_recipe(tmp_path, PULLOFF, "--set", 'material.youngs_modulus="206 GPa')
    assert_input_error(r, "material.youngs_modulus", tmp_path, before, out)
    assert "--set" in r.stderr


@pytest.mark.parametrize("value", ['"-1 us"', "nan", "inf", "-inf", "0"])
def test_every_time_not_a_positive_time(tmp_path, value):
    """outputs.every_time = nan / inf were tracebacks (int() of them), a negative time was
    taken as 'every step', and 0 too."""
    r, before, out = _run_recipe(tmp_path, PULLOFF + f'\n[outputs]\nmcap = "r.mcap"\nevery_time = {value}\n')
    assert_input_error(r, "outputs.every_time", tmp_path, before, out)


@pytest.mark.parametrize("name", ['"a\\u0000b.h5"', '"a\\nb.h5"', '"' + "c" * 300 + '.h5"'])
def test_output_file_name_that_cannot_be_written(tmp_path, name):
    """A NUL in an output name was a ValueError traceback; a newline or a 300-byte name would
    fail only when the checkpoint is first written, after the compile and the first rows."""
    r, before, out = _run_recipe(tmp_path, PULLOFF + f"\n[outputs]\ncheckpoint = {name}\n")
    assert_input_error(r, "outputs.checkpoint", tmp_path, before, out)


# --- sweeps ----------------------------------------------------------------------------------
SWEEP = """
[sweep]
recipe = "{recipe}"
set = ["run.parallel=false", "outputs.plots=false"]
[grid]
"{key}" = {values}
"""


def test_sweep_grid_value_out_of_range_is_refused_up_front(tmp_path):
    """A grid value that every run would refuse (nu = 0.7) ran the other points first and then
    ended 'exit 1, 1 run failed'; it is a mistake in the sweep file: exit 2, nothing run."""
    sp = tmp_path / "s.toml"
    sp.write_text(SWEEP.format(recipe=ROOT / "recipes/pulloff.toml", key="material.poisson_ratio",
                               values="[0.2, 0.7]"))
    before = files(tmp_path)
    out = tmp_path / "out"
    r = mcaframe(["sweep", str(sp), "--out", str(out), "--workers", "1"], tmp_path)
    assert_input_error(r, "grid.material.poisson_ratio", tmp_path, before, out)
    assert "0.7" in r.stderr and str(sp) in r.stderr


def test_sweep_into_a_folder_in_use_is_refused(tmp_path):
    """A sweep took no lock: two sweeps into one --out both ran, each rewriting runs.csv with its
    own rows only, and a run could write into a running sweep's folder.  The second exits 2
    and names the holder."""
    from mcaframe.run_folder import lock_sweep_folder
    sp = tmp_path / "s.toml"
    sp.write_text(SWEEP.format(recipe=ROOT / "recipes/pulloff.toml", key="material.poisson_ratio",
                               values="[0.2, 0.3]"))
    out = tmp_path / "out"
    out.mkdir()
    release = lock_sweep_folder(out)          # a sweep running there (this process)
    try:
        before = files(tmp_path)
        for args in (["sweep", str(sp), "--out", str(out), "--workers", "1"],
                     ["run", str(ROOT / "recipes/pulloff.toml"), "--out", str(out),
                      "--set", "run.parallel=false"]):
            r = mcaframe(args, tmp_path)
            lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
            assert r.returncode == 2 and len(lines) == 1, r.stderr[-2000:]
            assert "in use" in lines[0] and f"pid {os.getpid()}" in lines[0], lines[0]
            assert files(tmp_path) == before
    finally:
        release()


# --- extreme materials -----------------------------------------------------------------------
def _strict_json(text: str):
    def no(c):
        raise ValueError(f"{c} in summary.json")
    return json.loads(text, parse_constant=no)


def test_summary_has_no_nan_when_the_fit_has_no_points(tmp_path):
    """A specimen so heavy (rho = 1e12 kg/m^3) that the elastic fit range holds no row wrote
    "r2_stress": NaN into summary.json (not JSON; the issue: no NaN anywhere in it).  The values
    are null, with a warning naming them."""
    out = tmp_path / "out"
    r = mcaframe(["run", str(ROOT / "recipes/uniaxial_tension.toml"), "--out", str(out),
                  "--set", "run.parallel=false", "--set", "outputs.plots=false",
                  "--set", "scene.columns=12", "--set", "scene.rows=6",
                  "--set", "material.density=1e12", "--no-progress"], tmp_path)
    assert "Traceback" not in r.stderr
    s = _strict_json((out / "summary.json").read_text())
    assert s["status"] != "completed" or s["energy_residual"]["relative"] <= 0.02
    assert s["elastic_fit"]["r2_stress"] is None
    assert any("elastic_fit.r2_stress" in w for w in s["warnings"])
    # a run whose headline result (E, nu) is withheld does not say "completed"
    assert s["status"] == "unverified" and r.returncode == 4, (s["status"], r.returncode)
    u = s["unverified"]
    assert "elastic fit" in u["reason"] + u.get("scene_reason", "")


# --- kills -----------------------------------------------------------------------------------
def test_resume_after_a_kill_during_the_plots_leaves_no_plot_folder(tmp_path):
    """A run killed while it drew its plots left '.plots-RUNID.tmp/' (half-drawn PNGs) in --out,
    and the resume that completed it kept it there for good (found by SIGKILL the moment the
    folder appeared).  Here the killed run's folder is made by hand: the run's final checkpoint,
    its summary still 'running', and the plot folder."""
    out = tmp_path / "out"
    r = mcaframe(["run", str(ROOT / "recipes/pulloff.toml"), "--out", str(out),
                  "--set", "run.parallel=false", "--set", "outputs.plots=false",
                  "--set", 'outputs.checkpoint="ck.h5"', "--no-progress"], tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    stale = out / ".plots-0123456789abcdef.tmp"
    stale.mkdir()
    (stale / "load_curve.png").write_bytes(b"\x89PNG half")
    r = mcaframe(["run", "--resume", str(out / "ck.h5"), "--out", str(out), "--no-progress"],
                 tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert json.loads((out / "summary.json").read_text())["status"] == "completed"
    assert not [p.name for p in out.iterdir() if ".tmp" in p.name]



def _kill_when(args, cwd, appears: Path, timeout=300.0):
    """Start ``mcaframe ARGS`` and SIGKILL it the moment ``appears`` exists; True if it did."""
    import time
    p = subprocess.Popen([sys.executable, "-m", "mcaframe", *args], cwd=cwd,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    try:
        while p.poll() is None and time.monotonic() - t0 < timeout:
            if appears.exists():
                p.kill()
                p.wait()
                return True
            time.sleep(0.001)
        return False
    finally:
        if p.poll() is None:
            p.kill()
        p.wait()


def test_rerun_after_a_kill_as_the_recording_is_created(tmp_path):
    """A run killed the moment it created its recording (before its manifest listed the file)
    left a run.mcap that 'no mcaframe run in this folder created': the same command again
    exited 2 ("would overwrite 'run.mcap'") instead of running.  Every file of a run is listed
    before it is created."""
    out = tmp_path / "out"
    args = ["run", str(ROOT / "recipes/pulloff.toml"), "--out", str(out), "--no-progress",
            "--set", "run.parallel=false", "--set", "outputs.plots=false",
            "--set", 'outputs.mcap="run.mcap"']
    assert _kill_when(args, tmp_path, out / "run.mcap"), "the run ended before it was killed"
    r = mcaframe(args, tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert json.loads((out / "summary.json").read_text())["status"] == "completed"


# --- resume ----------------------------------------------------------------------------------
@pytest.mark.parametrize("change", ['material.youngs_modulus="150 GPa"', "laws.adhesion.stress=3e8",
                                    "run.damping=0.05", "scene.columns=10"])
def test_resume_with_a_recipe_of_another_run_is_refused(tmp_path, change):
    """`run RECIPE --resume ck.h5 --set material.youngs_modulus=...` continued the checkpoint
    with the other material and reported one "completed" run whose first part was another
    material's (tension: exit 0, E input 150 GPa, the first 2000 steps at 206 GPa).  A
    continued run may change its length, outputs and threads, not what it is."""
    out = tmp_path / "out"
    base = ["run", str(ROOT / "recipes/pulloff.toml"), "--set", "run.parallel=false",
            "--set", "outputs.plots=false", "--set", 'outputs.checkpoint="ck.h5"', "--no-progress"]
    r = mcaframe([*base, "--out", str(out)], tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    before = files(tmp_path)
    again = tmp_path / "again"
    r = mcaframe([*base, "--out", str(again), "--resume", str(out / "ck.h5"), "--set", change],
                 tmp_path)
    assert_input_error(r, change.split("=")[0], tmp_path, before, again)
    assert "--set" in r.stderr


# --- the kernel cache ------------------------------------------------------------------------
def test_kernel_module_with_a_non_utf8_byte_is_replaced(tmp_path, monkeypatch):
    """One damaged byte (0xff) in <cache>/kernels/step_<hash>.py: every later run warned 'kernel
    disk cache unavailable (UnicodeDecodeError)' and compiled in memory (30 s a run on the
    pulloff kernel), for good.  The promise (issue 18, item 9): warn, recompile, replace."""
    from mcaframe import kernel as K
    monkeypatch.setenv("MCAFRAME_CACHE_DIR", str(tmp_path / "cache"))
    name = "step_adversarial0000000001"
    source = "def run_steps():\n    return 7  # the kernel\n"
    folder = K._private_cache_folder()
    (folder / f"{name}.py").write_bytes(source.replace("#", "\xff").encode("latin-1"))
    try:
        assert K._load_file(name, source)() == 7
    finally:
        sys.modules.pop(f"mcaframe_kernel_{name}", None)
    assert (folder / f"{name}.py").read_bytes() == source.encode()


@pytest.mark.parametrize("content", ["[1]", "null", '"x"', "7", '{"serial": NaN}',
                                     '{"serial": "slow"}', '{"serial": 1e400}', "\xff"])
def test_damaged_compile_times_file(tmp_path, monkeypatch, content):
    """<cache>/kernels/compile_times.json holding '[1]' (JSON, not a table) made the run die
    with a TypeError traceback right after compiling its kernel (the run's folder was left with
    no summary); a NaN in it announced 'about nan s'.  It is only an estimate: a damaged one is
    ignored and rewritten."""
    from mcaframe import progress
    f = tmp_path / "compile_times.json"
    f.write_bytes(content.encode("latin-1"))
    monkeypatch.setattr(progress, "_times_file", lambda: f)
    assert progress._expected_compile_s("serial") == progress._DEFAULT_COMPILE_S["serial"]
    progress._remember_compile_s("serial", 12.3)
    assert json.loads(f.read_text())["serial"] == 12.3


def test_sweep_range_with_a_huge_num_is_refused_at_once(tmp_path):
    """{ start, stop, num = 100000000 } built all 1e8 values (minutes, gigabytes) before the
    grid-size check refused them; it is refused at once."""
    import time
    sp = tmp_path / "s.toml"
    sp.write_text(SWEEP.format(recipe=ROOT / "recipes/pulloff.toml", key="material.poisson_ratio",
                               values="{ start = 0.2, stop = 0.3, num = 100000000 }"))
    before = files(tmp_path)
    out = tmp_path / "out"
    t0 = time.monotonic()
    r = mcaframe(["sweep", str(sp), "--out", str(out), "--workers", "1"], tmp_path, timeout=120)
    assert time.monotonic() - t0 < 60
    assert_input_error(r, "grid.material.poisson_ratio.num", tmp_path, before, out)


def test_pulloff_peak_far_from_the_law_is_flagged(tmp_path):
    """An adhesion range of d / 2 (the largest allowed) gave peak_traction_Pa = 8.0e8 against
    the law's 4.6e8 (+75 %) with status 'completed', residual 0.01 %, and no word of it."""
    out = tmp_path / "out"
    r = mcaframe(["run", str(ROOT / "recipes/pulloff.toml"), "--out", str(out), "--no-progress",
                  "--set", "run.parallel=false", "--set", "outputs.plots=false",
                  "--set", 'laws.adhesion.range="12.5 um"', "--set", "scene.velocity=0.5",
                  "--set", "scene.columns=4"], tmp_path)
    assert "Traceback" not in r.stderr
    s = json.loads((out / "summary.json").read_text())
    off = s["peak_traction_Pa"] / s["adhesion_peak_traction_input_Pa"] - 1
    assert abs(off) > 0.1                               # the case: the peak is not the law's
    assert any("peak interface traction" in w for w in s["warnings"]), s["warnings"]


# --- a damaged manifest of an earlier run ------------------------------------------------------
@pytest.mark.parametrize("files_value", [5, None, ["mine.txt", 3]])
def test_damaged_manifest_of_an_earlier_run(tmp_path, files_value):
    """.mcaframe-run.json with "files": 5 or null (a damaged manifest) was a TypeError
    traceback; "files": ["mine.txt"] deleted the user's mine.txt, a file no run made.  The next
    run completes and leaves a file that is not a run's kind of file alone."""
    out = tmp_path / "out"
    out.mkdir()
    (out / ".mcaframe-run.json").write_text(json.dumps({"status": "completed", "files": files_value}))
    (out / "mine.txt").write_text("the user's\n")
    r = mcaframe(["run", str(ROOT / "recipes/pulloff.toml"), "--out", str(out), "--no-progress",
                  "-q", "--set", "run.parallel=false", "--set", "outputs.plots=false"], tmp_path)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert (out / "mine.txt").read_text() == "the user's\n"


@pytest.mark.parametrize("flag", ["--lo", "--hi", "--tol"])
def test_threshold_end_that_is_not_finite_names_its_flag(tmp_path, flag):
    """``mcaframe threshold ... --lo nan`` exited 2 but blamed ``--set`` (the value reached the
    recipe as an override); the message must name the flag the user typed."""
    rp = tmp_path / "recipe.toml"
    rp.write_text(PULLOFF)
    before = files(tmp_path)
    out = tmp_path / "out"
    ends = {"--lo": "92 MPa", "--hi": "874 MPa", "--tol": "10 MPa"}
    ends[flag] = "nan MPa"
    args = ["threshold", str(rp), "--key", "laws.adhesion.stress", "--out", str(out)]
    for k, v in ends.items():
        args += [k, v]
    r = mcaframe(args, tmp_path)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert len(lines) == 1 and lines[0].startswith(f"error: {flag}:"), lines
    assert not out.exists() and files(tmp_path) == before
