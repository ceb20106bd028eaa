"""What the bundled scenes share: the load-curve columns, the fits, the smooth velocity ramp and
saving a figure.  One home, so that two scenes never carry two copies of a formula."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from mcaframe.scenes import columns, linear_fit  # noqa: F401  (re-exported for the scenes)


def smooth_ramp_disp(t: float, tr: float, V: float) -> float:
    """Displacement of a velocity ramped 0 -> V by 0.5 (1 - cos(pi t / tr)) over tr."""
    if t <= 0.0:
        return 0.0
    if tr <= 0.0:
        return V * t
    if t >= tr:
        return V * (t - 0.5 * tr)
    return V * (0.5 * t - tr / (2.0 * math.pi) * math.sin(math.pi * t / tr))


def r_squared(x: np.ndarray, y: np.ndarray, slope: float, intercept: float) -> float:
    """Coefficient of determination of the line y = slope x + intercept on (x, y)."""
    if x.size < 2:
        return float("nan")
    res = y - (slope * x + intercept)
    tot = y - y.mean()
    sst = float((tot * tot).sum())
    return 1.0 - float((res * res).sum()) / sst if sst > 0 else float("nan")


def slope_stderr(x: np.ndarray, y: np.ndarray, slope: float, intercept: float) -> float:
    """Standard error of the least-squares slope: sqrt(SS_res / (n - 2) / S_xx)."""
    if x.size < 3:
        return float("nan")
    res = y - (slope * x + intercept)
    sxx = float(((x - x.mean()) ** 2).sum())
    return math.sqrt(float((res * res).sum()) / (x.size - 2) / sxx) if sxx > 0 else float("nan")


def save_figure(fig, out_dir, name: str, dpi: int) -> str:
    """Lay out, write ``out_dir/name`` and close a Figure of :data:`mcaframe.plots.figure_api`;
    returns the path written."""
    from mcaframe.plots import figure_api as plt
    fig.tight_layout()
    p = Path(out_dir) / name
    fig.savefig(p, dpi=dpi)
    plt.close(fig)
    return str(p)
