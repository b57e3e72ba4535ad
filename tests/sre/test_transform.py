import numpy as np
import pytest

from sre.errors import InvalidPoseError
from sre.transform import heading_frame, pose_to_matrix, quaternion_to_matrix, rpy_to_matrix, yaw_of


def test_quaternion_and_rpy_agree():
    rpy = (0.1, -0.4, 2.0)
    R = rpy_to_matrix(rpy)
    # Quaternion of the same rotation (ZYX order).
    cr, sr = np.cos(rpy[0] / 2), np.sin(rpy[0] / 2)
    cp, sp = np.cos(rpy[1] / 2), np.sin(rpy[1] / 2)
    cy, sy = np.cos(rpy[2] / 2), np.sin(rpy[2] / 2)
    q = (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)
    np.testing.assert_allclose(quaternion_to_matrix(q), R, atol=1e-12)


def test_pose_forms_are_equivalent():
    T1 = pose_to_matrix({"position": [1, 2, 3], "rpy": [0, 0, np.pi / 2]})
    T2 = pose_to_matrix({"position": [1, 2, 3], "orientation": [0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)]})
    T3 = pose_to_matrix({"matrix": T1.tolist()})
    np.testing.assert_allclose(T1, T2, atol=1e-12)
    np.testing.assert_allclose(T1, T3)
    np.testing.assert_allclose(pose_to_matrix(None), np.eye(4))
    # REP-103: yaw +90° turns x forward into y left.
    np.testing.assert_allclose(T1[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-12)


def test_small_quaternion_deviation_is_normalised():
    T = pose_to_matrix({"orientation": [0, 0, 0, 1.005]})
    np.testing.assert_allclose(T, np.eye(4), atol=1e-12)


@pytest.mark.parametrize("pose, match", [
    ({"orientation": [0, 0, 0, 0]}, "zero"),
    ({"orientation": [0, 0, 0, 2]}, "norm"),
    ({"position": [0, np.nan, 0]}, "finite"),
    ({"position": [0, 0]}, "3 numbers"),
    ({"rpy": [0, 0, 0], "orientation": [0, 0, 0, 1]}, "not both"),
    ({"pos": [0, 0, 0]}, "unknown"),
    (np.eye(3), "4x4"),
    (np.diag([2.0, 1, 1, 1]), "rigid"),
])
def test_bad_poses(pose, match):
    with pytest.raises(InvalidPoseError, match=match):
        pose_to_matrix(pose)


@pytest.mark.parametrize("eps", [0.0, 4e-4, 6e-4, 1e-3, 1e-9, 2e-9])
def test_rigid_check_accepts_what_allclose_accepts(eps):
    # The rigid-transform test is np.allclose's (atol 1e-3 on R R^T, 1e-9 on the last row, rtol 1e-5),
    # written without its overhead: the same verdict on either side of the tolerances.
    R = rpy_to_matrix([0.1, -0.2, 0.3])
    for T in (np.block([[R * (1 + eps), np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]]),
              np.vstack([np.hstack([R, np.ones((3, 1))]), [[0.0, 0.0, eps, 1.0]]])):
        Rt = T[:3, :3]
        expected = np.allclose(T[3], [0, 0, 0, 1], atol=1e-9) and np.allclose(Rt @ Rt.T, np.eye(3), atol=1e-3)
        if expected:
            np.testing.assert_array_equal(pose_to_matrix(T), T)
        else:
            with pytest.raises(InvalidPoseError, match="rigid"):
                pose_to_matrix(T)


def test_heading_frame_is_level_and_follows_direction():
    T_wb = pose_to_matrix({"position": [1, 0, 0.5], "rpy": [0.2, 0.3, 0.7]})
    assert yaw_of(T_wb) == pytest.approx(0.7)
    H = heading_frame(T_wb)
    np.testing.assert_allclose(H[:3, 2], [0, 0, 1])
    np.testing.assert_allclose(H[:3, 0], [np.cos(0.7), np.sin(0.7), 0])
    H2 = heading_frame(T_wb, direction=-1.0)
    np.testing.assert_allclose(H2[:3, 0], [np.cos(-1.0), np.sin(-1.0), 0])
    with pytest.raises(InvalidPoseError):
        heading_frame(T_wb, direction=float("nan"))
