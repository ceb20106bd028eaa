"""Step template, part 1 of 6: the configuration block, the switches derived from it, and the
index and geometry helpers every pass uses.

The template is one module cut into parts (``PARTS`` in ``__init__.py``).  ``compose`` joins
them into one generated module per law combination, with the block between the
``>>> configuration`` markers filled in, and drops each part's header and footer (the lines
between ``>>> part header`` / ``<<< part header`` and the ``part footer`` markers), which only
chain the parts when one is imported on its own: imported as they stand, the parts are the
elastic kernel.  Law functions are globals here, so Numba freezes them at compile time and
removes the branches of families that are off.
"""
import math

import llvmlite.binding as _llvm
import numba as nb
import numpy as np  # noqa: F401  (the other parts use np)

# LLVM's loop vectoriser gives up on a loop that needs more run-time overlap checks between its
# arrays than these budgets (8 and 128); _bonded_rows streams 20 rows (~200 checks, a few
# instructions per block of KBLK pairs).  Process-wide LLVM options, set before any kernel is
# compiled; the step template's hash (kernel.py) covers them.
_llvm.set_option("", "-runtime-memory-check-threshold=256")
_llvm.set_option("", "-vectorize-memory-check-threshold=256")

from mcaframe.kernel.control import (  # noqa: E402,F401
    BONDED, C_ADH_INTER, C_ALLB, C_DRAG, C_EQH, C_LX, C_LY, C_NCH, C_NITER, C_NQUIET, C_PMOD, C_QKG,
    C_QKP, C_QKZ, C_QUIET, C_RAMP, C_SKIN2, C_STOP_BREAK, C_TVISC, DRIVEN, FACE, FIXED, KBLK,
    KPAD, UNBONDED,
)
# the defaults of an elasticity law that is not given (the many-body law's Hooke increments,
# seed eq. 4) and of a plasticity law's return map: the same functions the bundled laws call
from mcaframe.kernel.hooke import hooke_normal, hooke_shear  # noqa: E402
from mcaframe.kernel.return_map import radial_return  # noqa: E402
from mcaframe.layout import (  # noqa: E402,F401
    AADH, ACONT, AREL, ADAMP, AFRAC, AFRIC, APLAS, ARXD, ARXF, ARYD, ARYF, AWEXT, AWINT, ABROKEN,
    BC_ROT, BC_X, BC_Y, EBCVX, EBCVY, EDSM, EDSMN, EEFREE, EEPS, EFX, EFY, EJ, EMASS, EMSC, EMZ,
    EOM, ERAD, ESEQ, ESM, ESXX, ESXY, ESYY, ESZZ, ETH, EVX, EVY, EX, EX0, EY, EY0, IBC, IBODY,
    IGROUP, IMAT, MA, MG, MK, MKM, MRHO, MWP, MWZ, MZZ, NC, OPEN, PAREA, PDPHI, PDR, PEA, PEB, PFX,
    PFY, PGAP, PMA, PMB, PNX, PNY, PRP, PSA, PSB, PTA, PTB, PVN, PVT, QI, QJ, QSTATE, QSUB,
    TOUCHING,
)

# the options of every jitted function of the step (the passes' own add parallel=PARALLEL)
JIT = dict(cache=False, fastmath=False, error_model="numpy", nogil=True)


@nb.njit(inline="always")
def _noop_scalar(a, p):
    return 0.0


@nb.njit(inline="always")
def _noop_fric(sig, tau, p):
    return 0.0


@nb.njit(inline="always")
def _noop_frac(sa, sb, ta, tb, smi, smj, seqi, seqj, p):
    return False


@nb.njit(inline="always")
def _noop_return(seq, sm, ep, G, dt, st, i, p):
    return False, seq, 0.0


@nb.njit(inline="always")
def _zero_of_ep(ep, p):
    return 0.0


@nb.njit(inline="always")
def _radial_return(seq, sm, ep, G, dt, st, i, p):
    """The return map of a plasticity law that gives only ``yield_stress`` and ``hardening``
    (yield_fn, hard_fn): the von Mises radial return of :mod:`mcaframe.kernel.return_map`, the
    same function the bundled laws call."""
    return radial_return(seq, 0.0, ep, G, p, yield_fn, hard_fn)


