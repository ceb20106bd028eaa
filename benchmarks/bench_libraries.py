"""Hand-written code against the library that could replace it (issue 22), side by side.

    python benchmarks/bench_libraries.py [--rounds 9] [--only components,protobuf,override]

Each comparison runs the two variants in *interleaved* rounds (A B, B A, A B, ...: the machine is
shared and noisy) and reports the median time per call of each and the median of the per-round
ratios ``library / hand-written`` (> 1: the library is slower).  Each also checks that the two
give identical results; a mismatch is printed as such and ends the script with status 1.

* ``components``: the wear analysis' connected components of the intact-bond graph,
  ``mcaframe.analysis.connected_components`` (numba union-find) against
  ``scipy.sparse.csgraph.connected_components``, with the same input checks, and relabelled to
  the documented numbering (components in the order of their lowest element index) where SciPy's
  labels are not already in that order.  Graphs: the default asperity scene (recipe
  ``asperity_contact.toml``: 2958 elements, 8496 bonds) intact and with 10 % of its bonds broken,
  and square lattices with diagonals of 40k and 640k elements (3 pairs per element) with 40 %
  broken; on the scene also the whole ``analyze_wear`` with either function.
* ``protobuf``: the MCAP recorder's messages for 10k elements: the ``/bonds`` SceneUpdate
  (``scene_update_bytes``: a numpy record array of encoded ``Point3`` and raw field tags) against
  the same message built with the ``foxglove_schemas_protobuf`` classes (``points.add`` per point,
  ``indices.extend``) and serialised, and with foxglove-sdk's ``foxglove.messages`` classes and
  ``encode()`` when that package is importable (it is not a dependency: measured with
  ``pip install --target DIR foxglove-sdk`` and ``PYTHONPATH=DIR``); the ``/elements`` PointCloud with its payload appended as
  raw bytes against ``pc.data = payload``; and ``McapRecorder.write()`` of a frame whose bonds
  changed (no writer thread: message building, zstd and the file write) with either bond
  builder.  Both messages are decoded with the protobuf classes and compared.
* ``override``: no timing (it runs once per ``--set``); checks that ``tomllib`` types the values
  as a recipe file does, which is the part a dotted-path library would not do (see README).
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

from mcaframe.snapshot import BONDED, UNBONDED  # noqa: E402

FAILED: list[str] = []


# ---------------------------------------------------------------------------------------------
# timing: interleaved rounds, batches long enough for the clock
# ---------------------------------------------------------------------------------------------
def _batch(f, k):
    t = time.perf_counter()
    for _ in range(k):
        f()
    return (time.perf_counter() - t) / k


def compare(label, hand, lib, rounds, min_batch_s=0.02):
    """Time ``hand`` and ``lib`` in interleaved rounds; print and return the median ratio."""
    hand(), lib()                                     # warm up (compile, caches)
    ks = []
    for f in (hand, lib):
        t = _batch(f, 1)
        ks.append(max(1, int(min_batch_s / max(t, 1e-7))))
    th, tl, ratio = [], [], []
    for r in range(rounds):
        if r % 2 == 0:
            a = _batch(hand, ks[0])
            b = _batch(lib, ks[1])
        else:
            b = _batch(lib, ks[1])
            a = _batch(hand, ks[0])
        th.append(a)
        tl.append(b)
        ratio.append(b / a)
    mh, ml, mr = np.median(th), np.median(tl), np.median(ratio)
    print(f"  {label:<46} hand {_fmt(mh):>9}  library {_fmt(ml):>9}  library/hand "
          f"{mr:6.2f}  (rounds {min(ratio):.2f}..{max(ratio):.2f})", flush=True)
    return mr


def _fmt(t):
    return f"{t * 1e6:.0f} us" if t < 1e-3 else f"{t * 1e3:.2f} ms"


def check(ok, what):
    print(f"  {'same' if ok else 'DIFFERENT'}: {what}")
    if not ok:
        FAILED.append(what)


# ---------------------------------------------------------------------------------------------
# 1. connected components
# ---------------------------------------------------------------------------------------------
def scipy_components(n, pi, pj, state, relabel=True):
    """``connected_components`` with SciPy's csgraph: the same input checks and output."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components as cc

    pi = np.ascontiguousarray(pi, dtype=np.int32)
    pj = np.ascontiguousarray(pj, dtype=np.int32)
    state = np.ascontiguousarray(state, dtype=np.int8)
    if not (pi.shape == pj.shape == state.shape):
        raise ValueError("pi, pj, state must have the same length")
    if pi.size and (min(pi.min(), pj.min()) < 0 or max(pi.max(), pj.max()) >= n):
        raise ValueError("pair indices out of range 0..n-1")
    keep = state == BONDED
    g = coo_matrix((np.ones(int(keep.sum()), np.int8), (pi[keep], pj[keep])), shape=(n, n))
    nc, labels = cc(g, directed=False)
    labels = labels.astype(np.int32, copy=False)
    if relabel and n:
        # the documented numbering: by each component's lowest element index
        first = np.full(nc, n, np.int64)
        np.minimum.at(first, labels, np.arange(n))
        if np.any(np.diff(first) < 0):
            rank = np.empty(nc, np.int32)
            rank[np.argsort(first, kind="stable")] = np.arange(nc, dtype=np.int32)
            labels = rank[labels]
    return labels, int(nc)


