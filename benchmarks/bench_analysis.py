"""Speed of the wear analysis and of the structure pictures, side by side with a reference.

    python benchmarks/bench_analysis.py [--rounds 5]

* **union-find** (``mcaframe.analysis.connected_components``) on a 1e5-element lattice graph
  with 3e5 pairs, 40 % of them broken, against ``scipy.sparse.csgraph.connected_components`` on
  the same graph when SciPy is importable (it is not a dependency of mcaframe), else against a
  NumPy sort of the pair list (a floor: any component search reads every pair).  The two
  labellings are also checked to be the same partition.
* **pictures** (``plot_structure``, ``plot_bonds``) of a 10k-element lattice, against an empty
  figure of the same size written as PNG (what any picture costs).

Speed lives here, not in timed unit tests (the machine is shared and noisy); the targets the
wear issue set were < 0.1 s for the union-find and < 2 s per picture.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from mcaframe.analysis import connected_components
from mcaframe.plots import _DPI, _PANEL_W_IN, plot_bonds, plot_structure
from mcaframe.snapshot import BONDED, UNBONDED

D = 25e-6


def lattice_graph(nx, ny, seed=1, broken=0.4):
    rng = np.random.default_rng(seed)
    idx = np.arange(nx * ny).reshape(ny, nx)
    p = np.concatenate([np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], 1),
                        np.stack([idx[:-1, :].ravel(), idx[1:, :].ravel()], 1),
                        np.stack([idx[:-1, :-1].ravel(), idx[1:, 1:].ravel()], 1)])
    p = p[rng.permutation(len(p))]
    state = np.where(rng.random(len(p)) < broken, UNBONDED, BONDED).astype(np.int8)
    return p[:, 0].astype(np.int32), p[:, 1].astype(np.int32), state


def best(f, rounds):
    ts = []
    for _ in range(rounds):
        t = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t)
    return min(ts)


def same_partition(a, b):
    """True if labellings a and b group the elements the same way."""
    pairs = np.unique(np.stack([a, b], 1), axis=0)
    return len(pairs) == len(np.unique(a)) == len(np.unique(b))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args(argv)

    nx, ny = 250, 400
    n = nx * ny
    pi, pj, state = lattice_graph(nx, ny)
    connected_components(n, pi, pj, state)            # compile or load the cache
    labels, nc = connected_components(n, pi, pj, state)
    t_uf = best(lambda: connected_components(n, pi, pj, state), args.rounds)
    try:
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components as cc

        keep = state == BONDED

        def ref():
            g = coo_matrix((np.ones(keep.sum()), (pi[keep], pj[keep])), shape=(n, n))
            return cc(g, directed=False)

        nref, lref = ref()
        assert nref == nc and same_partition(labels, lref), "union-find disagrees with SciPy"
        t_ref, what = best(ref, args.rounds), "scipy.sparse.csgraph (same partition)"
    except ImportError:
        t_ref = best(lambda: np.sort(pi.astype(np.int64) * n + pj), args.rounds)
        what = "NumPy sort of the pair keys"
    print(f"union-find, {n} elements, {len(pi)} pairs, {nc} components: {t_uf * 1e3:.1f} ms "
          f"(best of {args.rounds}); {what}: {t_ref * 1e3:.1f} ms; ratio {t_uf / t_ref:.2f}")

    nx, ny = 125, 80
    k, i = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
    x = np.stack([i * D + (k % 2) * D / 2, k * D * np.sqrt(3) / 2], -1).reshape(-1, 2)
    idx = np.arange(nx * ny).reshape(ny, nx)
    a = np.concatenate([idx[:, :-1].ravel(), idx[:-1, :].ravel()]).astype(np.int32)
    b = np.concatenate([idx[:, 1:].ravel(), idx[1:, :].ravel()]).astype(np.int32)
    st = np.full(a.size, BONDED, np.int8)
    eps = np.linspace(0, 0.1, len(x))
    out = Path(tempfile.mkdtemp(prefix="mcaframe-bench-plots-"))

    def empty():
        fig = Figure(figsize=(_PANEL_W_IN, 0.6 * _PANEL_W_IN))
        fig.add_subplot(1, 1, 1)
        fig.savefig(out / "empty.png", format="png", dpi=_DPI)

    t_e = best(empty, args.rounds)
    t_s = best(lambda: plot_structure(x, D / 2, eps, out / "s.png"), args.rounds)
    t_b = best(lambda: plot_bonds(x, a, b, st, out / "b.png"), args.rounds)
    print(f"pictures of {len(x)} elements (best of {args.rounds}): structure {t_s:.2f} s "
          f"({t_s / t_e:.1f}x an empty figure's PNG, {t_e:.2f} s), bonds {t_b:.2f} s "
          f"({t_b / t_e:.1f}x)")


if __name__ == "__main__":
    main()
