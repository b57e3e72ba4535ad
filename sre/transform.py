"""Frames and poses (SPEC §0, Eq. 1): sensor S -> base B -> world W, and the heading frame H.

Poses come in the forms the wire format uses: ``None`` (identity), a 4 x 4 homogeneous
matrix, or a mapping ``{"position": [x, y, z], "orientation": [qx, qy, qz, qw]}``,
``{"position": ..., "rpy": [roll, pitch, yaw]}`` (radians, R = Rz(yaw) Ry(pitch) Rx(roll),
the ROS/URDF convention) or ``{"matrix": 4x4}``. Quaternions are (x, y, z, w) as in ROS;
one within 1 % of unit length is normalised, a zero or farther one is an error.

The heading frame H has its origin at the base, z = world z (gravity up) and x along the
direction of motion projected on the horizontal plane.

>>> T = pose_to_matrix({"position": [1, 2, 3], "rpy": [0, 0, np.pi / 2]})
>>> np.round(transform_points(T, [[1.0, 0.0, 0.0]]), 6)
array([[1., 3., 3.]])
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InvalidPoseError

__all__ = ["pose_to_matrix", "quaternion_to_matrix", "rpy_to_matrix", "transform_points",
           "yaw_of", "heading_frame", "QUATERNION_NORM_TOLERANCE"]

QUATERNION_NORM_TOLERANCE = 0.01
"""Largest | |q| - 1 | that is normalised silently; beyond it a quaternion is rejected."""

_POSE_KEYS = {"position", "orientation", "rpy", "matrix"}


def _finite_vector(value: Any, n: int, what: str, field: str) -> NDArray[np.float64]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidPoseError(f"{what} must be {n} numbers, got {value!r}", field=field) from exc
    if arr.shape != (n,):
        raise InvalidPoseError(f"{what} must be {n} numbers, got shape {arr.shape}", field=field)
    if not np.all(np.isfinite(arr)):
        raise InvalidPoseError(f"{what} must be finite, got {arr.tolist()}", field=field)
    return arr


def quaternion_to_matrix(q: ArrayLike, field: str = "orientation") -> NDArray[np.float64]:
    """3 x 3 rotation matrix of a quaternion (x, y, z, w); normalised if within 1 % of unit."""
    q = _finite_vector(q, 4, "a quaternion (x, y, z, w)", field)
    norm = float(np.linalg.norm(q))
    if norm == 0.0:
        raise InvalidPoseError("the quaternion is zero", field=field)
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise InvalidPoseError(f"the quaternion's norm is {norm:.4g}, not 1 (tolerance "
                               f"{QUATERNION_NORM_TOLERANCE})", field=field)
    x, y, z, w = q / norm
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def rpy_to_matrix(rpy: ArrayLike, field: str = "rpy") -> NDArray[np.float64]:
    """3 x 3 rotation of roll, pitch, yaw [rad]: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = _finite_vector(rpy, 3, "rpy (roll, pitch, yaw) [rad]", field)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def pose_to_matrix(pose: Any, field: str = "pose") -> NDArray[np.float64]:
    """A pose in any accepted form (see the module docstring) as a 4 x 4 matrix.

    Raises
    ------
    InvalidPoseError
        If the pose is malformed, not finite, not a rigid transform, or its quaternion is
        zero or not within 1 % of unit length.
    """
    if pose is None:
        return np.eye(4)
    if isinstance(pose, Mapping):
        unknown = sorted(set(pose) - _POSE_KEYS)
        if unknown:
            raise InvalidPoseError(f"unknown pose key(s): {', '.join(unknown)}", field=field)
        if "matrix" in pose:
            if len(pose) != 1:
                raise InvalidPoseError("`matrix` excludes `position`/`orientation`/`rpy`", field=field)
            return pose_to_matrix(pose["matrix"], f"{field}.matrix")
        if "orientation" in pose and "rpy" in pose:
            raise InvalidPoseError("give `orientation` or `rpy`, not both", field=field)
        T = np.eye(4)
        if "position" in pose:
            T[:3, 3] = _finite_vector(pose["position"], 3, "position [m]", f"{field}.position")
        if "orientation" in pose:
            T[:3, :3] = quaternion_to_matrix(pose["orientation"], f"{field}.orientation")
        elif "rpy" in pose:
            T[:3, :3] = rpy_to_matrix(pose["rpy"], f"{field}.rpy")
        return T
    try:
        T = np.asarray(pose, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidPoseError(f"`{field}` must be a 4x4 matrix or a pose mapping", field=field) from exc
    if T.shape != (4, 4):
        raise InvalidPoseError(f"`{field}` must be a 4x4 matrix, got shape {T.shape}", field=field)
    if not np.all(np.isfinite(T)):
        raise InvalidPoseError(f"`{field}` must be finite", field=field)
    R = T[:3, :3]
    if not _close(T[3], _LAST_ROW, 1e-9) or not _close(R @ R.T, _EYE3, 1e-3) or np.linalg.det(R) < 0:
        raise InvalidPoseError(f"`{field}` is not a rigid transform (rotation + translation)", field=field)
    return T.copy()


_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_EYE3 = np.eye(3)


def _close(a: NDArray[np.float64], b: NDArray[np.float64], atol: float) -> bool:
    """``np.allclose(a, b, atol=atol)`` for finite arrays (its default rtol 1e-5), without its 50 µs of overhead."""
    return bool((np.abs(a - b) <= atol + 1e-5 * np.abs(b)).all())


def transform_points(T: NDArray[np.float64], points: ArrayLike) -> NDArray[np.float64]:
    """Apply a 4 x 4 transform to (N, 3) points."""
    p = np.asarray(points, dtype=np.float64)
    # einsum, not `@`: a BLAS call here competes with open3d's thread pool (measured up to 15x slower).
    return np.einsum("ij,nj->ni", T[:3, :3], p) + T[:3, 3]


def yaw_of(T: NDArray[np.float64]) -> float:
    """Heading [rad] of a pose: the angle of its x axis projected on the world xy-plane."""
    x_axis = T[:3, 0]
    if math.hypot(x_axis[0], x_axis[1]) < 1e-9:  # pointing straight up or down: use -z instead
        x_axis = -T[:3, 2] if x_axis[2] > 0 else T[:3, 2]
    return math.atan2(x_axis[1], x_axis[0])


def heading_frame(T_world_base: NDArray[np.float64], direction: float | None = None) -> NDArray[np.float64]:
    """T_world_heading: origin at the base, z up, x along ``direction`` (world yaw, rad; default base yaw)."""
    if direction is None:
        direction = yaw_of(T_world_base)
    elif not (isinstance(direction, (int, float, np.floating)) and math.isfinite(direction)):
        raise InvalidPoseError(f"`direction` must be a finite angle in radians, got {direction!r}",
                               field="direction")
    c, s = math.cos(direction), math.sin(direction)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = T_world_base[:3, 3]
    return T