def lattice_graph(nx, ny, seed=1, broken=0.4):
    """Square lattice with one diagonal (3 pairs per element), pairs shuffled, some broken."""
    rng = np.random.default_rng(seed)
    idx = np.arange(nx * ny).reshape(ny, nx)
    p = np.concatenate([np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], 1),
                        np.stack([idx[:-1, :].ravel(), idx[1:, :].ravel()], 1),
                        np.stack([idx[:-1, :-1].ravel(), idx[1:, 1:].ravel()], 1)])
    p = p[rng.permutation(len(p))]
    state = np.where(rng.random(len(p)) < broken, UNBONDED, BONDED).astype(np.int8)
    return p[:, 0].astype(np.int32), p[:, 1].astype(np.int32), state


def bench_components(rounds):
    import mcaframe
    import mcaframe.analysis.wear as wear
    from mcaframe.analysis import analyze_wear, connected_components, hexagonal_element_area

    print("1. connected components of the bond graph: numba union-find vs scipy.sparse.csgraph")
    sim = mcaframe.load(_ROOT / "recipes" / "asperity_contact.toml",
                        overrides={"run.parallel": False})
    s = sim.state
    el, pr = s.elements, s.pairs
    n = len(el["x"])
    rng = np.random.default_rng(3)
    cases = []
    for frac in (0.0, 0.1):
        st = pr["state"].copy()
        st[rng.random(len(st)) < frac] = UNBONDED
        cases.append((f"asperity scene {n} el., {int((st == BONDED).sum())} bonds",
                      n, pr["pi"], pr["pj"], st))
    for side in (200, 800):
        pi, pj, st = lattice_graph(side, side)
        cases.append((f"lattice {side * side} el., {int((st == BONDED).sum())} bonds",
                      side * side, pi, pj, st))
    for label, n_, pi, pj, st in cases:
        lab_h, nc_h = connected_components(n_, pi, pj, st)
        lab_raw, nc_raw = scipy_components(n_, pi, pj, st, relabel=False)
        lab_l, nc_l = scipy_components(n_, pi, pj, st)
        print(f" {label}: {nc_h} components; SciPy's own labels already in lowest-index order: "
              f"{bool(np.array_equal(lab_raw, lab_h))}")
        check(nc_l == nc_h and np.array_equal(lab_l, lab_h), f"labels, {label}")
        compare("components (scipy incl. order check)",
                lambda: connected_components(n_, pi, pj, st),
                lambda: scipy_components(n_, pi, pj, st), rounds)
        compare("components (scipy without order check)",
                lambda: connected_components(n_, pi, pj, st),
                lambda: scipy_components(n_, pi, pj, st, relabel=False), rounds)

    # the whole wear analysis of the scene, with either component search
    label, n_, pi, pj, st = cases[1]
    area = hexagonal_element_area(2 * float(np.median(el["radius"])))
    args = (el["x"], el["body"], el["group"], pi, pj, st, area, 1e-3, 7800.0)
    orig = wear.connected_components

    def with_(f):
        def run():
            wear.connected_components = f
            try:
                return analyze_wear(*args)
            finally:
                wear.connected_components = orig
        return run

    a, b = with_(orig)(), with_(scipy_components)()
    check(a.to_dict() == b.to_dict(), f"analyze_wear report, {label}")
    compare("analyze_wear, " + label.split(",")[0], with_(orig), with_(scipy_components), rounds)
    first_call(max(3, rounds // 3))


_FIRST = """
import time, numpy as np, sys
sys.path[:0] = {paths!r}
import mcaframe.analysis.wear as wear
from bench_libraries import scipy_components
pi, pj, st = np.array([0, 1], np.int32), np.array([1, 2], np.int32), np.ones(2, np.int8)
{pre}
t = time.perf_counter()
{call}
print(time.perf_counter() - t)
"""


def first_call(rounds):
    """A fresh process's first call, after ``import mcaframe``: the numba function's load from
    its disk cache (in a run, numba has already been started by the step kernel; a process
    whose first jitted call it is also pays numba's start, ~1-2 s) against the import of
    scipy.sparse.csgraph."""
    import subprocess

    paths = [str(_ROOT), str(pathlib.Path(__file__).resolve().parent)]
    warm = "import numba; numba.njit(lambda v: v + 1)(1)"
    calls = {"hand": (warm, "wear.connected_components(3, pi, pj, st)"),
             "hand_cold": ("", "wear.connected_components(3, pi, pj, st)"),
             "lib": (warm, "scipy_components(3, pi, pj, st)")}
    ts = {k: [] for k in calls}
    for r in range(rounds):
        for k in (list(calls) if r % 2 == 0 else list(calls)[::-1]):
            pre, call = calls[k]
            out = subprocess.run([sys.executable, "-c", _FIRST.format(paths=paths, pre=pre, call=call)],
                                 capture_output=True, text=True, check=True).stdout
            ts[k].append(float(out.split()[-1]))
    h, hc, l_ = (np.median(ts[k]) for k in ("hand", "hand_cold", "lib"))
    print(f"  {'first call, fresh process, numba started':<46} hand {_fmt(h):>9}  library "
          f"{_fmt(l_):>9}  library/hand {l_ / h:6.2f}  ({rounds} processes each)")
    print(f"  {'  (hand, numba not yet started in the process)':<46} hand {_fmt(hc):>9}", flush=True)


# ---------------------------------------------------------------------------------------------
# 2. protobuf messages of the MCAP recorder
# ---------------------------------------------------------------------------------------------
def hex_lattice(n, r=12.5e-6, seed=0):
    """~n elements of a hexagonal packing with noisy positions and its ~3n nearest-neighbour pairs."""
    rng = np.random.default_rng(seed)
    nx = int(np.ceil(np.sqrt(n)))
    ny = int(np.ceil(n / nx))
    j, i = np.divmod(np.arange(nx * ny), nx)
    x = np.stack([(i + 0.5 * (j % 2)) * 2 * r, j * np.sqrt(3) * r], 1)
    x += rng.normal(0, 1e-3 * r, x.shape)
    idx = np.arange(nx * ny).reshape(ny, nx)
    pairs = [np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], 1)]
    for jj in range(ny - 1):                      # the two neighbours in the row above
        a = idx[jj]
        b = idx[jj + 1]
        if jj % 2 == 0:
            pairs += [np.stack([a, b], 1), np.stack([a[1:], b[:-1]], 1)]
        else:
            pairs += [np.stack([a, b], 1), np.stack([a[:-1], b[1:]], 1)]
    p = np.concatenate(pairs).astype(np.int32)
    return x, r, p


