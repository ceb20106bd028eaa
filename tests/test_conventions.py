"""Command-line conventions: --version, python -m mcaframe, quiet non-TTY output, the one-line
error of a core install asked for a Rerun recording, the compile notice, the progress bar, and a
run that leaves the caller's matplotlib backend alone.

Runs are the tension specimen at 0.2 % strain (serial, 512 elements, about 2 s).
"""
from __future__ import annotations

import importlib.metadata
import io
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import mcaframe

ROOT = Path(__file__).resolve().parents[1]
TENSION = str(ROOT / "recipes" / "uniaxial_tension.toml")
SHORT = ["--set", "scene.strain=0.002", "--set", "run.parallel=false"]


def _py(*args, **kw):
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=300, **kw)


def test_version_and_python_m():
    r = _py("-m", "mcaframe", "--version")
    assert r.returncode == 0
    # the installed distribution's metadata (from pyproject.toml), not the module's own string
    assert r.stdout.strip() == f"mcaframe {importlib.metadata.version('mcaframe')}"
    assert mcaframe.__version__ == importlib.metadata.version("mcaframe")
    r = _py("-m", "mcaframe", "run", "--help")
    assert r.returncode == 0
    text = " ".join(r.stdout.split())
    for opt, words in (("--no-progress", "no progress bar"), ("-q, --quiet", "nothing on stdout"),
                       ("--json", "print the whole summary as JSON")):
        assert f"{opt} {words}" in text, (opt, text)          # each option has its help text


def test_non_tty_run_has_no_control_codes_and_no_json(tmp_path):
    r = _py("-m", "mcaframe", "run", TENSION, "--out", str(tmp_path / "a"), *SHORT)
    assert r.returncode == 0, r.stderr
    for stream in (r.stdout, r.stderr):
        assert "\r" not in stream and "\x1b" not in stream
    assert "step" in r.stderr                           # plain progress lines instead of a bar
    assert not r.stdout.lstrip().startswith("{")       # a short table, not the JSON
    assert len(r.stdout.splitlines()) < 30
    assert str(tmp_path / "a" / "summary.json") in r.stdout
    full = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert "youngs_modulus_Pa" in r.stdout and "recipe" in full



def test_json_and_quiet(tmp_path, capsys):
    from mcaframe.cli import main

    assert main(["run", TENSION, "--out", str(tmp_path / "b"), *SHORT, "--json"]) == 0
    out = capsys.readouterr().out
    full = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert json.loads(out)["youngs_modulus_Pa"] == full["youngs_modulus_Pa"]
    assert main(["run", TENSION, "--out", str(tmp_path / "c"), *SHORT, "-q"]) == 0
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err == ""


def test_tty_progress_is_one_updating_bar():
    from mcaframe.progress import Progress

    buf = io.StringIO()
    p = Progress(1000, True, stream=buf, tty=True)
    for k in range(1, 101):
        p(k * 10, 1000, 0.01 * k)
    out = buf.getvalue()
    assert "\r" in out                     # redrawn in place
    assert out.count("\n") <= 1            # one line, closed at the end
    assert "1000/1000" in out


def test_run_on_a_terminal_draws_one_bar(tmp_path):
    # stderr on a pseudo-terminal 120 columns wide, as in an interactive shell
    import fcntl
    import pty
    import struct
    import termios

    m, s = pty.openpty()
    fcntl.ioctl(s, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))
    p = subprocess.Popen([sys.executable, "-m", "mcaframe", "run", TENSION, "--out",
                          str(tmp_path / "t"), *SHORT], stdout=subprocess.PIPE, stderr=s, cwd=ROOT)
    os.close(s)
    buf = b""
    while True:
        try:
            d = os.read(m, 65536)
        except OSError:
            break
        if not d:
            break
        buf += d
    p.communicate(timeout=300)
    os.close(m)
    assert p.returncode == 0
    err = buf.decode("utf-8", "replace")
    bar = [ln for ln in err.split("\n") if "stepping" in ln]
    assert len(bar) == 1                     # one line, redrawn with carriage returns
    assert bar[0].count("\r") >= 2 and "4039/4039" in bar[0]
    assert "element-steps/s  ETA" not in err      # not the plain lines


def test_core_install_without_rerun_gives_one_error(tmp_path):
    # the core install lacks rerun-sdk and pyarrow: make them unimportable
    code = textwrap.dedent(f"""
        import sys
        sys.modules["rerun"] = None
        sys.modules["pyarrow"] = None
        from mcaframe.cli import main
        sys.exit(main(["run", {TENSION!r}, "--out", {str(tmp_path / 'r')!r},
                       "--set", "scene.strain=0.002", "--set", 'outputs.rerun="run.rrd"']))
    """)
    r = _py("-c", code)
    assert r.returncode == 2
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in r.stderr
    assert "outputs.rerun" in err[0] and 'pip install "mcaframe[rerun]"' in err[0]
    assert not (tmp_path / "r" / "run.rrd").exists()


