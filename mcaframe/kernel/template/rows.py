"""Step template, part 2 of 6: the formulas on scalars that every variant of a pass shares
(general, UNIFORM, the all-bonded rows), and the row functions that LLVM vectorises.

A formula is written once, here, as an inline function of scalars; the element and pair loops
of the passes and the row functions below call it, so the variants evaluate the exact same
expressions (LAMMPS's ``gran_sub_mod_kernel_defs.h`` does the same for its host and device
kernels)."""
# >>> part header
from mcaframe.kernel.template.config import *  # noqa: F403
# <<< part header


# ---- formulas on scalars -----------------------------------------------------------------------
@nb.njit(inline="always")
def _kick(v, f, im, drag, hdt):
    """Half kick of a velocity component: force f, inverse mass im, background drag."""
    return v + hdt * (f * im - drag * v)


@nb.njit(inline="always")
def _work(f0, f1, v, dt):
    """Trapezoidal work of a force component over the drift (exact for linear springs)."""
    return 0.5 * (f0 + f1) * v * dt


@nb.njit(inline="always")
def _drag_work(drag, m, v, dt):
    """Dissipation of the background drag over a step."""
    return drag * m * v * v * dt


@nb.njit(inline="always")
def _half_strains(ea0, eb0, dea, deb, Ri, Rj):
    """The halves' normal strains after this step's increments and their lever arms
    q = R (1 + eps), which carry the shear force's torque."""
    ea = ea0 + dea
    eb = eb0 + deb
    return ea, eb, Ri * (ONE + ea), Rj * (ONE + eb)


@nb.njit(inline="always")
def _dashpot_core(vn0, vt0, dr, dl, cn, ct, hS):
    """Kelvin-Voigt pair dashpot of a touching pair over this step's motion (dr, dl):
    sigma_v = cn dr, tau_v = ct dl with cn = M_p tvisc / ((R_i + R_j) dt) (P-wave modulus) and
    ct = (G_i + G_j) tvisc / ((R_i + R_j) dt) (relaxation time tvisc); hS = S / 2.  Returns
    its stresses and the dissipation, trapezoidal like the internal work (last step's dashpot
    stresses vn0, vt0 at the start of the step, this step's at its end)."""
    sv = cn * dr
    tv = ct * dl
    return sv, tv, hS * ((vn0 + sv) * dr + (vt0 + tv) * dl)


@nb.njit(inline="always")
def _force(S, sbar, tbar, nx, ny, qa, qb):
    """Pair force on element i, S (sbar n + tbar t) with t = (-n_y, n_x), and the torques on
    i and j (lever arms qa, qb) from the pair's mean normal and shear stresses."""
    return (S * (sbar * nx - tbar * ny), S * (sbar * ny + tbar * nx), qa * S * tbar,
            qb * S * tbar)


# ---- the same formulas on the state (element i, pair p) -----------------------------------------
@nb.njit(inline="always")
def _half_kick(E, i, bc, th, hdt, fx, fy, mz, im, iJ, drag):
    """Half kick of element i by the force and torque (fx, fy, mz), or its prescribed
    velocity (ramped by th) in the components its boundary mask bc names."""
    E[EVX, i] = E[EBCVX, i] * th if bc & BC_X else _kick(E[EVX, i], fx, im, drag, hdt)
    E[EVY, i] = E[EBCVY, i] * th if bc & BC_Y else _kick(E[EVY, i], fy, im, drag, hdt)
    E[EOM, i] = 0.0 if bc & BC_ROT else _kick(E[EOM, i], mz, iJ, drag, hdt)


@nb.njit(inline="always")
def _kick_drift(E, EI, i, dt, drag, th_half, Lx, Ly, skin2, im, iJ):
    """Half kick and drift of element i (inverse mass ``im``, inverse moment of inertia ``iJ``);
    1 if it moved more than half the skin since the last neighbour rebuild."""
    _half_kick(E, i, EI[IBC, i], th_half, 0.5 * dt, E[EFX, i], E[EFY, i], E[EMZ, i], im, iJ, drag)
    E[EX, i] += dt * E[EVX, i]
    E[EY, i] += dt * E[EVY, i]
    E[ETH, i] += dt * E[EOM, i]
    ddx = _min_image(E[EX, i] - E[EX0, i], Lx)
    ddy = _min_image(E[EY, i] - E[EY0, i], Ly)
    return 1 if ddx * ddx + ddy * ddy > skin2 else 0