def lib_scene_update_bytes(xy, pairs, thickness, t_ns):
    """``scene_update_bytes`` written with the foxglove_schemas_protobuf classes."""
    from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from mcaframe.recorders.mcap_recorder import _POSE

    su = SceneUpdate()
    ent = su.entities.add(frame_id="world", id="bonds")
    ent.timestamp.FromNanoseconds(t_ns)
    line = ent.lines.add(type=LinePrimitive.LINE_LIST, thickness=thickness, scale_invariant=False)
    line.pose.CopyFrom(_POSE)
    line.color.r = line.color.g = line.color.b = 0.7
    line.color.a = 1.0
    add = line.points.add                 # the fastest way found: 12 ms per 10k points, against
    for a, b in xy.tolist():              # 50-75 ms for extend() of Point3 objects
        add(x=a, y=b)
    line.indices.extend(np.ascontiguousarray(pairs, dtype=np.uint32).ravel().tolist())
    return su.SerializeToString()


def sdk_scene_update_bytes(xy, pairs, thickness, t_ns):
    """``scene_update_bytes`` written with foxglove-sdk's message classes (``foxglove.messages``,
    Rust-backed; not a dependency: measured when importable)."""
    import foxglove.messages as fm

    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    line = fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineList,
                            pose=fm.Pose(orientation=fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
                            thickness=thickness, scale_invariant=False,
                            points=[fm.Point3(x=a, y=b, z=0.0) for a, b in xy.tolist()],
                            color=fm.Color(r=0.7, g=0.7, b=0.7, a=1.0),
                            indices=np.ascontiguousarray(pairs, dtype=np.uint32).ravel().tolist())
    ent = fm.SceneEntity(timestamp=fm.Timestamp(sec=sec, nsec=nsec), frame_id="world", id="bonds",
                         lines=[line])
    return fm.SceneUpdate(entities=[ent]).encode()


