"""Issue 18: runs that never report a wrong result (items 3-7, 12-14, 16).

Every test runs the small serial tension specimen (128 elements, a few seconds) through the
command line in this process and checks what a user sees: exit codes, the one-line messages,
the files in --out, and results against an uninterrupted run.
"""
from __future__ import annotations

import csv
import json
import logging
import os
import shutil
import signal
from pathlib import Path

import pytest

from mcaframe import cli
from mcaframe import runner

ROOT = Path(__file__).resolve().parents[1]
TENSION = ROOT / "recipes" / "uniaxial_tension.toml"
ASPERITY = ROOT / "recipes" / "asperity_contact.toml"
SMALL = ["scene.columns=16", "scene.rows=8", "scene.strain=0.3", "scene.strain_rate='1000 1/s'",
         "scene.plastic_strain_rate='50000 1/s'", "run.parallel=false", "run.output_every=40"]


@pytest.fixture(autouse=True)
def _fresh_log_handler():
    # cli.main binds the "mcaframe" log handler to this test's captured stderr; a later test's
    # call must not flush the closed stream of an earlier one
    yield
    lg = logging.getLogger("mcaframe")
    for h in [h for h in lg.handlers if getattr(h, "_mcaframe", False)]:
        lg.removeHandler(h)


def run(out, *sets, recipe=TENSION, extra=()):
    args = ["run", str(recipe), "--out", str(out), "--no-progress", "--quiet", *extra]
    for s in list(SMALL if recipe == TENSION else []) + list(sets):
        args += ["--set", s]
    return cli.main(args)


def resume(ck, out, *extra):
    return cli.main(["run", "--resume", str(ck), "--out", str(out), "--no-progress", "--quiet",
                     *extra])


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ") or lines[0].startswith("interrupted")
    return lines[0]


def rows(folder):
    with open(Path(folder) / "load_curve.csv", newline="") as f:
        return list(csv.DictReader(f))


def summary(folder):
    return json.loads((Path(folder) / "summary.json").read_text())


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    """The uninterrupted reference run (to fracture, about 7000 steps)."""
    out = tmp_path_factory.mktemp("full")
    assert run(out, 'outputs.checkpoint="ck.h5"') == 0
    return out


# --- 5: one run per folder -----------------------------------------------------------------
def test_a_second_run_into_a_locked_folder_exits_2_naming_the_holder(tmp_path, capsys):
    holder = runner.OutputFolder(tmp_path)
    holder.open()
    try:
        holder.start(resume=False)
        before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
        assert run(tmp_path) == 2
        line = one_error_line(capsys)
        assert "in use by another run" in line and f"pid {os.getpid()}" in line
        after = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
        assert after == before                    # nothing of the holder's was touched
    finally:
        holder.close()
    assert run(tmp_path) == 0                     # free again once the holder is done


# --- 7: outputs stay inside --out, nothing foreign is replaced ------------------------------
@pytest.mark.parametrize("path", ["../escape.h5", "sub/../../escape.h5", "/tmp/mcaframe_escape.h5"])
def test_output_paths_outside_out_are_refused(tmp_path, capsys, path):
    out = tmp_path / "out"
    assert run(out, f'outputs.checkpoint="{path}"') == 2
    line = one_error_line(capsys)
    assert "outputs.checkpoint" in line and "outside the output folder" in line
    assert not out.exists()
    assert not (tmp_path / "escape.h5").exists()


def test_a_symlink_that_leads_out_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    (out / "run.mcap").symlink_to(victim)
    assert run(out, 'outputs.mcap="run.mcap"') == 2
    assert "outside the output folder" in one_error_line(capsys)
    (out / "load_curve.csv").symlink_to(victim)
    assert run(out) == 2
    assert "leads outside" in one_error_line(capsys)
    assert victim.read_text() == "keep me"


def test_a_crafted_checkpoint_recipe_cannot_write_outside(full, tmp_path, capsys):
    from mcaframe.recorders.checkpoint import read_checkpoint, write_checkpoint
    groups, meta = read_checkpoint(full / "ck.h5")
    meta["recipe"].setdefault("outputs", {})["checkpoint"] = "../../stolen.h5"
    bad = tmp_path / "bad.h5"
    write_checkpoint(bad, groups, meta)
    out = tmp_path / "a" / "b"
    assert resume(bad, out) == 2
    assert "outside the output folder" in one_error_line(capsys)
    assert not (tmp_path / "stolen.h5").exists()


