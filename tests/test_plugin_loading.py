"""Plugin loading (issue 21, "tried as a new plugin author would"): a broken plugin is reported
once by package and entry point and skipped; a law named like a bundled one is an error naming
both packages, resolved by ``package:law``, and the summary records the real name; an adhesion
law without ``stiffness=`` still gets the time-step check; recipe-local ``[plugins] files``;
the bundled plugins laid out by kind, no module sharing a name with a core module.

Third-party packages are simulated by a module and a ``*.dist-info`` folder (METADATA and
``entry_points.txt``) on ``PYTHONPATH``: exactly what ``importlib.metadata`` reads from an
installed distribution.  Each scenario runs in a fresh interpreter (the registry is built once
per process).  Nothing here compiles a step kernel.
"""
from __future__ import annotations

import importlib.util
import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import mcaframe
import mcaframe_plugins
from mcaframe.errors import UnstableTimeStep

ROOT = Path(__file__).resolve().parents[1]
TENSION = ROOT / "recipes" / "uniaxial_tension.toml"
CODE_PATH = [str(Path(mcaframe.__file__).resolve().parents[1]),
             str(Path(mcaframe_plugins.__file__).resolve().parents[1])]

EXP_LAW = '''
import math
import numba as nb
from mcaframe.hookspecs import hookimpl
from mcaframe.laws import Law, Parameter


@nb.njit(inline="always")
def t_exp(u, p):
    if u < 0.0 or u > 10.0 * p[1]:
        return 0.0
    return p[0] / p[1] * (u / p[1]) * math.exp(-u / p[1])


@nb.njit(inline="always")
def w_exp(u, p):
    x = min(max(u, 0.0), 10.0 * p[1]) / p[1]
    return p[0] * (1.0 - (1.0 + x) * math.exp(-x))


{name} = Law(family="adhesion", name="{law}",
          doc="exponential cohesive law T = (w/l)(u/l) exp(-u/l) (Xu and Needleman 1994)",
          params=(Parameter("work", "J/m^2", "w", default=1.0, lo=0.0),
                  Parameter("length", "m", "l", default=0.3e-9, lo=0.0, lo_open=True)),
          functions={{"traction": t_exp, "potential": w_exp}}{extra})
'''


def exp_law_source(name="EXP", law="my_exp", extra=", range=lambda p: 10.0 * p[1]", hook=True):
    src = EXP_LAW.format(name=name, law=law, extra=extra)
    if hook:
        src += f"\n\n@hookimpl\ndef mcaframe_adhesion_laws():\n    return [{name}]\n"
    return src


def fake_dist(root: Path, dist: str, module: str, source: str, entry: str = "laws") -> None:
    """An installed distribution ``dist`` whose entry point ``entry`` (group mcaframe) is
    ``module``."""
    (root / f"{module}.py").write_text(source)
    info = root / f"{dist}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[mcaframe]\n{entry} = {module}\n")


def run_py(code: str, *paths, args=(), cwd=None) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([*map(str, paths), *CODE_PATH,
                                         env.get("PYTHONPATH", "")])
    cmd = [sys.executable, "-c", textwrap.dedent(code), *args] if code else \
        [sys.executable, "-m", "mcaframe", *args]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=cwd, timeout=300)


# --------------------------------------------------------------------------------------------
def test_broken_plugin_is_reported_once_and_skipped(tmp_path):
    fake_dist(tmp_path, "badlaws", "badlaws_mod", exp_law_source(law="broken_exp", extra=""))
    # `mcaframe laws`: every bundled law listed, one warning naming package and entry point
    r = run_py(None, tmp_path, args=["laws"])
    assert r.returncode == 0, r.stderr
    assert "adhesion/dugdale" in r.stdout and "friction/coulomb" in r.stdout
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert "badlaws" in lines[0] and "entry point laws = badlaws_mod" in lines[0]
    assert "range=" in lines[0] and "Traceback" not in r.stderr
    # a run that does not use it goes on (its laws resolve, the summary's versions are
    # written); one that names its law is told why the law is missing
    code = f"""
        from mcaframe.recipe import load_recipe
        from mcaframe.model import build_model
        from mcaframe.registry import plugin_versions
        from mcaframe.errors import UserError
        r = load_recipe({str(TENSION)!r})
        m = build_model(r.section("laws"), r.material(), source=r.source)
        print("versions", len(plugin_versions()))
        try:
            build_model({{"adhesion": {{"law": "broken_exp"}}}}, {{}}, source="x.toml")
        except UserError as e:
            print("error", e)
    """
    r = run_py(code, tmp_path)
    assert r.returncode == 0, r.stderr
    assert "versions" in r.stdout
    err = [ln for ln in r.stdout.splitlines() if ln.startswith("error")][0]
    assert "x.toml" in err and "laws.adhesion.law" in err and "broken_exp" in err
    assert "badlaws" in err and "range=" in err
    assert r.stderr.count("mcaframe: warning") == 1     # reported once per process


