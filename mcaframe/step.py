"""The MCA time step, as the source that :func:`mcaframe.kernel.compose` specialises.

``run_steps`` advances the state by up to ``nsteps`` time steps.  The families that are off
(``law = "none"``) are compile-time ``False`` here and their branches are removed; law
*parameters* are runtime arrays.

One time step (seed eqs. 1-6; ``shared/reference/mca_formalism.md`` sections 2-8):

1. half kick, drift (velocity Verlet for translation and rotation), boundary velocities;
2. pair kinematics: length change ``dr``, axis rotation ``dphi`` (minimum image in x, y);
3. mean-stress increment ``dsm_i`` of every element from
   ``dsm_i = Km_i * dtheta_i(de_ij(dsm_i, dsm_j))`` with the free-surface correction (section 3.3):
   a predictor that assumes the neighbours' increments equal the element's own (exact for
   homogeneous deformation), then ``n_iter - 1`` block-Jacobi corrector sweeps;
4. pair update: the strain increment is split between the halves by force equality (section
   2.1), ``sigma_ij += 2 G de_ij + A dsm_i``, shear split (2.2) with ``tau = 2 G gamma``
   (tensorial gamma; equivalent to the paper's ``tau = G gamma_eng``); unbonded pairs follow the
   contact rules: compression only, tension up to the adhesion traction, friction limit; the
   pair dashpot; without plasticity and fracture laws, also the pair forces and torques;
5. element stress tensor (seed eq. 3), mean stress, von Mises stress; plastic return (plasticity
   law) giving the factor that scales the element's pair-stress deviators and sigma_zz (Wilkins).
   Without plasticity, fracture and adhesion laws nothing in the step reads these, and the pass
   runs on the last step of a call only (``STRESS_EACH_STEP``);
6. with a plasticity or fracture law: the scaling of the yielded elements' halves, the fracture
   check (fracture law) turning bonds into unbonded pairs, the pair forces and torques;
7. gather forces per element (CSR, no atomics), second half kick, reactions and work; fused
   with it, pass 1 of the next step.  With 2 mean-stress sweeps a step is thus 7 loops (6
   without plasticity and fracture; 5 also without adhesion, pass 5 then running on a call's
   last step only), plus one drift loop at the start of each call.  Without plasticity the
   pair halves are kept as one copy (``EQUAL_HALVES``), copied to the j-half rows at the end;
   when also every pair is bonded (``FASTB``), passes 3 and 4 skip the contact states.

(Writing the forces in pass 4 for every scene, and leaving pass 6 only the pairs it changes,
measured 5 % slower on the asperity scene, so pass 6 keeps them when it runs.)

This module is a template: the block between the ``>>> configuration`` markers names the laws
and the switches.  ``compose`` writes a copy with that block filled in (one file per law
combination, under the kernel cache folder) so that Numba can cache the compiled kernel on disk;
imported as it stands, the module is the elastic kernel.  Law functions are globals here, so
Numba freezes them at compile time and removes the branches of families that are off.
"""
import math

import llvmlite.binding as _llvm
import numba as nb
import numpy as np

# LLVM's loop vectoriser gives up on a loop that needs more run-time overlap checks between its
# arrays than these budgets (8 and 128); _bonded_rows streams 20 rows (~200 checks, a few
# instructions per block of KBLK pairs).  Process-wide LLVM options, set before any kernel is
# compiled; the step template's hash (kernel.py) covers them.
_llvm.set_option("", "-runtime-memory-check-threshold=256")
_llvm.set_option("", "-vectorize-memory-check-threshold=256")

from mcaframe.layout import (
    AADH, ACONT, AREL, ADAMP, AFRAC, AFRIC, APLAS, ARXD, ARXF, ARYD, ARYF, AWEXT, AWINT, ABROKEN,
    BC_ROT, BC_X, BC_Y, EBCVX, EBCVY, EDSM, EDSMN, EEFREE, EEPS, EFX, EFY, EJ, EMASS, EMSC, EMZ,
    EOM, ERAD, ESEQ, ESM, ESXX, ESXY, ESYY, ESZZ, ETH, EVX, EVY, EX, EX0, EY, EY0, IBC, IBODY,
    IGROUP, IMAT, MA, MG, MK, MKM, MRHO, MWP, MWZ, MZZ, NC, OPEN, PAREA, PDPHI, PDR, PEA, PEB, PFX, PFY,
    PGAP, PMA, PMB, PNX, PNY, PRP, PSA, PSB, PTA, PTB, PVN, PVT, QI, QJ, QSTATE, QSUB, TOUCHING,
)

BONDED, UNBONDED = 1, 2
FACE = 2.0 / math.sqrt(3.0)   # face separation per pair opening across a close-packed face
FIXED, DRIVEN = 1, 2

# control vector (runtime scalars)
(C_LX, C_LY, C_RAMP, C_NITER, C_TVISC, C_SKIN2, C_ADH_INTER, C_DRAG, C_PMOD, C_STOP_BREAK,
 C_NCH, C_ALLB) = range(12)
N_CTRL = 12
# pairs or elements per block of passes 2, 4 and 7 (6 scratch rows of 4 KiB per chunk: they stay
# in L1)
KBLK = 512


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
def _noop_scalar(a, p):
    return 0.0


@nb.njit(inline="always")
def _noop_fric(sig, tau, p):
    return 0.0


@nb.njit(inline="always")
def _noop_frac(sa, sb, ta, tb, smi, smj, seqi, seqj, p):
    return False


# >>> configuration (kernel.compose replaces this block)
PLAST = FRAC = ADH = FRIC = SECANT = UNIFORM = False
MANY = True
PARALLEL = CACHE = False
yield_fn = hard_fn = trac_fn = pot_fn = _noop_scalar
break_fn = _noop_frac
fric_fn = _noop_fric
# <<< configuration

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


@nb.njit(inline="always")
def _min_image_sel(d, L, iL, hL):
    """_min_image without branches (a select), for the vectorised kinematics: ``L`` the period
    (1 when none), ``iL`` its inverse, ``hL`` half of it (inf when not periodic).  It rounds
    d / L as d * (1 / L); the image differs from _min_image's only when d / L + 1/2 lies within
    an ulp of an integer, i.e. for a pair about half a period long, which no lattice pair is."""
    e = d - L * math.floor(d * iL + 0.5)
    return e if abs(d) > hL else d


@nb.njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _kinematics_rows(dxs, dys, nx_, ny_, dphi, dr, rp, dots, Lx1, Ly1, iLx, iLy, hx, hy):
    """Pass 2 on contiguous rows (a chunk of pairs): from the pair vectors (dxs, dys) the new
    length rp, its change dr, the unit normal (nx_, ny_) and the axis rotation dphi from the old
    normal.  Branch-free, so that LLVM vectorises it: the small-angle series for
    dphi = asin(n_old x n_new) is written for every pair, and the pairs that rotated by more than
    0.014 rad (dot product <= 0.9999; counted and returned) get atan2 in a fix-up loop, from
    the cross product left in ``dxs`` and the dot product left in ``dots`` (both float64 rows,
    so float32 storage gets the same atan2 as before)."""
    bad = 0
    for p in range(dxs.shape[0]):
        dx = _min_image_sel(dxs[p], Lx1, iLx, hx)
        dy = _min_image_sel(dys[p], Ly1, iLy, hy)
        r = math.sqrt(dx * dx + dy * dy)
        ir = 1.0 / r
        nx = dx * ir
        ny = dy * ir
        ox = nx_[p]
        oy = ny_[p]
        cr = ox * ny - oy * nx
        dt_ = ox * nx + oy * ny
        bad += 0 if dt_ > 0.9999 else 1
        # small rotation of the pair axis: asin(c) = c + c^3/6 + 3 c^5/40 + O(c^7), c < 0.015
        # (overwritten by atan2 in the fix-up loop where the rotation is larger)
        dphi[p] = cr * (1.0 + cr * cr * (1.0 / 6.0 + 0.075 * cr * cr))
        dots[p] = dt_
        dxs[p] = cr
        dr[p] = r - rp[p]
        rp[p] = r
        nx_[p] = nx
        ny_[p] = ny
    return bad



