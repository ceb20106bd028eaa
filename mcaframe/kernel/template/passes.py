"""Step template, part 5 of 6: the passes of a time step, each its own jitted function with
the state in and out (``parallel=PARALLEL``: every loop over elements or pairs runs as
``for ch in loop(nch)`` over contiguous chunks, each a plain serial loop; Numba's parfor
lowering of the bare loop bodies ran 25 % slower on one thread than the serial kernel, the
chunked form matches it, benchmarks/README.md).  Passes 2, 4 (all bonded) and 7 (UNIFORM)
work through each chunk in blocks of KBLK pairs or elements: the indirect loads into the
scratch rows ``KT`` per chunk, which stay in L1 (full-length rows were written back to L3
and fetched again every step), then a row function that LLVM vectorises."""
# >>> part header
from mcaframe.kernel.template.cores import *  # noqa: F403
# <<< part header


@nb.njit(parallel=PARALLEL, **JIT)
def drift(E, EI, ctrl, dt, th_half, nch):
    """Pass 1: half kick and drift of every element (the first step of a call; later steps
    drift in pass 7).  Returns how many elements moved more than half the skin."""
    N = E.shape[1]
    Lx = ctrl[C_LX]
    Ly = ctrl[C_LY]
    skin2 = ctrl[C_SKIN2]
    drag = ctrl[C_DRAG]
    im0 = 1.0 / E[EMASS, 0]
    iJ0 = 1.0 / E[EJ, 0]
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
    return moved


@nb.njit(parallel=PARALLEL, **JIT)
def kinematics(E, PI, PF, KT, KR, ctrl, nch):
    """Pass 2: pair length change dr and axis rotation dphi (minimum image in x, y).  Per
    block of a chunk: the pair vectors (the indirect loads), then the arithmetic over
    contiguous rows in _kinematics_rows, which LLVM vectorises (it does not vectorise a loop
    that has both); pairs that rotated by more than the small-angle series covers get atan2
    after it (its periodic images are branch-free, see _min_image_sel)."""
    P = PF.shape[1]
    Lx = ctrl[C_LX]
    Ly = ctrl[C_LY]
    Lx1 = Lx if Lx > 0.0 else 1.0
    Ly1 = Ly if Ly > 0.0 else 1.0
    iLx = 1.0 / Lx1
    iLy = 1.0 / Ly1
    hx = 0.5 * Lx if Lx > 0.0 else math.inf
    hy = 0.5 * Ly if Ly > 0.0 else math.inf
    for ch in loop(nch):
        lo, hi = _span(ch, P, nch)
        kt = KT[ch]
        for b0 in range(lo, hi, KBLK):
            b1, nk = _block(b0, hi)
            for q in range(nk):
                q = _nonneg(q)
                p = _nonneg(b0 + q)
                i, j = _ends(PI, p)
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


@nb.njit(parallel=PARALLEL, **JIT)
def mean_stress(E, EI, PF, PI, MAT, off, adj, ctrl, dt, nch, allb):
    """Pass 3: the mean-stress increment dsm_i of every element (block Jacobi, warm start): a
    predictor that assumes the neighbours' increments equal the element's own, then
    ``n_iter - 1`` corrector sweeps."""
    N = E.shape[1]
    n_iter = max(int(ctrl[C_NITER]), 1)
    G0, A0, R0, c0, k0, invR0, inv2G0, kd0, w0, iw0 = _consts(E, PF, MAT, ctrl, dt)[:10]
    for it in range(n_iter):
        # ping-pong buffers, arranged so that the last sweep writes EDSM (unsigned, like the
        # state indices: inside a parallel region LLVM cannot see that these row numbers are
        # >= 0)
        dst = _u(EDSM if (n_iter - 1 - it) % 2 == 0 else EDSMN)
        src = _u(EDSMN if dst == EDSM else EDSM)
        for ch in loop(nch):
            lo, hi = _span(ch, N, nch)
            for i in range(lo, hi):
                i = _nonneg(i)
                if UNIFORM:
                    _sweep_uniform(E, PI, PF, MAT, off, adj, i, it, n_iter, src, dst, allb, k0,
                                   c0, A0, kd0, w0, iw0, inv2G0)
                else:
                    _sweep_general(E, EI, PI, PF, MAT, off, adj, i, it, n_iter, src, dst)


