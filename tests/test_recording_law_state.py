"""Recordings carry law state by name (issue 21 item 2).

A small tension run with two recipe-local test laws that keep state: a plasticity law (Wilkins'
linear hardening) that keeps the largest von Mises stress each element has seen
(``plasticity.seq_max``, element state), and a Coulomb friction law with a pair state
``friction.age`` that starts at 1.5 and grows by dt in every step a pair touches.  The run is
recorded to MCAP and RRD; the final frame read back by name holds the final checkpoint's law
state (float32 of its float64), the element state as an element field and the pair state with
its pairs; the one-frame exports carry both, and a recording converted (MCAP to RRD, MCAP to
MCAP) keeps them.
"""
from __future__ import annotations

import textwrap

import numpy as np
import pytest

from mcaframe.recipe import load_recipe
from mcaframe.recorders.checkpoint import read_checkpoint
from mcaframe.recording import open_recording
from mcaframe.runner import run_recipe
from test_run_recording import RECIPE as TENSION

LAWS = textwrap.dedent('''
    import numba as nb
    from mcaframe.laws import Law, Parameter, StateVar
    from mcaframe_plugins.laws.plasticity import radial_return, linear_yield, linear_slope


    @nb.njit(inline="always")
    def peak_return(seq, sm, ep, G, dt, st, i, p):
        if seq > st[0, i]:
            st[0, i] = seq
        return radial_return(seq, 0.0, ep, G, p, linear_yield, linear_slope)


    PEAK = Law(family="plasticity", name="wilkins_peak",
               doc="""Wilkins linear hardening that keeps the largest seq seen (test law).""",
               params=(Parameter("yield_stress", "Pa", "sigma_y0", lo=0.0, lo_open=True,
                                 material_key="yield_stress"),
                       Parameter("hardening_modulus", "Pa", "K_e", lo=0.0, default=0.0,
                                 material_key="hardening_modulus")),
               functions={"yield_stress": linear_yield, "hardening": linear_slope,
                          "return_map": peak_return},
               state=(StateVar("eps_p", "element", "plastic strain"),
                      StateVar("seq_max", "element", "largest seq seen", unit="Pa")))


    @nb.njit(inline="always")
    def age_update(v, dt, st, k, p):
        st[0, k] += dt


    @nb.njit(inline="always")
    def age_limit_state(sig, tau, st, k, p):
        return p[0] * max(0.0, -sig)


    @nb.njit(inline="always")
    def age_limit(sig, tau, p):
        return p[0] * max(0.0, -sig)


    AGED = Law(family="friction", name="coulomb_age",
               doc="""Coulomb friction that counts the time each pair touched (test law).""",
               params=(Parameter("mu", "1", "friction coefficient", default=0.3, lo=0.0),),
               functions={"limit": age_limit, "update": age_update,
                          "limit_state": age_limit_state},
               state=(StateVar("age", "pair", "1.5 s + time touched", initial=1.5, unit="s"),))
    ''')

# the small tension run of test_run_recording, with the two test laws
RECIPE = TENSION.replace('[laws.plasticity]\nlaw = "wilkins"\n', textwrap.dedent("""\
    [plugins]
    files = ["state_laws.py"]
    [laws.plasticity]
    law = "wilkins_peak"
    [laws.friction]
    law = "coulomb_age"
    """))
assert "wilkins_peak" in RECIPE


@pytest.fixture(scope="module")
def state_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("lawstate")
    (d / "state_laws.py").write_text(LAWS)
    (d / "tension.toml").write_text(RECIPE)
    out = d / "out"
    run_recipe(load_recipe(d / "tension.toml"), out, progress=False, quiet=True)
    return out


def _last(path):
    rec = open_recording(path)
    frames = list(rec.frames())
    assert rec.notice is None and frames and frames[-1]["event"] == "final"
    return frames


@pytest.mark.parametrize("name", ["run.mcap", "run.rrd"])
def test_final_frame_holds_the_law_state_by_name(state_run, name):
    groups, meta = read_checkpoint(state_run / "ck.h5")
    es, ps = groups["law_state_elements"], groups["law_state_pairs"]
    assert set(es) == {"plasticity.seq_max"} and set(ps) == {"friction.age"}
    frames = _last(state_run / name)
    last = frames[-1]
    assert last["step"] == meta["integrator"]["step"]
    seq_max = last["fields"]["plasticity.seq_max"]
    np.testing.assert_array_equal(seq_max, es["plasticity.seq_max"].astype(np.float32))
    # the state is what the law says: the running maximum of the recorded seq, never below it
    assert seq_max.dtype == np.float32 and (seq_max >= last["fields"]["seq"]).all()
    assert seq_max.max() > 1e6                     # loaded: MPa, not the initial 0
    pairs = last["pairs"]
    assert list(pairs)[:3] == ["pi", "pj", "state"]
    # every pair of the neighbour list, in the checkpoint's order
    ints = groups["pair_ints"]
    np.testing.assert_array_equal(pairs["pi"], ints["pi"])
    np.testing.assert_array_equal(pairs["pj"], ints["pj"])
    np.testing.assert_array_equal(pairs["friction.age"], ps["friction.age"].astype(np.float32))
    # nothing touched unbonded in tension: the initial value everywhere (StateVar initial)
    assert (pairs["friction.age"] == np.float32(1.5)).all()
    assert (pairs["state"] == 1).sum() == len(last["bonds"])
    # every frame has its pairs (the list changes with rebuilds) and the element state grows
    assert all(f["pairs"] is not None for f in frames)
    first = frames[0]["fields"]["plasticity.seq_max"]
    assert (seq_max >= first).all() and (seq_max > first).any()