def test_a_file_no_run_created_is_not_overwritten_without_force(tmp_path, capsys):
    mine = tmp_path / "load_curve.csv"
    mine.write_text("my own data\n")
    assert run(tmp_path) == 2
    line = one_error_line(capsys)
    assert "would overwrite 'load_curve.csv'" in line and "--force" in line
    assert mine.read_text() == "my own data\n"
    assert not (tmp_path / "summary.json").exists()
    assert run(tmp_path, extra=["--force"]) == 0
    assert summary(tmp_path)["status"] == "completed"


def test_a_foreign_plot_name_is_kept_and_the_plot_goes_beside_it(tmp_path):
    png = tmp_path / "load_curve.png"
    png.write_bytes(b"not mcaframe's")
    assert run(tmp_path) == 0
    assert png.read_bytes() == b"not mcaframe's"
    s = summary(tmp_path)
    assert any("load_curve.png" in w for w in s["warnings"])
    assert s["plots"] and all(Path(p).is_file() and Path(p).name != "load_curve.png"
                              for p in s["plots"])


def test_rerun_replaces_its_own_results(tmp_path):
    assert run(tmp_path, "scene.strain=0.01") == 0
    assert run(tmp_path, "scene.strain=0.01") == 0        # its own files: no --force needed
    assert summary(tmp_path)["status"] == "completed"


# --- 4: a crashed re-run leaves nothing that reads as its own result ------------------------
def test_crashed_rerun_in_a_used_folder_leaves_no_stale_result(full, tmp_path, monkeypatch, capsys):
    used = tmp_path / "used"
    shutil.copytree(full, used)
    old_ck = tmp_path / "old_ck.h5"
    shutil.copy(used / "ck.h5", old_ck)
    # run B in the same folder dies at its 5th row (as a kill would: nothing after it runs)
    from mcaframe_plugins.scenes.tension import Tension
    orig = Tension.observe
    n = {"rows": 0}

    def dying(self, integ):
        n["rows"] += 1
        if n["rows"] == 5:
            raise SystemExit("killed")
        return orig(self, integ)

    monkeypatch.setattr(Tension, "observe", dying)
    with pytest.raises(SystemExit):
        run(used, "scene.strain_rate='4000 1/s'")
    monkeypatch.setattr(Tension, "observe", orig)
    s = summary(used)
    assert s["status"] == "running"               # not the old "completed"
    assert not (used / "ck.h5").exists()          # the old run's checkpoint is gone
    assert len(rows(used)) == 4                   # B's rows only
    # the old run's checkpoint, put back beside B's rows, is refused
    shutil.copy(old_ck, used / "ck.h5")
    capsys.readouterr()
    assert resume(used / "ck.h5", used) == 2
    line = one_error_line(capsys)
    assert "does not belong to the load curve" in line


# --- 12 + 3: SIGTERM stops like Ctrl-C; a resume into another folder is the whole run --------
def test_sigterm_interrupts_and_resume_elsewhere_gives_the_uninterrupted_run(full, tmp_path,
                                                                              monkeypatch):
    from mcaframe_plugins.scenes.tension import Tension
    orig = Tension.update_loading
    n = {"rows": 0}

    def term_at_row_30(self, integ):
        n["rows"] += 1
        if n["rows"] == 30:
            os.kill(os.getpid(), signal.SIGTERM)
        return orig(self, integ)

    monkeypatch.setattr(Tension, "update_loading", term_at_row_30)
    first = tmp_path / "first"
    assert run(first, 'outputs.checkpoint="ck.h5"') == 130
    monkeypatch.setattr(Tension, "update_loading", orig)
    s1 = summary(first)
    assert s1["status"] == "interrupted"
    assert len(rows(first)) == 30                 # stopped at the end of that row (row 0 is the 1st)
    # continued into a different, new folder
    second = tmp_path / "second"
    assert resume(first / "ck.h5", second) == 0
    ref, got = rows(full), rows(second)
    assert len(got) == len(ref)
    assert got == ref                             # every row, bit for bit (serial kernel)
    s2, sf = summary(second), summary(full)
    for k in ("ultimate_stress_Pa", "fractured", "ultimate_engineering_stress_Pa"):
        assert s2.get(k) == sf.get(k), k


