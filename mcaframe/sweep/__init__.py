"""Parameter sweeps and threshold searches on Dask: ``mcaframe sweep SWEEP.toml --out DIR``.

* :mod:`.spec`    -- the sweep file (base recipe, grid, threshold search, plot);
* :mod:`.search`  -- the threshold search as a state machine (bisection or k-section);
* :mod:`.worker`  -- one run as a Dask task (a normal run in its own folder);
* :mod:`.store`   -- the results tables (CSV, Parquet), written as runs complete;
* :mod:`.engine`  -- the Dask client/cluster and the loop that drives the searches;
* :mod:`.figures` -- the figure (e.g. seed Figs. 4, 5a, 5b) and the logistic fit.

Docs: ``docs/sweeps.md``.
"""
from .engine import SweepResult, run_sweep
from .spec import SweepSpec, load_sweep

__all__ = ["load_sweep", "run_sweep", "SweepSpec", "SweepResult"]
