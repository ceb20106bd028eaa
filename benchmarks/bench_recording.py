"""Cost of recording one frame (MCAP and Rerun) for 10k and 40k elements.

    python benchmarks/bench_recording.py [--frames 40] [--sizes 10000,40000] [--keep DIR]

The synthetic state is a hexagonal packing with noisy positions (random low mantissa bits, as in
a real run), ~3 bonds per element of which 5 break every 10th frame (``--bonds-every-frame``: every
frame; the bond network is written whenever it changes and every 10 frames), and the usual scalars.
Snapshots are built before timing starts, so only the recorder is timed.  Reported per frame:

* ``write ms``  -- median time spent inside ``write()`` (what the solver thread pays),
* ``wall ms``   -- (all writes + close) / frames: includes draining the MCAP writer thread and the
                   Rerun flush, i.e. the full CPU-side cost if nothing else overlaps,
* ``kB/frame``  -- file size / frames.

``--gap-ms G`` sleeps G ms between frames (solver work that releases the GIL): ``write ms`` then
shows what the solver thread pays when the MCAP writer thread can compress in the background.
"""
from __future__ import annotations

import argparse
import pathlib
import sys
import tempfile
import time

import numpy as np

_ROOT = pathlib.Path(__file__).resolve().parents[1]
for _p in (_ROOT, _ROOT / "plugins"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

from mcaframe.recorders.mcap_recorder import McapRecorder  # noqa: E402
from mcaframe.recorders.rerun_recorder import RerunRecorder  # noqa: E402
from mcaframe.snapshot import BONDED, UNBONDED, Snapshot  # noqa: E402

RUN_INFO = {"recipe": {"bench": True}, "versions": {"mcaframe": "0.1.0", "plugins": {}},
            "thickness": 1e-3, "density": 7800.0, "dt": 1e-9}


def hex_state(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    r = 12.5e-6
    nx = int(np.sqrt(n / 0.866)) + 1
    ij = np.stack(np.meshgrid(np.arange(nx), np.arange(nx)), -1).reshape(-1, 2)[:n]
    x = np.stack([(ij[:, 0] + 0.5 * (ij[:, 1] % 2)) * 2 * r, ij[:, 1] * np.sqrt(3) * r], 1)
    idx = {tuple(v): k for k, v in enumerate(ij.tolist())}
    pi, pj = [], []
    for k, (i, j) in enumerate(ij.tolist()):
        off = [(1, 0), (0, 1), (-1, 1)] if j % 2 == 0 else [(1, 0), (0, 1), (1, 1)]
        for di, dj in off:
            m = idx.get((i + di, j + dj))
            if m is not None:
                pi.append(k)
                pj.append(m)
    pi, pj = np.array(pi, np.int32), np.array(pj, np.int32)
    return rng, x, r, pi, pj


def make_snapshots(n: int, frames: int, break_every: int = 10):
    rng, x0, r, pi, pj = hex_state(n)
    state = np.full(len(pi), BONDED, np.int8)
    snaps = []
    for k in range(frames):
        if k % break_every == 0:
            state = state.copy()
            state[rng.integers(0, len(state), 5)] = UNBONDED
        el = {
            "x": x0 + rng.normal(0, 1e-3 * r, x0.shape), "v": rng.normal(0, 1.0, (n, 2)),
            "theta": rng.normal(0, 1e-3, n), "omega": rng.normal(0, 1e3, n),
            "radius": np.full(n, r), "body": (x0[:, 1] > x0[:, 1].mean()).astype(np.int32),
            "group": np.zeros(n, np.int8), "material": np.zeros(n, np.int32),
            "stress": rng.normal(0, 1e8, (n, 3)), "szz": rng.normal(0, 1e8, n),
            "sm": rng.normal(0, 1e8, n), "seq": np.abs(rng.normal(0, 3e8, n)),
            "eps_p": np.abs(rng.normal(0, 1e-3, n)) * (rng.random(n) < 0.2),
        }
        snaps.append(Snapshot(step=100 * k, time=k * 1e-7, elements=el,
                              pairs={"pi": pi, "pj": pj, "state": state},
                              scalars={"wear_volume": k * 1e-15, "fragments": float(k // 10),
                                       "broken_bonds": 5.0 * (k + 1), "fx": 1.0, "fy": 2.0},
                              event="cadence"))
    return snaps, len(pi)


def bench(cls, path, snaps, options, gap_s=0.0):
    rec = cls(path, options, RUN_INFO)
    per = []
    t0 = time.perf_counter()
    for s in snaps:
        a = time.perf_counter()
        rec.write(s)
        per.append(time.perf_counter() - a)
        if gap_s:
            time.sleep(gap_s)            # stands for solver work between frames (GIL released)
    rec.close()
    wall = time.perf_counter() - t0 - gap_s * len(snaps)
    return 1e3 * float(np.median(per)), 1e3 * wall / len(snaps), path.stat().st_size / len(snaps) / 1e3


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--sizes", default="10000,40000")
    ap.add_argument("--keep", help="keep the files in this directory")
    ap.add_argument("--gap-ms", type=float, default=0.0,
                    help="sleep between frames, standing for solver work (default 0: back to back)")
    ap.add_argument("--bonds-every-frame", action="store_true",
                    help="break bonds in every frame (the bond network is then written every frame)")
    args = ap.parse_args(argv)
    variants = [
        ("mcap (writer thread)", McapRecorder, ".mcap", {"threaded": True}),
        ("mcap (no thread)", McapRecorder, ".mcap", {"threaded": False}),
        ("rerun", RerunRecorder, ".rrd", {}),
    ]
    out = pathlib.Path(args.keep) if args.keep else pathlib.Path(tempfile.mkdtemp(prefix="bench_rec_"))
    out.mkdir(parents=True, exist_ok=True)
    print(f"frames={args.frames} gap={args.gap_ms} ms bonds_every_frame={args.bonds_every_frame}")
    print(f"{'elements':>9} {'bonds':>7} {'recorder':<22} {'write ms':>9} {'wall ms':>8} {'kB/frame':>9}")
    for n in (int(v) for v in args.sizes.split(",")):
        snaps, nb = make_snapshots(n, args.frames, 1 if args.bonds_every_frame else 10)
        for label, cls, suffix, opts in variants:
            path = out / f"bench_{n}_{label.split()[0]}{'_sync' if 'no thread' in label else ''}{suffix}"
            w, wall, kb = bench(cls, path, snaps, opts, args.gap_ms / 1e3)
            print(f"{n:>9} {nb:>7} {label:<22} {w:>9.2f} {wall:>8.2f} {kb:>9.1f}", flush=True)
    if not args.keep:
        for p in out.iterdir():
            p.unlink()
        out.rmdir()


if __name__ == "__main__":
    main()