def test_ctrl_c_during_the_kernel_compile_exits_130_with_one_line(tmp_path, monkeypatch, capsys):
    def interrupted(integ, quiet):
        raise KeyboardInterrupt

    from mcaframe import run_loop
    monkeypatch.setattr(run_loop, "compile_kernel", interrupted)
    out = tmp_path / "new"
    assert run(out) == 130
    line = one_error_line(capsys)
    assert line.startswith("interrupted") and "compile" in line
    assert not out.exists()                       # the folder it made is gone again


# --- 6: bond-break frames carry their own scalars ------------------------------------------
def test_bond_break_frames_carry_the_scalars_of_their_step(tmp_path):
    from mcaframe.recording import read_frames
    assert run(tmp_path, 'outputs.mcap="run.mcap"', "outputs.bonds_every=1",
               "outputs.break_min_steps=1") == 0
    frames = list(read_frames(tmp_path / "run.mcap"))
    brk = [f for f in frames if f["event"] == "bond_break"]
    assert brk
    nb0 = len(frames[0]["bonds"])
    checked = 0
    for f in brk:
        sc = f["scalars"]
        assert sc.get("step", f["step"]) == f["step"]   # (the recorder keeps the step apart)
        assert sc["time_s"] == pytest.approx(f["time"], rel=1e-12)
        if f["bonds"] is not None:
            assert sc["broken_bonds"] == nb0 - len(f["bonds"])
            checked += 1
    assert checked


# --- 13: size and length estimated before anything is allocated ----------------------------
def test_a_scene_too_large_for_memory_is_refused_at_once(tmp_path, capsys):
    import time
    t0 = time.perf_counter()
    out = tmp_path / "o"
    assert run(out, 'scene.element_size="0.1 um"', "run.parallel=false", recipe=ASPERITY) == 2
    assert time.perf_counter() - t0 < 20
    line = one_error_line(capsys)
    assert "GiB" in line and "elements" in line
    assert not out.exists()


def test_max_memory_is_a_limit(tmp_path, capsys):
    assert run(tmp_path / "o", 'run.max_memory="100 kB"') == 2
    assert "run.max_memory" in one_error_line(capsys)


def test_a_run_that_would_never_print_a_row_is_refused(tmp_path, capsys):
    assert run(tmp_path / "o", "material.youngs_modulus=1e30") == 2
    line = one_error_line(capsys)
    assert "element-steps" in line


def test_size_estimate_matches_the_built_scene():
    from mcaframe.recipe import load_recipe
    # the paper's scene (2958 elements): from builds at 2 and 4 times its element size
    rec = load_recipe(ASPERITY, ["run.parallel=false"])
    n_est = runner.estimate_elements(rec)
    scene, integ, _ = runner.build(rec)
    assert n_est == pytest.approx(integ.sys.n, rel=0.05)
    # the coarse recipe (768 elements) extrapolates from very coarse builds: within 40 %
    rec = load_recipe(ROOT / "recipes" / "asperity_contact_small.toml", ["run.parallel=false"])
    assert runner.estimate_elements(rec) == pytest.approx(runner.build(rec)[1].sys.n, rel=0.4)
    rec = load_recipe(TENSION, SMALL)
    assert runner.estimate_elements(rec) == 128          # sized by a count, not by d


# --- 14: every [outputs] key is type-checked -----------------------------------------------
@pytest.mark.parametrize("setting,key", [
    ('outputs.break_min_steps="x"', "outputs.break_min_steps"),
    ("outputs.break_min_steps=2.5", "outputs.break_min_steps"),
    ('outputs.on_break="no"', "outputs.on_break"),
    ("outputs.on_break=0", "outputs.on_break"),
    ("outputs.every=true", "outputs.every"),
    ("outputs.every_time=true", "outputs.every_time"),
    ("outputs.checkpoint=5", "outputs.checkpoint"),
    ("outputs.checkpoint_every=true", "outputs.checkpoint_every"),
])
def test_outputs_keys_are_type_checked(tmp_path, capsys, setting, key):
    out = tmp_path / "o"
    assert run(out, setting) == 2
    line = one_error_line(capsys)
    assert f"key '{key}'" in line and "allowed" in line
    assert not out.exists()


