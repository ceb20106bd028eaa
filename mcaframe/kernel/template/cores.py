"""Step template, part 4 of 6: the per-element and per-pair cores of the passes -- the
mean-stress sweep, the elastic trial of a pair, the element stress with the plastic return,
and the plastic scaling and fracture of a pair.  Each is written once; UNIFORM (one material
and one element size, constants of the call) selects its coefficients at compile time."""
# >>> part header
from mcaframe.kernel.template.contact import *  # noqa: F403
# <<< part header


# ---- pass 4: the elastic trial of a touching pair ---------------------------------------------
@nb.njit(inline="always")
def _pair_trial(E, EI, PF, MAT, p, i, j, dr, dt, G0, A0, R0, c0, k0, invR0, inv2G0, ivd0,
                el_p):
    """The strain increment split between the halves by force equality (section 2.1) with
    the half stiffness 2G, the shear split (2.2); the stresses from the elasticity law
    (el_n: sigma += 2 G de + A dsigma_m, el_t: tau += 2 G dgamma for the bundled laws).  Stores the
    halves' strains; returns the trial stresses, the lever arms, the shear displacement dl and
    the coefficients the contact rules and the dashpot need."""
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
    sa = el_n(sa, dea, dsi, Gi, Ai, el_p)
    sb = el_n(sb, deb, dsj, Gj, Aj, el_p)
    qa, qb = _add_half_strains(PF, p, dea, deb, Ri, Rj)
    dl = PF[PRP, p] * PF[PDPHI, p] - (qa * E[EOM, i] + qb * E[EOM, j]) * dt
    ta = PF[PTA, p]
    tb = PF[RTB, p]
    dga = (qb * (tb - ta) + 2.0 * Gj * dl) / (2.0 * (Gi * qb + Gj * qa))
    dgb = (ta - tb + 2.0 * Gi * dga) * h2Gj    # equal shear stresses of the halves
    ta = el_t(ta, dga, Gi, el_p)
    tb = el_t(tb, dgb, Gj, el_p)
    if EQUAL_HALVES:
        sb = sa    # (equal in exact arithmetic; one value, no round-off between them)
        tb = ta
    return sa, sb, ta, tb, qa, qb, dl, Gi, Gj, Ri, ivd


# ---- pass 5: element stress, mean stress, von Mises, plastic return ---------------------------
@nb.njit(inline="always")
def _element_stress(E, EI, PF, PI, MAT, KR, off, adj, pl_p, i, rv0, S0, dt, es):
    """Seed eq. 3 for element i, its mean and von Mises stresses, the free-surface strain,
    and the plastic return of the plasticity law (ret_fn: the factor M_i = seq_new / seq
    that pass 6 applies to the element's halves; ``es`` its element state rows).
    Returns the plastic dissipation and the cross term of the adhesion release (see
    open_update)."""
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
        s = _side(PF, p, side, PSA, RSB)
        tau = _side(PF, p, side, PTA, RTB)
        # seed eq. 3 with the outward normal n = +-(nx, ny) and t = (-n_y, n_x): the products
        # below are even in the sign of n; the tensor is symmetrised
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
            e_own = _side(PF, p, side, PEA, PEB)
            esum += e_own
            nb_ += 1
            if PLAST:
                t_s += s
                t_s2 += s * s
                t_t2 += (1.0 + e_own) * tau * tau    # shear lever arm q = R (1 + eps)
                t_n += 1
                srw = Ri * w
    e_relx = 0.0
    if ADH and MANY and rsq > 0.0:
        # the release of pass 4 booked each half with the mean stress before the step;
        # together they change sigma_m by rsum, and the energy -(S R A / (4 G w_p)) sigma_m^2
        # by the cross term as well (exact: (rsum^2 - rsq) times that factor)
        e_relx = rw * MAT[mi, MA] / (4.0 * Gi * MAT[mi, MWP]) * (rsum * rsum - rsq)
    sxx *= rv
    syy *= rv
    sxy *= rv
    if MANY and STRESS_EACH_STEP and not QUIET:
        E[ESZZ, i] += MAT[mi, MZZ] * E[EDSM, i]    # (else added in pass 3)
    szz = E[ESZZ, i]
    sm = MAT[mi, MWP] * ssum + MAT[mi, MWZ] * szz
    m3 = (sxx + syy + szz) / 3.0
    dxx = sxx - m3
    dyy = syy - m3
    dzz = szz - m3
    seq = math.sqrt(1.5 * (dxx * dxx + dyy * dyy + dzz * dzz + 2.0 * sxy * sxy))
    M = 1.0
    e_plas = 0.0
    if PLAST:
        ep = E[EEPS, i]
        yielded, snew, dep = ret_fn(seq, sm, ep, Gi, dt, es, i, pl_p)
        if yielded:
            M = snew / seq
            # dissipation = drop of the many-body elastic energy (see
            # Integrator.elastic_energy) when the halves and sigma_zz are scaled
            s2new = (t_n * sm * sm + 2.0 * sm * M * (t_s - t_n * sm)
                     + M * M * (t_s2 - 2.0 * sm * t_s + t_n * sm * sm))
            szz_new = sm + M * (szz - sm)
            # the mean stress changes where the element lacks neighbours
            ssum_new = ssum - t_s + t_n * sm + M * (t_s - t_n * sm)
            sm_new = MAT[mi, MWP] * ssum_new + MAT[mi, MWZ] * szz_new
            e_plas = srw / (4.0 * Gi) * (t_s2 + t_t2 - s2new - M * M * t_t2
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
    return e_plas, e_relx


# ---- pass 6: plastic scaling of a pair's halves, fracture, pair force -------------------------
@nb.njit(inline="always")
def _half_energy(S, R, G, s, t):
    """Elastic energy of a half with stresses s, t (volume S R)."""
    return S * R * ((s * s + t * t) / (4.0 * G))


# >>> part footer
__all__ = [n for n in dir() if not n.startswith("__")]
# <<< part footer