@nb.njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _bonded_rows(dsi, dsj, omi, omj, dr_, psa, pea, peb, prp, pdphi, pta, pvn, pvt, pnx, pny,
                 pfx, pfy, pma, pmb, ed, dt, k0, A0, c0, invR0, G0, R0, cvn0, cvt0, hS0, S0):
    """Pass 4 on contiguous rows for bonded pairs of one material and element size with equal
    halves (FASTB): the elastic update of the general loop without contact rules, the pair
    dashpot and the pair force.  ``dsi, dsj, omi, omj`` are the two elements' mean-stress
    increments and spins, gathered; ``ed`` receives each pair's dashpot dissipation (no sum
    here: a floating-point sum in the loop would stop LLVM vectorising it).  Without damping
    (cvn0 = cvt0 = 0) the dashpot terms are zeros."""
    for q in range(dr_.shape[0]):
        dr = dr_[q]
        di = dsi[q]
        dea = (k0 * dr + A0 * (dsj[q] - di)) * c0
        deb = dr * invR0 - dea
        sa = psa[q] + (2.0 * G0 * dea + A0 * di)
        ea = pea[q] + dea
        eb = peb[q] + deb
        pea[q] = ea
        peb[q] = eb
        qa = R0 * (1.0 + ea)
        qb = R0 * (1.0 + eb)
        dl = prp[q] * pdphi[q] - (qa * omi[q] + qb * omj[q]) * dt
        # equal halves: dga = dgb = dl / (qa + qb)
        ta = pta[q] + 2.0 * G0 * (dl / (qa + qb))
        psa[q] = sa
        pta[q] = ta
        # the Kelvin-Voigt dashpot (_dashpot), trapezoidal dissipation
        sv = cvn0 * dr
        tv = cvt0 * dl
        ed[q] = hS0 * ((pvn[q] + sv) * dr + (pvt[q] + tv) * dl)
        pvn[q] = sv
        pvt[q] = tv
        sbar = sa + pvn[q]
        tbar = ta + pvt[q]
        # the pair force (_pair_force)
        nx = pnx[q]
        ny = pny[q]
        pfx[q] = S0 * (sbar * nx - tbar * ny)
        pfy[q] = S0 * (sbar * ny + tbar * nx)
        pma[q] = qa * S0 * tbar
        pmb[q] = qb * S0 * tbar


@nb.njit(inline="always")
def _min_image_exact(d, L, L1):
    """_min_image as a select (``L1`` = L, or 1 when not periodic): the same division and
    floor, evaluated for every element, so that a vectorised loop gives _min_image's values."""
    e = d - L1 * math.floor(d / L1 + 0.5)
    return e if (L > 0.0 and abs(d) > 0.5 * L) else d


@nb.njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _element_rows(fx_, fy_, mz_, vx_, vy_, om_, efx, efy, emz, bcvx, bcvy, x_, y_, th_, x0_, y0_,
                 bc_, wi, we, wd, dt, drag, th_full, th_next, last, Lx, Ly, skin2, m, J, im, iJ):
    """Pass 7 on contiguous rows of elements of one material and size (UNIFORM: mass m,
    inertia J and their inverses): from the gathered pair forces (fx_, fy_, mz_), the
    trapezoidal work of the internal forces over the drift (into ``wi``; the prescribed
    components' share into ``we``; the drag's dissipation into ``wd``: no sums here, a
    floating-point sum in the loop would stop LLVM vectorising it), the second half kick or the
    prescribed motion, and unless ``last`` the next step's half kick and drift (_kick_drift) --
    the arithmetic of the element loop, branches written as selects.  Returns how many elements
    moved more than half the skin.

    With float32 storage, the half-step velocity and the force between the second half kick and
    the next drift stay in float64 here (the element loop read them back, rounded, from the
    rows; reading them back costs 2-3 % of the float64 step).  So float32 runs differ from the
    element loop's at float32 rounding, and so does a run split into calls differently (every
    call ends with a stored state); float64 runs are bit-identical."""
    moved = 0
    Lx1 = Lx if Lx > 0.0 else 1.0
    Ly1 = Ly if Ly > 0.0 else 1.0
    hdt = 0.5 * dt
    for q in range(fx_.shape[0]):
        fx = fx_[q]
        fy = fy_[q]
        mz = mz_[q]
        vx = vx_[q]
        vy = vy_[q]
        om = om_[q]
        wx = 0.5 * (efx[q] + fx) * vx * dt
        wy = 0.5 * (efy[q] + fy) * vy * dt
        wz = 0.5 * (emz[q] + mz) * om * dt
        wi[q] = wx + wy + wz
        bc = bc_[q]
        bx = (bc & BC_X) != 0
        by = (bc & BC_Y) != 0
        br = (bc & BC_ROT) != 0
        we[q] = (wx if bx else 0.0) + (wy if by else 0.0) + (wz if br else 0.0)
        wd[q] = ((0.0 if bx else drag * m * vx * vx * dt) + (0.0 if by else drag * m * vy * vy * dt)
                 + (0.0 if br else drag * J * om * om * dt))
        efx[q] = fx
        efy[q] = fy
        emz[q] = mz
        vx1 = bcvx[q] * th_full if bx else vx + 0.5 * dt * (fx * im - drag * vx)
        vy1 = bcvy[q] * th_full if by else vy + 0.5 * dt * (fy * im - drag * vy)
        om1 = 0.0 if br else om + 0.5 * dt * (mz * iJ - drag * om)
        if last:
            vx_[q] = vx1
            vy_[q] = vy1
            om_[q] = om1
        else:
            vx2 = bcvx[q] * th_next if bx else vx1 + hdt * (fx * im - drag * vx1)
            vy2 = bcvy[q] * th_next if by else vy1 + hdt * (fy * im - drag * vy1)
            om2 = 0.0 if br else om1 + hdt * (mz * iJ - drag * om1)
            vx_[q] = vx2
            vy_[q] = vy2
            om_[q] = om2
            x = x_[q] + dt * vx2
            y = y_[q] + dt * vy2
            x_[q] = x
            y_[q] = y
            th_[q] = th_[q] + dt * om2
            ddx = _min_image_exact(x - x0_[q], Lx, Lx1)
            ddy = _min_image_exact(y - y0_[q], Ly, Ly1)
            moved += 1 if ddx * ddx + ddy * ddy > skin2 else 0
    return moved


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
def _kick_drift(E, EI, i, dt, drag, th_half, Lx, Ly, skin2, im, iJ):
    """Half kick and drift of element i (inverse mass ``im``, inverse moment of inertia ``iJ``);
    1 if it moved more than half the skin since the last neighbour rebuild."""
    bc = EI[IBC, i]
    hdt = 0.5 * dt
    if bc & BC_X:
        E[EVX, i] = E[EBCVX, i] * th_half
    else:
        E[EVX, i] += hdt * (E[EFX, i] * im - drag * E[EVX, i])
    if bc & BC_Y:
        E[EVY, i] = E[EBCVY, i] * th_half
    else:
        E[EVY, i] += hdt * (E[EFY, i] * im - drag * E[EVY, i])
    if bc & BC_ROT:
        E[EOM, i] = 0.0
    else:
        E[EOM, i] += hdt * (E[EMZ, i] * iJ - drag * E[EOM, i])
    E[EX, i] += dt * E[EVX, i]
    E[EY, i] += dt * E[EVY, i]
    E[ETH, i] += dt * E[EOM, i]
    ddx = _min_image(E[EX, i] - E[EX0, i], Lx)
    ddy = _min_image(E[EY, i] - E[EY0, i], Ly)
    return 1 if ddx * ddx + ddy * ddy > skin2 else 0


