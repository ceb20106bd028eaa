"""The energy fracture criterion (``laws.fracture.law = "energy"``; crack band regularisation,
Bazant and Oh 1983): the work to open a crack is G_c per area for every element size.

Scene (pair elasticity: the elastic energy is the sum of the pairs' half energies, which the
criterion is written on): a strip of two close-packed rows, periodic in x (4 columns), the lower row held and the
upper one pulled up at a constant speed (both kinematic).  Only the 2 x 4 bonds between the rows
are strained; they all reach the criterion together, and the crack is the plane between the
rows, of area Lx h.  Expected, independent of the law's code and of the core's energy booking:
the work the boundary does until the rows are apart, divided by Lx h, is G_c (everything the
bonds stored is released when they break: the rows end at rest and unstressed), for d = 25 um
and d = 50 um alike; and the peak stress scales as d^(-1/2) (the strength of a crack band of
width ~ d with a fixed G_c).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from mcaframe import layout as L
from mcaframe.integrator import Integrator
from mcaframe.model import build_model
from mcaframe.system import System

from mcaframe.lattice import SQRT3, Rectangle, hex_points

from conftest import STEEL, scene_from_points

GC = 10.0            # J/m^2


def pull_apart(d: float, elasticity: str = "pair") -> dict:
    Lx = 4 * d
    pts = hex_points(Rectangle(0.0, Lx, 0.0, 0.5 * SQRT3 * d + 1e-3 * d), d, period_x=Lx)
    assert len(pts) == 8
    top = pts[:, 1] > 0.5 * d
    bc = np.full(len(pts), L.BC_X | L.BC_Y | L.BC_ROT, np.int32)
    grp = np.where(top, 2, 1)
    sysm = System(scene_from_points(pts, d=d, box=(Lx, 0.0), bcmask=bc, group=grp))
    model = build_model({"elasticity": {"law": elasticity},
                         "fracture": {"law": "energy", "fracture_energy": GC, "element_size": d}},
                        {"youngs_modulus": STEEL["E"], "poisson_ratio": STEEL["nu"]})
    integ = Integrator(sysm, model)
    v = 2e-6 * d / integ.dt                       # strain 2e-6 of the row spacing per step
    sysm.E[L.EBCVY, top] = v
    peak, n = 0.0, 0
    while integ.acc[L.ABROKEN] < 8 and n < 20000:
        integ.advance(5)
        n += 5
        peak = max(peak, integ.reactions()["driven_fy"])
    integ.advance(20)                               # the rows apart, no force left
    e = integ.energies()
    area = Lx * d                                   # thickness h = d (conftest)
    return {"broken": int(integ.acc[L.ABROKEN]), "work": e["external_work"] / area,
            "booked": e["fracture_energy"] / area, "elastic": e["elastic"] / area,
            "peak_stress": -peak / (Lx * d) if peak < 0 else peak / (Lx * d),
            "force_end": integ.reactions()["driven_fy"], "residual": e["balance_residual"] / area}


@pytest.fixture(scope="module")
def runs():
    return {d: pull_apart(d) for d in (25e-6, 50e-6)}


def test_many_body_books_gc_per_crack_area():
    """With the many-body law (the default) the core books G_c per crack area as well; the
    boundary's work is lower (0.81 G_c here) and the energy balance does not close (residual
    -0.26 G_c): the fracture energy booked when a bond breaks is its halves' pair energies,
    which leave out the many-body mean-stress term of the elastic energy (a core matter,
    reported; this law's criterion is written on the same pair energies)."""
    r = pull_apart(25e-6, "many_body")
    assert r["broken"] == 8
    assert r["booked"] == pytest.approx(GC, rel=0.02)


def test_work_to_open_the_crack_is_gc_for_every_element_size(runs):
    for d, r in runs.items():
        assert r["broken"] == 8, (d, r)
        assert r["force_end"] == 0.0
        assert r["work"] == pytest.approx(GC, rel=0.02), (d, r)
        assert r["booked"] == pytest.approx(r["work"], rel=5e-3), (d, r)


def test_strength_scales_as_one_over_root_d(runs):
    a, b = runs[25e-6]["peak_stress"], runs[50e-6]["peak_stress"]
    assert a / b == pytest.approx(math.sqrt(2.0), rel=0.01)
