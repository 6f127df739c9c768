"""Exceptions raised by the control package."""


class ControlError(ValueError):
    """Base class of every error the control package raises on bad input."""


class ParameterError(ControlError):
    """A controller parameter is out of its valid range or not finite."""


class SensorDataError(ControlError):
    """A sensor sample is unusable; it is never read as zero force.

    ``reason`` is one of ``non_finite``, ``stale``, ``frozen``, ``saturated``.
    """

    def __init__(self, message: str, reason: str = "non_finite"):
        super().__init__(message)
        self.reason = reason
