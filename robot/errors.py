"""Exceptions raised by the robot package."""


class RobotError(ValueError):
    """Base class of every error the robot package raises on bad input."""


class GeometryError(RobotError):
    """A geometry or plant parameter is invalid (non-finite, non-positive, inconsistent)."""


class UnreachablePoseError(RobotError):
    """A pose cannot be reached; ``reasons`` lists every violated limit."""

    def __init__(self, message: str, reasons: tuple[str, ...] = ()):
        super().__init__(message)
        self.reasons = reasons


class PlantDivergedError(RobotError):
    """The simulated plant went non-finite or broke its loop closure; it kept its last good
    state (see robot/plant.py)."""