@nb.njit(inline="always")
def _dashpot(PF, p, dr, dl, cn, ct, hS):
    """Kelvin-Voigt pair dashpot of a touching pair over this step's motion (dr, dl):
    sigma_v = cn dr, tau_v = ct dl with cn = M_p tvisc / ((R_i + R_j) dt) (P-wave modulus) and
    ct = (G_i + G_j) tvisc / ((R_i + R_j) dt) (relaxation time tvisc); hS = S / 2.  Stores its
    stresses for the force pass and returns the dissipation, trapezoidal like the internal work
    (last step's dashpot stress at the start of the step, this step's at its end)."""
    sv = cn * dr
    tv = ct * dl
    e = hS * ((PF[PVN, p] + sv) * dr + (PF[PVT, p] + tv) * dl)
    PF[PVN, p] = sv
    PF[PVT, p] = tv
    return e


@nb.njit(inline="always")
def _add_half_strains(PF, p, dea, deb, Ri, Rj):
    """Add this step's normal strains to the pair's two halves; return their lever arms
    q = R (1 + eps), which carry the shear force's torque."""
    ea = PF[PEA, p] + dea
    eb = PF[PEB, p] + deb
    PF[PEA, p] = ea
    PF[PEB, p] = eb
    return Ri * (1.0 + ea), Rj * (1.0 + eb)


@nb.njit(inline="always")
def _pair_force(PF, p, S, sbar, tbar, qa, qb):
    """Pair force on element i, S (sbar n + tbar t) with t = (-n_y, n_x), and the torques on
    i and j (lever arms qa, qb) from the pair's mean normal and shear stresses."""
    nx = PF[PNX, p]
    ny = PF[PNY, p]
    PF[PFX, p] = S * (sbar * nx - tbar * ny)
    PF[PFY, p] = S * (sbar * ny + tbar * nx)
    PF[PMA, p] = qa * S * tbar
    PF[PMB, p] = qb * S * tbar


@nb.njit(inline="always")
def _gather_forces(PF, off, adj, i):
    """Force and torque on element i from its pairs (the pair rows hold the force on the
    pair's first element, and each end's torque)."""
    fx = 0.0
    fy = 0.0
    mz = 0.0
    for k in range(_u(off[i]), _u(off[i + 1])):
        p = adj[0, k]
        if p >= 0:
            fx += PF[PFX, p]
            fy += PF[PFY, p]
            mz += PF[PMA, p]
        else:
            p = -p - 1
            fx -= PF[PFX, p]
            fy -= PF[PFY, p]
            mz += PF[PMB, p]
    return fx, fy, mz


@nb.njit(inline="always")
def adh_active(bi, bj, ctrl):
    if not ADH:
        return False
    if ctrl[C_ADH_INTER] > 0.5 and bi == bj:
        return False
    return True