@nb.njit(inline="always")
def _noop_update(v, dt, st, k, p):
    return None


@nb.njit(inline="always")
def _noop_limit_state(sig, tau, st, k, p):
    return 0.0


# >>> configuration (kernel.compose replaces this block)
PLAST = FRAC = ADH = FRIC = FRIC_ST = SECANT = UNIFORM = False
MANY = True
PARALLEL = CACHE = QUIET_LAWS = QUIET_ROWS = PAIR32 = False
PL_E0 = PL_E1 = FC_P0 = FC_P1 = 0
trac_fn = pot_fn = _noop_scalar
break_fn = _noop_frac
fric_fn = _noop_fric
# <<< configuration

# defaults of the roles a law may leave out (set here, after the block, so that a generated
# block names only the functions its laws give)
_g = globals()
for _role, _fn in (("el_n", hooke_normal), ("el_t", hooke_shear), ("yield_fn", _zero_of_ep),
                   ("hard_fn", _zero_of_ep),
                   ("ret_fn", _radial_return if PLAST and "yield_fn" in _g else _noop_return),
                   ("fric_upd", _noop_update), ("fric_st", _noop_limit_state)):
    _g.setdefault(_role, _fn)
del _g, _role, _fn

JIT["cache"] = CACHE
loop = nb.prange if PARALLEL else range
# no law changes the pair stresses after the pair update: its pass also writes the pair
# forces, and pass 6 is not compiled
FORCES_IN_4 = not (PLAST or FRAC)
# a law reads the element stresses during the run (the plastic return, the fracture criterion,
# the adhesion release energy through the mean stress): pass 5 runs every step.  Otherwise
# nothing in the step reads them, and pass 5 runs on the last step of a call only, which is
# when recorders, checkpoints and scenes read them (as LAMMPS tallies per-atom stress only on
# the steps an output asks for it)
STRESS_EACH_STEP = PLAST or FRAC or ADH
# Without a plasticity law the two halves of a pair carry equal stresses: the strain split of
# pass 4 is force equality (sigma_a = sigma_b, tau_a = tau_b after every update, for any two
# materials), and no other law scales one half alone.  The step then reads and writes the
# i-half only (rows RSB, RTB are read in place of PSB, PTB), and the j-half rows are copied
# from it once at the end of a call, so that every reader outside the kernel sees both.
EQUAL_HALVES = not PLAST
RSB = PSA if EQUAL_HALVES else PSB
RTB = PTA if EQUAL_HALVES else PTB
# A block whose pairs are all bonded (an elastic specimen, a body before contact) needs no
# contact rules: the sweeps skip the pair-state checks, the pair update runs a loop without
# them, and with equal halves the shear split reduces to d(gamma) = dl / (q_a + q_b).  The
# integrator sets the flag ``ctrl[C_ALLB]`` (``allb`` here) before each call; it holds for the
# whole call because, without a fracture law, no bond breaks, and unbonded pairs appear only at
# neighbour rebuilds, which happen between calls.
FASTB = UNIFORM and EQUAL_HALVES and not FRAC
# Quiet steps.  Pass 5 runs every step only for the laws that read its stresses (above); in a
# block whose pairs are all bonded, adhesion and friction laws have nothing to act on, and a
# plasticity or fracture law that says below which stress level Q it cannot act
# (Law.quiet_below, QUIET_LAWS) is idle on a step where
#   B = max(S, T, sqrt(3/2) (KG (S + T / sqrt 2) + Z), KP S + KZ Z) < Q,
# S, T the largest |sigma|, |tau| of the pair halves after pass 4, Z the largest |sigma_zz|:
# B bounds every element's von Mises and mean stress (the element tensor of seed eq. 3 is a sum
# of pair terms of Frobenius norm <= w (|sigma| + |tau| / sqrt 2) times R_i / V_i, and the von
# Mises stress is sqrt(3/2) times the deviator's norm, which is at most the tensor's).  On such
# a step passes 5 and 6 would change nothing but the outputs of pass 5 (the plastic factor is 1
# and no bond breaks), so they are skipped and pass 4 writes the forces (the same expression as
# pass 6): the trajectory is bit-identical.  sigma_zz then follows the mean-stress increment
# in pass 3 (as without these laws).  The integrator sets ctrl[C_QUIET] = Q for a call whose
# pairs are all bonded (else 0) and the factors KG, KP, KZ.
QUIET = QUIET_LAWS and STRESS_EACH_STEP
# With a plasticity or fracture law, quiet steps may also take the all-bonded rows of FASTB
# (QFAST): while no element has yielded, the halves of every pair carry equal stresses (force
# equality, as without plasticity), so passes 3 and 4 can keep one copy, as EQUAL_HALVES does.
# The runtime flag ctrl[C_EQH] says that the halves are equal; the kernel clears it for good
# at the first yield, or the first step that runs the general pair loop (whose two halves
# differ by rounding), and copies the i-halves to the j-halves before pass 5 reads them.  Up to
# the first yield the trajectory is then bit-identical to the elastic kernel's; the cost is the
# rows' compile time, paid only by kernels composed for an all-bonded block.
QFAST = QUIET and QUIET_ROWS and UNIFORM and (PLAST or FRAC)
FASTP = FASTB or QFAST
# Float32 arithmetic (PAIR32: the pair state is stored in float32, run.precision "mixed" or
# "float32").  FP is the pair state's type; the all-bonded pair rows (_bonded_rows) then compute
# in it, with their scalars and scratch rows cast to it and their constants typed by it (ONE),
# since a float64 literal or array would promote every operation to float64.  The kinematics
# rounds first and differences after: the stored length is fl(r) and the length change
# fl(r) - fl(r_old), exact in float32 (Sterbenz), so the lengths the pair update integrates
# telescope to fl(r_now) - fl(r_0) however many steps; the axis rotation is the cross product of
# the stored unit normals fl(n_old), fl(n) in float64 (exact products), so the rotations add up
# to the angle between the stored normals, to the asin series' truncation and the float32
# rounding of each stored increment.  Positions, velocities and element stresses keep
# E's type.  With float64 pair state FP(x) is x and ONE is 1.0: the same code, bit-identical.
FP = np.float32 if PAIR32 else np.float64
F64 = np.float64
ONE = FP(1.0)


