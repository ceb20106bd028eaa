"""Hexagonal close packing of equal disks, and regions built from shapes.

Element ``i`` of a body sits on the lattice ``x = x0 + (k + (row mod 2)/2) d``,
``y = y0 + row * d * sqrt(3)/2``.  Each element has six nearest neighbours at distance ``d``; the
contact (face) area of a pair is ``S0 = 2 R h / sqrt(3)`` (seed eq. 1) and the element area is
``Omega = (sqrt(3)/2) d^2`` (the hexagonal Voronoi cell), so that ``R S0 / (Omega h) = 1/3`` and
the element stress of seed eq. 3 reproduces the continuum tensor exactly for homogeneous strain.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

SQRT3 = math.sqrt(3.0)


def face_area(d: float, h: float) -> float:
    """S0 = 2 R h / sqrt(3) with R = d/2 (seed eq. 1)."""
    return d * h / SQRT3


def cell_area(d: float) -> float:
    """Area of the hexagonal cell of one element, (sqrt 3 / 2) d^2."""
    return 0.5 * SQRT3 * d * d


# --- shapes ---------------------------------------------------------------------------------
class Shape:
    """A 2D region; ``contains`` is vectorised over points."""

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def bounds(self) -> tuple[float, float, float, float]:  # pragma: no cover
        raise NotImplementedError

    def __or__(self, other: "Shape") -> "Shape":
        return Union(self, other)

    def __sub__(self, other: "Shape") -> "Shape":
        return Difference(self, other)


@dataclass(frozen=True)
class Rectangle(Shape):
    x0: float
    x1: float
    y0: float
    y1: float

    def contains(self, x, y):
        e = 1e-9 * max(abs(self.x1 - self.x0), abs(self.y1 - self.y0))
        return (x >= self.x0 - e) & (x < self.x1 - e) & (y >= self.y0 - e) & (y <= self.y1 + e)

    def bounds(self):
        return (self.x0, self.x1, self.y0, self.y1)


@dataclass(frozen=True)
class Trapezoid(Shape):
    """Trapezoid with horizontal parallel sides: ``base`` width at ``y_base``, ``top`` width at
    ``y_base + height`` (``height < 0`` points it downwards), centred on ``xc``."""
    xc: float
    y_base: float
    base: float
    top: float
    height: float

    def contains(self, x, y):
        s = (y - self.y_base) / self.height           # 0 at the base, 1 at the top
        half = 0.5 * (self.base + (self.top - self.base) * s)
        e = 1e-9
        ex = 1e-6 * max(self.base, self.top, abs(self.height))   # lattice points on the flank count
        return (s >= -e) & (s <= 1.0 + e) & (np.abs(x - self.xc) <= half + ex)

    def bounds(self):
        y0, y1 = sorted((self.y_base, self.y_base + self.height))
        w = 0.5 * max(self.base, self.top)
        return (self.xc - w, self.xc + w, y0, y1)


@dataclass(frozen=True)
class Union(Shape):
    a: Shape
    b: Shape

    def contains(self, x, y):
        return self.a.contains(x, y) | self.b.contains(x, y)

    def bounds(self):
        A, B = self.a.bounds(), self.b.bounds()
        return (min(A[0], B[0]), max(A[1], B[1]), min(A[2], B[2]), max(A[3], B[3]))


@dataclass(frozen=True)
class Difference(Shape):
    a: Shape
    b: Shape

    def contains(self, x, y):
        return self.a.contains(x, y) & ~self.b.contains(x, y)

    def bounds(self):
        return self.a.bounds()


def hex_points(shape: Shape, d: float, origin: tuple[float, float] = (0.0, 0.0),
               period_x: float = 0.0) -> np.ndarray:
    """Lattice points of the hexagonal close packing (spacing ``d``) inside ``shape``.

    ``origin`` is a lattice point (row 0).  With ``period_x > 0`` the points are wrapped into
    ``[0, period_x)``; the period must then be a whole number of spacings."""
    x0, x1, y0, y1 = shape.bounds()
    dy = 0.5 * SQRT3 * d
    r0 = math.floor((y0 - origin[1]) / dy) - 1
    r1 = math.ceil((y1 - origin[1]) / dy) + 1
    rows = np.arange(r0, r1 + 1)
    k0 = math.floor((x0 - origin[0]) / d) - 2
    k1 = math.ceil((x1 - origin[0]) / d) + 2
    ks = np.arange(k0, k1 + 1)
    R, K = np.meshgrid(rows, ks, indexing="ij")
    X = origin[0] + (K + 0.5 * (R % 2)) * d
    Y = origin[1] + R * dy
    X, Y = X.ravel(), Y.ravel()
    m = shape.contains(X, Y)
    pts = np.stack([X[m], Y[m]], axis=1)
    if period_x > 0.0:
        pts[:, 0] = np.mod(pts[:, 0], period_x)
        # drop exact duplicates created by wrapping
        key = np.round(pts / (1e-6 * d)).astype(np.int64)
        _, idx = np.unique(key, axis=0, return_index=True)
        pts = pts[np.sort(idx)]
    order = np.lexsort((pts[:, 0], pts[:, 1]))
    return pts[order]
