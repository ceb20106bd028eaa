"""Shared builders for the core physics tests.

Systems are built directly (lattice -> SceneData -> System -> Integrator), without recipes, so
that a test controls every element's velocity and boundary condition.  The expected values the
tests compare against (Hooke's law, wave speeds, energies) are written out in the tests from
textbook formulas, never taken from the code under test.

Fixtures return the builder functions, e.g.::

    def test_x(make_block, make_integrator):
        sysm = make_block(20, 20, nu=0.4)
        integ = make_integrator(sysm)
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from mcaframe import layout as L
from mcaframe.integrator import Integrator
from mcaframe.lattice import SQRT3, Rectangle, hex_points
from mcaframe.model import build_model
from mcaframe.system import Material, SceneData, System

D = 25e-6                  # element size [m] (seed paper)
DY = 0.5 * SQRT3 * D       # row spacing of the close packing
STEEL = dict(rho=7800.0, E=206e9, nu=0.28)


# --------------------------------------------------------------------------------------------
# independent expectations (continuum elasticity)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Elastic:
    """Isotropic constants from (E, nu, rho), written out here (not taken from mcaframe)."""
    E: float
    nu: float
    rho: float

    @property
    def G(self):
        return self.E / (2.0 * (1.0 + self.nu))

    @property
    def K(self):
        return self.E / (3.0 * (1.0 - 2.0 * self.nu))

    @property
    def lam(self):
        return self.E * self.nu / ((1.0 + self.nu) * (1.0 - 2.0 * self.nu))

    def hooke(self, eps: np.ndarray, plane: str = "strain"):
        """(sigma 2x2, sigma_zz) for the in-plane strain ``eps``.

        plane strain: sigma = 2 G eps + lambda tr(eps) I, sigma_zz = lambda tr(eps);
        plane stress: sigma = E / (1 - nu^2) [(1 - nu) eps + nu tr(eps) I], sigma_zz = 0."""
        tr = eps[0, 0] + eps[1, 1]
        if plane == "strain":
            return 2.0 * self.G * eps + self.lam * tr * np.eye(2), self.lam * tr
        c = self.E / (1.0 - self.nu ** 2)
        return c * ((1.0 - self.nu) * eps + self.nu * tr * np.eye(2)), 0.0

    def p_modulus(self, plane: str = "strain"):
        """Modulus of uniaxial strain in the plane: lambda + 2G (plane strain),
        E / (1 - nu^2) (plane stress, sigma_zz = 0)."""
        if plane == "strain":
            return self.lam + 2.0 * self.G
        return self.E / (1.0 - self.nu ** 2)

    def c_p(self, plane: str = "strain"):
        return math.sqrt(self.p_modulus(plane) / self.rho)

    def c_s(self):
        return math.sqrt(self.G / self.rho)


def elastic(nu=STEEL["nu"], E=STEEL["E"], rho=STEEL["rho"]) -> Elastic:
    return Elastic(E, nu, rho)


# --------------------------------------------------------------------------------------------
# builders
# --------------------------------------------------------------------------------------------
def scene_from_points(pts, *, d=D, nu=STEEL["nu"], E=STEEL["E"], rho=STEEL["rho"], box=(0.0, 0.0),
                      thickness=None, bcmask=None, bcv=None, group=None) -> SceneData:
    n = len(pts)
    return SceneData(
        x=np.asarray(pts, float), d=d, thickness=d if thickness is None else thickness,
        body=np.zeros(n, np.int32),
        group=np.zeros(n, np.int8) if group is None else np.asarray(group, np.int8),
        bcmask=np.zeros(n, np.int32) if bcmask is None else np.asarray(bcmask, np.int32),
        bcv=np.zeros((n, 2)) if bcv is None else np.asarray(bcv, float),
        materials=[Material(rho, E, nu)], material=np.zeros(n, np.int32), box=box)


def _make_block(nx, ny, *, d=D, plane="strain", centred=True, **mat) -> System:
    """Free hexagonal block ``nx d`` wide and ``ny d`` high (about nx*ny*1.15 elements).

    ``centred``: the block spans [-nx d/2, nx d/2) x [-ny d/2, ny d/2] around a lattice point at
    the origin, so positions are small numbers (round-off of a displacement increment scales with
    |x|, see test_patch)."""
    if centred:
        shape = Rectangle(-0.5 * nx * d, 0.5 * nx * d, -0.5 * ny * d, 0.5 * ny * d)
    else:
        shape = Rectangle(0.0, nx * d, 0.0, ny * d)
    pts = hex_points(shape, d)
    return System(scene_from_points(pts, d=d, **mat), plane=plane)


def strip_points(ncols, nrows, d=D):
    """``nrows`` close-packed rows of ``ncols`` elements, periodic in x with Lx = ncols d."""
    Lx = ncols * d
    pts = hex_points(Rectangle(0.0, Lx, 0.0, (nrows - 1) * DY + 1e-3 * d), d, period_x=Lx)
    assert len(pts) == ncols * nrows, (len(pts), ncols * nrows)
    return pts, Lx


def _make_periodic_strip(ncols, nrows, *, d=D, plane="strain", bottom_rows=0, bottom_mask=0,
                         bottom_v=(0.0, 0.0), **mat) -> System:
    """Strip periodic in x (box = (ncols d, 0)): every element away from the top and bottom rows
    has exactly six bonds.  The ``bottom_rows`` lowest rows get ``bcmask = bottom_mask`` and the
    prescribed velocity ``bottom_v`` (times the integrator's ramp)."""
    pts, Lx = strip_points(ncols, nrows, d)
    row = np.rint(pts[:, 1] / (0.5 * SQRT3 * d)).astype(int)
    n = len(pts)
    bcmask = np.zeros(n, np.int32)
    bcv = np.zeros((n, 2))
    grp = np.zeros(n, np.int8)
    sel = row < bottom_rows
    bcmask[sel] = bottom_mask
    bcv[sel] = bottom_v
    grp[sel] = 2
    sysm = System(scene_from_points(pts, d=d, box=(Lx, 0.0), bcmask=bcmask, bcv=bcv, group=grp,
                                    **mat), plane=plane)
    sysm.row = row
    return sysm


def _make_periodic_box(ncols, nrows, *, d=D, plane="strain", **mat) -> System:
    """Fully periodic close packing (no surface): ``nrows`` must be even, box = (ncols d,
    nrows sqrt(3)/2 d).  Every element has six bonds."""
    assert nrows % 2 == 0, "the hexagonal packing repeats every two rows"
    r, k = np.meshgrid(np.arange(nrows), np.arange(ncols), indexing="ij")
    x = (k + 0.5 * (r % 2)) * d
    y = r * 0.5 * SQRT3 * d
    pts = np.stack([x.ravel(), y.ravel()], axis=1)
    box = (ncols * d, nrows * 0.5 * SQRT3 * d)
    return System(scene_from_points(pts, d=d, box=box, **mat), plane=plane)


def _make_integrator(system, laws=None, material=None, **kw) -> Integrator:
    kw.setdefault("parallel", False)
    # without quiet steps unless a test asks (tests/test_quiet_steps.py): these tests check
    # other physics, and one kernel variant per law combination keeps the suite's compile time
    # down; the recipe-driven tests run with them, as `mcaframe run` does
    kw.setdefault("quiet_steps", False)
    model = build_model(laws or {}, material or {})
    return Integrator(system, model, **kw)


def distance_to_surface(system) -> np.ndarray:
    """Distance of each element centre from the block's bounding box (rectangular blocks)."""
    x, y = system.E[L.EX], system.E[L.EY]
    return np.minimum.reduce([x - x.min(), x.max() - x, y - y.min(), y.max() - y])


def bond_count(system) -> np.ndarray:
    return system.EI[L.INB0]


def total_energy(integ) -> float:
    e = integ.energies()
    return e["kinetic"] + e["elastic"]


# --------------------------------------------------------------------------------------------
# fixtures
# --------------------------------------------------------------------------------------------
@pytest.fixture
def make_block():
    return _make_block


@pytest.fixture
def make_periodic_strip():
    return _make_periodic_strip


@pytest.fixture
def make_periodic_box():
    return _make_periodic_box


@pytest.fixture
def make_integrator():
    return _make_integrator