def test_exports_and_convert_carry_the_law_state(state_run, tmp_path):
    from mcaframe.convert import convert
    from mcaframe.export import export_frame, export_recording

    groups, _ = read_checkpoint(state_run / "ck.h5")
    want_e = groups["law_state_elements"]["plasticity.seq_max"].astype(np.float32)
    want_p = groups["law_state_pairs"]["friction.age"].astype(np.float32)
    npz = np.load(export_frame(state_run / "run.mcap", -1, "npz", tmp_path / "f.npz"))
    np.testing.assert_array_equal(npz["plasticity.seq_max"], want_e)
    np.testing.assert_array_equal(npz["pair.friction.age"], want_p)
    csv = export_frame(state_run / "run.rrd", -1, "csv", tmp_path / "f.csv")
    head = csv.read_text().splitlines()[0].split(",")
    col = np.loadtxt(csv, delimiter=",", skiprows=1)[:, head.index("plasticity.seq_max")]
    np.testing.assert_array_equal(col.astype(np.float32), want_e)
    pcsv = tmp_path / "f_pairs.csv"
    assert pcsv.read_text().splitlines()[0] == "pi,pj,state,friction.age"
    np.testing.assert_array_equal(np.loadtxt(pcsv, delimiter=",", skiprows=1)[:, 3]
                                  .astype(np.float32), want_p)
    xyz = export_recording(state_run / "run.mcap", "-1", "extxyz", tmp_path / "f.extxyz")[0]
    # (extxyz: the dot becomes "_", which OVITO would read as a vector component)
    assert "plasticity_seq_max:R:1" in xyz.read_text().splitlines()[1]
    vtu = export_recording(state_run / "run.mcap", "-1", "vtu", tmp_path / "f.pvd")
    assert any('Name="plasticity.seq_max"' in p.read_text() for p in vtu[1:])
    # converted MCAP -> RRD and MCAP -> MCAP: the state survives by name, bit for bit
    for dst in ("c.rrd", "c.mcap"):
        convert(state_run / "run.mcap", tmp_path / dst)
        last = _last(tmp_path / dst)[-1]
        np.testing.assert_array_equal(last["fields"]["plasticity.seq_max"], want_e)
        np.testing.assert_array_equal(last["pairs"]["friction.age"], want_p)


def test_replay_summary_names_the_law_state(state_run):
    from mcaframe.recording_summary import summary

    text, _ = summary(state_run / "run.mcap")
    assert "plasticity.seq_max" in text and "pair law state: friction.age (" in text


# --------------------------------------------------------------------------------------------
# damage: a pair record is checked like the rest (synthetic frames, no kernel)
# --------------------------------------------------------------------------------------------
def _stateful_run(path, kind):
    import pathlib

    from recording_helpers import RUN_INFO, make_run

    from mcaframe.recorders.mcap_recorder import McapRecorder
    from mcaframe.recorders.rerun_recorder import RerunRecorder

    rng = np.random.default_rng(3)
    snaps = make_run(n=50, frames=6)
    for s in snaps:
        s.elements["plasticity.kappa"] = rng.random(s.n_elements)
        s.pairs["friction.psi"] = rng.random(len(s.pairs["pi"]))
    r = (RerunRecorder if kind == "rrd" else McapRecorder)(pathlib.Path(path), {}, RUN_INFO)
    for s in snaps:
        r.write(s)
        r.flush()
    r.close()
    return snaps


