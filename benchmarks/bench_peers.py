"""Peer benchmark: the same 40k hexagonal block through LAMMPS and through mcaframe.

    pip install -e .[bench]                  # LAMMPS (unofficial PyPI wheel) + MPICH
    python benchmarks/bench_peers.py [--quick] [--n 40000] [--rounds 3] [--target 1.0]
                                     [--par 1,2] [--skip lammps|mcaframe]

One lattice, one velocity field, one time step for every variant (``benchmarks/README.md``,
"Peer benchmark", lists the inputs):

* the block of ``bench_core.block`` (hexagonal, d = 25 um, steel, free, all nearest neighbours
  bonded, no breaking) with the small smooth velocity field of ``bench_core.excite``; dt is the
  mcaframe default (0.25 d / c_p, plane strain);
* LAMMPS (``lmp`` of the ``lammps`` wheel, 1 and 2 MPI ranks through the MPICH wheel's
  ``mpiexec``), atom style ``bpm/sphere`` read from one data file holding the same positions,
  masses, velocities and bond list:
  - ``bond_style bpm/rotational break no smooth no`` + ``pair_style granular``,
    ``fix nve/bpm/sphere disc``;
  - ``bond_style bpm/spring break no smooth no`` + ``pair_style granular``, ``fix nve/sphere disc``;
  - ``bond_style harmonic`` + ``pair_style granular``, ``fix nve/sphere disc``;
* mcaframe (serial kernel, and the ``prange`` kernel on 2 Numba threads): the elastic block
  (``bench_core.mca_integrator`` with ``bench_core.LAWS["elastic"]``), the block with all five
  law families on and none acting (``ALL_ON`` below), and the bare 6-bond spring kernel
  (``bench_core.Bare``).

Each timing is about ``--target`` seconds; variants are timed round-robin over ``--rounds``
rounds and the medians (and [min-max]) are printed in element-steps/s, with the ratios of the
issue's targets.  LAMMPS is timed by its own "Loop time" of a ``run N`` (setup and the data
file excluded), after a 10-step warm-up run in the same process; the log's neighbour-list
build count is checked (0 expected: the motion is far below half the skin).  The machine's
load average is printed with every round: on a shared machine the figures are ratios under
contention, not capacities.
"""
from __future__ import annotations

import argparse
import ctypes
import math
import os
import pathlib
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

import numba as nb
import numpy as np

_HERE = pathlib.Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))

import bench_core as bc  # noqa: E402  (puts the repository and plugins/ on sys.path)
from mcaframe import layout as L  # noqa: E402

HUGE = bc.HUGE
# all five families on, none acting: every pair is bonded (no unbonded pair within range or in
# contact, so adhesion and friction never act) and the stresses stay far below yield/strength
ALL_ON = {
    "plasticity": {"law": "wilkins", "yield_stress": HUGE, "hardening_modulus": 0.0},
    "fracture": {"law": "von_mises", "tensile_strength": HUGE},
    "adhesion": {"law": "dugdale", "stress": 460e6, "range": 1e-9},
    "friction": {"law": "coulomb", "coefficient": 0.3},
}
DAMPING = 0.1          # mcaframe's pair damping in the benchmark block (as bench_core, recipes)


# --------------------------------------------------------------------------------------------
# LAMMPS: locating the wheel's lmp and the MPICH wheel's mpiexec
# --------------------------------------------------------------------------------------------
def _mpich_dirs():
    """(lib folder holding libmpi.so.12, mpiexec path) of the ``mpich`` wheel, or (None, None)."""
    from importlib import metadata
    try:
        files = metadata.files("mpich") or []
    except metadata.PackageNotFoundError:
        return None, None
    lib = next((p.locate().parent for p in files if p.name.startswith("libmpi.so")), None)
    exe = next((p.locate() for p in files if p.name == "mpiexec"), None)
    return (str(lib) if lib else None), (str(exe) if exe else None)