@nb.njit(inline="always")
def _dashpot(PF, p, dr, dl, cn, ct, hS):
    """_dashpot_core on pair p: stores its stresses for the force pass and returns the
    dissipation."""
    PF[PVN, p], PF[PVT, p], e = _dashpot_core(PF[PVN, p], PF[PVT, p], dr, dl, cn, ct, hS)
    return e


@nb.njit(inline="always")
def _add_half_strains(PF, p, dea, deb, Ri, Rj):
    """Add this step's normal strains to pair p's two halves; return their lever arms."""
    PF[PEA, p], PF[PEB, p], qa, qb = _half_strains(PF[PEA, p], PF[PEB, p], dea, deb, Ri, Rj)
    return qa, qb


@nb.njit(inline="always")
def _pair_force(PF, p, S, sbar, tbar, qa, qb):
    """_force of pair p into its force and torque rows."""
    PF[PFX, p], PF[PFY, p], PF[PMA, p], PF[PMB, p] = _force(S, sbar, tbar, PF[PNX, p],
                                                           PF[PNY, p], qa, qb)


@nb.njit(inline="always")
def _store_halves(PF, p, sa, sb, ta, tb):
    """Store pair p's half stresses (the i-half only with EQUAL_HALVES)."""
    PF[PSA, p] = sa
    PF[PTA, p] = ta
    if not EQUAL_HALVES:
        PF[PSB, p] = sb
        PF[PTB, p] = tb


@nb.njit(inline="always")
def _side(PF, p, side, ra, rb):
    """Row ra of pair p seen from its element i (side 0), row rb from its element j."""
    return PF[ra, p] if side == 0 else PF[rb, p]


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


# ---- row functions (contiguous rows of a block, vectorised by LLVM) -----------------------------
@nb.njit(inline="always")
def _kinematics_row_loop(dxs, dys, nx_, ny_, dphi, dr, rp, dots, Lx1, Ly1, iLx, iLy, hx, hy,
                         periodic):
    """Pass 2 on contiguous rows (a chunk of pairs): from the pair vectors (dxs, dys) the new
    length rp, its change dr, the unit normal (nx_, ny_) and the axis rotation dphi from the old
    normal.  Branch-free, so that LLVM vectorises it: the small-angle series for
    dphi = asin(n_old x n_new) is written for every pair, and the pairs that rotated by more than
    0.014 rad (dot product <= 0.9999; counted and returned) get atan2 in a fix-up loop, from
    the cross product left in ``dxs`` and the dot product left in ``dots`` (both float64 rows,
    so float32 storage gets the same atan2 as before)."""
    bad = 0
    for p in range(dxs.shape[0]):
        if periodic:
            dx = _min_image_sel(dxs[p], Lx1, iLx, hx)
            dy = _min_image_sel(dys[p], Ly1, iLy, hy)
        else:
            dx = dxs[p]
            dy = dys[p]
        r = math.sqrt(dx * dx + dy * dy)
        ir = 1.0 / r
        # (PAIR32: rounded to the stored type before they are differenced, config.py; with
        # float64 pair state FP and F64 change nothing)
        rf = FP(r)
        nx = FP(dx * ir)
        ny = FP(dy * ir)
        ox = F64(nx_[p])
        oy = F64(ny_[p])
        cr = ox * ny - oy * nx
        dt_ = ox * nx + oy * ny
        bad += 0 if dt_ > 0.9999 else 1
        # small rotation of the pair axis: asin(c) = c + c^3/6 + 3 c^5/40 + O(c^7), c < 0.015
        # (overwritten by atan2 in the fix-up loop where the rotation is larger)
        dphi[p] = cr * (1.0 + cr * cr * (1.0 / 6.0 + 0.075 * cr * cr))
        dots[p] = dt_
        dxs[p] = cr
        dr[p] = rf - rp[p]
        rp[p] = rf
        nx_[p] = nx
        ny_[p] = ny
    return bad


