"""The figure of a sweep (``[plot]`` table of the sweep file), e.g. seed Figs. 4, 5a and 5b.

::

    [plot]
    file = "fig5a.png"
    x = "material.hardening_modulus"        # a grid key; its SI value ...
    x_divide = "material.youngs_modulus"    # ... divided by this recipe value (or a number)
    # x_reciprocal = true; x_times = "scene.height"   # e.g. L / delta from delta
    x_label = "K_e / E"
    x_log = true
    y_divide = "material.tensile_strength"  # the threshold divided by this (or a number)
    y_label = "sigma_0* / sigma_b"
    series = "laws.friction.coefficient"    # optional: one curve per value of this grid key
    fit = "logistic"                        # optional: sigmoid in log10(x), with uncertainties
    [[plot.paper]]                          # the paper's statements, drawn as bands
    label = "paper: 0.7-0.8 sigma_b below 0.01 E"
    x = [0.002, 0.01]
    y = [0.7, 0.8]

A converged threshold is drawn at the middle of its bracket with the bracket as its error bar;
an open-ended one (``< lo`` or ``> hi``) as an arrow from the end it was measured at.  Without a
threshold search, ``y`` names a column of the runs table (e.g. ``wear_mass_kg``).

The logistic fit, y = y_hi + (y_lo - y_hi) / (1 + exp(-(log10 x - m) / w)), uses the converged
points only (weights: the bracket half-widths); open-ended points are shown, not fitted.  Its
parameters and standard errors go to ``fit.json`` beside the figure.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..errors import UserError

__all__ = ["make_figure", "fit_logistic", "logistic"]

PLOT_KEYS = ("file", "title", "x", "x_divide", "x_times", "x_reciprocal", "x_label", "x_log", "y", "y_divide", "y_label",
             "series", "fit", "paper")


def logistic(lx, y_hi, y_lo, m, w):
    """Sigmoid in lx = log10 x: y_hi at small x, y_lo at large x, midpoint m, width w."""
    return y_lo + (y_hi - y_lo) / (1.0 + np.exp((lx - m) / w))


def fit_logistic(x, y, sigma) -> dict:
    """Least-squares logistic fit in log10(x); returns values and standard errors, or a note."""
    x, y, sigma = (np.asarray(a, float) for a in (x, y, sigma))
    if len(x) < 5:
        return {"fitted": False, "note": f"{len(x)} converged points: a 4-parameter sigmoid "
                                         "needs at least 5"}
    from scipy.optimize import curve_fit
    lx = np.log10(x)
    p0 = [float(y[np.argmin(lx)]), float(y[np.argmax(lx)]), float(np.median(lx)),
          max(0.1, 0.25 * float(np.ptp(lx)))]
    try:
        p, cov = curve_fit(logistic, lx, y, p0=p0, sigma=np.maximum(sigma, 1e-6),
                           absolute_sigma=True, maxfev=20000)
    except (RuntimeError, ValueError) as e:
        return {"fitted": False, "note": f"the fit did not converge ({e})"}
    err = np.sqrt(np.clip(np.diag(cov), 0, None))
    names = ("plateau_low_x", "plateau_high_x", "midpoint_log10_x", "width_log10_x")
    out = {"fitted": True, "points": int(len(x))}
    for nm, v, e in zip(names, p, err):
        out[nm] = float(v)
        out[nm + "_stderr"] = float(e)
    out["midpoint_x"] = float(10 ** p[2])
    resid = (y - logistic(lx, *p)) / np.maximum(sigma, 1e-6)
    out["chi2_per_dof"] = float((resid ** 2).sum() / max(1, len(x) - 4))
    return out


def _divisor(spec, point: dict, what, key: str) -> float:
    """A number, or the SI value of a recipe key at this point (grid value, else the recipe)."""
    if what is None:
        return 1.0
    if isinstance(what, (int, float)) and not isinstance(what, bool):
        return float(what)
    if not isinstance(what, str):
        raise UserError("must be a number or a recipe key", file=spec.source, key=f"plot.{key}",
                        value=what, allowed="e.g. 'material.youngs_modulus'")
    if what in point:
        return float(point[what][1])
    from ..recipe import load_recipe
    from .spec import to_si_number
    ov = list(spec.fixed) + [f"{k}={t}" for k, (t, _si) in point.items()
                             if t is not None and k != "case"]
    data = load_recipe(spec.recipe, ov).resolved()
    node = data
    for part in what.split("."):
        node = node.get(part) if isinstance(node, dict) else None
    v = to_si_number(node) if node is not None else None
    if v is None or v == 0:
        raise UserError("the recipe has no number at this key", file=spec.source,
                        key=f"plot.{key}", value=what, allowed="a recipe key holding a quantity")
    return float(v)


def make_figure(spec, res, out: Path) -> str | None:
    import matplotlib.figure

    pl = spec.plot
    bad = sorted(set(pl) - set(PLOT_KEYS))
    if bad:
        raise UserError("unknown plot key", file=spec.source, key=f"plot.{bad[0]}",
                        allowed=", ".join(PLOT_KEYS))
    xkey = pl.get("x") or (spec.varied_keys[0] if spec.varied_keys else None)
    if xkey is None or xkey not in spec.varied_keys:
        raise UserError("the x axis must be a grid key", file=spec.source, key="plot.x",
                        value=xkey, allowed=", ".join(spec.varied_keys) or "(no grid keys)")
    skey = pl.get("series")
    if skey is not None and skey not in spec.varied_keys:
        raise UserError("the series must be a grid key", file=spec.source, key="plot.series",
                        value=skey, allowed=", ".join(spec.varied_keys))
    points = spec.points()
    series: dict[str, list] = {}

    def xval(p):
        v = p[xkey][1]
        if pl.get("x_reciprocal"):
            v = 1.0 / v
        return v * _divisor(spec, p, pl.get("x_times"), "x_times") / \
            _divisor(spec, p, pl.get("x_divide"), "x_divide")

    if spec.threshold is not None:
        for t in res.thresholds:
            p = points[t["point"]]
            x = xval(p)
            yd = _divisor(spec, p, pl.get("y_divide"), "y_divide")
            lo = t.get("bracket_low_si")
            hi = t.get("bracket_high_si")
            name = p[skey][0].strip('"') if skey else ""
            series.setdefault(name, []).append(
                (x, None if lo is None else lo / yd, None if hi is None else hi / yd, t["status"]))
    else:
        ycol = pl.get("y", "wear_mass_kg")
        for r in res.runs:
            p = points[r["point"]]
            x = xval(p)
            yd = _divisor(spec, p, pl.get("y_divide"), "y_divide")
            v = r.get(ycol)
            name = p[skey][0].strip('"') if skey else ""
            if isinstance(v, (int, float)):
                series.setdefault(name, []).append((x, v / yd, v / yd, r.get("status")))
    fig = matplotlib.figure.Figure(figsize=(6.4, 4.4))
    ax = fig.add_subplot()
    fits = {}
    xs_all = [s[0] for pts in series.values() for s in pts]
    for j, pr in enumerate(pl.get("paper", []) or []):
        xr, yr = pr.get("x"), pr.get("y")
        if not (isinstance(xr, list) and isinstance(yr, list) and len(xr) == 2 and len(yr) == 2):
            raise UserError("a paper statement needs x = [a, b] and y = [c, d]", file=spec.source,
                            key=f"plot.paper[{j}]", value=pr)
        ax.fill_between(xr, [yr[0]] * 2, [yr[1]] * 2, alpha=0.18, color=f"C{7 + j % 3}",
                        label=pr.get("label", "paper"), lw=0)
    span = (max(xs_all) / min(xs_all)) if xs_all and min(xs_all) > 0 else 10.0
    nser = len(series)
    logx = bool(pl.get("x_log", span > 20))
    for c, (name, pts) in enumerate(sorted(series.items(), key=lambda kv: _num(kv[0]))):
        pts.sort()
        col = f"C{c}"
        # series side by side, so that markers at the same x stay visible
        off = (c - 0.5 * (nser - 1)) * (0.025 if logx else 0.01 * (max(xs_all) - min(xs_all)))
        raw = list(pts)                 # the fit uses the true x
        pts = [((x * 10 ** off) if logx else (x + off), lo, hi, st) for x, lo, hi, st in pts]
        lab = f"{skey.split('.')[-1]} = {name}" if skey else "mcaframe"
        conv = [(x, lo, hi) for x, lo, hi, st in pts if lo is not None and hi is not None
                and st in ("converged", "not_converged", "completed")]
        if conv:
            x = np.array([p[0] for p in conv])
            lo = np.array([p[1] for p in conv])
            hi = np.array([p[2] for p in conv])
            mid = 0.5 * (lo + hi)
            ax.errorbar(x, mid, yerr=[mid - lo, hi - mid], fmt="o", color=col, capsize=3,
                        label=lab)
            lab = None
        for x, lo, hi, st in pts:
            if st == "open_below" and hi is not None:      # threshold below lo: arrow down
                ax.annotate("", xy=(x, hi - 0.12), xytext=(x, hi),
                            arrowprops=dict(arrowstyle="->", color=col))
                ax.plot([x], [hi], "v", color=col, label=lab)
                lab = None
            elif st == "open_above" and lo is not None:    # threshold above hi: arrow up
                ax.annotate("", xy=(x, lo + 0.12), xytext=(x, lo),
                            arrowprops=dict(arrowstyle="->", color=col))
                ax.plot([x], [lo], "^", color=col, label=lab)
                lab = None
            elif st == "inverted":          # high at lo, low at hi: no single threshold
                ax.plot([x], [0.5], "x", color=col, ms=8, label=lab)
                lab = None
        if pl.get("fit") == "logistic" and spec.threshold is not None:
            ok = [(x, 0.5 * (l + h), 0.5 * (h - l)) for x, l, h, st in raw
                  if st == "converged" and l is not None and h is not None]
            f = fit_logistic([o[0] for o in ok], [o[1] for o in ok], [o[2] for o in ok]) \
                if ok else {"fitted": False, "note": "no converged point"}
            fits[name or "all"] = f
            if f.get("fitted"):
                xx = np.logspace(math.log10(min(xs_all)), math.log10(max(xs_all)), 200)
                ax.plot(xx, logistic(np.log10(xx), f["plateau_low_x"], f["plateau_high_x"],
                                     f["midpoint_log10_x"], f["width_log10_x"]), "-", color=col,
                        lw=1)
    if any(st in ("open_below", "open_above") for pts in series.values() for *_, st in pts):
        lo_, hi_ = ax.get_ylim()
        ax.set_ylim(min(lo_, -0.15), max(hi_, 1.1))     # room for the arrows
    if logx:
        ax.set_xscale("log")
    ax.set_xlabel(pl.get("x_label", xkey))
    ax.set_ylabel(pl.get("y_label", spec.threshold.key if spec.threshold else pl.get("y", "")))
    if pl.get("title"):
        ax.set_title(pl["title"], fontsize=10)
    ax.grid(alpha=0.3)
    if any(st == "inverted" for pts in series.values() for *_, st in pts):
        ax.text(0.01, 0.01, "x: inverted (high wear at lo, low at hi)", transform=ax.transAxes,
                fontsize=7, va="bottom")
    ax.legend(fontsize=7, loc="best", framealpha=0.8)
    fig.tight_layout()
    name = pl.get("file", "figure.png")
    if not isinstance(name, str) or "/" in name or "\\" in name or name.startswith("."):
        raise UserError("must be a plain file name", file=spec.source, key="plot.file",
                        value=name, allowed="a name like 'fig5a.png' (written into --out)")
    path = Path(out) / name
    fig.savefig(path, dpi=130)
    if fits:
        (Path(out) / "fit.json").write_text(json.dumps(fits, indent=2), encoding="utf-8")
    return str(path)


def _num(s: str):
    try:
        return (0, float(s.split()[0]))
    except (ValueError, IndexError):
        return (1, s)