def bench_protobuf(rounds, n=10_000):
    from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    import mcaframe.recorders.mcap_recorder as mr
    from mcaframe.recorders.base import element_fields
    from mcaframe.snapshot import Snapshot

    x, r, p = hex_lattice(n)
    n = len(x)
    thick, t_ns = 0.2 * r, 123_456_789
    print(f"2. MCAP recorder messages, {n} elements, {len(p)} bonds: raw bytes vs protobuf classes")
    hb = mr.scene_update_bytes(x, p, thick, t_ns)
    lb = lib_scene_update_bytes(x, p, thick, t_ns)
    check(SceneUpdate.FromString(hb) == SceneUpdate.FromString(lb),
          f"/bonds SceneUpdate decoded ({len(hb)} bytes; byte-identical: {hb == lb})")
    compare("/bonds SceneUpdate (line_list_bytes, _varint)",
            lambda: mr.scene_update_bytes(x, p, thick, t_ns),
            lambda: lib_scene_update_bytes(x, p, thick, t_ns), rounds)

    try:
        import foxglove.messages  # noqa: F401
    except ImportError:
        print("  (foxglove-sdk not importable: its variant skipped)")
    else:
        sb = sdk_scene_update_bytes(x, p, thick, t_ns)
        check(SceneUpdate.FromString(hb) == SceneUpdate.FromString(sb),
              f"/bonds SceneUpdate decoded, foxglove-sdk (byte-identical: {hb == sb})")
        compare("/bonds SceneUpdate, foxglove-sdk classes",
                lambda: mr.scene_update_bytes(x, p, thick, t_ns),
                lambda: sdk_scene_update_bytes(x, p, thick, t_ns), rounds)

    data = np.random.default_rng(1).random((n, len(mr.POINT_FIELDS)), np.float32).tobytes()

    def pc_head():
        pc = PointCloud(frame_id="world", pose=mr._POSE, point_stride=4 * len(mr.POINT_FIELDS),
                        fields=mr._FIELDS)
        pc.timestamp.FromNanoseconds(t_ns)
        return pc

    def pc_hand():
        return pc_head().SerializeToString() + b"\x32" + mr._varint(len(data)) + data

    def pc_lib():
        pc = pc_head()
        pc.data = data
        return pc.SerializeToString()

    a, b = pc_hand(), pc_lib()
    check(PointCloud.FromString(a) == PointCloud.FromString(b),
          f"/elements PointCloud decoded ({len(a)} bytes; byte-identical: {a == b})")
    compare("/elements PointCloud payload (_varint)", pc_hand, pc_lib, rounds)

    # the whole write() of a frame whose bonds changed, with either bond builder
    rng = np.random.default_rng(2)
    el = {"x": x, "v": rng.normal(0, 1, (n, 2)), "theta": np.zeros(n), "omega": np.zeros(n),
          "radius": np.full(n, r), "body": np.zeros(n, np.int32), "group": np.zeros(n, np.int8),
          "material": np.zeros(n, np.int32), "stress": rng.normal(0, 1e8, (n, 3)),
          "szz": np.zeros(n), "sm": np.zeros(n), "seq": np.zeros(n), "eps_p": np.zeros(n)}
    states = []
    st = np.full(len(p), BONDED, np.int8)
    for _ in range(2):                              # two bond sets: every frame changes them
        st = st.copy()
        st[rng.integers(0, len(st), 5)] = UNBONDED
        states.append(st)
    frame = {"k": 0}

    def snap():
        k = frame["k"] = frame["k"] + 1
        return Snapshot(step=k, time=k * 1e-9, elements=el,
                        pairs={"pi": p[:, 0], "pj": p[:, 1], "state": states[k % 2]},
                        scalars={}, event="cadence")

    tmp = pathlib.Path(tempfile.mkdtemp(prefix="mcaframe-bench-lib-"))
    info = {"recipe": {"bench": True}, "versions": {"mcaframe": "bench"}, "thickness": 1e-3,
            "density": 7800.0, "dt": 1e-9}
    recs = [mr.McapRecorder(tmp / f"{k}.mcap", {"threaded": False, "bonds_every": 1}, info)
            for k in ("hand", "lib")]
    fields0 = element_fields(snap())
    assert len(fields0["x"]) == n
    orig = mr.scene_update_bytes

    def write_hand():
        recs[0].write(snap())

    def write_lib():
        mr.scene_update_bytes = lib_scene_update_bytes
        try:
            recs[1].write(snap())
        finally:
            mr.scene_update_bytes = orig

    compare("McapRecorder.write(), frame with new bonds", write_hand, write_lib, rounds,
            min_batch_s=0.05)
    for rec in recs:
        rec.close()
    for f in tmp.iterdir():
        f.unlink()
    tmp.rmdir()


