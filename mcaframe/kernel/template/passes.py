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
    contiguous rows in _kinematics_rows_free (_kinematics_rows_periodic with a period), which
    LLVM vectorises (it does not vectorise a loop that has both); pairs that rotated by more
    than the small-angle series covers get atan2 after it (its periodic images are branch-free,
    see _min_image_sel)."""
    P = PF.shape[1]
    Lx = ctrl[C_LX]
    Ly = ctrl[C_LY]
    Lx1 = Lx if Lx > 0.0 else 1.0
    Ly1 = Ly if Ly > 0.0 else 1.0
    iLx = 1.0 / Lx1
    iLy = 1.0 / Ly1
    hx = 0.5 * Lx if Lx > 0.0 else math.inf
    hy = 0.5 * Ly if Ly > 0.0 else math.inf
    periodic = Lx > 0.0 or Ly > 0.0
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
            if periodic:
                nbad = _kinematics_rows_periodic(kt[0, :nk], kt[1, :nk], PF[PNX, b0:b1],
                                                 PF[PNY, b0:b1], PF[PDPHI, b0:b1],
                                                 PF[PDR, b0:b1], PF[PRP, b0:b1], kt[2, :nk],
                                                 Lx1, Ly1, iLx, iLy, hx, hy)
            else:
                nbad = _kinematics_rows_free(kt[0, :nk], kt[1, :nk], PF[PNX, b0:b1],
                                             PF[PNY, b0:b1], PF[PDPHI, b0:b1], PF[PDR, b0:b1],
                                             PF[PRP, b0:b1], kt[2, :nk], Lx1, Ly1, iLx, iLy, hx,
                                             hy)
            if nbad > 0:
                for q in range(nk):
                    q = _nonneg(q)
                    if not kt[2, q] > 0.9999:
                        PF[PDPHI, _nonneg(b0 + q)] = math.atan2(kt[0, q], kt[2, q])


@nb.njit(parallel=PARALLEL, **JIT)
def mean_stress(E, EI, PF, PI, MAT, off, adj, ell, ctrl, dt, nch, allb):
    """Pass 3: the mean-stress increment dsm_i of every element (block Jacobi, warm start): a
    predictor that assumes the neighbours' increments equal the element's own, then
    ``n_iter - 1`` corrector sweeps.  UNIFORM and all bonded, an interior element (NC entries)
    reads its pairs and neighbours from the fixed-width rows ``ell`` (neighbours.build_ell:
    the CSR's entries in the CSR's order, so the same sums in the same order as from the
    CSR)."""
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
                    # c, 2G/R and A are constants: sum first, scale once
                    q = 0.0
                    qdr = 0.0
                    ssrc = 0.0
                    nb_ = 0
                    # (two loops, not one with both branches: -11 % for the pass)
                    k0_ = _u(off[i])
                    # all bonded and all NC neighbours (an interior element): loops of a
                    # constant trip count over one contiguous row of ell, which LLVM unrolls
                    # (the body stays here: as an inline="always" helper taking the state
                    # arrays the pass ran 7-8x slower, for a reason not established)
                    full = FASTP and allb and _u(off[i + 1]) - k0_ == NC
                    if it != 1 and full:
                        for k in range(NC):
                            qdr += PF[PDR, _u(ell[0, i, k])]
                        nb_ = NC
                    elif it != 1:
                        # (sweep 1 takes q from the predictor, below)
                        for k in range(_u(off[i]), _u(off[i + 1])):
                            p, side = _adjacent(adj, k)
                            # (all bonded, see FASTB: every pair touches)
                            if not (FASTP and allb) and not _touching(PI, p):
                                continue
                            qdr += PF[PDR, p]
                            # (QFAST rows: the halves are equal, one copy is current)
                            if not (EQUAL_HALVES or (QFAST and allb)):
                                dsab = PF[PSB, p] - PF[PSA, p]
                                q += dsab if side == 0 else -dsab
                            nb_ += 1
                    if it > 0 and full:
                        for k in range(NC):
                            ssrc += E[src, _u(ell[1, i, k])]
                        if it == 1:
                            nb_ += NC
                    elif it > 0:
                        for k in range(_u(off[i]), _u(off[i + 1])):
                            if not (FASTP and allb):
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
                        # predictor: neighbours assumed to change their mean stress like this element (exact
                        # for homogeneous deformation); with equal neighbours their terms cancel
                        dsm = kd * c0 * q
                    else:
                        # sweep 1 reads the predictor kd c0 q of this element from its source buffer (the
                        # buffer sweep 0 wrote)
                        pre = E[src, i] if it == 1 else kd * c0 * q
                        if nmiss == 0:
                            dsm = (pre + w0 * ssrc) * iw0
                        else:
                            dsm = (pre + kd * c0 * A0 * ssrc) / (1.0 + kd * c0 * A0 * nb_)
                    E[dst, i] = dsm
                    if it == n_iter - 1 and (QUIET or not STRESS_EACH_STEP):
                        # sigma_zz follows the mean-stress increment (plane strain; here when pass 5 does not
                        # run every step)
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
                    s_own = _side(PF, p, side, PSA, RSB)
                    s_oth = _side(PF, p, side, RSB, PSA)
                    mj = _u(EI[IMAT, j])
                    Gj = MAT[mj, MG]
                    Rj = E[ERAD, j]
                    c = 1.0 / (2.0 * Gi + 2.0 * Gj * Ri / Rj)
                    num += c * (s_oth - s_own + 2.0 * Gj * PF[PDR, p] / Rj)
                    if it == 0:
                        # predictor: neighbours assumed to change their mean stress like this element
                        # (exact for homogeneous deformation)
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
                if it == n_iter - 1 and (QUIET or not STRESS_EACH_STEP):
                    E[ESZZ, i] += MAT[mi, MZZ] * dsm


@nb.njit(parallel=PARALLEL, **JIT)
def pair_update(E, EI, PF, PI, MAT, KP, KR, QM, ctrl, el_p, ad_p, fc_p, PS, dt, nch, allb,
                qon):
    """Pass 4: the elastic trial of every touching pair (_pair_trial), the contact rules of
    unbonded pairs (touching_rules, open_update), the pair dashpot; without plasticity and
    fracture laws also the pair forces and torques.  All bonded (FASTB and ``allb``): the
    rows of _bonded_rows instead.  Returns the energies (contact, friction, adhesion,
    release, dashpot).  A friction law with pair state (FRIC_ST) gets its update here, once
    a step for every touching unbonded pair, before the contact rules.  ``qon`` (QUIET, this
    call all bonded): also the forces, and each chunk's largest |sigma|, |tau| of the halves
    into ``QM[ch]`` for the quiet-step bound (config.py).  ``KP``: the rows' scratch, of the pair
    state's type (FP)."""
    P = PF.shape[1]
    tvisc = ctrl[C_TVISC]
    fs = PS[FC_P0:FC_P1]
    idt = 1.0 / dt
    (G0, A0, R0, c0, k0, invR0, inv2G0, kd0, w0, iw0, ivd0, m0, J0, im0, iJ0, rv0, S0, hS0, cvn0,
     cvt0) = _consts(E, PF, MAT, ctrl, dt)
    e_cont = 0.0
    e_fric = 0.0
    e_adh = 0.0
    e_rel = 0.0
    e_damp = 0.0
    for ch in loop(nch):
        lo, hi = _span(ch, P, nch)
        if FASTP and allb:
            # per block: the element values into scratch rows (the indirect loads), then
            # _bonded_rows over contiguous rows (the QFAST rows of a quiet step: also the
            # largest |sigma|, |tau| of the block for the quiet-step bound; FASTB with QUIET
            # means no plasticity or fracture law, Q = inf: no bound is needed)
            smx = 0.0
            tmx = 0.0
            kt = KP[ch]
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
                             FP(dt), FP(k0), FP(A0), FP(c0), FP(invR0), FP(G0), FP(R0),
                             FP(cvn0), FP(cvt0), FP(hS0), FP(S0), el_p)
                if tvisc > 0.0:
                    # (in pair order, as the general loop adds them)
                    for q in range(nk):
                        e_damp += kt[4, _nonneg(q)]
                if QFAST:
                    for q in range(b0, b1):
                        q = _nonneg(q)
                        smx = max(smx, abs(PF[PSA, q]))
                        tmx = max(tmx, abs(PF[PTA, q]))
            if QUIET:
                QM[ch, 0] = smx
                QM[ch, 1] = tmx
            continue
        smx = 0.0
        tmx = 0.0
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
                E, EI, PF, MAT, p, i, j, dr, dt, G0, A0, R0, c0, k0, invR0, inv2G0, ivd0, el_p)
            if st == UNBONDED:
                if FRIC_ST:
                    fric_upd(abs(dl) * idt, dt, fs, p, fc_p)
                sa, sb, ta, tb, opened, dc, df = touching_rules(
                    sa, sb, ta, tb, sticking_limit(EI, i, j, ctrl, ad_p), Gi, Gj, qa, qb, S, Ri,
                    fc_p, fs, p)
                if opened:
                    PI[QSUB, p] = OPEN
                    PF[PGAP, p] = 0.0
                e_cont += dc
                e_fric += df
            _store_halves(PF, p, sa, sb, ta, tb)
            if QUIET and qon:
                smx = max(smx, abs(sa), abs(sb))
                tmx = max(tmx, abs(ta), abs(tb))
            sbar = 0.5 * (sa + sb)
            tbar = 0.5 * (ta + tb)
            if tvisc > 0.0 and (st == BONDED or (st == UNBONDED and PI[QSUB, p] == TOUCHING)):
                # the pair dashpot, here where this step's motion is at hand; the force pass
                # adds its stresses to the pair force
                e_damp += _dashpot(PF, p, dr, dl, ctrl[C_PMOD] * tvisc * ivd,
                                   (Gi + Gj) * tvisc * ivd, 0.5 * S)
                sbar += PF[PVN, p]
                tbar += PF[PVT, p]
            if FORCES_IN_4 or (QUIET and qon):
                # (with QUIET, pass 6 writes them again on a step that is not quiet)
                if st == BONDED or st == UNBONDED:
                    _pair_force(PF, p, S, sbar, tbar, qa, qb)
                else:
                    PF[PFX, p] = 0.0
                    PF[PFY, p] = 0.0
                    PF[PMA, p] = 0.0
                    PF[PMB, p] = 0.0
        if QUIET:
            QM[ch, 0] = smx
            QM[ch, 1] = tmx
    return e_cont, e_fric, e_adh, e_rel, e_damp


