"""Elastic waves: the lattice's dynamic moduli are the continuum ones.

* Front speed: a strip periodic in x (so the motion is uniaxial strain, eps_xx = 0) whose two
  bottom rows are given a velocity step (smooth C1 ramp over 10 d/c_p).  The time at which the
  mean velocity of a row reaches half the imposed value, against the row's height, has slope
  c_p = sqrt((lambda + 2G) / rho) in plane strain (sqrt(E / ((1 - nu^2) rho)) in plane stress),
  and c_s = sqrt(G / rho) for a transverse step.  The half-value point of a smoothed step moves
  with the long-wave speed (the ramp only shifts it by a constant time); lattice dispersion
  spreads the front about the same point.
* Standing waves in a fully periodic box, along x (along the rows) and along y: the frequency of
  the longest mode is c k (isotropy of the hexagonal MCA lattice).

Continuum speeds come from conftest.Elastic (formulas written out there).
"""
from __future__ import annotations

import numpy as np
import pytest

from conftest import D, DY, elastic
from mcaframe import layout as L

PAIR = {"elasticity": {"law": "pair"}}


def front_speed(make_periodic_strip, make_integrator, nu, plane="strain", transverse=False,
                laws=None, nrows=240, ncols=6, v0=1.0, c_run=None):
    bv = (v0, 0.0) if transverse else (0.0, v0)
    sysm = make_periodic_strip(ncols, nrows, nu=nu, plane=plane, bottom_rows=2,
                               bottom_mask=L.BC_X | L.BC_Y, bottom_v=bv)
    el = elastic(nu)
    row = sysm.row
    # the periodic lattice wraps: every element off the top and bottom rows has six bonds
    inner = (row > 0) & (row < nrows - 1)
    assert (sysm.EI[L.INB0][inner] == 6).all()
    assert (sysm.EI[L.INB0][~inner] == 4).all()
    c_ref = el.c_s() if transverse else el.c_p(plane)
    integ = make_integrator(sysm, laws=laws, ramp_time=10.0 * D / el.c_p(plane))
    # run until a front at the expected speed (c_run, default c_ref) is ~20 rows below the top
    nsteps = int((nrows - 20) * DY / (c_run or c_ref) / integ.dt)
    f = L.EVX if transverse else L.EVY
    cnt = np.bincount(row)
    vel = np.empty((nsteps, nrows))
    for k in range(nsteps):
        integ.advance(1)
        vel[k] = np.bincount(row, sysm.E[f]) / cnt
    t = (np.arange(nsteps) + 1) * integ.dt
    rows = np.arange(20, nrows - 40)
    t_half = []
    for r in rows:
        v = vel[:, r]
        i = int(np.argmax(v >= 0.5 * v0))
        assert v[i] >= 0.5 * v0 and i > 0, f"the front never reached row {r}"
        t_half.append(t[i - 1] + (0.5 * v0 - v[i - 1]) / (v[i] - v[i - 1]) * integ.dt)
    slope = np.polyfit(np.array(t_half), rows * DY, 1)[0]
    return slope, c_ref


@pytest.mark.parametrize("nu,plane", [(0.1, "strain"), (0.28, "strain"), (0.4, "strain"),
                                      (0.28, "stress"), (0.4, "stress")])
def test_p_wave_front_speed(make_periodic_strip, make_integrator, nu, plane):
    c, c_ref = front_speed(make_periodic_strip, make_integrator, nu, plane)
    # measured: 0.994 - 0.996 c_p (the slight lag is lattice dispersion of the front)
    assert c == pytest.approx(c_ref, rel=0.03)


@pytest.mark.parametrize("nu", [0.1, 0.4])
def test_s_wave_front_speed(make_periodic_strip, make_integrator, nu):
    """Shear step: checks tau = 2 G gamma and the element spins (free, driven by the pair shear
    couples) at the dynamic level; measured 0.997 c_s."""
    c, c_ref = front_speed(make_periodic_strip, make_integrator, nu, transverse=True)
    assert c == pytest.approx(c_ref, rel=0.03)


def test_pair_law_p_wave_is_not_the_input_one(make_periodic_strip, make_integrator):
    """Control: without the many-body term the uniaxial-strain modulus of the lattice is 2G
    (k_n = k_s), not lambda + 2G: c = sqrt(2G / rho) = 0.577 c_p at nu = 0.4."""
    el = elastic(0.4)
    c_pair = np.sqrt(2.0 * el.G / el.rho)
    c, c_ref = front_speed(make_periodic_strip, make_integrator, 0.4, laws=PAIR, c_run=c_pair)
    assert c < 0.7 * c_ref
    assert c == pytest.approx(c_pair, rel=0.03)


def standing_wave_frequency(make_periodic_box, make_integrator, nu, direction, longitudinal,
                            plane="strain", laws=None, n=48):
    """Longest standing wave of a periodic box, initial velocity v0 sin(k s); the frequency from
    the zero crossings of its modal amplitude (at (2m + 1) pi / (2 Omega))."""
    if direction == "x":
        sysm = make_periodic_box(n, 4, nu=nu, plane=plane)
        Lw = sysm.box[0]
    else:
        sysm = make_periodic_box(4, 2 * int(round(n / (2 * np.sqrt(3) / 2))), nu=nu, plane=plane)
        Lw = sysm.box[1]
    E = sysm.E
    k = 2 * np.pi / Lw
    s = E[L.EX] if direction == "x" else E[L.EY]
    shape = np.sin(k * s)
    if longitudinal:
        f = L.EVX if direction == "x" else L.EVY
    else:
        f = L.EVY if direction == "x" else L.EVX
        # spin = the continuum rotation rate (1/2 curl v), so no spin mode is excited
        E[L.EOM] = (0.5 if direction == "x" else -0.5) * k * np.cos(k * s)
    E[f] = shape
    integ = make_integrator(sysm, laws=laws)
    el = elastic(nu)
    c = el.c_p(plane) if longitudinal else el.c_s()
    omega = c * k
    nsteps = int(2.2 * 2 * np.pi / omega / integ.dt)
    a = np.empty(nsteps)
    for i in range(nsteps):
        integ.advance(1)
        a[i] = (E[f] * shape).sum() / (shape ** 2).sum()
    t = (np.arange(nsteps) + 1) * integ.dt
    z = np.nonzero(np.sign(a[1:]) != np.sign(a[:-1]))[0]
    tz = t[z] - a[z] * (t[z + 1] - t[z]) / (a[z + 1] - a[z])
    assert len(tz) >= 3
    half_period = np.polyfit(np.arange(len(tz)), tz, 1)[0]
    return np.pi / half_period, omega


@pytest.mark.parametrize("nu", [0.1, 0.28, 0.4])
@pytest.mark.parametrize("direction", ["x", "y"])
@pytest.mark.parametrize("longitudinal", [True, False], ids=["P", "S"])
def test_standing_wave_frequency_isotropic(make_periodic_box, make_integrator, nu, direction,
                                           longitudinal):
    """kd = 2 pi / 48: lattice dispersion < 1e-3; measured 0.9975 - 0.9998 of c k."""
    w, w_ref = standing_wave_frequency(make_periodic_box, make_integrator, nu, direction,
                                       longitudinal)
    assert w == pytest.approx(w_ref, rel=0.005)