@nb.njit(inline="always")
def _ramp(t, tr):
    """Smooth (C1) ramp 0 -> 1 over tr: 0.5 (1 - cos(pi t / tr)); 1 for tr <= 0."""
    if tr <= 0.0 or t >= tr:
        return 1.0
    if t <= 0.0:
        return 0.0
    return 0.5 * (1.0 - math.cos(math.pi * t / tr))


@nb.njit(inline="always")
def _min_image(d, L):
    # the branch skips the division and floor for the usual |d| <= L/2 (same result)
    if L > 0.0 and abs(d) > 0.5 * L:
        d -= L * math.floor(d / L + 0.5)
    return d


@nb.njit(inline="always")
def _min_image_sel(d, L, iL, hL):
    """_min_image without branches (a select), for the vectorised kinematics: ``L`` the period
    (1 when none), ``iL`` its inverse, ``hL`` half of it (inf when not periodic).  It rounds
    d / L as d * (1 / L); the image differs from _min_image's only when d / L + 1/2 lies within
    an ulp of an integer, i.e. for a pair about half a period long, which no lattice pair is."""
    e = d - L * math.floor(d * iL + 0.5)
    return e if abs(d) > hL else d


@nb.njit(inline="always")
def _min_image_exact(d, L, L1):
    """_min_image as a select (``L1`` = L, or 1 when not periodic): the same division and
    floor, evaluated for every element, so that a vectorised loop gives _min_image's values."""
    e = d - L1 * math.floor(d / L1 + 0.5)
    return e if (L > 0.0 and abs(d) > 0.5 * L) else d


