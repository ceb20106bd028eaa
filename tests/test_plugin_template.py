"""The external plugin template (``examples/plugin_template``) proven end to end (issue 21 item 4).

The template is copied, installed with ``pip install --no-deps --no-build-isolation --target``
(no network: the running environment's setuptools builds it), and used from fresh processes
whose ``PYTHONPATH`` holds the target folder:

* ``mcaframe laws`` lists its law, with its package;
* its own conformance test (``mcaframe.testing.check_law``) passes;
* its recipe runs, and the pull-off gives the law's textbook values, written out here: the
  linear-softening law T(u) = sigma_c (1 - u / delta_c) peaks at sigma_c (the traction at
  contact) and its work of separation is G_c = sigma_c delta_c / 2 (the interface of the
  pull-off scene has the law's traction and work per area; tests/test_adhesion);
* an edit of the installed source (the law's traction halved) composes a new kernel (a new
  cached kernel file) and the next run follows the edit: peak sigma_c / 2.

Cost: two kernel compiles (the recipe's, reused by the conformance test through the disk cache,
and the edited one), each tens of seconds, plus the pull-off runs.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import mcaframe
import mcaframe_plugins

ROOT = Path(__file__).resolve().parents[1]
TEMPLATE = ROOT / "examples" / "plugin_template"
CODE_PATH = [str(Path(mcaframe.__file__).resolve().parents[1]),
             str(Path(mcaframe_plugins.__file__).resolve().parents[1])]
SIGMA_C, DELTA_C = 20e6, 100e-9         # the template recipe's values (a weak, long-range law:
#                                         the halves' elastic energy released at the end of the range,
#                                         ~ d sigma_c^2 / M per area, is 1 % of G_c)


def _can_build_wheels() -> str | None:
    try:
        import setuptools
    except ImportError:
        return "setuptools is not installed"
    v = tuple(int(x) for x in setuptools.__version__.split(".")[:2] if x.isdigit())
    try:
        import wheel  # noqa: F401
        return None
    except ImportError:
        pass
    if v < (70, 1):
        return (f"setuptools {setuptools.__version__} cannot build a wheel without the 'wheel' "
                "package (pip install 'setuptools>=70.1', the [test] extra)")
    return None


def _env(site: Path, cache: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(site), *CODE_PATH, env.get("PYTHONPATH", "")])
    env["MCAFRAME_CACHE_DIR"] = str(cache)
    env["NUMBA_CACHE_DIR"] = str(cache / "numba")
    return env


def _run(args, env, cwd, timeout=900):
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env,
                          cwd=cwd, timeout=timeout)


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    why = _can_build_wheels()
    if why:
        pytest.skip(why)
    tmp = tmp_path_factory.mktemp("plugin_template")
    src = tmp / "src"
    shutil.copytree(TEMPLATE, src, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info",
                                                                 "build", "out"))
    site = tmp / "site"
    env = dict(os.environ)
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps",
                        "--no-build-isolation", "--no-index", "--target", str(site), str(src)],
                       capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert (site / "mcaframe_example_law" / "__init__.py").is_file()
    return tmp, src, site


# slow: compiles a kernel variant no default test uses (about 40-110 s cold on 2 cores)
@pytest.mark.slow
def test_template_installs_lists_conforms_runs_and_recompiles(installed):
    tmp, src, site = installed
    cache = tmp / "cache"
    env = _env(site, cache)
    # listed, with its package
    r = _run(["-m", "mcaframe", "laws"], env, tmp)
    assert r.returncode == 0, r.stderr
    line = [ln for ln in r.stdout.splitlines() if "linear_softening" in ln]
    assert line and line[0].startswith("adhesion/linear_softening:")
    assert "(package mcaframe-example-law)" in line[0] and not r.stderr.strip()
    # runs its recipe: the law's textbook peak and work
    r = _run(["-m", "mcaframe", "run", str(src / "recipe.toml"), "--out", str(tmp / "out1")],
             env, tmp)
    assert r.returncode == 0, r.stdout + r.stderr
    s = json.loads((tmp / "out1" / "summary.json").read_text())
    assert s["laws"]["adhesion"]["law"] == "mcaframe-example-law:linear_softening"
    assert s["versions"]["plugins"].get("adhesion/mcaframe-example-law:linear_softening") == "1"
    assert s["peak_traction_Pa"] == pytest.approx(SIGMA_C, rel=0.03)
    assert s["work_of_separation_J_m2"] == pytest.approx(0.5 * SIGMA_C * DELTA_C, rel=0.05)
    # its own conformance test passes (the installed copy, not the source folder)
    r = _run(["-m", "pytest", "-q", "-p", "no:cacheprovider", str(src / "tests")], env, src)
    assert r.returncode == 0, r.stdout + r.stderr
    # an edited source: a new kernel, and the run follows the edit
    kernels = set((cache / "kernels").glob("step_*.py"))
    mod = site / "mcaframe_example_law" / "__init__.py"
    text = mod.read_text()
    assert "SCALE = 1.0" in text
    mod.write_text(text.replace("SCALE = 1.0", "SCALE = 0.5", 1))
    r = _run(["-m", "mcaframe", "run", str(src / "recipe.toml"), "--out", str(tmp / "out2")],
             env, tmp)
    assert r.returncode == 0, r.stdout + r.stderr
    new = set((cache / "kernels").glob("step_*.py")) - kernels
    assert len(new) == 1, new
    s2 = json.loads((tmp / "out2" / "summary.json").read_text())
    assert s2["peak_traction_Pa"] == pytest.approx(0.5 * SIGMA_C, rel=0.03)


def test_readme_plugin_example_works_as_pasted(tmp_path):
    """The README's two files (the law module and the complete pyproject.toml), pasted as they
    stand into a folder: they install, `mcaframe laws` lists the law, and it passes the kit's
    law checks (no kernel compile)."""
    why = _can_build_wheels()
    if why:
        pytest.skip(why)
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    sec = text[text.index("## Writing a law plugin"):]
    sec = sec[:sec.index("\n## ", 10)]
    py = sec.split("```python\n", 1)[1].split("```", 1)[0]
    toml = sec.split("```toml\n", 1)[1].split("```", 1)[0]
    assert py.startswith("# my_laws/__init__.py") and "[project.entry-points.mcaframe]" in toml
    src = tmp_path / "src"
    (src / "my_laws").mkdir(parents=True)
    (src / "my_laws" / "__init__.py").write_text(py)
    (src / "pyproject.toml").write_text(toml)
    site = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps",
                        "--no-build-isolation", "--no-index", "--target", str(site), str(src)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    env = _env(site, tmp_path / "cache")
    r = _run(["-m", "mcaframe", "laws"], env, tmp_path)
    assert r.returncode == 0, r.stderr
    assert "friction/coulomb_cohesion:" in r.stdout and "(package my-laws)" in r.stdout
    r = _run(["-c", "from mcaframe.testing import check_law\n"
                    "from my_laws import COHESIVE_COULOMB\n"
                    "print(check_law(COHESIVE_COULOMB, values={'coefficient': 0.3}, "
                    "scenes=False))"], env, tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "FAIL" not in r.stdout
