"""The TF tree of a bag (api/rosbag/tf.py): lookups against hand-computed transforms, interpolation, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from api.rosbag.tf import (ExtrapolationError, FrameNotFoundError, NotConnectedError, TfError, TransformTree,
                           matrix_to_quaternion, slerp)
from sre.transform import quaternion_to_matrix

S = 1_000_000_000          # ns per second
T0 = 1_700_000_000 * S     # an epoch stamp


def _yaw_q(yaw):
    return [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]


def _rz(yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


@pytest.fixture
def tree():
    """odom -> base_link: 1 m/s along x, turning 90 deg/s; base_link -> lidar: static, 1.7 m up, 10 deg nose down."""
    t = TransformTree()
    t.add("odom", "base_link", T0, [0.0, 0.0, 0.0], _yaw_q(0.0))
    t.add("odom", "base_link", T0 + S, [1.0, 0.0, 0.0], _yaw_q(math.pi / 2))
    pitch = math.radians(10.0)
    t.add("base_link", "lidar", 0, [0.2, 0.0, 1.7], [0.0, math.sin(pitch / 2), 0.0, math.cos(pitch / 2)], static=True)
    return t


def test_interpolation_is_linear_in_translation_and_slerp_in_rotation(tree):
    T = tree.lookup("odom", "base_link", T0 + S // 4)
    assert T[:3, 3] == pytest.approx([0.25, 0.0, 0.0], abs=1e-15)
    assert T[:3, :3] == pytest.approx(_rz(math.pi / 8), abs=1e-12)       # a quarter of 90 deg
    assert tree.lookup("odom", "base_link", T0 + S)[:3, 3] == pytest.approx([1.0, 0.0, 0.0])   # a sample: exact


def test_a_chain_composes_parent_to_child_transforms(tree):
    t = T0 + S // 2
    pitch = math.radians(10.0)
    Ry = np.array([[math.cos(pitch), 0, math.sin(pitch)], [0, 1, 0], [-math.sin(pitch), 0, math.cos(pitch)]])
    R_ob = _rz(math.pi / 4)
    want = np.eye(4)
    want[:3, :3] = R_ob @ Ry
    want[:3, 3] = np.array([0.5, 0.0, 0.0]) + R_ob @ np.array([0.2, 0.0, 1.7])
    got = tree.lookup("odom", "lidar", t)                          # T_odom_lidar
    assert got == pytest.approx(want, abs=1e-12)
    assert tree.lookup("lidar", "odom", t) == pytest.approx(np.linalg.inv(want), abs=1e-12)
    assert tree.lookup("lidar", "lidar", t) == pytest.approx(np.eye(4))
    # a point 1 m ahead of the lidar, in odom
    p = got @ np.array([1.0, 0.0, 0.0, 1.0])
    assert p[:3] == pytest.approx(want[:3, 3] + want[:3, 0])


def test_edges_above_the_common_ancestor_are_not_needed(tree):
    tree.add("map", "odom", 0, [5.0, 0.0, 0.0], [0, 0, 0, 1])       # one sample only, at t = 0
    tree.add("base_link", "camera", 0, [0.1, 0.0, 1.5], [0, 0, 0, 1], static=True)
    T = tree.lookup("lidar", "camera", T0 + S // 2)                 # through base_link, not map
    assert T.shape == (4, 4)
    with pytest.raises(ExtrapolationError, match=r"no transform map -> odom at t = 1700000000\.500000000 s"):
        tree.lookup("map", "lidar", T0 + S // 2)


def test_errors_name_the_frame(tree):
    with pytest.raises(FrameNotFoundError, match=r"frame 'velodyne' is not in the TF tree \(frames: base_link, "
                                                 r"lidar, odom\)") as err:
        tree.lookup("base_link", "velodyne", T0)
    assert err.value.frame == "velodyne" and isinstance(err.value, ValueError)
    tree.add("world", "gps", 0, [0, 0, 0], [0, 0, 0, 1], static=True)
    with pytest.raises(NotConnectedError, match="'gps' hangs under 'world', 'lidar' under 'odom'"):
        tree.lookup("lidar", "gps", T0)
    with pytest.raises(ExtrapolationError, match=r"span \[1700000000\.000000000, 1700000001\.000000000\] s"):
        tree.lookup("odom", "base_link", T0 + 2 * S)
    with pytest.raises(TfError, match="two parents"):
        tree.add("map", "base_link", T0, [0, 0, 0], [0, 0, 0, 1])
    with pytest.raises(TfError, match="on both /tf and /tf_static"):
        tree.add("odom", "base_link", T0, [0, 0, 0], [0, 0, 0, 1], static=True)
    with pytest.raises(TfError, match="not finite"):
        tree.add("odom", "base_link", T0, [0, math.nan, 0], [0, 0, 0, 1])


def test_tolerance_holds_the_nearest_sample():
    t = TransformTree(tolerance_s=0.05)
    t.add("odom", "base_link", T0, [1.0, 2.0, 0.0], [0, 0, 0, 1])
    assert t.lookup("odom", "base_link", T0 - S // 25)[:3, 3] == pytest.approx([1.0, 2.0, 0.0])   # 40 ms early
    with pytest.raises(ExtrapolationError):
        t.lookup("odom", "base_link", T0 + S // 10)                                               # 100 ms late
    with pytest.raises(ValueError, match="tolerance_s"):
        TransformTree(tolerance_s=-1.0)


def test_samples_out_of_order_and_leading_slashes():
    t = TransformTree()
    t.add("/odom", "/base_link", T0 + S, [2.0, 0.0, 0.0], [0, 0, 0, 1])
    t.add("odom", "base_link", T0, [0.0, 0.0, 0.0], [0, 0, 0, 1])
    assert t.lookup("odom", "base_link", T0 + S // 2)[0, 3] == pytest.approx(1.0)
    assert t.frames == ["base_link", "odom"] and t.parent_of("base_link") == "odom"


def test_quaternions_round_trip_and_slerp_keeps_unit_length():
    rng = np.random.default_rng(7)
    qs = rng.normal(size=(200, 4))
    qs /= np.linalg.norm(qs, axis=1, keepdims=True)
    qs = np.vstack([qs, [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0.7071068, 0.7071068, 0, 0]]])
    for q in qs:
        q = q / np.linalg.norm(q)
        back = matrix_to_quaternion(quaternion_to_matrix(q))
        assert min(np.abs(back - q).max(), np.abs(back + q).max()) < 1e-9
    a, b = qs[0], qs[1]
    for s in (0.0, 0.3, 1.0):
        assert np.linalg.norm(slerp(a, b, s)) == pytest.approx(1.0)
    assert min(np.abs(slerp(a, b, 1.0) - b).max(), np.abs(slerp(a, b, 1.0) + b).max()) < 1e-12
