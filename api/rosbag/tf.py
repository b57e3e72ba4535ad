"""A TF tree read from a bag: transforms between frames at any stamp, interpolated (no ROS install).

The tree holds one edge per child frame, ``parent -> child``, with the transform
``T_parent_child`` (it maps points in the child frame into the parent frame, as
``geometry_msgs/TransformStamped`` does): static edges (``/tf_static``) hold for every stamp,
dynamic ones (``/tf``, or a pose topic) are samples in time. Stamps are integer nanoseconds, as
in the messages: epoch seconds in a float64 resolve only about 0.24 µs, and at walking speed
that is already a micrometre of pose. :meth:`TransformTree.lookup`
follows tf2's ``lookupTransform(target, source, t)``: ``T_target_source`` through the
frames' nearest common ancestor, each dynamic edge interpolated at ``t`` between the two
samples around it (translation linearly, rotation by slerp), as tf2 does. A stamp outside
an edge's samples is refused (tf2's extrapolation error) unless within ``tolerance_s`` of
them, where the nearest sample holds.

Errors name what is missing (``TfError`` is a ``ValueError``)::

    TfError
    ├── FrameNotFoundError    a frame that no transform names
    ├── NotConnectedError     two frames in different trees
    └── ExtrapolationError    a stamp outside an edge's samples

>>> tree = TransformTree()
>>> tree.add("odom", "base_link", 0, [0.0, 0.0, 0.0], [0, 0, 0, 1])
>>> tree.add("odom", "base_link", 2_000_000_000, [2.0, 0.0, 0.0], [0, 0, 0, 1])
>>> tree.add("base_link", "lidar", 0, [0.1, 0.0, 1.7], [0, 0, 0, 1], static=True)
>>> tree.lookup("odom", "lidar", 500_000_000)[:3, 3].tolist()        # at t = 0.5 s
[0.6, 0.0, 1.7]
>>> tree.lookup("odom", "camera", 500_000_000)
Traceback (most recent call last):
...
api.rosbag.tf.FrameNotFoundError: frame 'camera' is not in the TF tree (frames: base_link, lidar, odom)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sre.transform import quaternion_to_matrix

__all__ = ["TransformTree", "TfError", "FrameNotFoundError", "NotConnectedError", "ExtrapolationError",
           "matrix_to_quaternion", "slerp", "normalize_frame"]


class TfError(ValueError):
    """A transform cannot be looked up; ``frame`` names the frame at fault."""

    def __init__(self, message: str, frame: str | None = None) -> None:
        super().__init__(message)
        self.frame = frame


class FrameNotFoundError(TfError):
    """No transform in the bag names this frame (as parent or child)."""


class NotConnectedError(TfError):
    """The two frames are in different trees: no chain of transforms joins them."""


class ExtrapolationError(TfError):
    """The stamp lies outside the samples of a dynamic edge on the chain (by more than the tolerance)."""


def normalize_frame(name: str) -> str:
    """A frame id without the leading ``/`` some ROS 1 era drivers still write."""
    return name.lstrip("/")


def matrix_to_quaternion(R: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion ``(x, y, z, w)``, ``w >= 0``, of a 3 x 3 rotation matrix (Shepperd's method).

    >>> matrix_to_quaternion(np.diag([1.0, -1.0, -1.0])).round(6).tolist()
    [1.0, 0.0, 0.0, 0.0]
    """
    m = np.asarray(R, dtype=np.float64)
    t = np.trace(m)
    if t > 0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    out = np.asarray(q) / np.linalg.norm(q)
    return -out if out[3] < 0 else out


