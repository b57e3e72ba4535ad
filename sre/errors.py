"""Errors raised by :mod:`sre`.

Our exception hierarchy::

    SREError                      base of everything this package raises on purpose
    ├── InvalidInputError         (also a ValueError) a caller's argument is malformed
    │   ├── EmptyCloudError       no usable point is left (empty, all NaN, all out of range)
    │   ├── InvalidPoseError      a pose is not finite, a quaternion is zero / far from unit
    │   ├── InvalidParameterError an unknown parameter name or a value out of its range
    │   └── StaleScanError        a scan older than the newest one a terrain map has applied
    └── ScanFormatError           (also a ValueError) a scan file cannot be read

A caller that only cares about bad input can catch ``ValueError``.
"""

from __future__ import annotations

__all__ = [
    "SREError",
    "InvalidInputError",
    "EmptyCloudError",
    "InvalidPoseError",
    "InvalidParameterError",
    "ScanFormatError",
    "StaleScanError",
]


class SREError(Exception):
    """Base class of the errors raised by :mod:`sre`."""


class InvalidInputError(SREError, ValueError):
    """An argument is malformed (shape, dtype, range). ``field`` names it when known."""

    def __init__(self, message: str, *, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field


class EmptyCloudError(InvalidInputError):
    """No usable point remains after dropping non-finite and out-of-range points."""


class InvalidPoseError(InvalidInputError):
    """A pose is not finite, or its quaternion is zero or far from unit length."""


class InvalidParameterError(InvalidInputError):
    """An analysis parameter or robot profile entry is unknown or out of range."""


class StaleScanError(InvalidInputError):
    """A scan's stamp is older than the newest scan a :class:`sre.TerrainMap` has applied (``field="stamp"``)."""


class ScanFormatError(SREError, ValueError):
    """A scan file is unreadable: unknown extension, truncated or malformed content."""