def test_plugin_whose_hook_raises_or_returns_junk_is_skipped(tmp_path):
    fake_dist(tmp_path, "raiser", "raiser_mod", textwrap.dedent("""
        from mcaframe.hookspecs import hookimpl
        @hookimpl
        def mcaframe_friction_laws():
            raise RuntimeError("boom")
        @hookimpl
        def mcaframe_fracture_laws():
            return ["not a law"]
    """))
    r = run_py(None, tmp_path, args=["laws"])
    assert r.returncode == 0, r.stderr
    assert "friction/coulomb" in r.stdout and "fracture/von_mises" in r.stdout
    assert "boom" in r.stderr and "not a mcaframe.laws.Law" in r.stderr
    assert all("raiser" in ln for ln in r.stderr.splitlines() if ln.strip())


def test_name_clash_with_a_bundled_law(tmp_path):
    fake_dist(tmp_path, "otherfric", "otherfric_mod", textwrap.dedent("""
        import numba as nb
        from mcaframe.hookspecs import hookimpl
        from mcaframe.laws import Law, Parameter
        @nb.njit(inline="always")
        def lim(s, t, p):
            return p[0]
        COULOMB = Law(family="friction", name="coulomb", doc="constant shear limit tau = c",
                      params=(Parameter("coefficient", "Pa", "c", default=1e6, lo=0.0),),
                      functions={"limit": lim})
        @hookimpl
        def mcaframe_friction_laws():
            return [COULOMB]
    """))
    r = run_py(None, tmp_path, args=["laws"])
    assert r.returncode == 0, r.stderr
    assert "friction/mcaframe:coulomb" in r.stdout
    assert "friction/otherfric:coulomb" in r.stdout and "(package otherfric)" in r.stdout
    code = """
        from mcaframe.model import build_model
        from mcaframe.errors import UserError
        try:
            build_model({"friction": {"law": "coulomb"}}, {}, source="x.toml")
        except UserError as e:
            print("error", e)
        for name in ("otherfric:coulomb", "mcaframe:coulomb"):
            m = build_model({"friction": {"law": name}}, {}, source="x.toml")
            print("law", name, m.describe()["friction"]["law"], m.law("friction").package)
    """
    r = run_py(code, tmp_path)
    assert r.returncode == 0, r.stderr
    out = r.stdout.splitlines()
    err = [ln for ln in out if ln.startswith("error")][0]
    assert "mcaframe" in err and "otherfric" in err and "'otherfric:coulomb'" in err
    assert "'mcaframe:coulomb'" in err and "x.toml" in err
    assert "law otherfric:coulomb otherfric:coulomb otherfric" in out
    assert "law mcaframe:coulomb coulomb mcaframe" in out
    # the CLI: one line, exit 2, no traceback (the error comes before any compile)
    r = run_py(None, tmp_path, args=["run", str(TENSION), "--out", str(tmp_path / "o"),
                                     "--set", 'laws.friction.law="coulomb"'])
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "otherfric" in r.stderr and "Traceback" not in r.stderr


