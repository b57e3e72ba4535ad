"""Reproducible synthetic scenes with known truth, sampled as a sensor sees them.

A :class:`Scene` is a triangle mesh in the world frame W (REP-103: x forward, y left,
z up, metres; gravity-aligned, floor at z = 0) whose faces are grouped into named
:class:`Part` objects, plus a ``truth`` dict of the quantities the scene was built
with (door width, clearance, ramp angle, ...). :meth:`Scene.scan` samples it by ray
casting (``open3d.t.geometry.RaycastingScene``) with a :class:`SpinningLidar` or a
:class:`DepthCamera` and returns a :class:`Scan`: the noisy points in the sensor frame,
the poses, the part and true normal of every hit and the true area of surface seen.

Frames
------
- W, world: z up, floor at z = 0. Every generator puts the robot at the origin facing +x.
- B, base: on the floor between the feet; ``Scene.base_pose`` is ``T_world_base``
  (identity by default).
- S, sensor: for both sensor models x forward (optical axis, lidar azimuth 0),
  y left, z up. This is *not* the camera optical frame (z forward). The default mount
  ``Scene.sensor_to_base`` = ``T_base_sensor`` puts the sensor 1.7 m above the base,
  level (a lidar on the humanoid's head).

Obstacles are placed ahead at x = 2.0 .. 2.6 m where it matters: the analysis' virtual
box spans that range ahead of the base by default (SPEC §5).

Examples
--------
>>> scene = step(height=0.15, x=2.0)
>>> [p.name for p in scene.parts], scene.truth["height"]
(['floor', 'riser', 'upper'], 0.15)
>>> scan = scene.scan(SpinningLidar(noise_m=0.0), seed=0)
>>> world = scan.points @ scan.sensor_pose[:3, :3].T + scan.sensor_pose[:3, 3]
>>> upper = scan.hit_part == 2
>>> bool(np.allclose(world[upper, 2], 0.15, atol=1e-4))
True
"""

from __future__ import annotations

import functools
import math
import numbers
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InvalidInputError, InvalidPoseError

__all__ = [
    "Part", "SpinningLidar", "DepthCamera", "Scan", "Scene", "pose_matrix", "look_at", "ray_caster",
    "flat_floor", "ramp", "ramp_plane", "stairs", "rough_patch", "doorway", "tunnel", "table",
    "step", "corridor", "wall", "truss", "curved_body", "closet", "mixed",
    "PART_KINDS", "DEFAULT_SENSOR_HEIGHT_M", "DEFAULT_FLOOR_SIZE_M",
]

#: Height of the default sensor mount above the base origin [m] (humanoid head lidar).
DEFAULT_SENSOR_HEIGHT_M = 1.7
#: Side of the square floor every generator adds, centred on the origin [m].
DEFAULT_FLOOR_SIZE_M = 20.0
#: Closed set of :attr:`Part.kind` values.
PART_KINDS = ("ground", "wall", "overhang", "obstacle")
#: Angular oversampling of the seen-area integration, per angular direction.
AREA_OVERSAMPLING = 3
#: Lower clamp of |cos(incidence)| in the seen-area integrand (caps grazing footprints).
MIN_INCIDENCE_COS = 0.05
#: Tolerance of the ray-region membership test [rad].
_ANGLE_EPS_RAD = 1e-9


# --------------------------------------------------------------------------- validation

def _real(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InvalidInputError(f"`{name}` must be a real number, got {value!r}", field=name)
    v = float(value)
    if not math.isfinite(v):
        raise InvalidInputError(f"`{name}` must be finite, got {value!r}", field=name)
    return v


def _positive(name: str, value: Any) -> float:
    v = _real(name, value)
    if not v > 0.0:
        raise InvalidInputError(f"`{name}` must be > 0, got {value!r}", field=name)
    return v


def _non_negative(name: str, value: Any) -> float:
    v = _real(name, value)
    if v < 0.0:
        raise InvalidInputError(f"`{name}` must be >= 0, got {value!r}", field=name)
    return v


def _count(name: str, value: Any, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or int(value) < minimum:
        raise InvalidInputError(f"`{name}` must be an integer >= {minimum}, got {value!r}", field=name)
    return int(value)


def _vector(name: str, value: Any, n: int) -> tuple[float, ...]:
    arr = np.asarray(value, dtype=np.float64) if not isinstance(value, str) else None
    if arr is None or arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"`{name}` must be {n} finite numbers, got {value!r}", field=name)
    return tuple(float(x) for x in arr)


def _choice(name: str, value: Any, options: tuple[str, ...]) -> str:
    if value not in options:
        raise InvalidInputError(f"`{name}` must be one of {options}, got {value!r}", field=name)
    return str(value)


def _as_pose(name: str, value: ArrayLike) -> NDArray[np.float64]:
    """Check a rigid (4, 4) homogeneous transform and return a float64 copy."""
    T = np.array(value, dtype=np.float64)
    if T.shape != (4, 4):
        raise InvalidPoseError(f"`{name}` must have shape (4, 4), got {T.shape}", field=name)
    if not np.all(np.isfinite(T)):
        raise InvalidPoseError(f"`{name}` must be finite", field=name)
    R = T[:3, :3]
    if (not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9)
            or not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0.0):
        raise InvalidPoseError(f"`{name}` must be a rigid transform (rotation + translation)", field=name)
    return T


