"""SRE: slopeness, roughness and empty-space traversability indices (Gholami & Ramirez-Serrano, 2025).

>>> import sre
>>> sre.score_ellipse((0, 1.44), (0.36, 0.86), (-1.78, 1.78, 0.06, 3.51), [[0, 0.299]], 0.1).S
2.309...
"""

from .ellipse import EllipseScore, score_ellipse
from .errors import (EmptyCloudError, InvalidInputError, InvalidParameterError, InvalidPoseError,
                     ScanFormatError, SREError, StaleScanError)
from .params import Params
from .pipeline import Analysis, analyze
from .mapping import TerrainMap
from .robot import Mode, RobotProfile, default_robot

__version__ = "0.1.0"

__all__ = [
    "analyze", "Analysis", "TerrainMap", "score_ellipse", "EllipseScore",
    "Params", "Mode", "RobotProfile", "default_robot",
    "SREError", "InvalidInputError", "EmptyCloudError", "InvalidPoseError", "InvalidParameterError",
    "ScanFormatError", "StaleScanError", "__version__",
]


def __getattr__(name: str):  # lazy: `sre.scenes` imports open3d's ray caster only when used
    if name == "scenes":
        import importlib

        return importlib.import_module(".scenes", __name__)
    raise AttributeError(f"module 'sre' has no attribute {name!r}")