# --------------------------------------------------------------------------------------------
def _import_file(path: Path, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def test_adhesion_law_without_stiffness_gets_the_time_step_check(tmp_path):
    """The issue's case: an exponential law (w = 1 J/m^2, l = 0.3 nm) with no ``stiffness=``
    ran at the default time step and reported a wrong pull-off.  Its slope is estimated from
    the traction; expected max |dT/du| = w / l^2 (at u = 0, by hand), and the default step is
    refused as for the bundled Lennard-Jones law."""
    from mcaframe.integrator import Integrator
    from mcaframe.model import Model
    from mcaframe.testing.pairs import _system
    from mcaframe.testing.checks import _Ctx, DEFAULT_MATERIAL
    from mcaframe_plugins.laws.adhesion import DUGDALE

    p = tmp_path / "exp_nostiff.py"
    p.write_text(exp_law_source(hook=False))
    law = _import_file(p, "exp_nostiff_test_module").EXP
    assert law.stiffness is not None and law.stiffness_estimated
    for w, l in ((1.0, 0.3e-9), (0.5, 2e-9)):
        k = law.stiffness(np.array([w, l]))
        assert k == pytest.approx(w / l ** 2, rel=2e-3)

    def pair():       # two touching elements of two bodies (unbonded), free
        c = _Ctx(law, np.zeros(2), DEFAULT_MATERIAL, {})
        return _system(c, [(0.0, 0.0), (25e-6, 0.0)], [0, 1], [0, 0], [0, 0], [(0, 0)] * 2)
    stiff = Model({"adhesion": law}, {"adhesion": np.array([1.0, 0.3e-9])})
    with pytest.raises(UnstableTimeStep, match="too stiff"):
        Integrator(pair(), stiff)
    soft = Model({"adhesion": law}, {"adhesion": np.array([1.0, 300e-9])})
    Integrator(pair(), soft)                 # k = 1.1e13 Pa/m: the lattice's limit governs
    # a secant (piecewise-constant) law has no slope to check: nothing is estimated
    assert DUGDALE.stiffness is None and not DUGDALE.stiffness_estimated


def test_law_descriptor_errors_are_clear():
    import numba as nb
    from mcaframe.laws import Law, LawError

    @nb.njit
    def t(u, p):
        return 0.0
    with pytest.raises(LawError, match="must give range="):
        Law("adhesion", "x", "d", functions={"traction": t, "potential": t})
    with pytest.raises(LawError, match="missing functions"):
        Law("adhesion", "x", "d", functions={"traction": t}, range=lambda p: 1e-9)
    with pytest.raises(LawError, match="numba.njit"):
        Law("friction", "x", "d", functions={"limit": lambda s, t, p: 0.0})
    with pytest.raises(LawError, match="identifier"):
        Law("friction", "a:b", "d", functions={"limit": t})


# --------------------------------------------------------------------------------------------
RECIPE = """
[scene]
type = "pulloff"
element_size = "25 um"

[material]
density = 7800
youngs_modulus = "206 GPa"
poisson_ratio = 0.28

[plugins]
files = {files}

[laws.adhesion]
law = "{law}"
"""


def test_recipe_local_plugin_files(tmp_path):
    (tmp_path / "laws").mkdir()
    (tmp_path / "laws" / "my_law.py").write_text(exp_law_source())
    (tmp_path / "only_laws.py").write_text(exp_law_source(name="QUICK", law="quick_exp",
                                                          hook=False))
    bad = exp_law_source(law="bad_exp", extra="")            # no range=
    bad_line = bad.splitlines().index('EXP = Law(family="adhesion", name="bad_exp",') + 1
    (tmp_path / "bad_law.py").write_text(bad)
    (tmp_path / "syntax.py").write_text("import math\n\ndef f(:\n    pass\n")
    cases = {"ok": ('["laws/my_law.py"]', "my_exp"),
             "quick": ('["only_laws.py"]', "quick_exp"),
             "missing": ('["nope.py"]', "my_exp"),
             "bad": ('["bad_law.py"]', "bad_exp"),
             "syntax": ('["syntax.py"]', "my_exp"),
             "notalist": ('3', "my_exp")}
    for k, (files, law) in cases.items():
        (tmp_path / f"{k}.toml").write_text(RECIPE.format(files=files, law=law))
    code = f"""
        import json, os
        from mcaframe.recipe import load_recipe, Recipe
        from mcaframe.model import build_model
        from mcaframe.errors import UserError
        out = {{}}
        os.chdir("/")                                  # relative to the recipe, not the cwd
        for k in {list(cases)!r}:
            try:
                r = load_recipe({str(tmp_path)!r} + f"/{{k}}.toml")
                m = build_model(r.section("laws"), r.material(), source=r.source)
                again = Recipe(r.resolved(), source="ck.h5 (recipe)")   # as a resume does
                out[k] = ["ok", m.describe()["adhesion"]["law"], r.data["plugins"]["files"]]
            except UserError as e:
                out[k] = ["error", str(e)]
        print(json.dumps(out))
    """
    r = run_py(code)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.splitlines()[-1])
    assert out["ok"][:2] == ["ok", "my_law.py:my_exp"]
    assert out["ok"][2] == [str((tmp_path / "laws" / "my_law.py").resolve())]
    assert out["quick"][:2] == ["ok", "only_laws.py:quick_exp"]
    kind, msg = out["missing"]
    assert kind == "error" and "missing.toml" in msg and "plugins.files" in msg and "nope.py" in msg
    kind, msg = out["bad"]
    assert kind == "error" and f"bad_law.py:{bad_line}" in msg and "range=" in msg
    kind, msg = out["syntax"]
    assert kind == "error" and "syntax.py:3" in msg
    kind, msg = out["notalist"]
    assert kind == "error" and "plugins.files" in msg and "list" in msg
    # the CLI: one line, exit 2, the file and line named, no traceback
    r = run_py(None, args=["run", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "o")])
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"bad_law.py:{bad_line}" in r.stderr


# --------------------------------------------------------------------------------------------
def test_plugins_laid_out_by_kind_no_module_shares_a_name():
    plug = Path(mcaframe_plugins.__file__).parent
    assert (plug / "laws").is_dir() and (plug / "scenes").is_dir()
    for fam in ("elasticity", "plasticity", "fracture", "adhesion", "friction"):
        assert (plug / "laws" / f"{fam}.py").is_file()
    core = {p.stem for p in Path(mcaframe.__file__).parent.rglob("*.py")} | \
        {p.name for p in Path(mcaframe.__file__).parent.rglob("*") if p.is_dir()}
    mine = [p for p in plug.rglob("*.py") if p.name != "__init__.py"]
    stems = [p.stem for p in mine]
    assert len(stems) == len(set(stems)), stems
    assert not ({s for s in stems} & core), sorted(set(stems) & core)
    # the bundled modules are found although the installed entry points may predate the move
    from mcaframe.registry import laws, scenes
    assert {"dugdale", "lennard_jones", "exponential"} <= set(laws("adhesion"))
    assert {"tension", "asperity_contact", "pulloff", "sliding", "simple_shear"} <= set(scenes())
    assert math.isfinite(laws("adhesion")["lennard_jones"].stiffness(np.array([1.0, 3e-10, 3e-9])))
