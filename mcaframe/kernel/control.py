"""Constants shared by the step kernel and the Python side: the pair states, the face factor,
the boundary groups and the layout of the control vector ``ctrl`` (runtime scalars that the
integrator sets before each kernel call)."""
import math

BONDED, UNBONDED = 1, 2     # pair states (PI[QSTATE]); 0: not interacting
FIXED, DRIVEN = 1, 2        # element groups whose reactions are summed

# An unbonded pair's opening u between two elements across a close-packed face is the pair gap
# h times FACE (the pairs across such a face are inclined at 60 degrees), so that a face has an
# adhesion law's range, peak traction and work per area.  The one definition of the factor
# 2/sqrt(3): the kernel and the integrator's stiffness check use it.
FACE = 2.0 / math.sqrt(3.0)

# control vector (runtime scalars).  The quiet-step slots (QUIET in the step template): the
# level C_QUIET below which no law acts (0: no quiet steps in this call), the geometry factors
# of the stress bound (C_QKG: max over elements of R_i / V_i * sum of its face areas; C_QKP:
# max |w_p| * neighbour count; C_QKZ: max |w_z|), and C_NQUIET, the kernel's count of the quiet
# steps it took (an output, summed over calls); C_EQH: 1 while the two halves of every pair
# carry equal stresses (set by the integrator for a new block, cleared by the kernel)
(C_LX, C_LY, C_RAMP, C_NITER, C_TVISC, C_SKIN2, C_ADH_INTER, C_DRAG, C_PMOD, C_STOP_BREAK,
 C_NCH, C_ALLB, C_QUIET, C_QKG, C_QKP, C_QKZ, C_NQUIET, C_EQH) = range(18)
N_CTRL = 18

# pairs or elements per block of passes 2, 4 and 7 (6 scratch rows of 4 KiB per chunk: they stay
# in L1)
KBLK = 512
# padding of each scratch row, in entries: rows of exactly 4 KiB start at the same address
# modulo 4096, and the CPU holds up a load that follows a store to another row at the same
# offset until the store's address is known in full ("4K aliasing": the store-to-load check
# compares the low 12 bits first).  The row functions load and store several scratch rows at
# the same index.  Measured on the 40k elastic block (bench_ab.py, 9 rounds): serial 0.987,
# 2 threads 0.975 of the unpadded step; bit-identical.
KPAD = 16
