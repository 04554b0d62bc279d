"""Units at the edge: every file and payload declares its units, converted once to mm / rad.

Internally robocal works in millimetres and radians. These helpers are the only place
where a declared unit string becomes a scale factor, and where an internal value becomes
the value every payload, export and page shows: lengths in mm, angles in deg (`to_edge`,
`from_edge`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal, overload

import numpy as np

from .typing import ArrayLike, FloatArray

LENGTH_UNITS: dict[str, float] = {"mm": 1.0, "m": 1000.0, "cm": 10.0, "um": 1e-3, "in": 25.4}
ANGLE_UNITS: dict[str, float] = {"rad": 1.0, "deg": np.pi / 180.0, "mrad": 1e-3}

Quantity = Literal["length", "angle"]


def length_scale(unit: str) -> float:
    """Factor that converts a length in `unit` to mm.

    Raises:
        ValueError: the unit is not a known length unit.
    """
    try:
        return LENGTH_UNITS[unit]
    except KeyError:
        raise ValueError(
            f"unknown length unit {unit!r}: expected one of {sorted(LENGTH_UNITS)}"
        ) from None


def angle_scale(unit: str) -> float:
    """Factor that converts an angle in `unit` to rad.

    Raises:
        ValueError: the unit is not a known angle unit.
    """
    try:
        return ANGLE_UNITS[unit]
    except KeyError:
        raise ValueError(
            f"unknown angle unit {unit!r}: expected one of {sorted(ANGLE_UNITS)}"
        ) from None


def scale_for(quantity: Quantity, unit: str) -> float:
    """Factor to internal units (mm or rad) for a quantity of the given kind."""
    if quantity == "length":
        return length_scale(unit)
    if quantity == "angle":
        return angle_scale(unit)
    raise ValueError(f"unknown quantity {quantity!r}: expected 'length' or 'angle'")


def internal_unit(quantity: Quantity) -> str:
    """The internal unit name of a quantity: 'mm' for length, 'rad' for angle."""
    return "mm" if quantity == "length" else "rad"


# --- edge values: what every payload and export carries ----------------------------------
DEG_PER_RAD = 180.0 / np.pi
EDGE_UNITS: dict[str, str] = {"mm": "mm", "rad": "deg"}
INTERNAL_UNITS: dict[str, str] = {edge: internal for internal, edge in EDGE_UNITS.items()}


def edge_unit(unit: str) -> str:
    """The unit a value of internal unit `unit` carries at the edge: 'mm' -> 'mm', 'rad' -> 'deg'.

    Raises:
        ValueError: `unit` is not an internal unit.
    """
    try:
        return EDGE_UNITS[unit]
    except KeyError:
        raise ValueError(f"unknown internal unit {unit!r}: expected one of {sorted(EDGE_UNITS)}") from None


def _factor(unit: str, table: dict[str, str], what: str) -> float:
    if unit not in table:
        raise ValueError(f"unknown {what} unit {unit!r}: expected one of {sorted(table)}")
    return DEG_PER_RAD if unit in ("rad", "deg") else 1.0


def _factors(units: str | Sequence[str], table: dict[str, str], what: str) -> float | FloatArray:
    if isinstance(units, str):
        return _factor(units, table, what)
    return np.array([_factor(u, table, what) for u in units], dtype=float)


@overload
def to_edge(value: float, unit: str) -> float: ...
@overload
def to_edge(value: ArrayLike, unit: str | Sequence[str]) -> FloatArray: ...
def to_edge(value: float | ArrayLike, unit: str | Sequence[str]) -> float | FloatArray:
    """An internal value (mm / rad) as the edge shows it (mm / deg): the one conversion
    every payload, export and page uses.

    Args:
        value: a number or an array (..., K) in internal units.
        unit: its internal unit, 'mm' or 'rad', or one per last-axis entry (K,) (a joint
            vector with revolute and prismatic joints, say).

    Returns:
        A float for a float, else an array; angles × 180/π (exactly `numpy.degrees`).
    """
    if isinstance(value, (int, float)) and isinstance(unit, str):
        return float(value) * _factor(unit, EDGE_UNITS, "internal")
    out: FloatArray = np.asarray(value, dtype=float) * _factors(unit, EDGE_UNITS, "internal")
    return out


@overload
def from_edge(value: float, unit: str) -> float: ...
@overload
def from_edge(value: ArrayLike, unit: str | Sequence[str]) -> FloatArray: ...
def from_edge(value: float | ArrayLike, unit: str | Sequence[str]) -> float | FloatArray:
    """An edge value (mm / deg) in internal units (mm / rad): the inverse of `to_edge`.

    `to_edge(from_edge(y, u), unit) == y` holds exactly for every `y = to_edge(x, unit)`
    (division by the factor `to_edge` multiplies with), so a stored payload read back and
    written again is the same bytes.
    """
    if isinstance(value, (int, float)) and isinstance(unit, str):
        return float(value) / _factor(unit, INTERNAL_UNITS, "edge")
    out: FloatArray = np.asarray(value, dtype=float) / _factors(unit, INTERNAL_UNITS, "edge")
    return out