def slerp(q0: ArrayLike, q1: ArrayLike, s: float) -> NDArray[np.float64]:
    """Spherical linear interpolation of unit quaternions ``(x, y, z, w)`` along the shorter arc, ``s`` in [0, 1].

    >>> half_turn = [0.0, 0.0, 1.0, 0.0]                       # 180 deg about z
    >>> np.round(slerp([0, 0, 0, 1], half_turn, 0.5), 6).tolist()   # 90 deg about z
    [0.0, 0.0, 0.707107, 0.707107]
    """
    a = np.asarray(q0, dtype=np.float64)
    b = np.asarray(q1, dtype=np.float64)
    d = float(np.dot(a, b))
    if d < 0.0:
        b, d = -b, -d
    if d > 0.9995:                                  # nearly equal: the chord is the arc
        out = a + s * (b - a)
    else:
        theta = math.acos(min(d, 1.0))
        out = (math.sin((1.0 - s) * theta) * a + math.sin(s * theta) * b) / math.sin(theta)
    return out / np.linalg.norm(out)


def _seconds(ns: int) -> str:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return f"{sec}.{nsec:09d}"


def _matrix(translation: NDArray[np.float64], quaternion: NDArray[np.float64]) -> NDArray[np.float64]:
    T = np.eye(4)
    T[:3, :3] = quaternion_to_matrix(quaternion)
    T[:3, 3] = translation
    return T


@dataclass
class _Edge:
    parent: str
    static: bool
    times: list[int] = field(default_factory=list)              # [ns]
    translations: list[NDArray[np.float64]] = field(default_factory=list)
    quaternions: list[NDArray[np.float64]] = field(default_factory=list)
    _sorted: bool = True

    def add(self, t: int, translation: NDArray[np.float64], quaternion: NDArray[np.float64]) -> None:
        if self.static:                             # a static edge holds its latest value
            self.times, self.translations, self.quaternions = [t], [translation], [quaternion]
            return
        if self.times and t < self.times[-1]:
            self._sorted = False
        self.times.append(t)
        self.translations.append(translation)
        self.quaternions.append(quaternion)

    def _sort(self) -> None:
        if not self._sorted:
            order = sorted(range(len(self.times)), key=lambda k: self.times[k])
            self.times = [self.times[k] for k in order]
            self.translations = [self.translations[k] for k in order]
            self.quaternions = [self.quaternions[k] for k in order]
            self._sorted = True

    def at(self, t: int, tolerance_ns: int, child: str) -> NDArray[np.float64]:
        if self.static:
            return _matrix(self.translations[0], self.quaternions[0])
        self._sort()
        times = self.times
        k = int(np.searchsorted(times, t, side="left"))
        if k < len(times) and times[k] == t:
            return _matrix(self.translations[k], self.quaternions[k])
        if 0 < k < len(times):
            s = (t - times[k - 1]) / (times[k] - times[k - 1])
            trans = (1.0 - s) * self.translations[k - 1] + s * self.translations[k]
            return _matrix(trans, slerp(self.quaternions[k - 1], self.quaternions[k], s))
        nearest = 0 if k == 0 else len(times) - 1
        if abs(t - times[nearest]) <= tolerance_ns:
            return _matrix(self.translations[nearest], self.quaternions[nearest])
        raise ExtrapolationError(
            f"no transform {self.parent} -> {child} at t = {_seconds(t)} s: its {len(times)} sample(s) span "
            f"[{_seconds(times[0])}, {_seconds(times[-1])}] s", frame=child)