@nb.njit(parallel=PARALLEL, **JIT)
def pair_update(E, EI, PF, PI, MAT, KT, KR, ctrl, ad_p, fc_p, dt, nch, allb):
    """Pass 4: the elastic trial of every touching pair (_pair_trial), the contact rules of
    unbonded pairs (touching_rules, open_update), the pair dashpot; without plasticity and
    fracture laws also the pair forces and torques.  All bonded (FASTB and ``allb``): the
    rows of _bonded_rows instead.  Returns the energies (contact, friction, adhesion,
    release, dashpot)."""
    P = PF.shape[1]
    tvisc = ctrl[C_TVISC]
    (G0, A0, R0, c0, k0, invR0, inv2G0, kd0, w0, iw0, ivd0, m0, J0, im0, iJ0, rv0, S0, hS0, cvn0,
     cvt0) = _consts(E, PF, MAT, ctrl, dt)
    e_cont = 0.0
    e_fric = 0.0
    e_adh = 0.0
    e_rel = 0.0
    e_damp = 0.0
    for ch in loop(nch):
        lo, hi = _span(ch, P, nch)
        if FASTB and allb:
            # per block: the element values into scratch rows (the indirect loads), then
            # _bonded_rows over contiguous rows
            kt = KT[ch]
            for b0 in range(lo, hi, KBLK):
                b1, nk = _block(b0, hi)
                for q in range(nk):
                    q = _nonneg(q)
                    i, j = _ends(PI, _nonneg(b0 + q))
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
            i, j = _ends(PI, p)
            S = S0 if UNIFORM else PF[PAREA, p]
            dr = PF[PDR, p]
            if st == UNBONDED and PI[QSUB, p] == OPEN:
                da, dz, dd = open_update(E, EI, PF, PI, MAT, KR, ctrl, ad_p, p, i, j, S, dr, dt,
                                         tvisc)
                e_adh += da
                e_rel += dz
                e_damp += dd
                continue
            sa, sb, ta, tb, qa, qb, dl, Gi, Gj, Ri, ivd = _pair_trial(
                E, EI, PF, MAT, p, i, j, dr, dt, G0, A0, R0, c0, k0, invR0, inv2G0, ivd0)
            if st == UNBONDED:
                sa, sb, ta, tb, opened, dc, df = touching_rules(
                    sa, sb, ta, tb, sticking_limit(EI, i, j, ctrl, ad_p), Gi, Gj, qa, qb, S, Ri,
                    fc_p)
                if opened:
                    PI[QSUB, p] = OPEN
                    PF[PGAP, p] = 0.0
                e_cont += dc
                e_fric += df
            _store_halves(PF, p, sa, sb, ta, tb)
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
    return e_cont, e_fric, e_adh, e_rel, e_damp


@nb.njit(parallel=PARALLEL, **JIT)
def element_stress(E, EI, PF, PI, MAT, KR, off, adj, ctrl, pl_p, dt, nch):
    """Pass 5: element stress tensor (seed eq. 3), mean and von Mises stress, plastic return
    (_element_stress).  Returns the plastic dissipation and the adhesion release's cross
    term."""
    N = E.shape[1]
    rv0, S0 = _consts(E, PF, MAT, ctrl, dt)[15:17]
    e_plas = 0.0
    e_relx = 0.0
    for ch in loop(nch):
        lo, hi = _span(ch, N, nch)
        for i in range(lo, hi):
            i = _nonneg(i)
            dp, dx = _element_stress(E, EI, PF, PI, MAT, KR, off, adj, pl_p, i, rv0, S0)
            e_plas += dp
            if ADH:
                e_relx += dx
    return e_plas, e_relx