class Lammps:
    """The ``lmp`` executable of the ``lammps`` wheel, run as ``mpiexec -n R lmp -in ...``."""

    def __init__(self):
        import importlib.util
        spec = importlib.util.find_spec("lammps")
        if spec is None:
            raise RuntimeError("LAMMPS is not installed: pip install -e .[bench]")
        self.root = pathlib.Path(spec.origin).parent
        self.lmp = str(self.root / "lmp")
        self.libdir, self.mpiexec = _mpich_dirs()
        if self.libdir is None:
            raise RuntimeError("the lammps wheel links libmpi.so.12: pip install mpich "
                               "(the [bench] extra installs lammps[mpi])")
        self.env = dict(os.environ)
        self.env["LD_LIBRARY_PATH"] = ":".join(
            p for p in (os.environ.get("LD_LIBRARY_PATH"), self.libdir) if p)
        self.env["OMP_NUM_THREADS"] = "1"

    def capabilities(self) -> dict:
        """Version, packages, MPI and accelerators, from the library itself (in-process)."""
        ctypes.CDLL(os.path.join(self.libdir, "libmpi.so.12"), mode=ctypes.RTLD_GLOBAL)
        import lammps
        lmp = lammps.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
        try:
            pk = set(lmp.installed_packages)
            try:
                import mpi4py  # noqa: F401
                have_mpi4py = True
            except ImportError:
                have_mpi4py = False
            return {"version": lmp.version(), "mpi": bool(lmp.has_mpi_support),
                    "mpi4py": have_mpi4py,
                    "packages": {p: p in pk for p in ("BPM", "GRANULAR", "MOLECULE", "OPENMP",
                                                      "KOKKOS", "GPU", "INTEL", "OPT")},
                    "accelerators": {k: v["api"] for k, v in lmp.accelerator_config.items()},
                    "bond styles": [s for s in lmp.available_styles("bond")
                                    if s.startswith(("bpm", "harmonic"))][:4]}
        finally:
            lmp.close()

    def run(self, infile: pathlib.Path, ranks: int, nsteps: int, cwd: pathlib.Path):
        """(loop seconds of the timed run, neighbour-list builds in it) of one fresh process."""
        cmd = ([self.mpiexec, "-n", str(ranks)] if ranks > 1 or self.mpiexec else []) + \
            [self.lmp, "-in", str(infile), "-var", "nsteps", str(nsteps), "-log", "none",
             "-nocite"]
        out = subprocess.run(cmd, capture_output=True, text=True, env=self.env, cwd=cwd,
                             timeout=600)
        if out.returncode != 0 or "Loop time" not in out.stdout:
            raise RuntimeError(f"LAMMPS failed ({' '.join(cmd)}):\n{out.stdout[-3000:]}\n"
                               f"{out.stderr[-2000:]}")
        loops = re.findall(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps", out.stdout)
        builds = re.findall(r"Neighbor list builds = (\d+)", out.stdout)
        cpu = re.findall(r"([0-9.]+)% CPU use", out.stdout)
        t, procs, steps = loops[-1]
        assert int(procs) == ranks and int(steps) == nsteps, loops
        return (float(t), int(builds[-1]) if builds else -1,
                float(cpu[-1]) if cpu else float("nan"))


# --------------------------------------------------------------------------------------------
# the LAMMPS model of the block
# --------------------------------------------------------------------------------------------
def lattice_stiffness(sysm):
    """Bond constants of a triangular lattice with the MCA material's shear modulus.

    For normal / tangential springs kn, ks on a triangular lattice of spacing d and thickness h
    (affine strain), lambda = sqrt3/4 (kn - ks) / h and mu = sqrt3/4 (kn + ks) / h, so the
    in-plane Poisson ratio is (kn - ks) / (3 kn + ks) <= 1/3.  We match mu = G and
    nu = the material's nu (0.28: the plane-stress in-plane ratio; the plane-strain one,
    nu / (1 - nu) = 0.39, is out of reach of any bond lattice), so ks / kn = (1 - 3 nu) / (1 + nu).
    The bending stiffness is that of a face of width a = d / sqrt3 carrying the normal
    stiffness: kb = kn a^2 / 12 (torque per radian)."""
    mat = sysm.scene.materials[0]
    G, nu, h, d = mat.G, mat.poisson_ratio, sysm.h, sysm.d
    nu2 = min(nu, 1.0 / 3.0)
    r = (1.0 - 3.0 * nu2) / (1.0 + nu2)                 # ks / kn
    kn = 4.0 * G * h / math.sqrt(3.0) / (1.0 + r)
    ks = r * kn
    a = d / math.sqrt(3.0)
    kb = kn * a * a / 12.0
    lam = math.sqrt(3.0) / 4.0 * (kn - ks) / h
    mu = math.sqrt(3.0) / 4.0 * (kn + ks) / h
    E2 = 4.0 * mu * (lam + mu) / (lam + 2.0 * mu)
    return {"kn": kn, "ks": ks, "kb": kb, "E2d": E2, "nu2d": lam / (lam + 2 * mu), "mu": mu}


def write_data(path: pathlib.Path, sysm, bonds_i, bonds_j):
    """A LAMMPS data file (atom style bpm/sphere, SI units) with the block's elements, velocities
    and bonds (1-based ids)."""
    E = sysm.E
    n, d = sysm.n, sysm.d
    x, y = E[L.EX], E[L.EY]
    m = E[L.EMASS]
    rho_sphere = m / (math.pi / 6.0 * d ** 3)    # 'density' column; the mass is set again below
    lo = (x.min() - 2 * d, y.min() - 2 * d)
    hi = (x.max() + 2 * d, y.max() + 2 * d)
    ids = np.arange(1, n + 1)
    with open(path, "w") as f:
        f.write("mcaframe bench_peers block\n\n")
        f.write(f"{n} atoms\n1 atom types\n{len(bonds_i)} bonds\n1 bond types\n\n")
        f.write(f"{lo[0]:.17g} {hi[0]:.17g} xlo xhi\n{lo[1]:.17g} {hi[1]:.17g} ylo yhi\n")
        f.write(f"{-0.5 * d:.17g} {0.5 * d:.17g} zlo zhi\n\n")
        f.write("Atoms # bpm/sphere\n\n")
        # atom-ID molecule-ID atom-type diameter density x y z
        cols = np.column_stack([ids, np.ones(n), np.ones(n), np.full(n, d), rho_sphere, x, y,
                                np.zeros(n)])
        np.savetxt(f, cols, fmt=["%d", "%d", "%d", "%.17g", "%.17g", "%.17g", "%.17g", "%.1f"])
        f.write("\nVelocities\n\n")
        cols = np.column_stack([ids, E[L.EVX], E[L.EVY], np.zeros((n, 4))])
        np.savetxt(f, cols, fmt=["%d"] + ["%.17g"] * 6)
        f.write("\nBonds\n\n")
        nb_ = len(bonds_i)
        cols = np.column_stack([np.arange(1, nb_ + 1), np.ones(nb_), bonds_i + 1, bonds_j + 1])
        np.savetxt(f, cols.astype(np.int64), fmt="%d")


def lammps_input(style: str, sysm, dt: float, data: str) -> str:
    """The input script of one LAMMPS variant; the timed run has ``${nsteps}`` steps."""
    d = sysm.d
    m = float(sysm.E[L.EMASS][0])
    mat = sysm.scene.materials[0]
    k = lattice_stiffness(sysm)
    mred = 0.5 * m
    jred = 0.5 * 0.5 * m * (0.5 * d) ** 2
    g_n = 2.0 * DAMPING * math.sqrt(k["kn"] * mred)       # DAMPING of critical, per bond
    g_s = 2.0 * DAMPING * math.sqrt(k["ks"] * mred)
    g_r = 2.0 * DAMPING * math.sqrt(k["kb"] * jred)
    big = 1e30                                             # critical forces/torques: unbreakable
    skin = 0.1 * d                                         # >> the motion in a timing
    head = f"""units si
dimension 2
boundary f f p
atom_style bpm/sphere
special_bonds lj 0.0 1.0 1.0 coul 1.0 1.0 1.0
newton on off
comm_modify vel yes cutoff {2.0 * d:.6g}
read_data {data}
set type 1 mass {m:.17g}
neighbor {skin:.6g} bin
neigh_modify every 1 delay 0 check yes
pair_style granular
pair_coeff * * hertz/material {mat.youngs_modulus:.6g} {DAMPING} {mat.poisson_ratio} &
    tangential mindlin NULL 1.0 0.3 damping tsuji
timestep {dt:.17g}
thermo_style custom step ke pe
thermo 1000000000
"""
    if style == "bpm_rotational":
        body = f"""bond_style bpm/rotational break no smooth no
bond_coeff 1 {k['kn']:.10g} {k['ks']:.10g} {k['kb']:.10g} {k['kb']:.10g} &
    {big:g} {big:g} {big:g} {big:g} {g_n:.6g} {g_s:.6g} {g_r:.6g} {g_r:.6g}
fix 1 all nve/bpm/sphere disc
"""
    elif style == "bpm_spring":
        body = f"""bond_style bpm/spring break no smooth no
bond_coeff 1 {k['kn']:.10g} 1.0 {g_n:.6g}
fix 1 all nve/sphere disc
"""
    elif style == "harmonic":
        body = f"""bond_style harmonic
bond_coeff 1 {0.5 * k['kn']:.10g} {d:.17g}
fix 1 all nve/sphere disc
"""
    else:
        raise ValueError(style)
    tail = """fix 2d all enforce2d
run 10
run ${nsteps}
"""
    return head + body + tail


LMP_STYLES = ("bpm_rotational", "bpm_spring", "harmonic")
LABELS = {
    "bpm_rotational": "LAMMPS bpm/rotational + granular",
    "bpm_spring": "LAMMPS bpm/spring + granular",
    "harmonic": "LAMMPS harmonic bonds + granular",
    "mca_elastic": "mcaframe elastic block",
    "mca_all": "mcaframe, all 5 families on, none acting",
    "mca_all_full": "  the same, quiet steps off",
    "bare": "bare 6-bond kernel (bench_core)",
    "bare_par": "  the same, prange build on 1 thread",
}


# --------------------------------------------------------------------------------------------
# the variants: each times about `target` seconds and returns element-steps/s
# --------------------------------------------------------------------------------------------
class McaVariant:
    def __init__(self, kind, n, par, threads):
        self.threads = threads
        nb.set_num_threads(threads)
        if kind in ("bare", "bare_par"):
            it = bc.mca_integrator(n, {}, par)          # only for its dt
            # (bare_par: the prange build of the same loops, run on one thread: Numba's parfor
            # lowering compiles the pair loop faster than the plain loop, so the bare kernel's
            # 2-thread figure is more than twice its serial one)
            self.obj = bc.Bare(bc.block(n), par or kind == "bare_par", it.dt)
            self.n = self.obj.n
        else:
            laws = bc.LAWS["elastic"] if kind == "mca_elastic" else ALL_ON
            self.obj = bc.mca_integrator(n, laws, par)
            # (the same kernel with its quiet steps switched off at run time:
            # run.quiet_steps = false)
            self.obj.quiet_steps = kind != "mca_all_full"
            self.n = self.obj.sys.n
        self.obj.advance(2)                               # compile (or load the cached kernel)
        self.steps = None

    def calibrate(self, target):
        nb.set_num_threads(self.threads)
        t = time.perf_counter()
        self.obj.advance(5)
        per = (time.perf_counter() - t) / 5
        self.steps = max(5, int(target / per))

    def time(self):
        nb.set_num_threads(self.threads)
        t = time.perf_counter()
        self.obj.advance(self.steps)
        return self.n * self.steps / (time.perf_counter() - t)

    def check(self):
        if hasattr(self.obj, "sys"):
            assert np.isfinite(self.obj.sys.E[L.EX]).all()
            assert (self.obj.sys.PI[L.QSTATE] == 1).all(), "a bond broke: not the elastic block"
        else:
            assert np.isfinite(self.obj.X).all()


class LmpVariant:
    def __init__(self, lmp, infile, ranks, n, workdir):
        self.lmp, self.infile, self.ranks, self.n, self.wd = lmp, infile, ranks, n, workdir
        self.steps = None
        self.builds = []
        self.cpu = []

    def calibrate(self, target):
        t, _, _ = self.lmp.run(self.infile, self.ranks, 20, self.wd)
        self.steps = max(10, int(target / (t / 20)))

    def time(self):
        t, builds, cpu = self.lmp.run(self.infile, self.ranks, self.steps, self.wd)
        self.builds.append(builds)
        self.cpu.append(cpu)
        return self.n * self.steps / t

    def check(self):
        pass


def _fmt(v):
    return f"{v / 1e6:7.2f}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 rounds of ~0.4 s per timing")
    ap.add_argument("--n", type=int, default=40000, help="target number of elements")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--target", type=float, default=None, help="seconds per timing (1.0)")
    ap.add_argument("--par", default="1,2", help="ranks / threads to interleave")
    ap.add_argument("--skip", default="", help="'lammps' or 'mcaframe'")
    ap.add_argument("--keep", default=None, help="keep the LAMMPS inputs in this folder")
    args = ap.parse_args(argv)
    target = args.target or (0.4 if args.quick else 1.0)
    pars = [int(p) for p in args.par.split(",")]
    t_start = time.perf_counter()
    print(f"bench_peers: {os.cpu_count()} CPUs (affinity {len(os.sched_getaffinity(0))}), "
          f"numba {nb.__version__}, load average at start {os.getloadavg()[0]:.2f}")

    sysm = bc.block(args.n)
    bc.excite(sysm)
    it = bc.mca_integrator(args.n, {}, False)
    dt, n = it.dt, sysm.n
    bi, bj = sysm.PI[L.QI], sysm.PI[L.QJ]
    assert (sysm.PI[L.QSTATE] == 1).all()
    k = lattice_stiffness(sysm)
    mat = sysm.scene.materials[0]
    print(f"block: {n} elements, {len(bi)} bonds, d = {sysm.d * 1e6:.1f} um, dt = {dt:.4e} s "
          f"(0.25 d/c_p), steel E = {mat.youngs_modulus / 1e9:.0f} GPa, nu = {mat.poisson_ratio}")

    variants = {}
    if "lammps" not in args.skip:
        lmp = Lammps()
        cap = lmp.capabilities()
        print(f"LAMMPS {cap['version']} (wheel at {lmp.root}); MPI: {cap['mpi']} "
              f"(mpiexec {lmp.mpiexec}); mpi4py: {cap['mpi4py']}")
        print("  packages: " + ", ".join(f"{p} {'yes' if v else 'no'}"
                                         for p, v in cap["packages"].items()))
        print(f"  accelerators: {cap['accelerators']}")
        print(f"  bonds: kn = {k['kn']:.4e} N/m, ks = {k['ks']:.4e} N/m, kb = {k['kb']:.4e} N m/rad"
              f" -> lattice mu = {k['mu'] / 1e9:.1f} GPa (G = {mat.G / 1e9:.1f}), "
              f"E2d = {k['E2d'] / 1e9:.1f} GPa, nu2d = {k['nu2d']:.3f}")
        wd = pathlib.Path(args.keep) if args.keep else pathlib.Path(
            tempfile.mkdtemp(prefix="mcaframe-peers-"))
        wd.mkdir(parents=True, exist_ok=True)
        write_data(wd / "block.data", sysm, bi, bj)
        for style in LMP_STYLES:
            inp = wd / f"in.{style}"
            inp.write_text(lammps_input(style, sysm, dt, "block.data"))
            for r in pars:
                variants[(style, r)] = LmpVariant(lmp, inp, r, n, wd)
    if "mcaframe" not in args.skip:
        t = time.perf_counter()
        for kind in ("mca_elastic", "mca_all", "mca_all_full", "bare"):
            for p in pars:
                variants[(kind, p)] = McaVariant(kind, args.n, p > 1, p)
        if 1 in pars:
            variants[("bare_par", 1)] = McaVariant("bare_par", args.n, False, 1)
        print(f"mcaframe kernels ready in {time.perf_counter() - t:.1f} s "
              f"(compiled, or loaded from the kernel cache)")

    for v in variants.values():
        v.calibrate(target)
    res = {key: [] for key in variants}
    loads = []
    keys = list(variants)
    for rnd in range(args.rounds):
        # round-robin, each round starting one variant later (a drift of the machine's load
        # then spreads over all variants instead of always hitting the same one)
        for key in keys[rnd % len(keys):] + keys[:rnd % len(keys)]:
            res[key].append(variants[key].time())
        loads.append(os.getloadavg()[0])
    for v in variants.values():
        v.check()
    med = {key: statistics.median(r) for key, r in res.items()}

    print()
    print(f"throughput, M element-steps/s: median [min-max] of {args.rounds} interleaved rounds, "
          f"~{target:g} s per timing")
    print("load average (1 min) after each round: " + ", ".join(f"{x:.2f}" for x in loads)
          + f" on {os.cpu_count()} CPUs")
    hdr = f"{'':44}" + "".join(f"{f'{p} rank/thr':>24}" for p in pars)
    print(hdr)
    order = [s for s in LMP_STYLES] + ["mca_elastic", "mca_all", "mca_all_full", "bare"]
    for kind in order + ["bare_par"]:
        if (kind, pars[0]) not in variants:
            continue
        row = f"{LABELS[kind]:44}"
        for p in pars:
            if (kind, p) not in res:
                row += " " * 24
                continue
            r = res[(kind, p)]
            cell = f"{_fmt(med[(kind, p)])} [{_fmt(min(r)).strip()}-{_fmt(max(r)).strip()}]"
            row += cell.rjust(24)
        print(row)
    lv = {key: v for key, v in variants.items() if isinstance(v, LmpVariant)}
    if lv:
        print("  LAMMPS's own '% CPU use' of each rank (median; 100 % = a core to itself): "
              + ", ".join(f"{kind} {p}: {statistics.median(v.cpu):.0f} %"
                          for (kind, p), v in lv.items()))
        print("  LAMMPS neighbour-list builds in the timed runs: " +
              ("none" if all(b == 0 for v in lv.values() for b in v.builds) else
               ", ".join(f"{kind} {p}: {v.builds}" for (kind, p), v in lv.items())))
        print("  (LAMMPS warns that bond style bpm/rotational is 'not intended for 2d use'; "
              "it runs)")

    def ratio(a, b, p):
        return med[(a, p)] / med[(b, p)] if (a, p) in med and (b, p) in med else float("nan")

    print()
    print("ratios of medians (per element-step; target in brackets)")
    lines = [("mca_all", "bpm_rotational", "full MCA physics / LAMMPS bpm/rotational", ">= 5"),
             ("mca_elastic", "bpm_rotational", "elastic block / LAMMPS bpm/rotational", ""),
             ("mca_elastic", "bare", "elastic block / bare kernel", ">= 0.35"),
             ("mca_elastic", "mca_all", "cost of all families on (none acting) / elastic",
              "<= 1.3"),
             ("mca_elastic", "mca_all_full", "  the same with quiet steps off", ""),
             ("mca_elastic", "harmonic", "elastic block / LAMMPS harmonic + granular", ""),
             ("mca_elastic", "bpm_spring", "elastic block / LAMMPS bpm/spring + granular", ""),
             ("bare", "harmonic", "bare kernel / LAMMPS harmonic + granular", "")]
    for a, b, text, tgt in lines:
        vals = "   ".join(f"{p}: {ratio(a, b, p):6.2f}" for p in pars)
        print(f"  {text:52} {vals}   {('[' + tgt + ']') if tgt else ''}")
    # the same ratios paired within each round (both timings of a round lie seconds apart, so a
    # drift of the machine's speed between rounds cancels; on this VM the bare kernel's rounds
    # alone spread 25-40 M element-steps/s)
    pairs_ = [("mca_elastic", "bare", "elastic block / bare kernel"),
              ("mca_elastic", "mca_all", "cost of all families on (none acting) / elastic")]
    if all((a, p) in res and (b, p) in res for a, b, _ in pairs_ for p in pars):
        print("  per-round ratios, median [min-max] over the rounds:")
        for a, b, text in pairs_:
            cells = []
            for p in pars:
                rr = [x / y for x, y in zip(res[(a, p)], res[(b, p)])]
                cells.append(f"{p}: {statistics.median(rr):.2f} [{min(rr):.2f}-{max(rr):.2f}]")
            print(f"    {text:50} " + "   ".join(cells))
    if len(pars) > 1:
        print(f"  speed-up of {pars[1]} over {pars[0]} ranks/threads: " + ", ".join(
            f"{kind} {med[(kind, pars[1])] / med[(kind, pars[0])]:.2f}"
            for kind in order if (kind, pars[0]) in variants))
    if ("bare_par", 1) in med and ("bare", 1) in med:
        extra = "".join(f"; bare on {p} threads / its prange build on 1: "
                        f"{med[('bare', p)] / med[('bare_par', 1)]:.2f}"
                        for p in pars if p > 1 and ("bare", p) in med)
        print(f"  bare kernel, prange build / serial build, both on 1 thread: "
              f"{med[('bare_par', 1)] / med[('bare', 1)]:.2f}{extra}")
        print(f"  elastic block / bare kernel's prange build on 1 thread: "
              f"{ratio('mca_elastic', 'bare_par', 1):.2f}")
    if "mcaframe" not in args.skip:
        try:
            print(f"numba threading layer: {nb.threading_layer()}, OMP_WAIT_POLICY="
                  f"{os.environ.get('OMP_WAIT_POLICY', '(unset)')}")
        except ValueError:
            pass
    la = os.getloadavg()
    print(f"load average at end {la[0]:.2f} {la[1]:.2f} {la[2]:.2f} on {os.cpu_count()} CPUs"
          + ("  -- the machine is shared and loaded: these are ratios under contention, not "
             "capacities" if la[0] > 0.5 * os.cpu_count() else ""))
    print(f"total {time.perf_counter() - t_start:.0f} s")
    if "lammps" not in args.skip and not args.keep:
        shutil.rmtree(wd, ignore_errors=True)
    return med


if __name__ == "__main__":
    main()
