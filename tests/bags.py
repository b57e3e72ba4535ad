"""ROS 2 bags of synthetic courses (tests/courses.py), written with ``rosbags`` for the replay tests.

A course bag holds what a robot records: the clouds on ``/points`` (``sensor_msgs/PointCloud2``
in the sensor frame ``lidar``, header stamped with the scan's stamp), ``odom -> base_link`` on
``/tf`` and ``base_link -> lidar`` on ``/tf_static``. The TF samples are at chosen times
(``tf_times``: by default exactly the clouds' stamps, so lookups need no interpolation and a
replay sees the course's own poses bit for bit; else the trajectory's poses at those times,
exact for a straight drive at constant speed and heading). Stamps start at ``t0_s`` (an
epoch-like 1.7e9 s by default, as a real bag's) and log times equal header stamps plus
``log_delay_ns``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from api.pointcloud2 import to_pointcloud2
from api.rosbag import messages as msgs
from api.rosbag.bag import OutputBag
from api.rosbag.tf import matrix_to_quaternion
from tests.courses import Course

__all__ = ["write_course_bag", "T0_S", "CLOUD_TOPIC"]

T0_S = 1_700_000_000
"""First stamp of a course bag [s] (integer, so stamps in ns are exact)."""
CLOUD_TOPIC = "/points"


def _ns(t_s: float) -> int:
    return int(round(t_s * 1e9))


def _tf(parent: str, child: str, T: np.ndarray, stamp_ns: int) -> dict:
    q = matrix_to_quaternion(T[:3, :3])
    return {"header": {"stamp": msgs.stamp_of(stamp_ns), "frame_id": parent}, "child_frame_id": child,
            "transform": {"translation": dict(zip("xyz", (float(v) for v in T[:3, 3]))),
                          "rotation": dict(zip("xyzw", (float(v) for v in q)))}}


def _pose_at(course: Course, t: float) -> np.ndarray:
    """The base pose at course time ``t`` [s], linear between the scans' poses (and beyond them)."""
    stamps = np.asarray(course.stamps)
    k = int(np.clip(np.searchsorted(stamps, t) - 1, 0, len(stamps) - 2))
    s = (t - stamps[k]) / (stamps[k + 1] - stamps[k])
    a, b = course.scans[k].base_pose, course.scans[k + 1].base_pose
    T = a.copy()
    T[:3, 3] = (1.0 - s) * a[:3, 3] + s * b[:3, 3]
    return T


def write_course_bag(path: str | Path, course: Course, storage: str, *, tf_times: Sequence[float] | None = None,
                     sensor_frame: str = "lidar", base_frame: str = "base_link", odom_frame: str = "odom",
                     static_tf: bool = True, odometry_topic: str | None = None, t0_s: int = T0_S,
                     log_delay_ns: int = 2_000_000, point_dtype: str = "<f4") -> Path:
    """Write ``course`` as a rosbag2 folder at ``path`` (see the module docstring); returns the path.

    ``tf_times`` are course times [s] (0 = the first scan); ``static_tf=False`` leaves out
    ``base_link -> lidar`` (a bag with a missing frame); ``odometry_topic`` puts the base poses
    on that ``nav_msgs/Odometry`` topic instead of ``/tf``.
    """
    path = Path(path)
    times = list(course.stamps) if tf_times is None else list(tf_times)
    with OutputBag(path, storage) as out:
        out.add_topic("/tf_static", msgs.TF_MESSAGE)
        out.add_topic("/tf", msgs.TF_MESSAGE)
        out.add_topic(CLOUD_TOPIC, msgs.POINT_CLOUD2)
        if odometry_topic is not None:
            out.add_topic(odometry_topic, msgs.ODOMETRY)
        if static_tf:
            mount = course.scans[0].sensor_to_base
            out.write("/tf_static", _ns(t0_s), {"transforms": [_tf(base_frame, sensor_frame, mount, _ns(t0_s))]})
        for t in times:
            on_scan = [k for k, s in enumerate(course.stamps) if s == t]
            T = course.scans[on_scan[0]].base_pose if on_scan else _pose_at(course, t)
            stamp = _ns(t0_s) + _ns(t)
            tf = _tf(odom_frame, base_frame, T, stamp)
            if odometry_topic is None:
                out.write("/tf", stamp + log_delay_ns, {"transforms": [tf]})
                continue
            tr = tf["transform"]
            zero6 = {"linear": {"x": 0.0, "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": 0.0}}
            out.write(odometry_topic, stamp + log_delay_ns, {
                "header": tf["header"], "child_frame_id": base_frame,
                "pose": {"pose": {"position": tr["translation"], "orientation": tr["rotation"]},
                         "covariance": [0.0] * 36},
                "twist": {"twist": zero6, "covariance": [0.0] * 36}})
        for scan, t in zip(course.scans, course.stamps):
            stamp = _ns(t0_s) + _ns(t)
            cloud = to_pointcloud2(scan.points, dtype=point_dtype)
            cloud["header"] = {"stamp": msgs.stamp_of(stamp), "frame_id": sensor_frame}
            cloud["data"] = np.frombuffer(cloud["data"], dtype=np.uint8)
            cloud["fields"] = [dict(f) for f in cloud["fields"]]
            out.write(CLOUD_TOPIC, stamp + log_delay_ns, cloud)
    return path