@nb.njit(parallel=PARALLEL, **JIT)
def scale_break(E, EI, PF, PI, MAT, ctrl, fr_p, ad_p, fc_p, dt, nch):
    """Pass 6 (with a plasticity or fracture law): the scaling of the yielded elements'
    halves, the fracture check, the pair forces (_scale_break).  Returns the bonds broken,
    the fracture energy, and the contact energy and friction dissipation of the contact rules
    after the scaling."""
    P = PF.shape[1]
    tvisc = ctrl[C_TVISC]
    cs = _consts(E, PF, MAT, ctrl, dt)    # (G0, R0 and S0 are cs[0], cs[2] and cs[16])
    nbroken = 0
    e_frac = e_cont = e_fric = 0.0
    for ch in loop(nch):
        lo, hi = _span(ch, P, nch)
        for p in range(lo, hi):
            b, de, dc, df = _scale_break(E, EI, PF, PI, MAT, ctrl, fr_p, ad_p, fc_p, _nonneg(p),
                                         tvisc, cs[0], cs[2], cs[16])
            nbroken += b
            e_frac += de
            e_cont += dc
            e_fric += df
    return nbroken, e_frac, e_cont, e_fric


@nb.njit(parallel=PARALLEL, **JIT)
def gather_kick(E, EI, PF, MAT, off, adj, KT, ctrl, dt, th_full, th_next, last, nch):
    """Pass 7: gather the pair forces per element (CSR, no atomics), trapezoidal work, second
    half kick or prescribed motion, and unless ``last`` pass 1 of the next step (half kick
    and drift), fused.  Returns (elements moved beyond half the skin, internal work, work of
    the prescribed components, drag dissipation)."""
    N = E.shape[1]
    Lx = ctrl[C_LX]
    Ly = ctrl[C_LY]
    skin2 = ctrl[C_SKIN2]
    drag = ctrl[C_DRAG]
    dragging = drag != 0.0
    m0, J0, im0, iJ0 = _consts(E, PF, MAT, ctrl, dt)[11:15]
    moved_next = 0
    wint = wext = wdrag = 0.0
    for ch in loop(nch):
        lo, hi = _span(ch, N, nch)
        if UNIFORM:
            # per block: the pair forces gathered into scratch rows (the indirect loads), then
            # _element_rows over contiguous rows
            kt = KT[ch]
            for b0 in range(lo, hi, KBLK):
                b1, nk = _block(b0, hi)
                for q in range(nk):
                    q = _nonneg(q)
                    kt[0, q], kt[1, q], kt[2, q] = _gather_forces(PF, off, adj, _nonneg(b0 + q))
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
            wx = _work(E[EFX, i], fx, vx, dt)
            wy = _work(E[EFY, i], fy, vy, dt)
            wz = _work(E[EMZ, i], mz, om, dt)
            wint -= wx + wy + wz
            bc = EI[IBC, i]
            if bc & BC_X:
                wext -= wx
            if bc & BC_Y:
                wext -= wy
            if bc & BC_ROT:
                wext -= wz
            E[EFX, i] = fx
            E[EFY, i] = fy
            E[EMZ, i] = mz
            m = E[EMASS, i]
            J = E[EJ, i]
            im = 1.0 / m
            iJ = 1.0 / J
            if dragging:
                wdrag += 0.0 if bc & BC_X else _drag_work(drag, m, vx, dt)
                wdrag += 0.0 if bc & BC_Y else _drag_work(drag, m, vy, dt)
                wdrag += 0.0 if bc & BC_ROT else _drag_work(drag, J, om, dt)
            _half_kick(E, i, bc, th_full, 0.5 * dt, fx, fy, mz, im, iJ, drag)
            if not last:
                moved_next += _kick_drift(E, EI, i, dt, drag, th_next, Lx, Ly, skin2, im, iJ)
    return moved_next, wint, wext, wdrag


@nb.njit(parallel=PARALLEL, **JIT)
def copy_halves(PF, nch):
    """The j-halves, equal to the i-halves (see EQUAL_HALVES), for readers outside the step."""
    P = PF.shape[1]
    for ch in loop(nch):
        lo, hi = _span(ch, P, nch)
        for p in range(lo, hi):
            p = _nonneg(p)
            PF[PSB, p] = PF[PSA, p]
            PF[PTB, p] = PF[PTA, p]


@nb.njit(**JIT)
def reactions(E, EI, acc):
    """Reactions of the last step (the force the boundary applies), once per call: a serial
    sum here instead of four more reductions in every step's gather pass."""
    rxf = 0.0
    ryf = 0.0
    rxd = 0.0
    ryd = 0.0
    for i in range(E.shape[1]):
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


# >>> part footer
__all__ = [n for n in dir() if not n.startswith("__")]
# <<< part footer