# The row loops are compiled once for each value of their flags (constants at the call, so
# LLVM drops the branch).  Written as selects, the periodic image was computed for every row
# (a floor and selects per coordinate) even without a period: skipping it there made the 40k
# elastic block's step 0.79x serial.  A run-time branch on the flag was not enough in pass 7,
# whose large loop LLVM did not unswitch (driven alone: 536 us against 333 us with the flag a
# constant).  Without a period the pair vector is used as it is, which _min_image_sel returns
# too: bit-identical.
@nb.njit(**JIT)
def _kinematics_rows_free(dxs, dys, nx_, ny_, dphi, dr, rp, dots, Lx1, Ly1, iLx, iLy, hx,
                          hy):
    """_kinematics_row_loop without a period (``hx = hy = inf``; the period arguments are not
    read)."""
    return _kinematics_row_loop(dxs, dys, nx_, ny_, dphi, dr, rp, dots, Lx1, Ly1, iLx, iLy, hx,
                                hy, False)


@nb.njit(**JIT)
def _kinematics_rows_periodic(dxs, dys, nx_, ny_, dphi, dr, rp, dots, Lx1, Ly1, iLx, iLy, hx,
                              hy):
    """_kinematics_row_loop with the minimum image in x and y (a coordinate without a period
    has ``h = inf``, whose image is the value itself)."""
    return _kinematics_row_loop(dxs, dys, nx_, ny_, dphi, dr, rp, dots, Lx1, Ly1, iLx, iLy, hx,
                                hy, True)


@nb.njit(**JIT)
def _bonded_rows(dsi, dsj, omi, omj, dr_, psa, pea, peb, prp, pdphi, pta, pvn, pvt, pnx, pny,
                 pfx, pfy, pma, pmb, ed, dt, k0, A0, c0, invR0, G0, R0, cvn0, cvt0, hS0, S0, el_p):
    """Pass 4 on contiguous rows for bonded pairs of one material and element size with equal
    halves (FASTB): the elastic update of the general loop without contact rules, the pair
    dashpot and the pair force.  The stresses come from the elasticity law (el_n, el_t).  ``dsi, dsj, omi, omj`` are the two elements' mean-stress
    increments and spins, gathered; ``ed`` receives each pair's dashpot dissipation (no sum
    here: a floating-point sum in the loop would stop LLVM vectorising it).  Without damping
    (cvn0 = cvt0 = 0) the dashpot terms are zeros.  With float32 pair state (PAIR32) every
    argument is float32, and so is the arithmetic (8 lanes of AVX2 instead of 4)."""
    for q in range(dr_.shape[0]):
        dr = dr_[q]
        di = dsi[q]
        dea = (k0 * dr + A0 * (dsj[q] - di)) * c0
        deb = dr * invR0 - dea
        sa = el_n(psa[q], dea, di, G0, A0, el_p)
        pea[q], peb[q], qa, qb = _half_strains(pea[q], peb[q], dea, deb, R0, R0)
        dl = prp[q] * pdphi[q] - (qa * omi[q] + qb * omj[q]) * dt
        # equal halves: dga = dgb = dl / (qa + qb)
        ta = el_t(pta[q], dl / (qa + qb), G0, el_p)
        psa[q] = sa
        pta[q] = ta
        pvn[q], pvt[q], ed[q] = _dashpot_core(pvn[q], pvt[q], dr, dl, cvn0, cvt0, hS0)
        pfx[q], pfy[q], pma[q], pmb[q] = _force(S0, sa + pvn[q], ta + pvt[q], pnx[q], pny[q],
                                                qa, qb)


