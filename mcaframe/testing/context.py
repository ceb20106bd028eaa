"""What the conformance checks share: the law under test with its reference parameters, the
failure of a check, and the face factor of the core (kept apart so that the law checks and the
scene checks import it from below, not from each other)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..laws import Law

FACE = 2.0 / math.sqrt(3.0)      # u = h 2/sqrt(3): the face separation the core hands the law


class _Fail(Exception):
    pass


def _need(cond, msg):
    if not cond:
        raise _Fail(msg)


@dataclass
class _Ctx:
    law: Law
    p: np.ndarray                 # the reference parameter array (SI)
    material: dict
    values: dict

    def fn(self, name):
        return self.law.functions[name]

    def with_param(self, k: int, v: float) -> np.ndarray:
        q = self.p.copy()
        q[k] = v
        return q
