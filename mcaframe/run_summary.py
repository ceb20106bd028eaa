"""The summary of a run (``summary.json``): the scene's results, the energy balance and its
residual, the run's figures, the laws, versions and the recipe (as given and resolved), the
warnings, and the scene's plots."""
from __future__ import annotations

import logging
import math
import time

import numba
import numpy as np

from . import __version__
from .progress import say
from .registry import plugin_versions
from .run_guard import STATUS_EXIT, WARN_RESIDUAL, energy_check


def summarize(recipe, scene, integ, opts: dict, nsteps: int, result, folder, *, resume,
              t_start: float, quiet: bool, plots: bool = True) -> dict:
    """The summary of the run that ended as ``result`` (a :class:`mcaframe.run_loop.RunResult`);
    the scene's plots are written into ``folder``, the warnings said on stderr (not when
    ``quiet``)."""
    status, diverged, rows = result.status, result.diverged, result.rows
    summary = {"scene": scene.name, "status": status}
    warnings: list[str] = []
    if diverged:
        summary["diverged"] = {"reason": diverged, "step": integ.step, "time_s": integ.t}
    if rows:
        try:
            summary.update(scene.summarize(integ, rows))
            sw = summary.pop("warnings", None)        # the scene's own notes come first
            if isinstance(sw, list):
                warnings[:0] = [str(w) for w in sw]
            elif sw:
                warnings.insert(0, str(sw))
        except Exception as e:
            if status == "completed":
                raise
            warnings.append(f"the scene's results could not be computed from the partial run ({e})")
        # a scene that cannot vouch for its headline result (a tension fit that failed its
        # checks) says why; a run that reached its end is then 'unverified', not 'completed'
        scene_why = summary.pop("unverified_reason", None)
        if scene_why and status == "completed":
            status = "unverified"
            summary["unverified"] = {"reason": str(scene_why), "source": "scene"}
            warnings.append(f"the run is 'unverified': {scene_why}")
        if status not in ("completed", "unverified") and "regime" in summary:
            summary["regime_note"] = (f"from a run that ended '{status}' at step {integ.step} of "
                                      f"{nsteps}: the pass is not complete")
    if opts.get("precision", "float64") != "float64":
        # what the energy balance does not see: rates below a float32 length's resolution (the
        # spacing of float32 numbers at this run's element size)
        d = float(integ.sys.d)
        res = float(np.spacing(np.float32(d)))
        warnings.append(f"run.precision = {opts['precision']!r}: the pair state is float32 and "
                        f"resolves a pair length to {res / d:.1e} of it ({res:.2g} m at "
                        f"d = {d:.3g} m); a step's length change below that, as in small waves, "
                        "is rounding, and so is the pair dashpot's stress from it "
                        "(README, 'float32')")
    summary["energy"] = integ.energies()
    chk = energy_check(summary["energy"])
    summary["energy_residual"] = chk
    if chk["relative"] > WARN_RESIDUAL:
        why = (f"energy balance residual {chk['residual_J']:.3e} J is "
               f"{100 * chk['relative']:.3g} % of the energy scale {chk['scale_J']:.3e} J, "
               f"above the bound of {100 * WARN_RESIDUAL:g} %")
        if status in ("completed", "unverified"):
            # the run reached its end, but a balance that does not close means the integration
            # did not follow the model: its results are written, not vouched for (the first
            # reason given; a scene's own reason, if any, is kept beside it)
            status = "unverified"
            also = summary.get("unverified", {}).get("reason")
            summary["unverified"] = {"reason": why, "bound": WARN_RESIDUAL,
                                     **({"scene_reason": also} if also else {})}
            if "regime" in summary:
                summary["regime_note"] = f"from a run whose {why}: not vouched for"
            why += ("; the run is 'unverified' (a smaller run.dt_factor or sliding velocity "
                    "usually closes it)")
        warnings.append(why + ": the results are not reliable")
    summary["status"] = status
    done = integ.step - result.step0
    wall, t_c = result.wall_time_s, result.compile_time_s
    summary["run"] = {"steps": integ.step, "dt_s": integ.dt, "simulated_time_s": integ.t,
                      "elements": integ.sys.n, "bonds_initial": integ.sys.nbond0,
                      "wall_time_s": wall, "total_time_s": time.perf_counter() - t_start,
                      "element_steps_per_s": integ.sys.n * done / max(wall, 1e-9),
                      "threads": numba.get_num_threads() if opts["parallel"] else 1,
                      "parallel_reason": opts.get("parallel_reason"),
                      "compile_time_s": t_c,
                      # steps that skipped the law passes (no law could act; run.quiet_steps)
                      "quiet_steps": integ.quiet_step_count,
                      "resumed_from": str(resume) if resume else None,
                      "run_id": folder.run_id,
                      "exit_code": STATUS_EXIT.get(status, 1)}
    summary["laws"] = integ.model.describe()
    summary["versions"] = {"mcaframe": __version__, "plugins": plugin_versions()}
    summary["recipe"] = recipe.resolved()
    # every value the run used, defaults included, in SI (the recipe above holds only what it
    # says; the laws' values are under "laws")
    summary["resolved"] = {"scene": {"type": scene.name, **scene.p}, "material": dict(scene.material),
                           "run": dict(opts)}
    summary["recipe_source"] = recipe.source
    summary["overrides"] = recipe.overrides
    summary["warnings"] = warnings
    summary["plots"] = []
    if rows and plots:
        try:
            summary["plots"] = folder.plots(lambda d: scene.plot(rows, summary, d), warnings)
        except Exception as e:
            summary["plots"] = []
            say(f"warning: plotting failed: {e}", logging.WARNING)
    bad: list[str] = []
    for k in list(summary):
        if k not in ("recipe", "overrides", "warnings"):      # (the recipe is as given)
            summary[k] = _finite(summary[k], k, bad)
    if bad:
        warnings.append(f"{len(bad)} value(s) of the results are not finite numbers (NaN or "
                        f"inf) and are written as null: {', '.join(bad[:8])}"
                        + (" ..." if len(bad) > 8 else ""))
    for w in warnings:
        if not quiet:
            say(f"warning: {w}", logging.WARNING)
    return summary


def _finite(v, where: str, bad: list):
    """``v`` with every float that is NaN or infinite replaced by None (JSON has no NaN: a
    summary.json holding one is not JSON that other tools read); their paths go to ``bad``."""
    if isinstance(v, dict):
        return {k: _finite(x, f"{where}.{k}", bad) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_finite(x, f"{where}[{i}]", bad) for i, x in enumerate(v)]
    if isinstance(v, (float, np.floating)) and not math.isfinite(float(v)):
        bad.append(where)
        return None
    return v
