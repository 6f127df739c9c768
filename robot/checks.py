"""The one check of a scalar parameter, shared by the robot package's frozen dataclasses."""

from __future__ import annotations

import math

from robot.errors import GeometryError, RobotError


def require_number(
    name: str,
    value,
    *,
    positive: bool = False,
    nonnegative: bool = False,
    error: type[RobotError] = GeometryError,
) -> None:
    """Raise ``error`` unless ``value`` is a finite int or float (not a bool), and > 0 with
    ``positive`` or >= 0 with ``nonnegative``."""
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if ok and positive:
        ok = value > 0.0
    elif ok and nonnegative:
        ok = value >= 0.0
    if not ok:
        bound = " > 0" if positive else (" >= 0" if nonnegative else "")
        raise error(f"{name} must be a finite number{bound}, got {value!r}")
