"""Quantities with units in recipes, via pint: ``"25 um"``, ``"206 GPa"``, ``"5 m/s"``.

Internally everything is SI.  A bare number is taken as SI already.
"""
from __future__ import annotations

import functools

from .errors import UserError


@functools.lru_cache(maxsize=1)
def _ureg():
    import pint
    return pint.UnitRegistry()


def to_si(value, unit: str, *, source: str = "", key: str = "") -> float:
    """Convert ``value`` (number or string with units) to a float in the SI unit ``unit``
    (``"1"`` for dimensionless)."""
    if isinstance(value, bool):
        raise UserError("expected a number", file=source, key=key, value=value,
                        allowed=f"a number or a string with units of {unit}")
    if isinstance(value, (int, float)):
        return float(value)
    if not isinstance(value, str):
        raise UserError("expected a number", file=source, key=key, value=value,
                        allowed=f"a number or a string with units of {unit}")
    ureg = _ureg()
    try:
        q = ureg.Quantity(value.strip())
    except Exception:
        raise UserError("cannot read this quantity", file=source, key=key, value=value,
                        allowed=f"a number or a string like '25 um' with units of {unit}") from None
    target = ureg.Unit("") if unit in ("1", "") else ureg.Unit(unit)
    try:
        return float(q.to(target).magnitude)
    except Exception:
        raise UserError(f"wrong unit (needs {unit})", file=source, key=key, value=value,
                        allowed=f"a quantity convertible to {unit}") from None
