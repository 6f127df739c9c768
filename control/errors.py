"""Exceptions raised by the control package."""


class ControlError(ValueError):
    """Base class of every error the control package raises on bad input."""


class ParameterError(ControlError):
    """A controller parameter is out of its valid range or not finite."""


class SensorDataError(ControlError):
    """A sensor sample is non-finite, stale or otherwise unusable; it is never read as zero."""