class TransformTree:
    """Transforms between frames over time (see the module docstring).

    Parameters
    ----------
    tolerance_s : float
        How far before the first or after the last sample of a dynamic edge a lookup may go
        (the nearest sample then holds) [s]; 0 (tf2's behaviour) refuses any extrapolation.
    """

    def __init__(self, tolerance_s: float = 0.0) -> None:
        if not (tolerance_s >= 0 and math.isfinite(tolerance_s)):
            raise ValueError(f"`tolerance_s` must be >= 0 s, got {tolerance_s!r}")
        self.tolerance_s = float(tolerance_s)
        self._tolerance_ns = int(round(tolerance_s * 1e9))
        self._edges: dict[str, _Edge] = {}

    @property
    def frames(self) -> list[str]:
        """Every frame named by a transform, sorted."""
        return sorted(set(self._edges) | {e.parent for e in self._edges.values()})

    def parent_of(self, frame: str) -> str | None:
        """The frame's parent, None for a root (or an unknown frame)."""
        edge = self._edges.get(frame)
        return None if edge is None else edge.parent

    def add(self, parent: str, child: str, stamp_ns: int, translation: ArrayLike, quaternion: ArrayLike, *,
            static: bool = False) -> None:
        """Add ``T_parent_child`` at ``stamp_ns`` [ns] (translation [m], quaternion ``(x, y, z, w)``).

        Raises
        ------
        TfError
            ``child`` already has another parent, is its own parent, or was static and is now
            dynamic (or the other way round); a non-finite value.
        """
        parent, child = normalize_frame(parent), normalize_frame(child)
        if parent == child:
            raise TfError(f"a transform from frame {child!r} to itself", frame=child)
        trans = np.asarray(translation, dtype=np.float64).reshape(3)
        quat = np.asarray(quaternion, dtype=np.float64).reshape(4)
        norm = float(np.linalg.norm(quat))
        if not (np.isfinite(trans).all() and np.isfinite(quat).all()) or norm < 1e-9:
            raise TfError(f"transform {parent} -> {child} at t = {_seconds(stamp_ns)} s is not finite (or a zero "
                          "quaternion)", frame=child)
        edge = self._edges.get(child)
        if edge is None:
            edge = self._edges[child] = _Edge(parent, static)
        elif edge.parent != parent:
            raise TfError(f"frame {child!r} has two parents in the bag: {edge.parent!r} and {parent!r}", frame=child)
        elif edge.static != static:
            raise TfError(f"transform {parent} -> {child} is on both /tf and /tf_static", frame=child)
        edge.add(int(stamp_ns), trans, quat / norm)

    def _chain(self, frame: str) -> list[str]:
        """``frame``, its parent, ..., the root."""
        chain = [frame]
        while chain[-1] in self._edges:
            chain.append(self._edges[chain[-1]].parent)
            if len(chain) > len(self._edges) + 1:
                raise TfError(f"the TF tree has a loop through frame {frame!r}", frame=frame)
        return chain

    def _to_ancestor(self, chain: list[str], stop: int, t: int) -> NDArray[np.float64]:
        """``T_ancestor_frame`` for ``chain[0]`` up to ``chain[stop]``."""
        T = np.eye(4)
        for child in reversed(chain[:stop]):
            T = T @ self._edges[child].at(t, self._tolerance_ns, child)
        return T

    def lookup(self, target: str, source: str, stamp_ns: int) -> NDArray[np.float64]:
        """``T_target_source`` at ``stamp_ns`` [ns]: maps points in ``source`` into ``target`` (4 x 4).

        Raises
        ------
        FrameNotFoundError, NotConnectedError, ExtrapolationError
        """
        target, source = normalize_frame(target), normalize_frame(source)
        if source == target:
            return np.eye(4)
        known = set(self.frames)
        for frame in (source, target):
            if frame not in known:
                shown = ", ".join(sorted(known)) or "none: the bag has no transforms"
                raise FrameNotFoundError(f"frame {frame!r} is not in the TF tree (frames: {shown})", frame=frame)
        up_source, up_target = self._chain(source), self._chain(target)
        common = next((f for f in up_source if f in set(up_target)), None)
        if common is None:
            raise NotConnectedError(f"frames {source!r} and {target!r} are not connected: {source!r} hangs under "
                                    f"{up_source[-1]!r}, {target!r} under {up_target[-1]!r}", frame=source)
        T_common_source = self._to_ancestor(up_source, up_source.index(common), int(stamp_ns))
        T_common_target = self._to_ancestor(up_target, up_target.index(common), int(stamp_ns))
        return np.linalg.solve(T_common_target, T_common_source)