def _read_all(path):
    import warnings

    rec = open_recording(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return rec, list(rec.frames())


@pytest.mark.parametrize("kind", ["mcap", "rrd"])
def test_damaged_files_never_give_wrong_law_state(tmp_path, kind):
    src = tmp_path / f"run.{kind}"
    snaps = _stateful_run(src, kind)
    rec, good = _read_all(src)
    assert rec.notice is None and len(good) == len(snaps)
    for f, s in zip(good, snaps):
        np.testing.assert_array_equal(f["fields"]["plasticity.kappa"],
                                      s.elements["plasticity.kappa"].astype(np.float32))
        np.testing.assert_array_equal(f["pairs"]["friction.psi"],
                                      s.pairs["friction.psi"].astype(np.float32))
    by_step = {g["step"]: g for g in good}
    data = src.read_bytes()
    bad = tmp_path / f"bad.{kind}"
    rng = np.random.default_rng(21)
    for _ in range(60):
        d = bytearray(data)
        d[int(rng.integers(12, len(d)))] ^= 1 << int(rng.integers(0, 8))
        bad.write_bytes(bytes(d))
        try:
            _, frames = _read_all(bad)
        except Exception as e:           # only the clear refusal of a wholly unreadable file
            from mcaframe.errors import UserError
            assert isinstance(e, UserError), e
            continue
        for f in frames:
            g = by_step[f["step"]]
            np.testing.assert_array_equal(f["fields"]["plasticity.kappa"],
                                          g["fields"]["plasticity.kappa"])
            if f["pairs"] is not None:
                for k, v in g["pairs"].items():
                    np.testing.assert_array_equal(f["pairs"][k], v)


def test_a_lost_rrd_pair_record_leaves_its_frame_without_pair_state(tmp_path):
    import struct

    from mcaframe.recorders.rrd_messages import rrd_arrow_msg

    src = tmp_path / "run.rrd"
    _stateful_run(src, "rrd")
    data = src.read_bytes()
    off = 12
    pair_msgs = []
    while off + 16 <= len(data):
        k, ln = struct.unpack_from("<QQ", data, off)
        if k == 0:
            break
        if k == 2 and rrd_arrow_msg(data[off + 16:off + 16 + ln]).entity_path == "/pairs":
            pair_msgs.append((off, ln))
        off += 16 + ln
    assert len(pair_msgs) == 6
    o, ln = pair_msgs[3]
    d = bytearray(data)
    d[o + 16 + ln // 2:o + 16 + ln // 2 + 8] = b"\xff" * 8
    (tmp_path / "bad.rrd").write_bytes(bytes(d))
    rec, frames = _read_all(tmp_path / "bad.rrd")
    assert len(frames) == 6 and "damaged" in rec.notice
    assert [f["pairs"] is None for f in frames] == [False, False, False, True, False, False]


def test_an_emptied_rrd_pair_checksum_is_damage_not_a_crash(tmp_path):
    """A pair record whose ``pairs_crc`` / ``frame`` cells a damaged byte left empty (CI met one
    with a random bit flip: the reader raised IndexError) is a damaged record: every frame still
    reads with its own law state, and the notice says the file is damaged."""
    import pathlib

    import pyarrow as pa
    import rerun as rr

    from recording_helpers import RUN_INFO, make_run

    from mcaframe.recorders.rerun_recorder import ENTITY_PAIRS, RerunRecorder

    rng = np.random.default_rng(5)
    snaps = make_run(n=30, frames=4)
    for s in snaps:
        s.elements["plasticity.kappa"] = rng.random(s.n_elements)
        s.pairs["friction.psi"] = rng.random(len(s.pairs["pi"]))
    src = tmp_path / "run.rrd"
    r = RerunRecorder(pathlib.Path(src), {}, RUN_INFO)
    for k, s in enumerate(snaps):
        r.write(s)
        if k == 1:      # a pair row with empty list cells, as damage can leave one
            r._rec.log(ENTITY_PAIRS, rr.AnyValues(
                pair_i=pa.array(s.pairs["pi"], pa.int32()), pair_j=pa.array(s.pairs["pj"], pa.int32()),
                pair_state=pa.array(s.pairs["state"], pa.int8()),
                frame=pa.array([], pa.int64()), pairs_crc=pa.array([], pa.uint32())))
        r.flush()
    r.close()
    rec, frames = _read_all(src)
    assert len(frames) == len(snaps)
    assert rec.notice is not None and "damaged" in rec.notice
    for f, s in zip(frames, snaps):
        np.testing.assert_array_equal(f["fields"]["plasticity.kappa"],
                                      s.elements["plasticity.kappa"].astype(np.float32))
        assert f["pairs"] is not None
        np.testing.assert_array_equal(f["pairs"]["friction.psi"],
                                      s.pairs["friction.psi"].astype(np.float32))


def test_an_mcap_that_lost_its_metadata_replays_elements_not_pairs(tmp_path):
    """A damaged byte in the header record (found by fuzzing: byte 12, bit 5) loses the mcaframe
    metadata, so the file reads as a foreign MCAP.  Its frames must still come from ``/elements``
    -- not from the first point cloud, which may be ``/pairs`` (its 'elements' would be pairs)."""
    src = tmp_path / "run.mcap"
    snaps = _stateful_run(src, "mcap")
    d = bytearray(src.read_bytes())
    d[12] ^= 1 << 5
    (tmp_path / "bad.mcap").write_bytes(bytes(d))
    rec, frames = _read_all(tmp_path / "bad.mcap")
    assert rec.notice is not None and "damaged" in rec.notice
    assert len(frames) == len(snaps)
    for f, s in zip(frames, snaps):
        assert "pi" not in f["fields"] and len(f["fields"]["x"]) == s.n_elements
        np.testing.assert_array_equal(f["fields"]["plasticity.kappa"],
                                      s.elements["plasticity.kappa"].astype(np.float32))