@nb.njit(parallel=PARALLEL, **JIT)
def element_stress(E, EI, PF, PI, MAT, KR, off, adj, ctrl, pl_p, ES, dt, nch):
    """Pass 5: element stress tensor (seed eq. 3), mean and von Mises stress, plastic return
    (_element_stress).  Returns the plastic dissipation and the adhesion release's cross
    term."""
    N = E.shape[1]
    es = ES[PL_E0:PL_E1]
    rv0, S0 = _consts(E, PF, MAT, ctrl, dt)[15:17]
    e_plas = 0.0
    e_relx = 0.0
    for ch in loop(nch):
        lo, hi = _span(ch, N, nch)
        for i in range(lo, hi):
            i = _nonneg(i)
            dp, dx = _element_stress(E, EI, PF, PI, MAT, KR, off, adj, pl_p, i, rv0, S0, dt, es)
            e_plas += dp
            if ADH:
                e_relx += dx
    return e_plas, e_relx


@nb.njit(parallel=PARALLEL, **JIT)
def scale_break(E, EI, PF, PI, MAT, ctrl, fr_p, ad_p, fc_p, PS, dt, nch):
    """Pass 6 (with a plasticity or fracture law): the scaling of the yielded elements'
    halves (then the contact rules again for a touching unbonded pair: touching_rules, as in
    pass 4), the fracture check turning a bond into an unbonded pair (just_broken), the pair
    forces.  Returns the bonds broken,
    the fracture energy, and the contact energy and friction dissipation of the contact rules
    after the scaling."""
    P = PF.shape[1]
    tvisc = ctrl[C_TVISC]
    fs = PS[FC_P0:FC_P1]
    cs = _consts(E, PF, MAT, ctrl, dt)
    G0 = cs[0]
    R0 = cs[2]
    S0 = cs[16]
    nbroken = 0
    e_frac = e_cont = e_fric = 0.0
    for ch in loop(nch):
        lo, hi = _span(ch, P, nch)
        for p in range(lo, hi):
            p = _nonneg(p)
            st = PI[QSTATE, p]
            i, j = _ends(PI, p)
            sa = PF[PSA, p]
            sb = PF[RSB, p]
            ta = PF[PTA, p]
            tb = PF[RTB, p]
            S = S0 if UNIFORM else PF[PAREA, p]
            # written out, not _touching(PI, p): with the helper inlined here the serial elastic step
            # measured 30 % slower (bench_passes / A-B of the two templates)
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
            broke = 0
            de_frac = 0.0
            de_cont = 0.0
            de_fric = 0.0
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
                    # the scaled stresses are a new trial for the contact rules: beyond the sticking
                    # limit the pair opens, and a slip books its dissipation (the lever arms as in
                    # the force below)
                    sa, sb, ta, tb, opened, de_cont, de_fric = touching_rules(
                        sa, sb, ta, tb, sticking_limit(EI, i, j, ctrl, ad_p), Gi, Gj,
                        Ri * (1.0 + PF[PEA, p]), Rj * (1.0 + PF[PEB, p]), S, Ri, fc_p, fs, p)
                    if opened:
                        PI[QSUB, p] = OPEN
                        PF[PGAP, p] = 0.0
            if FRAC and st == BONDED:
                if break_fn(sa, sb, ta, tb, E[ESM, i], E[ESM, j], E[ESEQ, i], E[ESEQ, j], fr_p):
                    changed = True
                    broke = 1
                    e0 = _half_energy(S, Ri, Gi, sa, ta) + _half_energy(S, Rj, Gj, sb, tb)
                    PI[QSTATE, p] = UNBONDED
                    sa, sb, ta, tb, opened = just_broken(sa, sb, ta, tb,
                                                         sticking_limit(EI, i, j, ctrl, ad_p), fc_p,
                                                         fs, p)
                    if opened:
                        # a crack opens: gap from zero, traction of the adhesion law
                        PI[QSUB, p] = OPEN
                        PF[PGAP, p] = 0.0
                    else:
                        PI[QSUB, p] = TOUCHING
                    de_frac = e0 - (_half_energy(S, Ri, Gi, sa, ta) + _half_energy(S, Rj, Gj, sb, tb))
            if changed:
                _store_halves(PF, p, sa, sb, ta, tb)
            sbar = 0.5 * (sa + sb)
            tbar = 0.5 * (ta + tb)
            if tvisc > 0.0 and touching:
                # the pair dashpot's stresses (pass 4)
                sbar += PF[PVN, p]
                tbar += PF[PVT, p]
            _pair_force(PF, p, S, sbar, tbar, Ri * (1.0 + PF[PEA, p]), Rj * (1.0 + PF[PEB, p]))
            nbroken += broke
            e_frac += de_frac
            e_cont += de_cont
            e_fric += de_fric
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


# >>> part footer
__all__ = [n for n in dir() if not n.startswith("__")]
# <<< part footer
