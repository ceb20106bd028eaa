"""The read-only view of a simulation at one instant, handed to recorders and analysis.

Data flows one way: the integrator produces a :class:`Snapshot`; recorders, wear analysis and
plots consume it.  A snapshot holds copies (or read-only views) of the state arrays, SI units.

Element fields (length N):
    x        (N, 2) float64  centre position [m]
    v        (N, 2) float64  velocity [m/s]
    theta    (N,)   float64  rotation angle [rad]
    omega    (N,)   float64  angular velocity [rad/s]
    radius   (N,)   float64  element radius R = d/2 [m]
    body     (N,)   int32    body id (0, 1, ...)
    group    (N,)   int8     0 = free, 1 = fixed, 2 = driven
    material (N,)   int32    material id
    stress   (N, 3) float64  element average stress (sxx, syy, sxy) [Pa], seed eq. 3
    szz      (N,)   float64  out-of-plane stress [Pa]
    sm       (N,)   float64  mean stress [Pa]
    seq      (N,)   float64  von Mises equivalent stress [Pa]
    eps_p    (N,)   float64  accumulated plastic strain intensity [-]
Pair fields (length P; one row per pair, both halves in the row):
    pi, pj   (P,)   int32    element indices
    state    (P,)   int8     0 = not interacting, 1 = bonded, 2 = unbonded (contact)
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

FREE, FIXED, DRIVEN = 0, 1, 2
NOT_INTERACT, BONDED, UNBONDED = 0, 1, 2


@dataclass
class Snapshot:
    step: int
    time: float                      # simulated time [s]
    elements: dict[str, np.ndarray]  # see module docstring
    pairs: dict[str, np.ndarray]     # pi, pj, state (+ law state columns)
    scalars: dict[str, float] = field(default_factory=dict)  # forces, energies, wear figures
    box: tuple[float, float] = (0.0, 0.0)  # periodic lengths (Lx, Ly); 0 = not periodic
    event: str = "cadence"           # "cadence", "bond_break", "final"

    @property
    def n_elements(self) -> int:
        return int(self.elements["x"].shape[0])

    def bonds(self) -> np.ndarray:
        """(B, 2) int32 element index pairs of the intact (bonded) pairs."""
        m = self.pairs["state"] == BONDED
        return np.stack([self.pairs["pi"][m], self.pairs["pj"][m]], axis=1).astype(np.int32)
