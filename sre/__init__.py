"""SRE: slopeness, roughness and empty-space traversability indices (Gholami & Ramirez-Serrano, 2025)."""

from .errors import (EmptyCloudError, InvalidInputError, InvalidParameterError, InvalidPoseError,
                     ScanFormatError, SREError)
from .params import Params
from .robot import Mode, RobotProfile, default_robot

__version__ = "0.1.0"

__all__ = [
    "Params", "Mode", "RobotProfile", "default_robot",
    "SREError", "InvalidInputError", "EmptyCloudError", "InvalidPoseError", "InvalidParameterError",
    "ScanFormatError", "__version__",
]