def _rotate(d: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Rows of `d` (N, 3) rotated by `R` (3, 3), i.e. ``d @ R.T``.

    einsum, not BLAS: OpenBLAS threads right after an open3d cast contend with its
    thread pool and run an order of magnitude slower on few cores.
    """
    return np.einsum("ij,kj->ik", d, R)


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


# --------------------------------------------------------------------------- poses

def _rot_x(a: float) -> NDArray[np.float64]:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_y(a: float) -> NDArray[np.float64]:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a: float) -> NDArray[np.float64]:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def ray_caster() -> tuple[Any, Any]:
    """``(open3d, open3d.core)``, which cast the rays of every scan here.

    Raises
    ------
    ModuleNotFoundError
        open3d is not installed: it is the ``scenes`` extra (``pip install 'sre[scenes]'``), which
        the default install and the image leave out.
    """
    try:
        import open3d
        import open3d.core
    except ImportError as exc:
        raise ModuleNotFoundError("sre.scenes casts rays with open3d, which the default install leaves out: "
                                  "pip install 'sre[scenes]'", name="open3d") from exc
    return open3d, open3d.core


def pose_matrix(position: ArrayLike = (0.0, 0.0, 0.0), rpy: ArrayLike = (0.0, 0.0, 0.0)) -> NDArray[np.float64]:
    """Homogeneous transform from a position and roll/pitch/yaw.

    Parameters
    ----------
    position : (3,) array_like of float
        Translation [m].
    rpy : (3,) array_like of float
        Roll, pitch, yaw [rad]; ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (REP-103 fixed axes).
        A positive pitch turns the x axis nose *down*.

    Returns
    -------
    (4, 4) ndarray of float64

    Examples
    --------
    >>> T = pose_matrix((0.0, 0.0, 1.7), (0.0, np.pi / 2, 0.0))
    >>> np.round(T[:3, 0], 6).tolist()   # x axis now points down
    [0.0, 0.0, -1.0]
    """
    p = _vector("position", position, 3)
    r, pch, y = _vector("rpy", rpy, 3)
    T = np.eye(4)
    T[:3, :3] = _rot_z(y) @ _rot_y(pch) @ _rot_x(r)
    T[:3, 3] = p
    return T


def look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)) -> NDArray[np.float64]:
    """Pose of a sensor at `eye` whose +x axis points at `target` and whose z is roughly `up`.

    Parameters
    ----------
    eye, target : (3,) array_like of float
        Positions [m] in the frame the pose is expressed in; must differ.
    up : (3,) array_like of float
        Preferred z direction. When the view direction is parallel to it, the world
        +x axis is used instead (then +y): looking straight down with the default `up`
        gives a sensor whose z points along world +x and whose y along world +y.

    Returns
    -------
    (4, 4) ndarray of float64
        ``T_frame_sensor`` with columns x = view direction, y = z × x, z = x × y.

    Examples
    --------
    >>> T = look_at((0.0, 0.0, 2.0), (0.0, 0.0, 0.0))
    >>> np.round(T[:3, :3], 6).tolist()
    [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]
    """
    e = np.array(_vector("eye", eye, 3))
    x = np.array(_vector("target", target, 3)) - e
    n = np.linalg.norm(x)
    if n < 1e-12:
        raise InvalidInputError("`eye` and `target` must differ", field="target")
    x /= n
    for u in (np.array(_vector("up", up, 3)), np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])):
        y = np.cross(u, x)
        ny = np.linalg.norm(y)
        if ny > 1e-9:
            break
    y /= ny
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, np.cross(x, y), e
    return T


# --------------------------------------------------------------------------- parts and sensors

@dataclass(frozen=True)
class Part:
    """A named group of scene faces.

    Attributes
    ----------
    name : str
        Unique within its scene (e.g. ``"floor"``, ``"wall"``, ``"ceiling"``).
    kind : {'ground', 'wall', 'overhang', 'obstacle'}
        What the part is to a walking robot: support surfaces, vertical faces, surfaces
        seen from below, free-standing bodies.
    slope_deg : float or None
        Angle [deg] between world +z and the normal of the part's defining planar surface
        as the sensor sees it: top/support surfaces 0 (ramps: their angle), walls,
        risers and boxes seen from the side 90, undersides seen from below 180; None
        when the part is curved or has no single plane (rough patch, truss, cylinder).
    """

    name: str
    kind: str
    slope_deg: float | None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise InvalidInputError(f"`name` must be a non-empty str, got {self.name!r}", field="name")
        _choice("kind", self.kind, PART_KINDS)
        if self.slope_deg is not None:
            s = _real("slope_deg", self.slope_deg)
            if not 0.0 <= s <= 180.0:
                raise InvalidInputError(f"`slope_deg` must be in [0, 180], got {s!r}", field="slope_deg")
            object.__setattr__(self, "slope_deg", s)


def _angular_region(lo: float, hi: float, n_rays: int, *, circular: bool = False) -> tuple[np.ndarray, float]:
    """Midpoint-rule cell centres over [lo, hi] (rad), AREA_OVERSAMPLING cells per ray gap.

    For a circular axis the region is the full circle starting at `lo`, with
    ``AREA_OVERSAMPLING * n_rays`` cells. Returns (centres, cell width).
    """
    n = AREA_OVERSAMPLING * (n_rays if circular else n_rays - 1)
    if n <= 0 or hi <= lo:
        return np.empty(0), 0.0
    width = (hi - lo) / n
    return lo + (np.arange(n) + 0.5) * width, width


@dataclass(frozen=True)
class SpinningLidar:
    """A spinning multi-beam lidar (defaults: the paper's VLP-16 as the brief states it).

    Rays leave the sensor origin at the ring elevations ``linspace(fov_down_deg,
    fov_up_deg, rings)`` (a single ring sits at the middle) and the azimuths
    ``azimuth_min_deg + k * azimuth_step_deg``; a full circle (``max - min == 360``)
    uses ``round(360 / step)`` azimuths, evenly spaced, without repeating the end.
    Azimuth is counter-clockwise from +x (towards +y, REP-103); elevation is positive up.

    Attributes
    ----------
    rings : int
        Number of beams, >= 1.
    fov_up_deg, fov_down_deg : float
        Elevation of the top and bottom ring [deg], in [-90, 90], down <= up.
    azimuth_step_deg : float
        Azimuth spacing [deg], > 0.
    azimuth_min_deg, azimuth_max_deg : float
        Azimuth sweep [deg]; ``0 < max - min <= 360``.
    noise_m : float
        Standard deviation of the Gaussian range noise along each ray [m], >= 0.
    min_range_m, max_range_m : float
        Hits outside ``[min_range_m, max_range_m]`` (true range) give no return [m].
    tilts_deg : tuple of float
        Nodding head: the whole sweep is repeated once per tilt with the sensor pitched by
        that angle about its y axis (positive = nose down) about the sensor origin. All
        rays and points are expressed in the *untilted* sensor frame.
    ring_elevations_deg : tuple of float, optional
        Explicit, possibly non-uniform ring elevations [deg] (an HDL-64E's two blocks); then
        ``rings``, ``fov_down_deg`` and ``fov_up_deg`` are taken from them (their number, lowest
        and highest) and any values given for those are replaced.

    Examples
    --------
    >>> lidar = SpinningLidar()
    >>> lidar.directions().shape
    (28800, 3)
    >>> lidar.fov
    {'elevation_deg': (-10.0, 10.0), 'azimuth_deg': (-180.0, 180.0)}
    """

    rings: int = 16
    fov_up_deg: float = 10.0
    fov_down_deg: float = -10.0
    azimuth_step_deg: float = 0.2
    azimuth_min_deg: float = -180.0
    azimuth_max_deg: float = 180.0
    noise_m: float = 0.03
    min_range_m: float = 0.3
    max_range_m: float = 100.0
    tilts_deg: tuple[float, ...] = (0.0,)
    ring_elevations_deg: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.ring_elevations_deg is not None:
            el = self.ring_elevations_deg
            if isinstance(el, (str, bytes)) or not hasattr(el, "__len__") or len(el) == 0:
                raise InvalidInputError(f"`ring_elevations_deg` must be a non-empty tuple of angles, got {el!r}",
                                        field="ring_elevations_deg")
            e = tuple(sorted(_real("ring_elevations_deg", x) for x in el))
            if len(set(e)) != len(e):
                raise InvalidInputError("`ring_elevations_deg` must not repeat an elevation",
                                        field="ring_elevations_deg")
            object.__setattr__(self, "ring_elevations_deg", e)
            object.__setattr__(self, "rings", len(e))
            object.__setattr__(self, "fov_down_deg", e[0])
            object.__setattr__(self, "fov_up_deg", e[-1])
        _count("rings", self.rings)
        up, down = _real("fov_up_deg", self.fov_up_deg), _real("fov_down_deg", self.fov_down_deg)
        if not -90.0 <= down <= up <= 90.0:
            raise InvalidInputError("need -90 <= `fov_down_deg` <= `fov_up_deg` <= 90", field="fov_down_deg")
        _positive("azimuth_step_deg", self.azimuth_step_deg)
        span = _real("azimuth_max_deg", self.azimuth_max_deg) - _real("azimuth_min_deg", self.azimuth_min_deg)
        if not 0.0 < span <= 360.0 + 1e-9:
            raise InvalidInputError("need 0 < `azimuth_max_deg` - `azimuth_min_deg` <= 360", field="azimuth_max_deg")
        _sensor_ranges(self)
        tilts = self.tilts_deg
        if isinstance(tilts, (str, bytes)) or not hasattr(tilts, "__len__") or len(tilts) == 0:
            raise InvalidInputError(f"`tilts_deg` must be a non-empty tuple of angles, got {tilts!r}", field="tilts_deg")
        t = tuple(_real("tilts_deg", x) for x in tilts)
        if any(abs(x) >= 90.0 for x in t):
            raise InvalidInputError("every tilt must be in (-90, 90) deg", field="tilts_deg")
        object.__setattr__(self, "tilts_deg", t)

    @classmethod
    def from_sensor(cls, sensor: Any, **overrides: Any) -> "SpinningLidar":
        """The ray pattern of a spinning :class:`sre.sensors.SensorModel` (or preset name): its ring
        elevations, azimuth step, range limits and range noise; ``overrides`` set any attribute.

        >>> SpinningLidar.from_sensor("hdl64", azimuth_min_deg=-45.0, azimuth_max_deg=45.0).rings
        64
        """
        from .sensors import get_sensor

        m = get_sensor(sensor)
        if m.kind != "spinning":
            raise InvalidInputError(f"`sensor` must be a spinning lidar, got a {m.kind} model ({m.name})",
                                    field="sensor")
        kw: dict[str, Any] = {"ring_elevations_deg": m.ring_elevations_deg, "azimuth_step_deg": m.azimuth_step_deg,
                              "noise_m": m.range_noise_m or 0.0, "min_range_m": m.min_range_m or 0.3,
                              "max_range_m": m.max_range_m or 100.0}
        kw.update(overrides)
        return cls(**kw)

    @property
    def _full_circle(self) -> bool:
        return self.azimuth_max_deg - self.azimuth_min_deg >= 360.0 - 1e-9

    @property
    def elevations_deg(self) -> NDArray[np.float64]:
        """(rings,) ring elevations [deg], bottom ring first."""
        if self.ring_elevations_deg is not None:
            return np.array(self.ring_elevations_deg)
        if self.rings == 1:
            return np.array([0.5 * (self.fov_down_deg + self.fov_up_deg)])
        return np.linspace(self.fov_down_deg, self.fov_up_deg, self.rings)

    @property
    def azimuths_deg(self) -> NDArray[np.float64]:
        """(A,) azimuths of one ring [deg], from ``azimuth_min_deg`` upwards."""
        span = self.azimuth_max_deg - self.azimuth_min_deg
        if self._full_circle:
            n = max(1, round(360.0 / self.azimuth_step_deg))
            return self.azimuth_min_deg + np.arange(n) * (360.0 / n)
        n = int(math.floor(span / self.azimuth_step_deg + 1e-9)) + 1
        return self.azimuth_min_deg + np.arange(n) * self.azimuth_step_deg

    @functools.cached_property
    def _directions(self) -> NDArray[np.float64]:
        el = np.radians(self.elevations_deg)[:, None]
        az = np.radians(self.azimuths_deg)[None, :]
        d = np.stack(np.broadcast_arrays(np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)), axis=-1)
        d = d.reshape(-1, 3)
        out = np.concatenate([_rotate(d, _rot_y(math.radians(t))) for t in self.tilts_deg], axis=0)
        return _readonly(out)

    def directions(self) -> NDArray[np.float64]:
        """Unit ray directions in the (untilted) sensor frame.

        Returns
        -------
        (R, 3) ndarray of float64, read-only
            ``R = len(tilts_deg) * rings * A``; row ``(k * rings + i) * A + j`` is tilt k,
            ring i (bottom first), azimuth j. Tilt k's rays are ``Ry(tilt_k) @ d``.
        """
        return self._directions

    @functools.cached_property
    def _fov(self) -> tuple[tuple[float, float], tuple[float, float]]:
        lo_az, hi_az = float(self.azimuth_min_deg), float(self.azimuth_max_deg)
        if all(t == 0.0 for t in self.tilts_deg):
            return (float(self.elevations_deg[0]), float(self.elevations_deg[-1])), \
                (lo_az, hi_az if self._full_circle else float(self.azimuths_deg[-1]))
        d = self._directions
        el = np.degrees(np.arcsin(np.clip(d[:, 2], -1.0, 1.0)))
        elev = (float(el.min()), float(el.max()))
        if self._full_circle:
            return elev, (lo_az, hi_az)
        mid = 0.5 * (lo_az + hi_az)
        az = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
        az = (az - mid + 180.0) % 360.0 - 180.0 + mid
        return elev, (float(az.min()), float(az.max()))

    @property
    def fov(self) -> dict[str, tuple[float, float]]:
        """Angular extent of the rays in the untilted sensor frame, tilts included [deg].

        ``{"elevation_deg": (lo, hi), "azimuth_deg": (lo, hi)}``: ring elevations from the
        bottom to the top ring (over all tilts, measured from the rays), and the azimuth
        sweep (``azimuth_min_deg``, ``azimuth_max_deg``) for a full circle, else the first
        to the last ray.
        """
        e, a = self._fov
        return {"elevation_deg": e, "azimuth_deg": a}

    def _area_samples(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Oversampled directions (M, 3) and their weights = solid angle [sr] / coverage."""
        return self._area_grid

    @functools.cached_property
    def _area_grid(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        el_deg = self.elevations_deg
        lo, hi = math.radians(el_deg[0]), math.radians(el_deg[-1])
        el, d_el = _angular_region(lo, hi, self.rings)
        az_deg = self.azimuths_deg
        a0 = math.radians(self.azimuth_min_deg)
        if self._full_circle:
            az, d_az = _angular_region(a0, a0 + 2.0 * math.pi, az_deg.size, circular=True)
            a1 = a0 + 2.0 * math.pi
        else:
            a1 = math.radians(az_deg[-1])
            az, d_az = _angular_region(a0, a1, az_deg.size)
        if el.size == 0 or az.size == 0:
            return np.empty((0, 3)), np.empty(0)
        E, A = np.meshgrid(el, az, indexing="ij")
        E, A = E.ravel(), A.ravel()
        base = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1)
        d_omega = np.cos(E) * d_az * d_el
        rots = [_rot_y(math.radians(t)) for t in self.tilts_deg]
        dirs = [_rotate(base, R) for R in rots]
        if len(rots) == 1:
            return _readonly(dirs[0]), _readonly(d_omega)
        # Union of the tilted sweeps: weight each sample by 1 / (number of sweeps covering it).
        weights = []
        for k, dk in enumerate(dirs):
            cover = np.ones(dk.shape[0])
            for j, Rj in enumerate(rots):
                if j == k:
                    continue
                u = _rotate(dk, Rj.T)      # the direction in sweep j's own frame
                e = np.arcsin(np.clip(u[:, 2], -1.0, 1.0))
                inside = (e >= lo - _ANGLE_EPS_RAD) & (e <= hi + _ANGLE_EPS_RAD)
                if not self._full_circle:
                    mid = 0.5 * (a0 + a1)
                    a = (np.arctan2(u[:, 1], u[:, 0]) - mid + math.pi) % (2.0 * math.pi) - math.pi + mid
                    inside &= (a >= a0 - _ANGLE_EPS_RAD) & (a <= a1 + _ANGLE_EPS_RAD)
                cover += inside
            weights.append(d_omega / cover)
        return _readonly(np.concatenate(dirs)), _readonly(np.concatenate(weights))


@dataclass(frozen=True)
class DepthCamera:
    """A pinhole depth camera with Gaussian range noise along each ray.

    The focal lengths follow from the field of view across the outer pixel edges,
    ``fx = (width / 2) / tan(hfov / 2)`` and ``fy = (height / 2) / tan(vfov / 2)`` [px];
    pixel (row r, column c), row 0 at the top and column 0 at the left, has the ray
    ``(1, -u, -v)`` normalised in the sensor frame (x forward, y left, z up), with
    ``u = (c + 0.5 - width / 2) / fx`` and ``v = (r + 0.5 - height / 2) / fy``.

    Attributes
    ----------
    width, height : int
        Image size [px], >= 1.
    hfov_deg, vfov_deg : float
        Horizontal and vertical field of view across the outer pixel edges [deg], in (0, 180).
    noise_m : float
        Standard deviation of the range noise along each ray [m], >= 0.
    min_range_m, max_range_m : float
        Hits outside ``[min_range_m, max_range_m]`` (true range) give no return [m].

    Examples
    --------
    >>> cam = DepthCamera(width=4, height=3)
    >>> cam.directions().shape
    (12, 3)
    """

    width: int = 160
    height: int = 120
    hfov_deg: float = 87.0
    vfov_deg: float = 58.0
    noise_m: float = 0.003
    min_range_m: float = 0.2
    max_range_m: float = 10.0

    def __post_init__(self) -> None:
        _count("width", self.width)
        _count("height", self.height)
        for name in ("hfov_deg", "vfov_deg"):
            v = _real(name, getattr(self, name))
            if not 0.0 < v < 180.0:
                raise InvalidInputError(f"`{name}` must be in (0, 180), got {v!r}", field=name)
        _sensor_ranges(self)

    @property
    def _focal(self) -> tuple[float, float]:
        return (0.5 * self.width / math.tan(math.radians(self.hfov_deg) / 2.0),
                0.5 * self.height / math.tan(math.radians(self.vfov_deg) / 2.0))

    @property
    def _uv_max(self) -> tuple[float, float]:
        """Image-plane coordinates of the last pixel centre (first = minus it)."""
        fx, fy = self._focal
        return 0.5 * (self.width - 1) / fx, 0.5 * (self.height - 1) / fy

    @staticmethod
    def _rays(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        d = np.stack([np.ones_like(u), -u, -v], axis=-1)
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    @functools.cached_property
    def _directions(self) -> NDArray[np.float64]:
        fx, fy = self._focal
        u = (np.arange(self.width) + 0.5 - 0.5 * self.width) / fx
        v = (np.arange(self.height) + 0.5 - 0.5 * self.height) / fy
        V, U = np.meshgrid(v, u, indexing="ij")
        return _readonly(self._rays(U.ravel(), V.ravel()))

    def directions(self) -> NDArray[np.float64]:
        """Unit ray directions in the sensor frame.

        Returns
        -------
        (height * width, 3) ndarray of float64, read-only
            Row-major pixels: row ``r * width + c`` is pixel (r, c).
        """
        return self._directions

    @property
    def fov(self) -> dict[str, tuple[float, float]]:
        """Angular extent of the pixel-centre grid along the image axes [deg].

        ``{"elevation_deg": (-a, a), "azimuth_deg": (-b, b)}`` with ``a = atan(v_max)``,
        ``b = atan(u_max)`` for the last pixel centre; slightly less than half of
        ``vfov_deg`` / ``hfov_deg``, which run to the outer pixel edges.
        """
        um, vm = self._uv_max
        a, b = math.degrees(math.atan(vm)), math.degrees(math.atan(um))
        return {"elevation_deg": (-a, a), "azimuth_deg": (-b, b)}

    def _area_samples(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Oversampled directions (M, 3) and their solid angles [sr]."""
        return self._area_grid

    @functools.cached_property
    def _area_grid(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        um, vm = self._uv_max
        u, du = _angular_region(-um, um, self.width)
        v, dv = _angular_region(-vm, vm, self.height)
        if u.size == 0 or v.size == 0:
            return np.empty((0, 3)), np.empty(0)
        V, U = np.meshgrid(v, u, indexing="ij")
        U, V = U.ravel(), V.ravel()
        return _readonly(self._rays(U, V)), _readonly(du * dv / (1.0 + U * U + V * V) ** 1.5)


def _sensor_ranges(sensor: SpinningLidar | DepthCamera) -> None:
    _non_negative("noise_m", sensor.noise_m)
    lo, hi = _non_negative("min_range_m", sensor.min_range_m), _positive("max_range_m", sensor.max_range_m)
    if not lo < hi:
        raise InvalidInputError("need `min_range_m` < `max_range_m`", field="min_range_m")


# --------------------------------------------------------------------------- scan and scene

@dataclass(frozen=True, eq=False)
class Scan:
    """One ray-cast sweep of a :class:`Scene`.

    Attributes
    ----------
    points : (N, 3) ndarray of float64
        Hits in the sensor frame S [m] (untilted frame for a nodding lidar), noise added
        along each ray: ``direction * (t + noise)``. No-return rays are dropped.
    base_pose : (4, 4) ndarray
        ``T_world_base``.
    sensor_to_base : (4, 4) ndarray
        ``T_base_sensor``.
    sensor_pose : (4, 4) ndarray
        ``T_world_sensor = base_pose @ sensor_to_base``; world points are
        ``points @ R.T + p`` with ``R, p = sensor_pose[:3, :3], sensor_pose[:3, 3]``.
    hit_part : (N,) ndarray of int64
        Index into ``scene.parts`` of the surface each point hit.
    hit_normal : (N, 3) ndarray of float64
        True unit normal of the hit face in the world frame, facing the sensor.
    seen_area_m2 : float
        True area of scene surface the sensor sees [m²] (see :meth:`Scene.scan`); NaN
        when not computed.
    seen_area_by_part : dict of str to float
        The same per part name (every part listed, 0.0 when unseen).
    fov : dict
        The sensor's :attr:`fov` [deg].
    sensor : SpinningLidar or DepthCamera
        The sensor model used.
    ray_index : (N,) ndarray of int64
        Row of ``sensor.directions()`` each point came from.
    """

    points: NDArray[np.float64] = field(repr=False)
    base_pose: NDArray[np.float64] = field(repr=False)
    sensor_to_base: NDArray[np.float64] = field(repr=False)
    sensor_pose: NDArray[np.float64] = field(repr=False)
    hit_part: NDArray[np.int64] = field(repr=False)
    hit_normal: NDArray[np.float64] = field(repr=False)
    seen_area_m2: float
    seen_area_by_part: dict[str, float]
    fov: dict
    sensor: object
    ray_index: NDArray[np.int64] = field(repr=False)

    def world_points(self) -> NDArray[np.float64]:
        """(N, 3) the points in the world frame [m] (noise included)."""
        R, p = self.sensor_pose[:3, :3], self.sensor_pose[:3, 3]
        return _rotate(self.points, R) + p


@dataclass(frozen=True, eq=False)
class Scene:
    """A triangle-mesh scene in the world frame with its parts and truth.

    Attributes
    ----------
    name : str
        Generator name (``"doorway"``, ...).
    vertices : (V, 3) ndarray of float64
        World coordinates [m].
    faces : (F, 3) ndarray of int64
        Vertex indices of each triangle (winding is not significant).
    face_part : (F,) ndarray of int64
        Index into `parts` of each face.
    parts : tuple of Part
        Named face groups; names are unique.
    truth : dict
        Generator-specific truth (documented per generator), JSON-serialisable plain
        Python values; lengths in m, angles in deg (keys say ``_deg`` where ambiguous).
    base_pose : (4, 4) ndarray
        Default ``T_world_base`` (identity: at the origin facing +x).
    sensor_to_base : (4, 4) ndarray
        Default ``T_base_sensor``: 1.7 m above the base, level.
    """

    name: str
    vertices: NDArray[np.float64] = field(repr=False)
    faces: NDArray[np.int64] = field(repr=False)
    face_part: NDArray[np.int64] = field(repr=False)
    parts: tuple[Part, ...]
    truth: dict
    base_pose: NDArray[np.float64] = field(default_factory=lambda: np.eye(4), repr=False)
    sensor_to_base: NDArray[np.float64] = field(
        default_factory=lambda: pose_matrix((0.0, 0.0, DEFAULT_SENSOR_HEIGHT_M)), repr=False)

    def __post_init__(self) -> None:
        v = np.array(self.vertices, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] == 0 or not np.all(np.isfinite(v)):
            raise InvalidInputError(f"`vertices` must be a finite (V, 3) array, got {v.shape}", field="vertices")
        f = np.array(self.faces)
        if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0 or not np.issubdtype(f.dtype, np.integer):
            raise InvalidInputError(f"`faces` must be an integer (F, 3) array, got {f.shape}", field="faces")
        f = f.astype(np.int64)
        if f.min() < 0 or f.max() >= v.shape[0]:
            raise InvalidInputError("`faces` index outside `vertices`", field="faces")
        parts = tuple(self.parts)
        if not parts or not all(isinstance(p, Part) for p in parts):
            raise InvalidInputError("`parts` must be a non-empty tuple of Part", field="parts")
        if len({p.name for p in parts}) != len(parts):
            raise InvalidInputError("part names must be unique", field="parts")
        fp = np.array(self.face_part)
        if fp.shape != (f.shape[0],) or not np.issubdtype(fp.dtype, np.integer) \
                or fp.min() < 0 or fp.max() >= len(parts):
            raise InvalidInputError("`face_part` must be (F,) indices into `parts`", field="face_part")
        e1, e2 = v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]
        n = np.cross(e1, e2)
        norm = np.linalg.norm(n, axis=1)
        if np.any(norm <= 1e-14):
            raise InvalidInputError("`faces` contains degenerate (zero-area) triangles", field="faces")
        object.__setattr__(self, "vertices", _readonly(v))
        object.__setattr__(self, "faces", _readonly(f))
        object.__setattr__(self, "face_part", _readonly(fp.astype(np.int64)))
        object.__setattr__(self, "parts", parts)
        object.__setattr__(self, "base_pose", _readonly(_as_pose("base_pose", self.base_pose)))
        object.__setattr__(self, "sensor_to_base", _readonly(_as_pose("sensor_to_base", self.sensor_to_base)))
        object.__setattr__(self, "_face_normal", _readonly(n / norm[:, None]))
        object.__setattr__(self, "_raycaster", None)

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_raycaster"] = None   # open3d scenes do not pickle; rebuilt on demand
        return state

    def part_index(self, name: str) -> int:
        """Index in `parts` of the part called `name` (InvalidInputError if absent)."""
        for i, p in enumerate(self.parts):
            if p.name == name:
                return i
        raise InvalidInputError(f"no part named {name!r}; parts are {[p.name for p in self.parts]}", field="name")

    def with_box(self, name: str, lo: ArrayLike, hi: ArrayLike, *, kind: str = "obstacle") -> "Scene":
        """This scene plus an axis-aligned closed box ``[lo, hi]`` (world, m) as a new part ``name``.

        The truth gains ``{name: {"lo": [...], "hi": [...]}}``. For scenes that change over
        time (a box put down, then taken away with :meth:`without`).

        >>> s = flat_floor().with_box("box", (2.0, -0.3, 0.0), (2.6, 0.3, 0.5))
        >>> [p.name for p in s.parts], s.truth["box"]["hi"]
        (['floor', 'box'], [2.6, 0.3, 0.5])
        """
        lo3, hi3 = _vector("lo", lo, 3), _vector("hi", hi, 3)
        if not all(h > low for low, h in zip(lo3, hi3)):
            raise InvalidInputError("`hi` must exceed `lo` on every axis", field="hi")
        if any(p.name == name for p in self.parts):
            raise InvalidInputError(f"the scene already has a part named {name!r}", field="name")
        b = _MeshBuilder.of(self)
        b.aabb(b.part(name, kind, 0.0), lo3, hi3)
        out = b.build(self.name, {**self.truth, name: {"lo": list(lo3), "hi": list(hi3)}})
        return Scene(out.name, out.vertices, out.faces, out.face_part, out.parts, out.truth, self.base_pose,
                     self.sensor_to_base)

    def without(self, *names: str) -> "Scene":
        """This scene with the named parts removed (their faces dropped; the other parts keep their names).

        >>> s = flat_floor().with_box("box", (2.0, -0.3, 0.0), (2.6, 0.3, 0.5)).without("box")
        >>> [p.name for p in s.parts], s.faces.shape[0]
        (['floor'], 2)
        """
        drop = {self.part_index(n) for n in names}
        keep_parts = [i for i in range(len(self.parts)) if i not in drop]
        if not keep_parts:
            raise InvalidInputError("cannot remove every part of a scene", field="names")
        renumber = np.full(len(self.parts), -1, dtype=np.int64)
        renumber[keep_parts] = np.arange(len(keep_parts))
        kept = renumber[self.face_part] >= 0
        used = np.unique(self.faces[kept])
        vmap = np.full(self.vertices.shape[0], -1, dtype=np.int64)
        vmap[used] = np.arange(used.size)
        truth = {k: v for k, v in self.truth.items() if k not in names}
        return Scene(self.name, self.vertices[used], vmap[self.faces[kept]], renumber[self.face_part[kept]],
                     tuple(self.parts[i] for i in keep_parts), truth, self.base_pose, self.sensor_to_base)

    def _cast(self, origin: np.ndarray, dirs_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cast rays; return t (float64, inf on a miss) and the hit face (int64, -1 on a miss)."""
        o3d, o3c = ray_caster()

        rc = self._raycaster
        if rc is None:
            rc = o3d.t.geometry.RaycastingScene()
            rc.add_triangles(o3c.Tensor(self.vertices.astype(np.float32)),
                             o3c.Tensor(self.faces.astype(np.uint32)))
            object.__setattr__(self, "_raycaster", rc)
        if dirs_world.shape[0] == 0:
            return np.empty(0), np.empty(0, dtype=np.int64)
        rays = np.empty((dirs_world.shape[0], 6), dtype=np.float32)
        rays[:, :3] = origin
        rays[:, 3:] = dirs_world
        ans = rc.cast_rays(o3c.Tensor(rays))
        t = ans["t_hit"].numpy().astype(np.float64)
        prim = ans["primitive_ids"].numpy().astype(np.int64)
        miss = ~np.isfinite(t) | (prim == int(o3d.t.geometry.RaycastingScene.INVALID_ID))
        t[miss] = np.inf
        prim[miss] = -1
        return t, prim

    def scan(self, sensor: SpinningLidar | DepthCamera | None = None, *, base_pose: ArrayLike | None = None,
             sensor_to_base: ArrayLike | None = None, seed: int = 0, with_seen_area: bool = True) -> Scan:
        """Ray-cast the scene as `sensor` sees it.

        Every ray of ``sensor.directions()`` is cast from the sensor origin (world pose
        ``base_pose @ sensor_to_base``). Hits with true range ``min_range_m <= t <=
        max_range_m`` are kept; Gaussian range noise (sigma = ``noise_m``, drawn for every
        ray in ray order from ``np.random.default_rng(seed)``) is added along the ray.

        Seen area: the true area of surface in view, independent of any meshing of the
        points. On a noise-free cast of rays oversampled ``AREA_OVERSAMPLING`` (3) times in
        each angular direction over the region spanned by the sensor's own ray grid (first
        to last ring / pixel centre, full circle for a 360° lidar; nothing beyond the
        outermost samples), each in-range hit i contributes its footprint
        ``t_i² dΩ_i / max(|cos θ_i|, 0.05)``, θ_i the incidence angle between the ray and
        the true face normal and dΩ_i the solid angle of its cell: ``du dv / (1 + u² + v²)^1.5``
        on the camera's image plane, ``cos(el) Δaz Δel`` for the lidar. A nodding lidar's
        tilted sweeps are combined as a union: a sample covered by k sweeps counts 1/k.
        This is a midpoint rule and converges to the continuous visible area (exact for a
        camera facing a plane).

        Parameters
        ----------
        sensor : SpinningLidar or DepthCamera, optional
            Default ``SpinningLidar()``.
        base_pose : (4, 4) array_like, optional
            ``T_world_base``; default ``self.base_pose``.
        sensor_to_base : (4, 4) array_like, optional
            ``T_base_sensor``; default ``self.sensor_to_base``.
        seed : int
            Seed of the noise generator.
        with_seen_area : bool
            False skips the oversampled cast (``seen_area_m2`` is then NaN and
            ``seen_area_by_part`` empty).

        Returns
        -------
        Scan

        Raises
        ------
        InvalidInputError
            Unknown sensor type or bad seed.
        InvalidPoseError
            A pose that is not a finite rigid (4, 4) transform.
        """
        if sensor is None:
            sensor = SpinningLidar()
        if not isinstance(sensor, (SpinningLidar, DepthCamera)):
            raise InvalidInputError(f"`sensor` must be a SpinningLidar or DepthCamera, got {type(sensor).__name__}",
                                    field="sensor")
        seed = _count("seed", seed, minimum=0)
        T_wb = self.base_pose if base_pose is None else _as_pose("base_pose", base_pose)
        T_bs = self.sensor_to_base if sensor_to_base is None else _as_pose("sensor_to_base", sensor_to_base)
        T_ws = T_wb @ T_bs
        R, origin = T_ws[:3, :3], T_ws[:3, 3]

        dirs = sensor.directions()
        dirs_w = _rotate(dirs, R)
        t, prim = self._cast(origin, dirs_w)
        noise = np.random.default_rng(seed).normal(0.0, sensor.noise_m, size=dirs.shape[0])
        idx = np.flatnonzero((t >= sensor.min_range_m) & (t <= sensor.max_range_m))
        points = dirs[idx] * (t[idx] + noise[idx])[:, None]
        face = prim[idx]
        normal = self._face_normal[face]
        normal = normal * -np.sign(np.einsum("ij,ij->i", normal, dirs_w[idx]) + 1e-300)[:, None]

        names = [p.name for p in self.parts]
        if with_seen_area:
            a_dirs, weight = sensor._area_samples()
            a_dirs_w = _rotate(a_dirs, R)
            at, ap = self._cast(origin, a_dirs_w)
            ok = np.flatnonzero((at >= sensor.min_range_m) & (at <= sensor.max_range_m))
            cos_inc = np.abs(np.einsum("ij,ij->i", self._face_normal[ap[ok]], a_dirs_w[ok]))
            area = at[ok] ** 2 * weight[ok] / np.maximum(cos_inc, MIN_INCIDENCE_COS)
            by_part = np.bincount(self.face_part[ap[ok]], weights=area, minlength=len(names))
            seen, seen_by = float(area.sum()), {n: float(a) for n, a in zip(names, by_part)}
        else:
            seen, seen_by = math.nan, {}

        return Scan(
            points=_readonly(np.ascontiguousarray(points, dtype=np.float64)),
            base_pose=_readonly(T_wb.copy()), sensor_to_base=_readonly(T_bs.copy()), sensor_pose=_readonly(T_ws),
            hit_part=_readonly(self.face_part[face]), hit_normal=_readonly(normal),
            seen_area_m2=seen, seen_area_by_part=seen_by, fov=sensor.fov, sensor=sensor,
            ray_index=_readonly(idx.astype(np.int64)),
        )


# --------------------------------------------------------------------------- mesh building

class _MeshBuilder:
    """Accumulates triangles grouped into parts, then makes a :class:`Scene`."""

    def __init__(self) -> None:
        self._verts: list[np.ndarray] = []
        self._faces: list[np.ndarray] = []
        self._fpart: list[np.ndarray] = []
        self._parts: list[Part] = []
        self._nv = 0

    @classmethod
    def of(cls, scene: Scene) -> "_MeshBuilder":
        """A builder holding `scene`'s triangles and parts (to add more)."""
        b = cls()
        b._verts, b._faces, b._fpart = [scene.vertices], [scene.faces], [scene.face_part]
        b._parts, b._nv = list(scene.parts), scene.vertices.shape[0]
        return b

    def part(self, name: str, kind: str, slope_deg: float | None) -> int:
        self._parts.append(Part(name, kind, None if slope_deg is None else float(slope_deg)))
        return len(self._parts) - 1

    def add(self, part: int, vertices: ArrayLike, faces: ArrayLike) -> None:
        v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
        f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        n = np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
        f = f[n > 1e-12]          # drop degenerate triangles (skirts crossing zero, poles)
        if f.shape[0] == 0:
            return
        self._verts.append(v)
        self._faces.append(f + self._nv)
        self._fpart.append(np.full(f.shape[0], part, dtype=np.int64))
        self._nv += v.shape[0]

    def quad(self, part: int, a: ArrayLike, b: ArrayLike, c: ArrayLike, d: ArrayLike) -> None:
        """Planar quad with corners a, b, c, d in order around it."""
        self.add(part, [a, b, c, d], [[0, 1, 2], [0, 2, 3]])

    def rect_z(self, part: int, x0: float, x1: float, y0: float, y1: float, z: float) -> None:
        """Horizontal rectangle [x0, x1] x [y0, y1] at height z (skipped if empty)."""
        if x1 - x0 > 1e-12 and y1 - y0 > 1e-12:
            self.quad(part, (x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z))

    def box(self, part: int, center: ArrayLike, size: ArrayLike, rotation: np.ndarray | None = None) -> None:
        """Closed box of edge lengths `size` about `center`, axes rotated by `rotation`."""
        s = 0.5 * np.asarray(size, dtype=np.float64)
        corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=np.float64) * s
        if rotation is not None:
            corners = corners @ np.asarray(rotation).T
        corners += np.asarray(center, dtype=np.float64)
        faces = [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5],    # -x, +x
                 [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],    # -y, +y
                 [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]    # -z, +z
        self.add(part, corners, faces)

    def aabb(self, part: int, lo: ArrayLike, hi: ArrayLike) -> None:
        lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        self.box(part, 0.5 * (lo + hi), hi - lo)

    def floor(self, part: int, size: float, hole: tuple[float, float, float, float] | None = None) -> None:
        """Square floor of side `size` at z = 0 centred on the origin, minus an optional
        rectangular `hole` (x0, x1, y0, y1) lying inside it."""
        h = 0.5 * size
        if hole is None:
            self.rect_z(part, -h, h, -h, h, 0.0)
            return
        x0, x1, y0, y1 = hole
        self.rect_z(part, -h, x0, -h, h, 0.0)
        self.rect_z(part, x1, h, -h, h, 0.0)
        self.rect_z(part, x0, x1, -h, y0, 0.0)
        self.rect_z(part, x0, x1, y1, h, 0.0)

    def build(self, name: str, truth: dict) -> Scene:
        return Scene(name=name, vertices=np.concatenate(self._verts), faces=np.concatenate(self._faces),
                     face_part=np.concatenate(self._fpart), parts=tuple(self._parts), truth=truth)


def _floor_size(floor_size: Any, *extent: float) -> float:
    """Validate `floor_size` and that the listed |coordinates| lie strictly inside the floor."""
    s = _positive("floor_size", floor_size)
    if extent and max(abs(e) for e in extent) >= 0.5 * s:
        raise InvalidInputError(f"the scene does not fit on a {s} m floor; enlarge `floor_size`", field="floor_size")
    return s


# --------------------------------------------------------------------------- component adders

def _add_rough(b: _MeshBuilder, part: int, amplitude: float, wavelength: float, size: float,
               center: tuple[float, float], resolution: float) -> tuple[float, float, float, float]:
    """Heightfield z = A sin(2πx/λ) sin(2πy/λ) (world x, y) on a square patch, with vertical
    skirts down/up to z = 0 along its border so it closes onto the floor. Returns the hole."""
    cx, cy = center
    x0, x1, y0, y1 = cx - size / 2, cx + size / 2, cy - size / 2, cy + size / 2
    n = max(2, int(math.ceil(size / resolution)))
    xs, ys = np.linspace(x0, x1, n + 1), np.linspace(y0, y1, n + 1)
    k = 2.0 * math.pi / wavelength

    def height(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return amplitude * np.sin(k * x) * np.sin(k * y)

    X, Y = np.meshgrid(xs, ys, indexing="ij")
    V = np.stack([X, Y, height(X, Y)], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a = (i * (n + 1) + j).ravel()
    bb, c, d = a + (n + 1), a + (n + 1) + 1, a + 1
    b.add(part, V, np.concatenate([np.stack([a, bb, c], 1), np.stack([a, c, d], 1)]))
    for edge in ("x0", "x1", "y0", "y1"):
        t = ys if edge[0] == "x" else xs
        ex = np.full_like(t, x0 if edge == "x0" else x1) if edge[0] == "x" else t
        ey = t if edge[0] == "x" else np.full_like(t, y0 if edge == "y0" else y1)
        top = np.stack([ex, ey, height(ex, ey)], axis=-1)
        bot = np.stack([ex, ey, np.zeros_like(ex)], axis=-1)
        m = t.size
        q = np.arange(m - 1)
        b.add(part, np.concatenate([top, bot]),
              np.concatenate([np.stack([q, q + 1, m + q + 1], 1), np.stack([q, m + q + 1, m + q], 1)]))
    return x0, x1, y0, y1


def _add_door_wall(b: _MeshBuilder, part: int, width: float, height: float, wall_x: float, thickness: float,
                   wall_width: float, wall_height: float, center_y: float = 0.0) -> None:
    xa, xb = wall_x - thickness / 2, wall_x + thickness / 2
    ya, yb = center_y - wall_width / 2, center_y + wall_width / 2
    b.aabb(part, (xa, ya, 0.0), (xb, center_y - width / 2, wall_height))
    b.aabb(part, (xa, center_y + width / 2, 0.0), (xb, yb, wall_height))
    b.aabb(part, (xa, center_y - width / 2, height), (xb, center_y + width / 2, wall_height))


def _add_cylinder(b: _MeshBuilder, part: int, radius: float, length: float, center: tuple[float, float, float],
                  axis: str, segments: int) -> None:
    th = np.linspace(0.0, 2.0 * math.pi, segments, endpoint=False)
    s = np.linspace(-length / 2, length / 2, 2)
    # local frame: axis along local x; circle in local (y, z)
    ring = np.stack([np.cos(th), np.sin(th)], axis=-1) * radius
    local = np.concatenate([np.stack([np.full(segments, s[k]), ring[:, 0], ring[:, 1]], -1) for k in (0, 1)]
                           + [np.array([[s[0], 0.0, 0.0], [s[1], 0.0, 0.0]])])
    q = np.arange(segments)
    qn = (q + 1) % segments
    side = np.concatenate([np.stack([q, qn, segments + qn], 1), np.stack([q, segments + qn, segments + q], 1)])
    c0, c1 = 2 * segments, 2 * segments + 1
    caps = np.concatenate([np.stack([np.full(segments, c0), qn, q], 1),
                           np.stack([np.full(segments, c1), segments + q, segments + qn], 1)])
    R = np.eye(3) if axis == "x" else _rot_z(math.pi / 2)
    b.add(part, local @ R.T + np.asarray(center), np.concatenate([side, caps]))


def _add_sphere(b: _MeshBuilder, part: int, radius: float, center: tuple[float, float, float], segments: int) -> None:
    n_lat, n_lon = max(4, segments // 2), segments
    lat = np.linspace(-math.pi / 2, math.pi / 2, n_lat + 1)
    lon = np.linspace(0.0, 2.0 * math.pi, n_lon, endpoint=False)
    La, Lo = np.meshgrid(lat, lon, indexing="ij")
    V = np.stack([np.cos(La) * np.cos(Lo), np.cos(La) * np.sin(Lo), np.sin(La)], -1).reshape(-1, 3) * radius
    i, j = np.meshgrid(np.arange(n_lat), np.arange(n_lon), indexing="ij")
    a = (i * n_lon + j).ravel()
    bq = (i * n_lon + (j + 1) % n_lon).ravel()
    c, d = bq + n_lon, a + n_lon
    b.add(part, V + np.asarray(center), np.concatenate([np.stack([a, bq, c], 1), np.stack([a, c, d], 1)]))


def _add_truss(b: _MeshBuilder, part: int, x: float, width: float, height: float, beam: float, n_bays: int,
               center_y: float) -> None:
    ys = center_y + np.linspace(-width / 2 + beam / 2, width / 2 - beam / 2, n_bays + 1)
    zb, zt = beam / 2, height - beam / 2
    b.aabb(part, (x - beam / 2, center_y - width / 2, 0.0), (x + beam / 2, center_y + width / 2, beam))
    b.aabb(part, (x - beam / 2, center_y - width / 2, height - beam), (x + beam / 2, center_y + width / 2, height))
    for y in ys:
        b.aabb(part, (x - beam / 2, y - beam / 2, 0.0), (x + beam / 2, y + beam / 2, height))
    for k in range(n_bays):
        ya, yb = (ys[k], ys[k + 1]) if k % 2 == 0 else (ys[k + 1], ys[k])
        dy, dz = yb - ya, zt - zb
        length = math.hypot(dy, dz)
        ang = math.atan2(dz, dy)          # rotation about x taking local y onto the diagonal
        b.box(part, (x, 0.5 * (ya + yb), 0.5 * (zb + zt)), (beam, length, beam), _rot_x(ang))


def _add_closet(b: _MeshBuilder, part: int, size: tuple[float, float, float], center: tuple[float, float],
                yaw_deg: float) -> None:
    b.box(part, (center[0], center[1], size[2] / 2), size, _rot_z(math.radians(yaw_deg)))


# --------------------------------------------------------------------------- generators

def flat_floor(size: float = DEFAULT_FLOOR_SIZE_M) -> Scene:
    """A square floor of side `size` [m] at z = 0 centred on the origin.

    Parts: ``floor`` (0°). Truth: ``{"size"}``.
    """
    s = _positive("size", size)
    b = _MeshBuilder()
    b.floor(b.part("floor", "ground", 0.0), s)
    return b.build("flat_floor", {"size": s})


def ramp(angle_deg: float, start_x: float = 1.0, length: float = 4.0, width: float = 4.0, *,
         floor_size: float = DEFAULT_FLOOR_SIZE_M) -> Scene:
    """Floor, then a plane inclined at `angle_deg` rising along +x from `start_x`, then a plateau.

    The ramp spans x ∈ [start_x, start_x + length] (horizontal run `length` [m]) and
    |y| <= width / 2; the plateau at height ``length * tan(angle)`` runs on to the far
    floor edge. The solid is closed by vertical sides (cut out of the floor).

    Parts: ``floor`` (0°), ``ramp`` (|angle|), ``plateau`` (0°), ``ramp_side`` (90°).
    Truth: ``{"angle_deg", "start_x", "length", "width", "top_height"}``.
    """
    ang = _real("angle_deg", angle_deg)
    if not -90.0 < ang < 90.0:
        raise InvalidInputError(f"`angle_deg` must be in (-90, 90), got {ang!r}", field="angle_deg")
    x0, run, w = _real("start_x", start_x), _positive("length", length), _positive("width", width)
    s = _floor_size(floor_size, x0, x0 + run, w / 2)
    x1, x2, H = x0 + run, 0.5 * s, run * math.tan(math.radians(ang))
    b = _MeshBuilder()
    fl, rp, pl, sd = (b.part("floor", "ground", 0.0), b.part("ramp", "ground", abs(ang)),
                      b.part("plateau", "ground", 0.0), b.part("ramp_side", "wall", 90.0))
    b.floor(fl, s, hole=(x0, x2, -w / 2, w / 2))
    b.quad(rp, (x0, -w / 2, 0.0), (x1, -w / 2, H), (x1, w / 2, H), (x0, w / 2, 0.0))
    b.rect_z(pl, x1, x2, -w / 2, w / 2, H)
    if abs(H) > 1e-12:
        for y in (-w / 2, w / 2):
            b.add(sd, [(x0, y, 0.0), (x1, y, 0.0), (x1, y, H)], [[0, 1, 2]])
            b.quad(sd, (x1, y, 0.0), (x2, y, 0.0), (x2, y, H), (x1, y, H))
        b.quad(sd, (x2, -w / 2, 0.0), (x2, w / 2, 0.0), (x2, w / 2, H), (x2, -w / 2, H))
    truth = {"angle_deg": ang, "start_x": x0, "length": run, "width": w, "top_height": float(H)}
    return b.build("ramp", truth)


def ramp_plane(angle_deg: float, size: float = 10.0) -> Scene:
    """One inclined plane z = x tan(angle) through the origin, rising along +x; no floor.

    The plane covers x, y ∈ [-size/2, size/2] (horizontal projection) [m].

    Parts: ``ramp`` (|angle|). Truth: ``{"angle_deg", "size"}``.
    """
    ang = _real("angle_deg", angle_deg)
    if not -90.0 < ang < 90.0:
        raise InvalidInputError(f"`angle_deg` must be in (-90, 90), got {ang!r}", field="angle_deg")
    h = 0.5 * _positive("size", size)
    z = h * math.tan(math.radians(ang))
    b = _MeshBuilder()
    b.quad(b.part("ramp", "ground", abs(ang)), (-h, -h, -z), (h, -h, z), (h, h, z), (-h, h, -z))
    return b.build("ramp_plane", {"angle_deg": ang, "size": 2.0 * h})


def stairs(step_height: float = 0.15, step_depth: float = 0.3, n_steps: int = 5, start_x: float = 1.5,
           width: float = 2.0, *, landing: float = 1.0, floor_size: float = DEFAULT_FLOOR_SIZE_M) -> Scene:
    """A straight flight of `n_steps` steps going up along +x, |y| <= width / 2.

    Riser i (0-based) stands at ``x = start_x + i * step_depth`` from ``i * step_height``
    to ``(i + 1) * step_height``; the top tread is a landing `landing` m deep.

    Parts: ``floor`` (0°), ``treads`` (0°), ``risers`` (90°), ``stair_side`` (90°: sides, back).
    Truth: ``{"step_height", "step_depth", "n_steps", "start_x", "width", "landing", "top_height"}``.
    """
    h, d = _positive("step_height", step_height), _positive("step_depth", step_depth)
    n = _count("n_steps", n_steps)
    x0, w, land = _real("start_x", start_x), _positive("width", width), _positive("landing", landing)
    x_end = x0 + (n - 1) * d + land
    s = _floor_size(floor_size, x0, x_end, w / 2)
    b = _MeshBuilder()
    fl, tr, rs, sd = (b.part("floor", "ground", 0.0), b.part("treads", "ground", 0.0),
                      b.part("risers", "wall", 90.0), b.part("stair_side", "wall", 90.0))
    b.floor(fl, s, hole=(x0, x_end, -w / 2, w / 2))
    for i in range(n):
        xa, xb = x0 + i * d, (x0 + (i + 1) * d if i < n - 1 else x_end)
        za, zb = i * h, (i + 1) * h
        b.rect_z(tr, xa, xb, -w / 2, w / 2, zb)
        b.quad(rs, (xa, -w / 2, za), (xa, w / 2, za), (xa, w / 2, zb), (xa, -w / 2, zb))
        for y in (-w / 2, w / 2):
            b.quad(sd, (xa, y, 0.0), (xb, y, 0.0), (xb, y, zb), (xa, y, zb))
    b.quad(sd, (x_end, -w / 2, 0.0), (x_end, w / 2, 0.0), (x_end, w / 2, n * h), (x_end, -w / 2, n * h))
    truth = {"step_height": h, "step_depth": d, "n_steps": n, "start_x": x0, "width": w, "landing": land,
             "top_height": n * h}
    return b.build("stairs", truth)


def rough_patch(amplitude: float, wavelength: float = 0.4, size: float = 3.0,
                center: tuple[float, float] = (2.5, 0.0), *, resolution: float = 0.015,
                floor_size: float = DEFAULT_FLOOR_SIZE_M) -> Scene:
    """A square patch of egg-crate relief in a flat floor.

    On the patch (side `size` [m] about `center`), ``z = amplitude * sin(2πx/λ) * sin(2πy/λ)``
    in world x, y, triangulated on a grid of about `resolution` [m]; vertical skirts close
    its border onto the floor (which has the patch cut out).

    Parts: ``floor`` (0°), ``rough`` (None; includes the skirts).
    Truth: ``{"amplitude", "wavelength", "size", "center"}``.
    """
    A, lam = _non_negative("amplitude", amplitude), _positive("wavelength", wavelength)
    sz, c, res = _positive("size", size), _vector("center", center, 2), _positive("resolution", resolution)
    s = _floor_size(floor_size, c[0] - sz / 2, c[0] + sz / 2, c[1] - sz / 2, c[1] + sz / 2)
    b = _MeshBuilder()
    fl, rg = b.part("floor", "ground", 0.0), b.part("rough", "ground", None)
    hole = _add_rough(b, rg, A, lam, sz, c, res)
    b.floor(fl, s, hole=hole)
    return b.build("rough_patch", {"amplitude": A, "wavelength": lam, "size": sz, "center": list(c)})


def doorway(width: float = 1.0, height: float = 2.0, wall_x: float = 2.3, thickness: float = 0.1,
            wall_width: float = 8.0, wall_height: float = 3.0, *, floor_size: float = DEFAULT_FLOOR_SIZE_M) -> Scene:
    """A wall across the path with a rectangular opening from the floor up, centred at y = 0.

    The wall occupies x ∈ [wall_x - thickness/2, wall_x + thickness/2], |y| <= wall_width/2,
    z ∈ [0, wall_height]; the opening |y| < width/2, z < height.

    Parts: ``floor`` (0°), ``wall`` (90°).
    Truth: ``{"door_width", "door_height", "door_center_y", "wall_x", "thickness", "wall_width", "wall_height"}``.
    """
    w, h = _positive("width", width), _positive("height", height)
    x, t = _real("wall_x", wall_x), _positive("thickness", thickness)
    ww, wh = _positive("wall_width", wall_width), _positive("wall_height", wall_height)
    if not w < ww:
        raise InvalidInputError("`width` must be < `wall_width`", field="width")
    if not h < wh:
        raise InvalidInputError("`height` must be < `wall_height`", field="height")
    s = _floor_size(floor_size, x - t / 2, x + t / 2, ww / 2)
    b = _MeshBuilder()
    b.floor(b.part("floor", "ground", 0.0), s)
    _add_door_wall(b, b.part("wall", "wall", 90.0), w, h, x, t, ww, wh)
    truth = {"door_width": w, "door_height": h, "door_center_y": 0.0, "wall_x": x, "thickness": t,
             "wall_width": ww, "wall_height": wh}
    return b.build("doorway", truth)


def tunnel(clearance: float = 0.8, start_x: float = 1.8, length: float = 2.0, width: float = 6.0,
           thickness: float = 0.1, *, floor_size: float = DEFAULT_FLOOR_SIZE_M) -> Scene:
    """A floating horizontal slab (low overhang) with its underside at z = `clearance`.

    The slab spans x ∈ [start_x, start_x + length], |y| <= width/2,
    z ∈ [clearance, clearance + thickness].

    Parts: ``floor`` (0°), ``ceiling`` (the underside, 180°), ``ceiling_top`` (0°),
    ``ceiling_edge`` (the four sides, 90°).
    Truth: ``{"clearance", "start_x", "length", "width", "thickness"}``.
    """
    c, x0 = _positive("clearance", clearance), _real("start_x", start_x)
    L, w, t = _positive("length", length), _positive("width", width), _positive("thickness", thickness)
    s = _floor_size(floor_size, x0, x0 + L, w / 2)
    x1, y0, y1, z1 = x0 + L, -w / 2, w / 2, c + t
    b = _MeshBuilder()
    b.floor(b.part("floor", "ground", 0.0), s)
    under, top, edge = (b.part("ceiling", "overhang", 180.0), b.part("ceiling_top", "ground", 0.0),
                        b.part("ceiling_edge", "wall", 90.0))
    b.rect_z(under, x0, x1, y0, y1, c)
    b.rect_z(top, x0, x1, y0, y1, z1)
    b.quad(edge, (x0, y0, c), (x0, y1, c), (x0, y1, z1), (x0, y0, z1))
    b.quad(edge, (x1, y0, c), (x1, y1, c), (x1, y1, z1), (x1, y0, z1))
    b.quad(edge, (x0, y0, c), (x1, y0, c), (x1, y0, z1), (x0, y0, z1))
    b.quad(edge, (x0, y1, c), (x1, y1, c), (x1, y1, z1), (x0, y1, z1))
    return b.build("tunnel", {"clearance": c, "start_x": x0, "length": L, "width": w, "thickness": t})


def table(height: float = 0.75, size: tuple[float, float] = (1.2, 0.8), center: tuple[float, float] = (2.5, 0.0),
          thickness: float = 0.04, legs: bool = True, *, leg_width: float = 0.04, leg_inset: float = 0.05,
          floor_size: float = DEFAULT_FLOOR_SIZE_M) -> Scene:
    """A table: a top slab of `size` (x, y) [m] whose top is at `height`, on 4 square legs.

    Legs (side `leg_width`) stand `leg_inset` in from each corner, from the floor to the underside.

    Parts: ``floor`` (0°), ``table_top`` (0°; its edges and underside included),
    ``table_legs`` (90°, only if `legs`).
    Truth: ``{"height", "clearance", "thickness", "top": {"x_min", "x_max", "y_min", "y_max",
    "z_min", "z_max"}, "legs"}`` with ``clearance = height - thickness``.
    """
    h, t = _positive("height", height), _positive("thickness", thickness)
    if not t < h:
        raise InvalidInputError("`thickness` must be < `height`", field="thickness")
    sx, sy = _vector("size", size, 2)
    _positive("size", min(sx, sy))
    cx, cy = _vector("center", center, 2)
    lw, li = _positive("leg_width", leg_width), _non_negative("leg_inset", leg_inset)
    if legs and not (2 * (li + lw) < min(sx, sy)):
        raise InvalidInputError("legs do not fit under the top", field="leg_width")
    s = _floor_size(floor_size, cx - sx / 2, cx + sx / 2, cy - sy / 2, cy + sy / 2)
    b = _MeshBuilder()
    b.floor(b.part("floor", "ground", 0.0), s)
    top = {"x_min": cx - sx / 2, "x_max": cx + sx / 2, "y_min": cy - sy / 2, "y_max": cy + sy / 2,
           "z_min": h - t, "z_max": h}
    b.aabb(b.part("table_top", "overhang", 0.0), (top["x_min"], top["y_min"], h - t), (top["x_max"], top["y_max"], h))
    if legs:
        lp = b.part("table_legs", "obstacle", 90.0)
        for ex in (-1, 1):
            for ey in (-1, 1):
                lx, ly = cx + ex * (sx / 2 - li - lw / 2), cy + ey * (sy / 2 - li - lw / 2)
                b.aabb(lp, (lx - lw / 2, ly - lw / 2, 0.0), (lx + lw / 2, ly + lw / 2, h - t))
    truth = {"height": h, "clearance": h - t, "thickness": t, "top": {k: float(v) for k, v in top.items()},
             "legs": bool(legs)}
    return b.build("table", truth)


def step(height: float = 0.15, x: float = 2.0, *, floor_size: float = DEFAULT_FLOOR_SIZE_M) -> Scene:
    """Floor, then a level floor at z = `height` (negative: a step down) from x = `x` onwards.

    Parts: ``floor`` (0°), ``riser`` (90°), ``upper`` (0°). Truth: ``{"height", "x"}``.
    """
    h, x0 = _real("height", height), _real("x", x)
    if h == 0.0:
        raise InvalidInputError("`height` must be non-zero", field="height")
    s = _floor_size(floor_size, x0)
    e = 0.5 * s
    b = _MeshBuilder()
    fl, rs, up = b.part("floor", "ground", 0.0), b.part("riser", "wall", 90.0), b.part("upper", "ground", 0.0)
    b.rect_z(fl, -e, x0, -e, e, 0.0)
    b.quad(rs, (x0, -e, 0.0), (x0, e, 0.0), (x0, e, h), (x0, -e, h))
    b.rect_z(up, x0, e, -e, e, h)
    return b.build("step", {"height": h, "x": x0})


def corridor(width: float = 0.9, length: float = 6.0, wall_height: float = 2.0, start_x: float = 0.5,
             axis: Literal["x", "y"] = "x", *, thickness: float = 0.1,
             floor_size: float = DEFAULT_FLOOR_SIZE_M) -> Scene:
    """Two long parallel walls with an inner gap `width` [m].

    ``axis="x"``: walls along x over x ∈ [start_x, start_x + length], inner faces at
    y = ±width/2. ``axis="y"``: the same turned 90° about z (walls along y over
    y ∈ [start_x, start_x + length], inner faces at x = ∓width/2).

    Parts: ``floor`` (0°), ``wall_left`` (90°; +y side for axis x), ``wall_right`` (90°).
    Truth: ``{"width", "length", "wall_height", "start_x", "axis", "thickness"}``.
    """
    w, L, wh = _positive("width", width), _positive("length", length), _positive("wall_height", wall_height)
    x0, t, ax = _real("start_x", start_x), _positive("thickness", thickness), _choice("axis", axis, ("x", "y"))
    s = _floor_size(floor_size, x0, x0 + L, w / 2 + t)
    b = _MeshBuilder()
    b.floor(b.part("floor", "ground", 0.0), s)
    left, right = b.part("wall_left", "wall", 90.0), b.part("wall_right", "wall", 90.0)
    R = np.eye(3) if ax == "x" else _rot_z(math.pi / 2)
    for p, sign in ((left, 1.0), (right, -1.0)):
        b.box(p, R @ np.array([x0 + L / 2, sign * (w / 2 + t / 2), wh / 2]), (L, t, wh), R)
    return b.build("corridor", {"width": w, "length": L, "wall_height": wh, "start_x": x0, "axis": ax,
                                "thickness": t})


def wall(x: float = 2.0, width: float = 20.0, height: float = 3.0, *, thickness: float = 0.1,
         floor_size: float = DEFAULT_FLOOR_SIZE_M) -> Scene:
    """A full wall across the path, no gap: x ∈ [x - thickness/2, x + thickness/2], |y| <= width/2.

    A `width` reaching the floor edge is allowed (the wall may span the floor).

    Parts: ``floor`` (0°), ``wall`` (90°). Truth: ``{"x", "width", "height", "thickness", "front_x"}``.
    """
    x0, w, h, t = _real("x", x), _positive("width", width), _positive("height", height), _positive("thickness", thickness)
    s = _floor_size(floor_size, x0 - t / 2, x0 + t / 2)
    b = _MeshBuilder()
    b.floor(b.part("floor", "ground", 0.0), s)
    b.aabb(b.part("wall", "wall", 90.0), (x0 - t / 2, -w / 2, 0.0), (x0 + t / 2, w / 2, h))
    return b.build("wall", {"x": x0, "width": w, "height": h, "thickness": t, "front_x": x0 - t / 2})


def truss(x: float = 2.3, width: float = 2.0, height: float = 2.0, beam: float = 0.05, n_bays: int = 4, *,
          center_y: float = 0.0, floor_size: float = DEFAULT_FLOOR_SIZE_M) -> Scene:
    """A vertical planar truss standing on the floor in the plane x = `x` (facing the robot).

    Square beams of side `beam` [m]: bottom and top chords, ``n_bays + 1`` posts evenly
    spaced across `width` (centred on `center_y`), and one diagonal per bay (alternating).

    Parts: ``floor`` (0°), ``truss`` (None).
    Truth: ``{"x", "width", "height", "beam", "n_bays", "center_y"}``.
    """
    x0, w, h, bm = _real("x", x), _positive("width", width), _positive("height", height), _positive("beam", beam)
    n, cy = _count("n_bays", n_bays), _real("center_y", center_y)
    if not (n + 1) * bm < w or not 2 * bm < h:
        raise InvalidInputError("beams do not fit: need (n_bays + 1) * beam < width and 2 * beam < height",
                                field="beam")
    s = _floor_size(floor_size, x0 + bm, cy + w / 2, cy - w / 2)
    b = _MeshBuilder()
    b.floor(b.part("floor", "ground", 0.0), s)
    _add_truss(b, b.part("truss", "obstacle", None), x0, w, h, bm, n, cy)
    return b.build("truss", {"x": x0, "width": w, "height": h, "beam": bm, "n_bays": n, "center_y": cy})


def curved_body(radius: float = 0.4, length: float = 1.5, center: tuple[float, float] = (2.3, 0.0),
                shape: Literal["cylinder", "sphere"] = "cylinder", axis: Literal["x", "y"] = "y", *,
                segments: int = 128, floor_size: float = DEFAULT_FLOOR_SIZE_M) -> Scene:
    """A horizontal cylinder lying on the floor (or a sphere resting on it) at `center` (x, y).

    The cylinder's axis (along `axis`, length `length`, capped) is at z = radius; the
    sphere's centre too (`length` unused). `segments` facets around the circumference.

    Parts: ``floor`` (0°), ``body`` (None).
    Truth: ``{"shape", "radius", "length", "axis", "center": [x, y, z], "top_z"}``.
    """
    r, L = _positive("radius", radius), _positive("length", length)
    c = _vector("center", center, 2)
    sh, ax = _choice("shape", shape, ("cylinder", "sphere")), _choice("axis", axis, ("x", "y"))
    seg = _count("segments", segments, minimum=8)
    s = _floor_size(floor_size, c[0] + r + L / 2, c[0] - r - L / 2, c[1] + r + L / 2, c[1] - r - L / 2)
    b = _MeshBuilder()
    b.floor(b.part("floor", "ground", 0.0), s)
    part = b.part("body", "obstacle", None)
    centre = (c[0], c[1], r)
    if sh == "cylinder":
        _add_cylinder(b, part, r, L, centre, ax, seg)
    else:
        _add_sphere(b, part, r, centre, seg)
    truth = {"shape": sh, "radius": r, "length": L, "axis": ax, "center": list(centre), "top_z": 2.0 * r}
    return b.build("curved_body", truth)


def closet(size: tuple[float, float, float] = (0.6, 1.0, 2.0), center: tuple[float, float] = (2.3, 0.0),
           yaw_deg: float = 0.0, *, floor_size: float = DEFAULT_FLOOR_SIZE_M) -> Scene:
    """A tall closed box (cabinet) of `size` (depth x, width y, height z) [m] on the floor.

    Parts: ``floor`` (0°), ``closet`` (90°: seen from the side).
    Truth: ``{"size": [dx, dy, dz], "center": [x, y], "yaw_deg", "top_z"}``.
    """
    sz = _vector("size", size, 3)
    _positive("size", min(sz))
    c, yaw = _vector("center", center, 2), _real("yaw_deg", yaw_deg)
    rad = 0.5 * math.hypot(sz[0], sz[1])
    s = _floor_size(floor_size, c[0] + rad, c[0] - rad, c[1] + rad, c[1] - rad)
    b = _MeshBuilder()
    b.floor(b.part("floor", "ground", 0.0), s)
    _add_closet(b, b.part("closet", "obstacle", 90.0), sz, c, yaw)
    return b.build("closet", {"size": list(sz), "center": list(c), "yaw_deg": yaw, "top_z": sz[2]})


def mixed(seed: int = 0, *, floor_size: float = DEFAULT_FLOOR_SIZE_M) -> Scene:
    """A test area like the paper's Fig. 7, around a robot at the origin facing +x.

    Ahead: a rough patch (x ≈ 0.6 .. 1.8) and then a wall at x = 2.3 (4 m wide, 2.5 m
    high) with a 1.0 x 2.0 m door centred at y = 0; left: a closet; right: a cylinder
    lying along x; behind: a truss. `seed` jitters the side objects by up to ±0.1 m and
    draws the rough amplitude in [0.03, 0.06] m (``np.random.default_rng(seed)``).

    Parts: ``floor`` (0°), ``rough`` (None), ``wall`` (90°), ``closet`` (90°),
    ``body`` (None), ``truss`` (None).
    Truth: ``{"seed", "parts", "door_width", "door_height", "door_center_y", "wall_x",
    "wall_thickness", "wall_width", "wall_height", "rough": {...}, "closet": {...},
    "body": {...}, "truss": {...}}``; the nested dicts hold each generator's keys.
    """
    sd = _count("seed", seed, minimum=0)
    rng = np.random.default_rng(sd)
    j = rng.uniform(-0.1, 0.1, size=6)
    amp = float(rng.uniform(0.03, 0.06))
    s = _floor_size(floor_size, 3.0)
    b = _MeshBuilder()
    fl = b.part("floor", "ground", 0.0)
    rough = {"amplitude": amp, "wavelength": 0.4, "size": 1.2, "center": [1.2, 0.0]}
    hole = _add_rough(b, b.part("rough", "ground", None), amp, 0.4, 1.2, (1.2, 0.0), 0.015)
    b.floor(fl, s, hole=hole)
    door = {"door_width": 1.0, "door_height": 2.0, "door_center_y": 0.0, "wall_x": 2.3,
            "wall_thickness": 0.1, "wall_width": 4.0, "wall_height": 2.5}
    _add_door_wall(b, b.part("wall", "wall", 90.0), 1.0, 2.0, 2.3, 0.1, 4.0, 2.5)
    cl = {"size": [0.6, 1.0, 2.0], "center": [1.2 + float(j[0]), 1.75 + float(j[1])], "yaw_deg": 0.0, "top_z": 2.0}
    _add_closet(b, b.part("closet", "obstacle", 90.0), tuple(cl["size"]), tuple(cl["center"]), 0.0)
    body = {"shape": "cylinder", "radius": 0.3, "length": 1.2, "axis": "x",
            "center": [1.2 + float(j[2]), -1.6 + float(j[3]), 0.3], "top_z": 0.6}
    _add_cylinder(b, b.part("body", "obstacle", None), 0.3, 1.2, tuple(body["center"]), "x", 96)
    tr = {"x": -1.5 + float(j[4]), "width": 2.0, "height": 2.0, "beam": 0.05, "n_bays": 4, "center_y": float(j[5])}
    _add_truss(b, b.part("truss", "obstacle", None), tr["x"], 2.0, 2.0, 0.05, 4, tr["center_y"])
    truth = {"seed": sd, "parts": [p.name for p in b._parts], **door, "rough": rough, "closet": cl, "body": body,
             "truss": tr}
    return b.build("mixed", truth)
