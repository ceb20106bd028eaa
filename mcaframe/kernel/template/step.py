"""Step template, part 6 of 6: ``run_steps``, the time step as a short loop over the passes.

``run_steps`` advances the state by up to ``nsteps`` time steps.  The families that are off
(``law = "none"``) are compile-time ``False`` and their branches are removed; law *parameters*
are runtime arrays.

One time step (seed eqs. 1-6; ``shared/reference/mca_formalism.md`` sections 2-8), one function
per pass (part 5, ``passes.py``):

1. ``drift``: half kick, drift (velocity Verlet for translation and rotation), boundary
   velocities;
2. ``kinematics``: pair length change ``dr``, axis rotation ``dphi`` (minimum image in x, y);
3. ``mean_stress``: mean-stress increment ``dsm_i`` of every element from
   ``dsm_i = Km_i * dtheta_i(de_ij(dsm_i, dsm_j))`` with the free-surface correction (section
   3.3): a predictor that assumes the neighbours' increments equal the element's own (exact for
   homogeneous deformation), then ``n_iter - 1`` block-Jacobi corrector sweeps;
4. ``pair_update``: the strain increment is split between the halves by force equality
   (section 2.1), ``sigma_ij += 2 G de_ij + A dsm_i``, shear split (2.2) with ``tau = 2 G gamma``
   (tensorial gamma; equivalent to the paper's ``tau = G gamma_eng``); unbonded pairs follow the
   contact model (part 3, ``contact.py``): compression only, tension up to the adhesion
   traction, friction limit; the pair dashpot; without plasticity and fracture laws, also the
   pair forces and torques;
5. ``element_stress``: element stress tensor (seed eq. 3), mean stress, von Mises stress;
   plastic return (plasticity law) giving the factor that scales the element's pair-stress
   deviators and sigma_zz (Wilkins).  Without plasticity, fracture and adhesion laws nothing in
   the step reads these, and the pass runs on the last step of a call only
   (``STRESS_EACH_STEP``);
6. ``scale_break``: with a plasticity or fracture law, the scaling of the yielded elements'
   halves, the fracture check (fracture law) turning bonds into unbonded pairs, the pair forces
   and torques;
7. ``gather_kick``: gather forces per element (CSR, no atomics), second half kick, work; fused
   with it, pass 1 of the next step.  With 2 mean-stress sweeps a step is thus 7 loops (6
   without plasticity and fracture; 5 also without adhesion, pass 5 then running on a call's
   last step only), plus one drift loop at the start of each call.  On a quiet step (QUIET in
   config.py: an all-bonded block whose stresses stay below the level at which its laws could
   act) passes 5 and 6 are skipped.  Without plasticity the
   pair halves are kept as one copy (``EQUAL_HALVES``), copied to the j-half rows at the end
   (``copy_halves``); when also every pair is bonded (``FASTB``), passes 3 and 4 skip the
   contact states.  The reactions are summed once per call (``reactions``).

(Writing the forces in pass 4 for every scene, and leaving pass 6 only the pairs it changes,
measured 5 % slower on the asperity scene, so pass 6 keeps them when it runs.)
"""
# >>> part header
from mcaframe.kernel.template.passes import *  # noqa: F403
# <<< part header


# the per-call helpers of run_steps (not passes of the step)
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


@nb.njit(**JIT)
def _any_yielded(E):
    """An element yielded in this step's pass 5 (its plastic factor is not 1)."""
    for i in range(E.shape[1]):
        if E[EMSC, i] != 1.0:
            return True
    return False


@nb.njit(**JIT)
def _quiet_bound(E, QM, ctrl):
    """The bound B of the quiet-step test (config.py, QUIET) on every element's von Mises and
    mean stress and every half's |sigma|, |tau|, from this step's pair maxima ``QM`` (pass 4)
    and sigma_zz (pass 3), with a relative margin of 1e-9 for rounding."""
    S = 0.0
    T = 0.0
    for ch in range(QM.shape[0]):
        S = max(S, QM[ch, 0])
        T = max(T, QM[ch, 1])
    Z = 0.0
    for i in range(E.shape[1]):
        Z = max(Z, abs(E[ESZZ, i]))
    seq = math.sqrt(1.5) * (ctrl[C_QKG] * (S + T * math.sqrt(0.5)) + Z)
    sm = ctrl[C_QKP] * S + ctrl[C_QKZ] * Z
    return max(S, T, seq, sm) * (1.0 + 1e-9)