# --- 16: small things -----------------------------------------------------------------------
def test_a_set_value_error_names_set_not_the_recipe(tmp_path, capsys):
    assert run(tmp_path / "o", "material.poisson_ratio=abc") == 2
    line = one_error_line(capsys)
    assert line.startswith("error: --set: key 'material.poisson_ratio'")
    assert str(TENSION) not in line
    assert run(tmp_path / "o", "material.poisson_ratio=0.7") == 2
    assert one_error_line(capsys).startswith("error: --set: key 'material.poisson_ratio'")


def test_no_empty_out_folder_after_a_build_error(tmp_path, capsys):
    out = tmp_path / "deep" / "new"
    assert run(out, "scene.columns=3") == 2
    one_error_line(capsys)
    assert not (tmp_path / "deep").exists()


def test_a_stray_checkpoint_temporary_is_removed_on_resume(full, tmp_path):
    work = tmp_path / "w"
    shutil.copytree(full, work)
    stray = work / ".ck.h5.12345.tmp"
    stray.write_bytes(b"\x89HDF half written")
    assert resume(work / "ck.h5", work) == 0
    assert not stray.exists()


# --- 6: the pictures of a resumed run --------------------------------------------------------
@pytest.mark.slow
def test_structure_frames_survive_a_resume(tmp_path, monkeypatch):
    """structure.png draws the start and mid-pass states the scene kept; after a resume they
    are those of the uninterrupted run (they were both the resume state)."""
    from mcaframe_plugins.scenes.asperity import AsperityContact
    small = ROOT / "recipes" / "asperity_contact_small.toml"
    sets = ["run.parallel=false", 'scene.sliding_distance="0.15 mm"', "run.output_every=50"]
    seen = {}
    orig_plot = AsperityContact.plot

    def spy(self, rows_, summary_, out_dir):
        seen[Path(out_dir).parent.name] = {k: (s.step, s.time) for k, s in self.frames.items()}
        return orig_plot(self, rows_, summary_, out_dir)

    monkeypatch.setattr(AsperityContact, "plot", spy)
    ref = tmp_path / "ref"
    assert run(ref, *sets, recipe=small) == 0
    orig_up = AsperityContact.update_loading
    mid_step = seen["ref"]["mid-pass"][0]

    def term_after_mid(self, integ):
        if integ.step >= mid_step + 500 and not getattr(self, "_sent", False):
            self._sent = True
            os.kill(os.getpid(), signal.SIGTERM)
        return orig_up(self, integ)

    monkeypatch.setattr(AsperityContact, "update_loading", term_after_mid)
    cut = tmp_path / "cut"
    assert run(cut, *sets, 'outputs.checkpoint="ck.h5"', recipe=small) == 130
    monkeypatch.setattr(AsperityContact, "update_loading", orig_up)
    resume_step = summary(cut)["run"]["steps"]
    assert resume_step > mid_step
    assert resume(cut / "ck.h5", cut) == 0
    got, want = seen["cut"], seen["ref"]
    assert got["start"] == want["start"] and got["start"][0] == 0
    assert got["mid-pass"] == want["mid-pass"] and got["mid-pass"][0] < resume_step
    assert got["end"] == want["end"]


def test_resuming_a_completed_run_adds_no_steps(full, tmp_path):
    """The final checkpoint of a run the scene ended early (the specimen separated) has nothing
    left to step: continued elsewhere, it gives the same load curve (it stepped on, 7 rows)."""
    assert resume(full / "ck.h5", tmp_path) == 0
    assert rows(tmp_path) == rows(full)
    assert summary(tmp_path)["run"]["steps"] == summary(full)["run"]["steps"]


@pytest.mark.parametrize("sets", [['outputs.checkpoint="load_curve.csv"'],
                                  ['outputs.checkpoint="summary.json"'],
                                  ['outputs.checkpoint="a.h5"', 'outputs.mcap="a.h5"']])
def test_two_outputs_in_one_file_are_refused(tmp_path, capsys, sets):
    out = tmp_path / "o"
    assert run(out, *sets) == 2
    assert "two outputs in one file" in one_error_line(capsys)
    assert not out.exists()


def test_an_unknown_outputs_key_leaves_a_used_folder_untouched(tmp_path, capsys):
    assert run(tmp_path, "scene.strain=0.01") == 0
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    assert run(tmp_path, "outputs.bogus=1") == 2
    assert "outputs.bogus" in one_error_line(capsys)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()} == before
