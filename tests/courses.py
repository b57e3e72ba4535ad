"""Synthetic courses for terrain-map tests: ray-cast scans from poses along a trajectory.

A course is a scene (or one scene per scan, for a world that changes), a sensor and a list
of base poses; :func:`drive` casts one scan per pose with its own noise seed and a stamp
``period_s`` apart. Shared by ``tests/sre/test_mapping.py``, the e2e planning tests and the
service's map tests.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from sre import scenes

__all__ = ["MAP_LIDAR", "Course", "drive", "corridor", "straight_poses", "cells_where"]

#: A 32-ring lidar looking from 30° down to 10° up (HDL-32-like), 0.4° azimuth steps: at the default
#: 1.7 m mount it sees the floor from 2.9 m out, so the robot stands in its own blind zone.
MAP_LIDAR = scenes.SpinningLidar(rings=32, fov_down_deg=-30.0, fov_up_deg=10.0, azimuth_step_deg=0.4, noise_m=0.02)


@dataclass(frozen=True)
class Course:
    """One scan per pose: ``scans[k]`` seen from ``poses[k]`` at ``stamps[k]``."""

    scans: tuple[scenes.Scan, ...]
    stamps: tuple[float, ...]

    def updates(self):
        """``(points, kwargs)`` for :meth:`sre.TerrainMap.update`, scan by scan."""
        for scan, stamp in zip(self.scans, self.stamps):
            yield scan.points, {"pose": scan.base_pose, "sensor_to_base": scan.sensor_to_base, "stamp": stamp}


def straight_poses(x0: float, x1: float, step: float, y: float = 0.0, yaw: float = 0.0) -> list[np.ndarray]:
    """Base poses every `step` metres from x0 to x1 (inclusive) along y = `y`, facing `yaw`."""
    n = int(round(abs(x1 - x0) / step)) + 1
    return [scenes.pose_matrix((x, y, 0.0), (0.0, 0.0, yaw)) for x in np.linspace(x0, x1, n)]


def drive(scene: scenes.Scene | Sequence[scenes.Scene], poses: Sequence[np.ndarray],
          sensor: scenes.SpinningLidar | scenes.DepthCamera = MAP_LIDAR, *, period_s: float = 0.1,
          seed: int = 0) -> Course:
    """Cast one scan per pose (scene k for pose k when `scene` is a sequence); seeds seed, seed + 1, ..."""
    per = list(scene) if isinstance(scene, (list, tuple)) else [scene] * len(poses)
    scans = tuple(s.scan(sensor, base_pose=p, seed=seed + k, with_seen_area=False)
                  for k, (s, p) in enumerate(zip(per, poses)))
    return Course(scans=scans, stamps=tuple(period_s * k for k in range(len(poses))))


def corridor(length: float = 30.0, width: float = 3.0, start_x: float = -6.0) -> scenes.Scene:
    """Two 2 m walls along x, ``width`` apart, from ``start_x`` for ``length`` metres, on a large floor."""
    return scenes.corridor(width=width, length=length, wall_height=2.0, start_x=start_x,
                           floor_size=2.0 * (abs(start_x) + length) + 10.0)


def cells_where(grid: dict, x_range: tuple[float, float], y_range: tuple[float, float]) -> np.ndarray:
    """(rows, cols) bool: cells whose centre lies in the x / y ranges [m]."""
    rows, cols = grid["shape"]
    r = grid["resolution"]
    xc = grid["origin"][0] + (np.arange(cols) + 0.5) * r
    yc = grid["origin"][1] + (np.arange(rows) + 0.5) * r
    return ((yc[:, None] >= y_range[0]) & (yc[:, None] <= y_range[1])
            & (xc[None, :] >= x_range[0]) & (xc[None, :] <= x_range[1]))