@nb.njit(**JIT)
def run_steps(nsteps, dt, step0, E, EI, PF, PI, off, adj, ell, MAT, ctrl, el_p, pl_p, fr_p,
              ad_p, fc_p, ES, PS, acc):
    """Advance up to ``nsteps`` steps; return the number done (stops early when an element
    moved more than half the Verlet skin since the last neighbour rebuild, or a bond broke
    and ``ctrl`` asks for event frames).  ``el_p ... fc_p``: the laws' parameter arrays;
    ``ES``, ``PS``: the law state per element and per pair (rows, see Model.state_layout);
    ``off``, ``adj``: the CSR adjacency, ``ell`` its interior as fixed-width rows
    (neighbours.build_ell)."""
    N = E.shape[1]
    P = PF.shape[1]
    tr = ctrl[C_RAMP]
    done = 0
    if N == 0:
        return nsteps
    # the chunk count comes in ctrl: nb.get_num_threads() here would stop Numba caching the
    # kernel on disk
    nch = max(int(ctrl[C_NCH]), 1) if PARALLEL else 1
    # every pair bonded (see FASTB; set by the integrator before each call: a check here
    # would be one more parallel region)
    allb = FASTB and ctrl[C_ALLB] > 0.5
    # scratch rows of passes 2 and 7 (KT, float64) and of the all-bonded rows of pass 4 (KP, the
    # pair state's type, see PAIR32), one allocation per call (a call runs up to an output
    # row of steps); with an adhesion law, KR carries each half's mean-stress change released
    # in pass 4, which pass 5 books per element
    # (rows padded by KPAD: no 4K aliasing between them, see kernel/control.py)
    KT = np.empty((nch, 6, KBLK + KPAD))
    KP = np.empty((nch, 5, KBLK + KPAD), FP)
    KR = np.empty((2, P if ADH else 0))
    # quiet steps (QUIET in config.py): this call is all bonded and the laws' level Q > 0
    qlev = ctrl[C_QUIET]
    qon = QUIET and qlev > 0.0
    # the halves are equal (QFAST: the all-bonded rows may run; see config.py)
    eqh = QFAST and qon and (ctrl[C_EQH] > 0.5 or not PLAST)
    QM = np.zeros((nch, 2))
    moved = 0
    for step in range(nsteps):
        # time from the step count, so any chunking of a run gives the same numbers
        t = (step0 + step) * dt
        th_full = _ramp(t + dt, tr)
        if step == 0:
            moved = drift(E, EI, ctrl, dt, _ramp(t + 0.5 * dt, tr), nch)
        kinematics(E, PI, PF, KT, KR, ctrl, nch)
        # this step on the all-bonded rows (FASTB, or QFAST while the halves are equal)
        fb = allb or (QFAST and qon and eqh)
        if MANY:
            mean_stress(E, EI, PF, PI, MAT, off, adj, ell, ctrl, dt, nch, fb)
        e_cont, e_fric, e_adh, e_rel, e_damp = pair_update(E, EI, PF, PI, MAT, KP, KR, QM,
                                                           ctrl, el_p, ad_p, fc_p, PS, dt, nch,
                                                           fb, qon)
        if QFAST and PLAST and not fb:
            # the general loop wrote two halves (equal only up to rounding, and a yield in
            # this call may scale one alone): for good, in later calls too
            eqh = False
            ctrl[C_EQH] = 0.0
        acc[ADAMP] += e_damp
        acc[ACONT] += e_cont
        acc[AFRIC] += e_fric
        acc[AADH] += e_adh
        acc[AREL] += e_rel
        # (the step is known to be the call's last here unless a bond breaks in pass 6, which
        # needs a fracture law, and then pass 5 runs every step)
        quiet = False
        if QUIET and qon:
            quiet = _quiet_bound(E, QM, ctrl) < qlev
            if quiet:
                ctrl[C_NQUIET] += 1.0
        if (STRESS_EACH_STEP and not quiet) or step == nsteps - 1 or moved > 0:
            if QFAST and fb:
                # the rows kept the i-halves only
                copy_halves(PF, nch)
            e_plas, e_relx = element_stress(E, EI, PF, PI, MAT, KR, off, adj, ctrl, pl_p, ES,
                                            dt, nch)
            acc[APLAS] += e_plas
            acc[AREL] += e_relx
            if QFAST and PLAST and fb and _any_yielded(E):
                # pass 6 scales one half alone: the halves differ from now on
                eqh = False
                ctrl[C_EQH] = 0.0
        nbroken = 0
        if not FORCES_IN_4 and not quiet:
            nbroken, e_frac, e_cont, e_fric = scale_break(E, EI, PF, PI, MAT, ctrl, fr_p, ad_p,
                                                          fc_p, PS, dt, nch)
            acc[ABROKEN] += nbroken
            acc[AFRAC] += e_frac
            acc[ACONT] += e_cont
            acc[AFRIC] += e_fric
            if nbroken > 0:
                # unbonded pairs now: no more quiet steps in this call
                qon = False
        # the last step of this call: no drift of the next step
        last = step == nsteps - 1 or moved > 0 or (nbroken > 0 and ctrl[C_STOP_BREAK] > 0.5)
        # the next step's half-step time, computed as that step computes it (chunking-exact)
        th_next = _ramp((step0 + step + 1) * dt + 0.5 * dt, tr)
        moved_next, wint, wext, wdrag = gather_kick(E, EI, PF, MAT, off, adj, KT, ctrl, dt,
                                                    th_full, th_next, last, nch)
        acc[AWINT] += wint
        acc[AWEXT] += wext
        acc[ADAMP] += wdrag
        done += 1
        if last:
            break
        moved = moved_next
    if EQUAL_HALVES:
        copy_halves(PF, nch)
    reactions(E, EI, acc)
    return done


# >>> part footer
__all__ = [n for n in dir() if not n.startswith("__")]
# <<< part footer