# Index hygiene.  Numba wraps negative indices (``a[-1]``) with a compare and select per
# access unless it sees that an index is unsigned; LLVM removes them only where it can prove
# the index >= 0 itself.  Indices read from the state (pair ends, CSR entries, material ids)
# are therefore cast with _u, and the chunked loop indices, whose sign LLVM cannot see inside
# a parallel region, clamped with _nonneg (an unsigned loop index there let LLVM vectorise
# pass 2 into slower gathers: 2.5x slower).  Measured: -12 % per serial step on the scene.
@nb.njit(inline="always")
def _u(k):
    """An index known to be >= 0, as an unsigned integer (no wraparound code)."""
    return nb.uint64(k)


@nb.njit(inline="always")
def _nonneg(k):
    """A loop index known to be >= 0, in a form LLVM sees is >= 0 (one select)."""
    return k if k >= 0 else 0


@nb.njit(inline="always")
def _span(ch, n, nch):
    """Index range [lo, hi) of chunk ch when 0..n-1 is cut into nch chunks."""
    return ch * n // nch, (ch + 1) * n // nch


@nb.njit(inline="always")
def _block(b0, hi):
    """End and length of the block of up to KBLK pairs or elements that starts at b0."""
    b1 = min(b0 + KBLK, hi)
    return b1, b1 - b0


@nb.njit(inline="always")
def _ends(PI, p):
    """The two elements of pair p (unsigned indices)."""
    return _u(PI[QI, p]), _u(PI[QJ, p])


@nb.njit(inline="always")
def _adjacent(adj, k):
    """Pair index and side (0: the element is the pair's i, 1: its j) of CSR entry k."""
    p = adj[0, k]
    m = p >> 31             # -1 for the j side (p < 0 encodes -p - 1), else 0: no branch
    return _u(p ^ m), -m


@nb.njit(inline="always")
def _touching(PI, p):
    """A bonded pair, or an unbonded one in contact: it carries the elastic response."""
    st = PI[QSTATE, p]
    return st == BONDED or (st == UNBONDED and PI[QSUB, p] == TOUCHING)


@nb.njit(inline="always")
def _consts(E, PF, MAT, ctrl, dt):
    """The coefficients of a call for UNIFORM (one material and one element size, as in every
    scene cut from one lattice): constants of the loops, without divisions or material lookups
    there.  Equal masses, inertias and face areas are checked by the integrator."""
    G0 = MAT[0, MG]
    A0 = MAT[0, MA]
    R0 = E[ERAD, 0]
    c0 = 1.0 / (4.0 * G0)            # 1 / (2 G_i + 2 G_j R_i / R_j)
    k0 = 2.0 * G0 / R0               # 2 G_j / R_j
    invR0 = 1.0 / R0
    inv2G0 = 0.5 / G0
    kd0 = MAT[0, MKM] / (0.5 * NC)   # K_i / D for an element with all its neighbours
    w0 = kd0 * c0 * A0               # its corrector weight, and 1 / (1 + NC w0)
    iw0 = 1.0 / (1.0 + w0 * NC)
    ivd0 = 1.0 / (2.0 * R0 * dt)     # 1 / ((R_i + R_j) dt)
    m0 = E[EMASS, 0]
    J0 = E[EJ, 0]
    im0 = 1.0 / E[EMASS, 0]
    iJ0 = 1.0 / E[EJ, 0]
    rv0 = R0 * MAT[0, MRHO] * im0    # R_i / volume_i
    S0 = PF[PAREA, 0] if PF.shape[1] > 0 else 0.0   # one face area
    tvisc = ctrl[C_TVISC]
    cvn0 = ctrl[C_PMOD] * tvisc * ivd0   # the pair dashpot's normal and shear coefficients
    cvt0 = 2.0 * G0 * tvisc * ivd0
    return (G0, A0, R0, c0, k0, invR0, inv2G0, kd0, w0, iw0, ivd0, m0, J0, im0, iJ0, rv0, S0,
            0.5 * S0, cvn0, cvt0)


# >>> part footer
__all__ = [n for n in dir() if not n.startswith("__")]
# <<< part footer