def test_compile_notice_before_and_time_after(tmp_path, monkeypatch):
    # a tiny Numba function with the disk cache, in a module of its own: the first call
    # compiles (notice before, time after), a fresh dispatcher then finds it cached (no notice)
    monkeypatch.setenv("MCAFRAME_CACHE_DIR", str(tmp_path / "cache"))
    mod = tmp_path / "tiny_kernel_mod.py"
    mod.write_text("import numba\n@numba.njit(cache=True)\ndef run_steps(n):\n    return n + 1\n")
    code = textwrap.dedent(f"""
        import io, sys, importlib.util
        from mcaframe.progress import compile_kernel
        spec = importlib.util.spec_from_file_location("tiny_kernel_mod", {str(mod)!r})
        m = importlib.util.module_from_spec(spec)
        sys.modules["tiny_kernel_mod"] = m
        spec.loader.exec_module(m)
        class Integ:
            kernel = m.run_steps
            def compile(self):
                import time; t = time.perf_counter(); m.run_steps(0); return time.perf_counter() - t
        buf = io.StringIO()
        compile_kernel(Integ(), stream=buf)
        print(buf.getvalue(), end="")
    """)
    env = {**os.environ, "MCAFRAME_CACHE_DIR": str(tmp_path / "cache")}
    first = _py("-c", code, env=env)
    assert first.returncode == 0, first.stderr
    lines = first.stdout.splitlines()
    assert lines[0].startswith("  compiling the kernel (first run on this machine, about ")
    assert lines[1].startswith("  compiled the kernel in ")
    assert (tmp_path / "cache" / "kernels" / "compile_times.json").is_file()
    second = _py("-c", code, env=env)
    assert second.returncode == 0 and "compiling" not in second.stdout


def test_run_leaves_the_matplotlib_backend_alone(tmp_path):
    code = textwrap.dedent(f"""
        import sys, matplotlib
        matplotlib.use("svg")
        from mcaframe.recipe import load_recipe
        from mcaframe.runner import run_recipe
        r = load_recipe({TENSION!r}, ["scene.strain=0.002", "run.parallel=false"])
        s = run_recipe(r, {str(tmp_path / 't')!r}, progress=False, quiet=True)
        assert s["plots"], s.get("plots")
        print(matplotlib.get_backend(), "matplotlib.pyplot" in sys.modules)
    """)
    r = _py("-c", code)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["svg", "False"]
    assert (tmp_path / "t" / "load_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# --------------------------------------------------------------------------------------------
# pictures
# --------------------------------------------------------------------------------------------
def _lattice(nx, ny, d=25e-6):
    import numpy as np

    k, i = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
    x = np.stack([i * d + (k % 2) * d / 2, k * d * np.sqrt(3) / 2], -1).reshape(-1, 2)
    dx = x[None, :, :] - x[:, None, :]
    a, b = np.nonzero(np.triu(np.abs(np.linalg.norm(dx, axis=-1) - d) < 1e-6 * d, 1))
    return x, a.astype(np.int32), b.astype(np.int32)


def test_structure_panels_share_one_scale_and_show_broken_bonds(tmp_path):
    import numpy as np
    from matplotlib.image import imread

    from mcaframe.plots import evolution_figure, plot_evolution
    from mcaframe.snapshot import BONDED, UNBONDED

    d = 25e-6
    x, a, b = _lattice(24, 10, d)
    frames = []
    for k in range(3):
        st = np.full(a.size, BONDED, np.int8)
        st[: 3 * k] = UNBONDED                      # 0, 3, 6 bonds broken
        xk = x.copy()
        xk[x[:, 1] > 4 * d, 0] += 10 * k * d        # the upper half slides away: wider extent
        frames.append(dict(x=xk, radius=d / 2, eps_p=np.zeros(len(x)), pi=a, pj=b, state=st,
                           box=None))
    fig = evolution_figure(frames, ["start", "mid", "end"])
    lims = {(ax.get_xlim(), ax.get_ylim()) for ax in fig.axes[:-1]}     # the colour bar aside
    assert len(lims) == 1                            # every panel at one scale
    (x0, x1), (y0, y1) = lims.pop()
    assert x0 <= x[:, 0].min() and x1 >= x[:, 0].max() + 20 * d   # covering the last frame
    titles = [ax.get_title() for ax in fig.axes[1:6:2]]     # structure, bonds, structure, ...
    assert [t.split()[0] for t in titles] == ["0", "3", "6"]

    p = tmp_path / "evo.png"
    plot_evolution(frames, p, ["start", "mid", "end"])
    img = imread(p)[..., :3]
    red = (img[..., 0] > 0.6) & (img[..., 1] < 0.35) & (img[..., 2] < 0.35)
    h, w = red.shape
    bottom = red[h // 2 + 20:, :]                    # the bond row, below its titles
    thirds = [bottom[:, int(w * c / 3.3): int(w * (c + 1) / 3.3)].sum() for c in range(3)]
    assert thirds[0] == 0 and thirds[1] > 0 and thirds[2] > thirds[1]