@nb.njit(inline="always")
def _element_row_loop(fx_, fy_, mz_, vx_, vy_, om_, efx, efy, emz, bcvx, bcvy, x_, y_, th_, x0_,
                      y0_, bc_, wi, we, wd, sc, last, periodic):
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
    # (the scalars as one tuple: a call of more than 30 arguments is compiled by Python as a
    # call with *args, which Numba cannot inline)
    dt, drag, th_full, th_next, Lx, Ly, skin2, m, J, im, iJ = sc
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
        wx = _work(efx[q], fx, vx, dt)
        wy = _work(efy[q], fy, vy, dt)
        wz = _work(emz[q], mz, om, dt)
        wi[q] = wx + wy + wz
        bc = bc_[q]
        bx = (bc & BC_X) != 0
        by = (bc & BC_Y) != 0
        br = (bc & BC_ROT) != 0
        we[q] = (wx if bx else 0.0) + (wy if by else 0.0) + (wz if br else 0.0)
        wd[q] = ((0.0 if bx else _drag_work(drag, m, vx, dt))
                 + (0.0 if by else _drag_work(drag, m, vy, dt))
                 + (0.0 if br else _drag_work(drag, J, om, dt)))
        efx[q] = fx
        efy[q] = fy
        emz[q] = mz
        vx1 = bcvx[q] * th_full if bx else _kick(vx, fx, im, drag, 0.5 * dt)
        vy1 = bcvy[q] * th_full if by else _kick(vy, fy, im, drag, 0.5 * dt)
        om1 = 0.0 if br else _kick(om, mz, iJ, drag, 0.5 * dt)
        if last:
            vx_[q] = vx1
            vy_[q] = vy1
            om_[q] = om1
        else:
            vx2 = bcvx[q] * th_next if bx else _kick(vx1, fx, im, drag, hdt)
            vy2 = bcvy[q] * th_next if by else _kick(vy1, fy, im, drag, hdt)
            om2 = 0.0 if br else _kick(om1, mz, iJ, drag, hdt)
            vx_[q] = vx2
            vy_[q] = vy2
            om_[q] = om2
            x = x_[q] + dt * vx2
            y = y_[q] + dt * vy2
            x_[q] = x
            y_[q] = y
            th_[q] = th_[q] + dt * om2
            if periodic:
                ddx = _min_image_exact(x - x0_[q], Lx, Lx1)
                ddy = _min_image_exact(y - y0_[q], Ly, Ly1)
            else:
                # (what _min_image_exact returns without a period)
                ddx = x - x0_[q]
                ddy = y - y0_[q]
            moved += 1 if ddx * ddx + ddy * ddy > skin2 else 0
    return moved


@nb.njit(**JIT)
def _element_rows(fx_, fy_, mz_, vx_, vy_, om_, efx, efy, emz, bcvx, bcvy, x_, y_, th_, x0_, y0_,
                  bc_, wi, we, wd, dt, drag, th_full, th_next, last, Lx, Ly, skin2, m, J, im, iJ):
    """_element_row_loop for this call's ``last`` and period, each compiled apart (see
    _kinematics_rows_free): the last step of a call (no drift, no skin test), a step without a
    period, a step with one."""
    sc = (dt, drag, th_full, th_next, Lx, Ly, skin2, m, J, im, iJ)
    if last:
        return _element_row_loop(fx_, fy_, mz_, vx_, vy_, om_, efx, efy, emz, bcvx, bcvy, x_, y_,
                                 th_, x0_, y0_, bc_, wi, we, wd, sc, True, False)
    if Lx > 0.0 or Ly > 0.0:
        return _element_row_loop(fx_, fy_, mz_, vx_, vy_, om_, efx, efy, emz, bcvx, bcvy, x_, y_,
                                 th_, x0_, y0_, bc_, wi, we, wd, sc, False, True)
    return _element_row_loop(fx_, fy_, mz_, vx_, vy_, om_, efx, efy, emz, bcvx, bcvy, x_, y_,
                             th_, x0_, y0_, bc_, wi, we, wd, sc, False, False)


# >>> part footer
__all__ = [n for n in dir() if not n.startswith("__")]
# <<< part footer