# ---------------------------------------------------------------------------------------------
# 3. --set override
# ---------------------------------------------------------------------------------------------
def bench_override():
    from mcaframe.recipe import apply_override

    print("3. --set: values typed by tomllib, as in a recipe file")
    d = {}
    for text, want in [("material.poisson_ratio=0.4", 0.4), ('laws.adhesion.stress="25 um"', "25 um"),
                       ("run.parallel=true", True), ("run.steps=2000", 2000),
                       ("laws.adhesion.stress=500e6", 5e8), ("run.tag=25 um", "25 um"),
                       ("scene.sizes=[1, 2]", [1, 2])]:
        apply_override(d, text)
        keys = text.split("=", 1)[0].split(".")
        got = d[keys[0]]
        for k in keys[1:]:
            got = got[k]
        check(got == want and type(got) is type(want), f"{text!r} -> {got!r}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--only", default="components,protobuf,override")
    args = ap.parse_args(argv)
    only = set(args.only.split(","))
    try:
        import os
        print(f"load average at start: {os.getloadavg()[0]:.1f} ({os.cpu_count()} CPUs)")
    except OSError:
        pass
    if "components" in only:
        bench_components(args.rounds)
    if "protobuf" in only:
        bench_protobuf(args.rounds)
    if "override" in only:
        bench_override()
    if FAILED:
        print("MISMATCH:", "; ".join(FAILED))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
