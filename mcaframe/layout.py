"""Memory layout of the simulation state: structure-of-arrays, one row per field.

Element float fields live in ``E[field, element]`` (shape ``(NE, N)``, C order, so each field is a
contiguous row -- structure of arrays in one buffer, one argument for the kernel).  Element
integer fields live in ``EI[field, element]``.  Pairs likewise in ``PF[field, pair]`` and
``PI[field, pair]``; each pair row holds *both halves* (a = element ``i``, b = element ``j``).

The names below are the single source of truth; checkpoints and recordings store the fields by
these names (see :func:`element_fields` / :func:`pair_fields`), so adding a field here is all it
takes for it to be carried.
"""
from __future__ import annotations

# --- element float fields -------------------------------------------------------------------
E_FIELDS = (
    "x", "y", "vx", "vy", "theta", "omega",
    "fx", "fy", "mz",                # internal force and torque from pairs [N, N m]
    "mass", "inertia", "radius",
    "sxx", "syy", "sxy", "szz",      # element average stress (seed eq. 3) and sigma_zz [Pa]
    "sm", "seq", "eps_p",            # mean stress, von Mises stress, plastic strain intensity
    "dsm", "dsm_new",                # mean-stress increment (warm start) and iteration buffer
    "eps_free",                      # free-surface strain (for q_free = R (1 + eps_free))
    "bcvx", "bcvy",                  # prescribed velocity (before the ramp) [m/s]
    "x0", "y0",                      # position at the last neighbour rebuild (Verlet skin)
    "mscale",                        # this step's radial-return factor M_i (1 = elastic)
)
EF = {n: k for k, n in enumerate(E_FIELDS)}
(EX, EY, EVX, EVY, ETH, EOM, EFX, EFY, EMZ, EMASS, EJ, ERAD, ESXX, ESYY, ESXY, ESZZ, ESM, ESEQ,
 EEPS, EDSM, EDSMN, EEFREE, EBCVX, EBCVY, EX0, EY0, EMSC) = range(len(E_FIELDS))

EI_FIELDS = ("body", "group", "material", "bcmask", "nbond0")
EIF = {n: k for k, n in enumerate(EI_FIELDS)}
IBODY, IGROUP, IMAT, IBC, INB0 = range(len(EI_FIELDS))
BC_X, BC_Y, BC_ROT = 1, 2, 4       # bits of bcmask: which components are prescribed

# --- pair float fields ----------------------------------------------------------------------
P_FIELDS = (
    "s_a", "s_b",          # normal stress of each half [Pa], tension positive
    "t_a", "t_b",          # shear stress of each half [Pa]
    "e_a", "e_b",          # accumulated normal strain of each half
    "r_prev",              # distance at the previous step [m]
    "nx_prev", "ny_prev",  # unit normal at the previous step
    "gap",                 # opening of an unbonded pair beyond touching [m]
    "dr", "dphi",          # this step's length change and axis rotation (scratch)
    "area",                # contact area S_ij [m^2]
    "fx", "fy", "m_a", "m_b",  # this step's force on i and torques on i, j (scratch)
    "visc_n", "visc_t",    # last step's dashpot stresses (for the trapezoidal dissipation)
)
# (the name -> row dict is P_INDEX, not PF: the kernels call the pair float array PF)
P_INDEX = {n: k for k, n in enumerate(P_FIELDS)}
(PSA, PSB, PTA, PTB, PEA, PEB, PRP, PNX, PNY, PGAP, PDR, PDPHI, PAREA, PFX, PFY, PMA, PMB, PVN, PVT) = range(len(P_FIELDS))

PI_FIELDS = ("pi", "pj", "state", "sub")
PIF = {n: k for k, n in enumerate(PI_FIELDS)}
QI, QJ, QSTATE, QSUB = range(len(PI_FIELDS))
# state (see mcaframe.snapshot): 0 not interacting, 1 bonded, 2 unbonded
# sub for unbonded pairs: 0 touching (elastic contact), 1 open (gap > 0 tracked in 'gap')
TOUCHING, OPEN = 0, 1

# --- material table ---------------------------------------------------------------------------
M_FIELDS = ("rho", "G", "K", "A", "Km", "zz", "w_pairs", "w_zz", "E", "nu")
MF = {n: k for k, n in enumerate(M_FIELDS)}
MRHO, MG, MK, MA, MKM, MZZ, MWP, MWZ, ME, MNU = range(len(M_FIELDS))

# --- scalar accumulators (energies, reactions) ------------------------------------------------
ACC_FIELDS = (
    "work_internal",      # -int sum(F.v + M omega) dt : energy taken up by the pairs [J]
    "work_external",      # work of the boundary on prescribed elements [J]
    "plastic_dissipation", "friction_dissipation", "adhesion_work", "fracture_energy",
    "contact_dissipation", "damping_dissipation",
    "adhesion_release",   # elastic energy of open pairs' halves lost when their traction drops
    "rx_fixed", "ry_fixed", "rx_driven", "ry_driven",   # reactions (force the boundary applies) [N]
    "broken_bonds",
)
ACC = {n: k for k, n in enumerate(ACC_FIELDS)}
(AWINT, AWEXT, APLAS, AFRIC, AADH, AFRAC, ACONT, ADAMP, AREL, ARXF, ARYF, ARXD, ARYD, ABROKEN) = range(len(ACC_FIELDS))

NC = 6  # coordination number of the hexagonal close packing