@nb.njit(parallel=PARALLEL, cache=CACHE, fastmath=False, nogil=True, error_model="numpy")
def run_steps(nsteps, dt, step0, E, EI, PF, PI, off, adj, MAT, ctrl, pl_p, fr_p, ad_p, fc_p,
              acc):
    """Advance up to ``nsteps`` steps; return the number done (stops early when an element
    moved more than half the Verlet skin since the last neighbour rebuild, or a bond broke
    and ``ctrl`` asks for event frames)."""
    N = E.shape[1]
    P = PF.shape[1]
    Lx = ctrl[C_LX]
    Ly = ctrl[C_LY]
    tr = ctrl[C_RAMP]
    n_iter = max(int(ctrl[C_NITER]), 1)
    tvisc = ctrl[C_TVISC]
    skin2 = ctrl[C_SKIN2]
    drag = ctrl[C_DRAG]
    dragging = drag != 0.0
    done = 0
    if N == 0:
        return nsteps
    # UNIFORM (compile-time): one material and one element size, as in every scene cut from one
    # lattice; the pair coefficients below are then constants of the call, without divisions
    # or material lookups in the loops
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
    im0 = 1.0 / E[EMASS, 0]          # equal masses and inertias (checked by the integrator)
    iJ0 = 1.0 / E[EJ, 0]
    rv0 = R0 * MAT[0, MRHO] * im0    # R_i / volume_i
    S0 = PF[PAREA, 0] if P > 0 else 0.0   # one face area (checked by the integrator)
    hS0 = 0.5 * S0
    cvn0 = ctrl[C_PMOD] * tvisc * ivd0   # the pair dashpot's normal and shear coefficients
    cvt0 = 2.0 * G0 * tvisc * ivd0
    # every loop over elements or pairs runs as `for ch in loop(nch)` over contiguous chunks,
    # each a plain serial loop: Numba's parfor lowering of the bare loop bodies ran 25 % slower
    # on one thread than the serial kernel; the chunked form matches it (benchmarks/README.md)
    # (the chunk count comes in ctrl: nb.get_num_threads() here would stop Numba caching the
    # kernel on disk)
    nch = max(int(ctrl[C_NCH]), 1) if PARALLEL else 1
    # every pair bonded (see FASTB; set by the integrator before each call: a check here
    # would be one more parallel region, +14 % compile time of the parallel kernel)
    allb = FASTB and ctrl[C_ALLB] > 0.5
    # pass 2's periodic images without branches (see _min_image_sel) and its scratch rows (one
    # allocation per call, not per step: a call runs up to an output row of steps)
    Lx1 = Lx if Lx > 0.0 else 1.0
    Ly1 = Ly if Ly > 0.0 else 1.0
    iLx = 1.0 / Lx1
    iLy = 1.0 / Ly1
    hx = 0.5 * Lx if Lx > 0.0 else math.inf
    hy = 0.5 * Ly if Ly > 0.0 else math.inf
    # passes 2, 4 (all bonded) and 7 (UNIFORM) work through each chunk in blocks of KBLK pairs or
    # elements: the indirect loads into scratch rows per chunk, which stay in L1 (full-length
    # rows were written back to L3 and fetched again every step), then a row function that LLVM
    # vectorises (_kinematics_rows, _bonded_rows, _element_rows)
    KT = np.empty((nch, 6, KBLK))
    # (with an adhesion law, KR carries each half's mean-stress change released in pass 4,
    # which pass 5 books per element)
    KR = np.empty((2, P if ADH else 0))
    moved = 0
    for step in range(nsteps):
        # time from the step count, so any chunking of a run gives the same numbers
        t = (step0 + step) * dt
        th_half = _ramp(t + 0.5 * dt, tr)
        th_full = _ramp(t + dt, tr)
        # ---- 1. half kick + drift (first step of the call; later steps drift in pass 7) ---
        if step == 0:
            moved = 0
            for ch in loop(nch):
                lo, hi = _span(ch, N, nch)
                for i in range(lo, hi):
                    i = _nonneg(i)
                    if UNIFORM:
                        moved += _kick_drift(E, EI, i, dt, drag, th_half, Lx, Ly, skin2, im0, iJ0)
                    else:
                        moved += _kick_drift(E, EI, i, dt, drag, th_half, Lx, Ly, skin2,
                                             1.0 / E[EMASS, i], 1.0 / E[EJ, i])
        # ---- 2. pair kinematics -------------------------------------------------------
        # per block of a chunk: the pair vectors (the indirect loads), then the arithmetic over
        # contiguous rows in _kinematics_rows, which LLVM vectorises (it does not vectorise a
        # loop that has both); pairs that rotated by more than the small-angle series covers
        # get atan2 after it
        for ch in loop(nch):
            lo, hi = _span(ch, P, nch)
            kt = KT[ch]
            for b0 in range(lo, hi, KBLK):
                b1 = min(b0 + KBLK, hi)
                nk = b1 - b0
                for q in range(nk):
                    q = _nonneg(q)
                    p = _nonneg(b0 + q)
                    i = _u(PI[QI, p])
                    j = _u(PI[QJ, p])
                    kt[0, q] = E[EX, j] - E[EX, i]
                    kt[1, q] = E[EY, j] - E[EY, i]
                    if ADH:
                        KR[0, p] = 0.0
                        KR[1, p] = 0.0
                nbad = _kinematics_rows(kt[0, :nk], kt[1, :nk], PF[PNX, b0:b1], PF[PNY, b0:b1],
                                        PF[PDPHI, b0:b1], PF[PDR, b0:b1], PF[PRP, b0:b1],
                                        kt[2, :nk], Lx1, Ly1, iLx, iLy, hx, hy)
                if nbad > 0:
                    for q in range(nk):
                        q = _nonneg(q)
                        if not kt[2, q] > 0.9999:
                            PF[PDPHI, _nonneg(b0 + q)] = math.atan2(kt[0, q], kt[2, q])
        # ---- 3. mean-stress increments (block Jacobi, warm start) ---------------------
        if MANY:
            for it in range(n_iter):
                # ping-pong buffers, arranged so that the last sweep writes EDSM
                # (unsigned, like the state indices: inside a parallel region LLVM cannot see
                # that these row numbers are >= 0)
                dst = _u(EDSM if (n_iter - 1 - it) % 2 == 0 else EDSMN)
                src = _u(EDSMN if dst == EDSM else EDSM)
                for ch in loop(nch):
                    lo, hi = _span(ch, N, nch)
                    for i in range(lo, hi):
                        i = _nonneg(i)
                        if UNIFORM:
                            # c, 2G/R and A are constants: sum first, scale once
                            q = 0.0
                            qdr = 0.0
                            ssrc = 0.0
                            nb_ = 0
                            # (two loops, not one with both branches: -11 % for the pass)
                            if it != 1:
                                # (sweep 1 takes q from the predictor, below)
                                for k in range(_u(off[i]), _u(off[i + 1])):
                                    p, side = _adjacent(adj, k)
                                    # (all bonded, see FASTB: every pair touches)
                                    if not (FASTB and allb) and not _touching(PI, p):
                                        continue
                                    qdr += PF[PDR, p]
                                    if not EQUAL_HALVES:
                                        dsab = PF[PSB, p] - PF[PSA, p]
                                        q += dsab if side == 0 else -dsab
                                    nb_ += 1
                            if it > 0:
                                for k in range(_u(off[i]), _u(off[i + 1])):
                                    if not (FASTB and allb):
                                        p, side = _adjacent(adj, k)
                                        if not _touching(PI, p):
                                            continue
                                    ssrc += E[src, _u(adj[1, k])]
                                    if it == 1:
                                        nb_ += 1
                            q += k0 * qdr
                            nmiss = NC - nb_
                            kd = kd0
                            if nmiss > 0:
                                kd = MAT[0, MKM] / (0.5 * NC + nmiss * A0 * MAT[0, MKM] * inv2G0)
                            if it == 0:
                                # predictor: neighbours assumed to change their mean stress like
                                # this element (exact for homogeneous deformation); with equal
                                # neighbours their terms cancel
                                dsm = kd * c0 * q
                            else:
                                # sweep 1 reads the predictor kd c0 q of this element from its
                                # source buffer (the buffer sweep 0 wrote)
                                pre = E[src, i] if it == 1 else kd * c0 * q
                                if nmiss == 0:
                                    dsm = (pre + w0 * ssrc) * iw0
                                else:
                                    dsm = (pre + kd * c0 * A0 * ssrc) / (1.0 + kd * c0 * A0 * nb_)
                            E[dst, i] = dsm
                            if it == n_iter - 1 and not STRESS_EACH_STEP:
                                # sigma_zz follows the mean-stress increment (plane strain;
                                # here when pass 5 does not run every step)
                                E[ESZZ, i] += MAT[0, MZZ] * dsm
                            continue
                        mi = _u(EI[IMAT, i])
                        Gi = MAT[mi, MG]
                        Ai = MAT[mi, MA]
                        Ki = MAT[mi, MKM]
                        Ri = E[ERAD, i]
                        num = 0.0
                        csum = 0.0
                        nb_ = 0
                        for k in range(_u(off[i]), _u(off[i + 1])):
                            p, side = _adjacent(adj, k)
                            if not _touching(PI, p):
                                continue
                            j = _u(adj[1, k])
                            if side == 0:
                                s_own = PF[PSA, p]
                                s_oth = PF[RSB, p]
                            else:
                                s_own = PF[RSB, p]
                                s_oth = PF[PSA, p]
                            mj = _u(EI[IMAT, j])
                            Gj = MAT[mj, MG]
                            Rj = E[ERAD, j]
                            c = 1.0 / (2.0 * Gi + 2.0 * Gj * Ri / Rj)
                            num += c * (s_oth - s_own + 2.0 * Gj * PF[PDR, p] / Rj)
                            if it == 0:
                                # predictor: neighbours assumed to change their mean stress
                                # like this element (exact for homogeneous deformation)
                                csum += c * (Ai - MAT[mj, MA])
                            else:
                                num += c * MAT[mj, MA] * E[src, j]
                                csum += c * Ai
                            nb_ += 1
                        nmiss = NC - nb_
                        if nmiss < 0:
                            nmiss = 0
                        D = 0.5 * NC + nmiss * Ai * Ki / (2.0 * Gi)
                        kd = Ki / D
                        dsm = kd * num / (1.0 + kd * csum)
                        E[dst, i] = dsm
                        if it == n_iter - 1 and not STRESS_EACH_STEP:
                            E[ESZZ, i] += MAT[mi, MZZ] * dsm
        # ---- 4. pair update: elastic trial + contact rules -----------------------------
        e_cont = 0.0
        e_fric = 0.0
        e_adh = 0.0
        e_rel = 0.0
        e_damp = 0.0
        for ch in loop(nch):
            lo, hi = _span(ch, P, nch)
            if FASTB and allb:
                # bonded pairs of one material and size, equal halves: the elastic update below
                # without contact rules (same equations, A = A_i = A_j, G, R constants), per
                # block: the element values into scratch rows (the indirect loads), then
                # _bonded_rows over contiguous rows, which LLVM vectorises
                kt = KT[ch]
                for b0 in range(lo, hi, KBLK):
                    b1 = min(b0 + KBLK, hi)
                    nk = b1 - b0
                    for q in range(nk):
                        q = _nonneg(q)
                        p = _nonneg(b0 + q)
                        i = _u(PI[QI, p])
                        j = _u(PI[QJ, p])
                        kt[0, q] = E[EDSM, i] if MANY else 0.0
                        kt[1, q] = E[EDSM, j] if MANY else 0.0
                        kt[2, q] = E[EOM, i]
                        kt[3, q] = E[EOM, j]
                    _bonded_rows(kt[0, :nk], kt[1, :nk], kt[2, :nk], kt[3, :nk], PF[PDR, b0:b1],
                                 PF[PSA, b0:b1], PF[PEA, b0:b1], PF[PEB, b0:b1], PF[PRP, b0:b1],
                                 PF[PDPHI, b0:b1], PF[PTA, b0:b1], PF[PVN, b0:b1],
                                 PF[PVT, b0:b1], PF[PNX, b0:b1], PF[PNY, b0:b1], PF[PFX, b0:b1],
                                 PF[PFY, b0:b1], PF[PMA, b0:b1], PF[PMB, b0:b1], kt[4, :nk],
                                 dt, k0, A0, c0, invR0, G0, R0, cvn0, cvt0, hS0, S0)
                    if tvisc > 0.0:
                        # (in pair order, as the general loop adds them)
                        for q in range(nk):
                            e_damp += kt[4, _nonneg(q)]
                continue
            for p in range(lo, hi):
                p = _nonneg(p)
                st = PI[QSTATE, p]
                i = _u(PI[QI, p])
                j = _u(PI[QJ, p])
                S = S0 if UNIFORM else PF[PAREA, p]
                dr = PF[PDR, p]
                if st == UNBONDED and PI[QSUB, p] == OPEN:
                    # opening branch: the pair holds the adhesion traction of its gap.  The law
                    # sees the separation of a close-packed face, u = h * 2/sqrt(3) (the pairs
                    # across such a face are inclined at 60 degrees), so that a face has the
                    # law's range, peak traction and work per area.
                    h0 = PF[PGAP, p]
                    h1 = h0 + dr
                    PF[PGAP, p] = h1
                    s_old_a = PF[PSA, p]
                    s_old_b = PF[RSB, p]
                    adh = adh_active(EI[IBODY, i], EI[IBODY, j], ctrl)
                    u0 = max(h0, 0.0) * FACE
                    u1 = max(h1, 0.0) * FACE
                    sig = 0.0
                    if adh:
                        # the law's own work, exact (also on re-contact: the energy returns)
                        e_adh += S / FACE * (pot_fn(u1, ad_p) - pot_fn(u0, ad_p))
                    if h1 <= 0.0:
                        PI[QSUB, p] = TOUCHING        # re-contact: elastic branch from zero stress
                        PF[PGAP, p] = 0.0
                        if tvisc > 0.0:
                            Ri = E[ERAD, i]
                            Rj = E[ERAD, j]
                            dl = PF[PRP, p] * PF[PDPHI, p] - (Ri * (1.0 + PF[PEA, p]) * E[EOM, i]
                                                              + Rj * (1.0 + PF[PEB, p]) * E[EOM, j]) * dt
                            ivd = tvisc / ((Ri + Rj) * dt)
                            e_damp += _dashpot(PF, p, dr, dl, ctrl[C_PMOD] * ivd,
                                               (MAT[EI[IMAT, i], MG] + MAT[EI[IMAT, j], MG]) * ivd,
                                               0.5 * S)
                    elif adh:
                        if SECANT and abs(u1 - u0) > 1e-9 * (u0 + u1) + 1e-300:
                            # piecewise-constant laws (Dugdale): the secant over the step, so
                            # a step that jumps past the range still does the work sigma_0 delta
                            sig = (pot_fn(u1, ad_p) - pot_fn(u0, ad_p)) / (u1 - u0)
                        else:
                            # smooth laws: the traction at the current gap (no lag, no
                            # negative damping)
                            sig = trac_fn(u1, ad_p)
                    # the halves' stress changes with their strains frozen (massless half
                    # springs): book the change of their elastic energy (release at the end
                    # of the range), mean-stress term included
                    Gi = MAT[EI[IMAT, i], MG]
                    Gj = MAT[EI[IMAT, j], MG]
                    ki = MAT[EI[IMAT, i], MA] / MAT[EI[IMAT, i], MWP] if MANY else 0.0
                    kj = MAT[EI[IMAT, j], MA] / MAT[EI[IMAT, j], MWP] if MANY else 0.0
                    smi = E[ESM, i]
                    smj = E[ESM, j]
                    smi2 = smi + MAT[EI[IMAT, i], MWP] * (sig - s_old_a)
                    smj2 = smj + MAT[EI[IMAT, j], MWP] * (sig - s_old_b)
                    rel_a = S * E[ERAD, i] / (4.0 * Gi) * (s_old_a * s_old_a - sig * sig
                                                          - ki * (smi * smi - smi2 * smi2))
                    rel_b = S * E[ERAD, j] / (4.0 * Gj) * (s_old_b * s_old_b - sig * sig
                                                          - kj * (smj * smj - smj2 * smj2))
                    e_rel += rel_a + rel_b
                    if ADH:
                        # each half's share of its element's mean-stress change: two halves of
                        # one element released in the same step change it together, and pass 5
                        # books the cross term of the -(A/w_p) sigma_m^2 energy that the two
                        # bookings above, each from the same sigma_m, leave out
                        KR[0, p] = smi2 - smi
                        KR[1, p] = smj2 - smj
                    PF[PSA, p] = sig
                    PF[PTA, p] = 0.0
                    if not EQUAL_HALVES:
                        PF[PSB, p] = sig
                        PF[PTB, p] = 0.0
                    if FORCES_IN_4:
                        sbar = sig
                        tbar = 0.0
                        if tvisc > 0.0 and PI[QSUB, p] == TOUCHING:
                            sbar += PF[PVN, p]
                            tbar = PF[PVT, p]
                        _pair_force(PF, p, S, sbar, tbar, E[ERAD, i] * (1.0 + PF[PEA, p]),
                                    E[ERAD, j] * (1.0 + PF[PEB, p]))
                    continue
                dsi = E[EDSM, i] if MANY else 0.0
                dsj = E[EDSM, j] if MANY else 0.0
                sa = PF[PSA, p]
                sb = PF[RSB, p]
                if UNIFORM:
                    Gi = G0
                    Gj = G0
                    Ai = A0
                    Aj = A0
                    Ri = R0
                    Rj = R0
                    dea = (sb - sa + k0 * dr + A0 * (dsj - dsi)) * c0
                    deb = dr * invR0 - dea
                    h2Gj = inv2G0
                    ivd = ivd0
                else:
                    mi = _u(EI[IMAT, i])
                    mj = _u(EI[IMAT, j])
                    Gi = MAT[mi, MG]
                    Gj = MAT[mj, MG]
                    Ai = MAT[mi, MA]
                    Aj = MAT[mj, MA]
                    Ri = E[ERAD, i]
                    Rj = E[ERAD, j]
                    dea = (sb - sa + 2.0 * Gj * dr / Rj + Aj * dsj - Ai * dsi) / (2.0 * Gi + 2.0 * Gj * Ri / Rj)
                    deb = (dr - Ri * dea) / Rj
                    h2Gj = 0.5 / Gj
                    ivd = 1.0 / ((Ri + Rj) * dt)
                sa += 2.0 * Gi * dea + Ai * dsi
                sb += 2.0 * Gj * deb + Aj * dsj
                qa, qb = _add_half_strains(PF, p, dea, deb, Ri, Rj)
                dl = PF[PRP, p] * PF[PDPHI, p] - (qa * E[EOM, i] + qb * E[EOM, j]) * dt
                ta = PF[PTA, p]
                tb = PF[RTB, p]
                dga = (qb * (tb - ta) + 2.0 * Gj * dl) / (2.0 * (Gi * qb + Gj * qa))
                dgb = (ta - tb + 2.0 * Gi * dga) * h2Gj    # equal shear stresses of the halves
                ta += 2.0 * Gi * dga
                tb += 2.0 * Gj * dgb
                if EQUAL_HALVES:
                    sb = sa    # (equal in exact arithmetic; one value, no round-off between them)
                    tb = ta
                if st == UNBONDED:
                    cap = 0.0
                    adh = adh_active(EI[IBODY, i], EI[IBODY, j], ctrl)
                    if adh:
                        cap = trac_fn(0.0, ad_p)
                    if sa > cap or sb > cap:
                        # tension beyond the sticking limit: open (gap starts at zero); both
                        # halves take the traction, so a half below it (plasticity scales the
                        # halves apart) gains energy, booked here too (negative)
                        vol = S * Ri
                        e_cont += vol * ((sa * sa - cap * cap) / (4.0 * Gi)
                                             + (sb * sb - cap * cap) / (4.0 * Gj)
                                             + (ta * ta) / (4.0 * Gi) + (tb * tb) / (4.0 * Gj))
                        PI[QSUB, p] = OPEN
                        PF[PGAP, p] = 0.0
                        sa = cap
                        sb = cap
                        ta = 0.0
                        tb = 0.0
                    else:
                        la = fric_fn(sa, ta, fc_p) if FRIC else 0.0
                        lb = fric_fn(sb, tb, fc_p) if FRIC else 0.0
                        if abs(ta) > la or abs(tb) > lb:
                            # slip: dissipation = limit stress x slip displacement x area
                            exa = max(abs(ta) - la, 0.0)
                            exb = max(abs(tb) - lb, 0.0)
                            slip = exa * qa / (2.0 * Gi) + exb * qb / (2.0 * Gj)
                            e_fric += S * 0.5 * (la + lb) * slip
                            ta = math.copysign(min(abs(ta), la), ta)
                            tb = math.copysign(min(abs(tb), lb), tb)
                PF[PSA, p] = sa
                PF[PTA, p] = ta
                if not EQUAL_HALVES:
                    PF[PSB, p] = sb
                    PF[PTB, p] = tb
                sbar = 0.5 * (sa + sb)
                tbar = 0.5 * (ta + tb)
                if tvisc > 0.0 and (st == BONDED or (st == UNBONDED and PI[QSUB, p] == TOUCHING)):
                    # the pair dashpot, here where this step's motion is at hand; the force pass
                    # adds its stresses to the pair force
                    e_damp += _dashpot(PF, p, dr, dl, ctrl[C_PMOD] * tvisc * ivd,
                                       (Gi + Gj) * tvisc * ivd, 0.5 * S)
                    sbar += PF[PVN, p]
                    tbar += PF[PVT, p]
                if FORCES_IN_4:
                    if st == BONDED or st == UNBONDED:
                        _pair_force(PF, p, S, sbar, tbar, qa, qb)
                    else:
                        PF[PFX, p] = 0.0
                        PF[PFY, p] = 0.0
                        PF[PMA, p] = 0.0
                        PF[PMB, p] = 0.0
        acc[ADAMP] += e_damp
        acc[ACONT] += e_cont
        acc[AFRIC] += e_fric
        acc[AADH] += e_adh
        acc[AREL] += e_rel
        # ---- 5. element stress, mean stress, von Mises, plastic return ------------------
        e_plas = 0.0
        e_relx = 0.0
        # (the step is known to be the call's last here unless a bond breaks in pass 6, which
        # needs a fracture law, and then this pass runs every step)
        stress_now = STRESS_EACH_STEP or step == nsteps - 1 or moved > 0
        if stress_now:
            for ch in loop(nch):
                lo, hi = _span(ch, N, nch)
                for i in range(lo, hi):
                    i = _nonneg(i)
                    mi = _u(EI[IMAT, i])
                    Gi = MAT[mi, MG]
                    Ri = E[ERAD, i]
                    rv = rv0 if UNIFORM else Ri * MAT[mi, MRHO] / E[EMASS, i]     # R_i / volume_i
                    sxx = 0.0
                    syy = 0.0
                    sxy = 0.0
                    ssum = 0.0
                    esum = 0.0
                    nb_ = 0
                    t_s = 0.0      # sums over the halves that the plastic return scales
                    t_s2 = 0.0
                    t_t2 = 0.0
                    t_n = 0
                    srw = 0.0      # S R of this element's halves (equal for all its pairs)
                    rsum = 0.0     # mean-stress changes of the halves released in pass 4
                    rsq = 0.0
                    rw = 0.0
                    for k in range(_u(off[i]), _u(off[i + 1])):
                        p, side = _adjacent(adj, k)
                        st = PI[QSTATE, p]
                        if st != BONDED and st != UNBONDED:
                            continue
                        if side == 0:
                            s = PF[PSA, p]
                            tau = PF[PTA, p]
                        else:
                            s = PF[RSB, p]
                            tau = PF[RTB, p]
                        # seed eq. 3 with the outward normal n = +-(nx, ny) and t = (-n_y, n_x): the
                        # products below are even in the sign of n; the tensor is symmetrised
                        nx = PF[PNX, p]
                        ny = PF[PNY, p]
                        nxx = nx * nx
                        nyy = ny * ny
                        nxy = nx * ny
                        w = S0 if UNIFORM else PF[PAREA, p]
                        sxx += w * (s * nxx - tau * nxy)
                        syy += w * (s * nyy + tau * nxy)
                        sxy += w * (s * nxy + 0.5 * tau * (nxx - nyy))
                        ssum += s
                        if ADH and MANY and st == UNBONDED:
                            dlt = KR[0, p] if side == 0 else KR[1, p]
                            rsum += dlt
                            rsq += dlt * dlt
                            rw = Ri * w
                        if st == BONDED or PI[QSUB, p] == TOUCHING:
                            e_own = PF[PEA, p] if side == 0 else PF[PEB, p]
                            esum += e_own
                            nb_ += 1
                            if PLAST:
                                t_s += s
                                t_s2 += s * s
                                t_t2 += (1.0 + e_own) * tau * tau    # shear lever arm q = R (1 + eps)
                                t_n += 1
                                srw = Ri * w
                    if ADH and MANY and rsq > 0.0:
                        # the release of pass 4 booked each half with the mean stress before the
                        # step; together they change sigma_m by rsum, and the energy
                        # -(S R A / (4 G w_p)) sigma_m^2 by the cross term as well (exact:
                        # (rsum^2 - rsq) times that factor)
                        e_relx += rw * MAT[mi, MA] / (4.0 * Gi * MAT[mi, MWP]) * (rsum * rsum - rsq)
                    sxx *= rv
                    syy *= rv
                    sxy *= rv
                    if MANY and STRESS_EACH_STEP:
                        E[ESZZ, i] += MAT[mi, MZZ] * E[EDSM, i]    # (else added in pass 3)
                    szz = E[ESZZ, i]
                    sm = MAT[mi, MWP] * ssum + MAT[mi, MWZ] * szz
                    m3 = (sxx + syy + szz) / 3.0
                    dxx = sxx - m3
                    dyy = syy - m3
                    dzz = szz - m3
                    seq = math.sqrt(1.5 * (dxx * dxx + dyy * dyy + dzz * dzz + 2.0 * sxy * sxy))
                    M = 1.0
                    if PLAST:
                        ep = E[EEPS, i]
                        sy = yield_fn(ep, pl_p)
                        if seq > sy:
                            # radial return with hardening: seq - 3G dep = sigma_y(ep + dep)
                            dep = (seq - sy) / (3.0 * Gi + hard_fn(ep, pl_p))
                            for _ in range(3):   # Newton refinement for nonlinear hardening
                                f = seq - 3.0 * Gi * dep - yield_fn(ep + dep, pl_p)
                                dep += f / (3.0 * Gi + hard_fn(ep + dep, pl_p))
                            if dep < 0.0:
                                dep = 0.0
                            snew = seq - 3.0 * Gi * dep
                            M = snew / seq
                            # dissipation = drop of the many-body elastic energy (see
                            # Integrator.elastic_energy) when the halves and sigma_zz are scaled
                            s2new = (t_n * sm * sm + 2.0 * sm * M * (t_s - t_n * sm)
                                     + M * M * (t_s2 - 2.0 * sm * t_s + t_n * sm * sm))
                            szz_new = sm + M * (szz - sm)
                            # the mean stress changes where the element lacks neighbours
                            ssum_new = ssum - t_s + t_n * sm + M * (t_s - t_n * sm)
                            sm_new = MAT[mi, MWP] * ssum_new + MAT[mi, MWZ] * szz_new
                            e_plas += srw / (4.0 * Gi) * (t_s2 + t_t2 - s2new - M * M * t_t2
                                                          + MAT[mi, MWZ] / MAT[mi, MWP] * (szz * szz - szz_new * szz_new)
                                                          - MAT[mi, MA] / MAT[mi, MWP] * (sm * sm - sm_new * sm_new))
                            E[EEPS, i] = ep + dep
                            E[ESZZ, i] = szz_new
                            sxx = m3 + M * (sxx - m3)
                            syy = m3 + M * (syy - m3)
                            sxy = M * sxy
                            seq = snew
                    E[EMSC, i] = M
                    E[ESXX, i] = sxx
                    E[ESYY, i] = syy
                    E[ESXY, i] = sxy
                    E[ESM, i] = sm
                    E[ESEQ, i] = seq
                    if nb_ < NC:
                        ef = (0.5 * NC * sm / MAT[mi, MKM] - esum) / (NC - nb_)
                        E[EEFREE, i] = min(max(ef, -0.2), 0.2)
                    else:
                        E[EEFREE, i] = 0.0
        acc[APLAS] += e_plas
        acc[AREL] += e_relx
        # ---- 6. plastic scaling of pair halves, fracture, pair forces -------------------
        nbroken = 0
        e_frac = 0.0
        if not FORCES_IN_4:
            for ch in loop(nch):
                lo, hi = _span(ch, P, nch)
                for p in range(lo, hi):
                    p = _nonneg(p)
                    st = PI[QSTATE, p]
                    i = _u(PI[QI, p])
                    j = _u(PI[QJ, p])
                    S = S0 if UNIFORM else PF[PAREA, p]
                    sa = PF[PSA, p]
                    sb = PF[RSB, p]
                    ta = PF[PTA, p]
                    tb = PF[RTB, p]
                    # written out, not _touching(PI, p): with the helper inlined here the serial
                    # elastic step measured 30 % slower (bench_passes / A-B of the two templates)
                    touching = st == BONDED or (st == UNBONDED and PI[QSUB, p] == TOUCHING)
                    if st != BONDED and st != UNBONDED:
                        PF[PFX, p] = 0.0
                        PF[PFY, p] = 0.0
                        PF[PMA, p] = 0.0
                        PF[PMB, p] = 0.0
                        continue
                    if UNIFORM:
                        Gi = G0
                        Gj = G0
                        Ri = R0
                        Rj = R0
                    else:
                        Gi = MAT[EI[IMAT, i], MG]
                        Gj = MAT[EI[IMAT, j], MG]
                        Ri = E[ERAD, i]
                        Rj = E[ERAD, j]
                    changed = False
                    Mi = E[EMSC, i] if PLAST else 1.0
                    Mj = E[EMSC, j] if PLAST else 1.0
                    if PLAST and touching and (Mi != 1.0 or Mj != 1.0):
                        # an element yielded this step: its halves' deviators are scaled (pass 5)
                        changed = True
                        smi = E[ESM, i]
                        smj = E[ESM, j]
                        sa = smi + Mi * (sa - smi)
                        sb = smj + Mj * (sb - smj)
                        ta *= Mi
                        tb *= Mj
                        if st == UNBONDED:
                            cap = trac_fn(0.0, ad_p) if adh_active(EI[IBODY, i], EI[IBODY, j], ctrl) else 0.0
                            if sa > cap or sb > cap:
                                sa = min(sa, cap)
                                sb = min(sb, cap)
                            la = fric_fn(sa, ta, fc_p) if FRIC else 0.0
                            lb = fric_fn(sb, tb, fc_p) if FRIC else 0.0
                            ta = math.copysign(min(abs(ta), la), ta)
                            tb = math.copysign(min(abs(tb), lb), tb)
                    if FRAC and st == BONDED:
                        if break_fn(sa, sb, ta, tb, E[ESM, i], E[ESM, j], E[ESEQ, i], E[ESEQ, j], fr_p):
                            changed = True
                            nbroken += 1
                            e0 = S * Ri * ((sa * sa + ta * ta) / (4.0 * Gi)) + S * Rj * ((sb * sb + tb * tb) / (4.0 * Gj))
                            PI[QSTATE, p] = UNBONDED
                            st = UNBONDED
                            # the broken bond follows the contact rules of pass 4: an unbonded pair in
                            # contact carries tension up to the adhesion traction at zero gap, so it
                            # opens only beyond it (opening below it would raise its stress to the
                            # traction: negative fracture energy)
                            cap = trac_fn(0.0, ad_p) if adh_active(EI[IBODY, i], EI[IBODY, j], ctrl) else 0.0
                            if sa > cap or sb > cap:
                                # a crack opens: gap from zero, traction of the adhesion law
                                PI[QSUB, p] = OPEN
                                PF[PGAP, p] = 0.0
                                sa = cap
                                sb = cap
                                ta = 0.0
                                tb = 0.0
                            else:
                                PI[QSUB, p] = TOUCHING
                                la = fric_fn(sa, ta, fc_p) if FRIC else 0.0
                                lb = fric_fn(sb, tb, fc_p) if FRIC else 0.0
                                ta = math.copysign(min(abs(ta), la), ta)
                                tb = math.copysign(min(abs(tb), lb), tb)
                            e1 = S * Ri * ((sa * sa + ta * ta) / (4.0 * Gi)) + S * Rj * ((sb * sb + tb * tb) / (4.0 * Gj))
                            e_frac += e0 - e1
                    if changed:
                        PF[PSA, p] = sa
                        PF[PTA, p] = ta
                        if not EQUAL_HALVES:
                            PF[PSB, p] = sb
                            PF[PTB, p] = tb
                    sbar = 0.5 * (sa + sb)
                    tbar = 0.5 * (ta + tb)
                    if tvisc > 0.0 and touching:
                        # the pair dashpot's stresses (pass 4)
                        sbar += PF[PVN, p]
                        tbar += PF[PVT, p]
                    _pair_force(PF, p, S, sbar, tbar, Ri * (1.0 + PF[PEA, p]), Rj * (1.0 + PF[PEB, p]))
            acc[ABROKEN] += nbroken
            acc[AFRAC] += e_frac
        # ---- 7. gather forces, second half kick, reactions, work ------------------------
        # the last step of this call: no drift of the next step
        last = step == nsteps - 1 or moved > 0 or (nbroken > 0 and ctrl[C_STOP_BREAK] > 0.5)
        # the next step's half-step time, computed as that step computes it (chunking-exact)
        th_next = _ramp((step0 + step + 1) * dt + 0.5 * dt, tr)
        moved_next = 0
        wint = 0.0
        wext = 0.0
        wdrag = 0.0
        for ch in loop(nch):
            lo, hi = _span(ch, N, nch)
            if UNIFORM:
                # per block: the pair forces gathered into scratch rows (the indirect loads), then
                # _element_rows over contiguous rows, which LLVM vectorises
                kt = KT[ch]
                for b0 in range(lo, hi, KBLK):
                    b1 = min(b0 + KBLK, hi)
                    nk = b1 - b0
                    for q in range(nk):
                        q = _nonneg(q)
                        i = _nonneg(b0 + q)
                        fx, fy, mz = _gather_forces(PF, off, adj, i)
                        kt[0, q] = fx
                        kt[1, q] = fy
                        kt[2, q] = mz
                    moved_next += _element_rows(
                        kt[0, :nk], kt[1, :nk], kt[2, :nk], E[EVX, b0:b1], E[EVY, b0:b1],
                        E[EOM, b0:b1], E[EFX, b0:b1], E[EFY, b0:b1], E[EMZ, b0:b1],
                        E[EBCVX, b0:b1], E[EBCVY, b0:b1], E[EX, b0:b1], E[EY, b0:b1],
                        E[ETH, b0:b1], E[EX0, b0:b1], E[EY0, b0:b1], EI[IBC, b0:b1],
                        kt[3, :nk], kt[4, :nk], kt[5, :nk], dt, drag, th_full, th_next, last,
                        Lx, Ly, skin2, m0, J0, im0, iJ0)
                    for q in range(nk):
                        q = _nonneg(q)
                        wint -= kt[3, q]
                        wext -= kt[4, q]
                        wdrag += kt[5, q]
                continue
            for i in range(lo, hi):
                i = _nonneg(i)
                fx, fy, mz = _gather_forces(PF, off, adj, i)
                vx = E[EVX, i]
                vy = E[EVY, i]
                om = E[EOM, i]
                # trapezoidal work of the internal forces over the drift (exact for linear springs)
                wx = 0.5 * (E[EFX, i] + fx) * vx * dt
                wy = 0.5 * (E[EFY, i] + fy) * vy * dt
                wint -= wx + wy + 0.5 * (E[EMZ, i] + mz) * om * dt
                bc = EI[IBC, i]
                if bc & BC_X:
                    wext -= wx
                if bc & BC_Y:
                    wext -= wy
                if bc & BC_ROT:
                    wext -= 0.5 * (E[EMZ, i] + mz) * om * dt
                E[EFX, i] = fx
                E[EFY, i] = fy
                E[EMZ, i] = mz
                if UNIFORM:
                    m = m0
                    J = J0
                    im = im0
                    iJ = iJ0
                else:
                    m = E[EMASS, i]
                    J = E[EJ, i]
                    im = 1.0 / m
                    iJ = 1.0 / J
                if bc & BC_X:
                    E[EVX, i] = E[EBCVX, i] * th_full
                else:
                    if dragging:
                        wdrag += drag * m * vx * vx * dt
                    E[EVX, i] += 0.5 * dt * (fx * im - drag * vx)
                if bc & BC_Y:
                    E[EVY, i] = E[EBCVY, i] * th_full
                else:
                    if dragging:
                        wdrag += drag * m * vy * vy * dt
                    E[EVY, i] += 0.5 * dt * (fy * im - drag * vy)
                if bc & BC_ROT:
                    E[EOM, i] = 0.0
                else:
                    if dragging:
                        wdrag += drag * J * om * om * dt
                    E[EOM, i] += 0.5 * dt * (mz * iJ - drag * om)
                if not last:
                    # pass 1 of the next step, fused: its half kick and drift
                    moved_next += _kick_drift(E, EI, i, dt, drag, th_next, Lx, Ly, skin2, im, iJ)
        acc[AWINT] += wint
        acc[AWEXT] += wext
        acc[ADAMP] += wdrag
        done += 1
        if last:
            break
        moved = moved_next
    if EQUAL_HALVES:
        # the j-halves, equal to the i-halves (see EQUAL_HALVES), for readers outside the step
        for ch in loop(nch):
            lo, hi = _span(ch, P, nch)
            for p in range(lo, hi):
                p = _nonneg(p)
                PF[PSB, p] = PF[PSA, p]
                PF[PTB, p] = PF[PTA, p]
    # reactions of the last step (the force the boundary applies), once per call: a serial
    # sum here instead of four more reductions in every step's gather pass
    rxf = 0.0
    ryf = 0.0
    rxd = 0.0
    ryd = 0.0
    for i in range(N):
        bc = EI[IBC, i]
        if bc & (BC_X | BC_Y):
            g = EI[IGROUP, i]
            if bc & BC_X:
                if g == FIXED:
                    rxf -= E[EFX, i]
                elif g == DRIVEN:
                    rxd -= E[EFX, i]
            if bc & BC_Y:
                if g == FIXED:
                    ryf -= E[EFY, i]
                elif g == DRIVEN:
                    ryd -= E[EFY, i]
    acc[ARXF] = rxf
    acc[ARYF] = ryf
    acc[ARXD] = rxd
    acc[ARYD] = ryd
    return done

