"""Bad input to sre.analyze: a clear ValueError subclass, never a crash or a silent wrong answer."""

import numpy as np
import pytest

import sre
from sre.errors import EmptyCloudError, InvalidInputError, InvalidParameterError, InvalidPoseError


def _floor(n=40):
    xs = np.linspace(0.5, 3.0, n)
    X, Y = np.meshgrid(xs, np.linspace(-1, 1, n))
    return np.stack([X.ravel(), Y.ravel(), np.full(X.size, -1.0)], 1)


@pytest.mark.parametrize("points, error, match", [
    (np.zeros((0, 3)), EmptyCloudError, "empty"),
    (np.full((10, 3), np.nan), EmptyCloudError, "no finite point"),
    (np.zeros((10, 2)), InvalidInputError, r"shape \(N, 3\)"),
    (np.zeros(9), InvalidInputError, "shape"),
    (np.array([["a", "b", "c"]]), InvalidInputError, "dtype"),
    (np.zeros((4, 3), dtype=complex), InvalidInputError, "dtype"),
    (np.zeros((4, 3), dtype=bool), InvalidInputError, "dtype"),
    ("not points", InvalidInputError, "string"),
    (np.full((10, 3), 1e6), EmptyCloudError, "within"),
])
def test_bad_points(points, error, match):
    with pytest.raises(error, match=match):
        sre.analyze(points, grid=False)


@pytest.mark.parametrize("kwargs, error, match", [
    ({"pose": {"orientation": [0, 0, 0, 0]}}, InvalidPoseError, "zero"),
    ({"pose": {"orientation": [0, 0, 0.5, 0.5]}}, InvalidPoseError, "norm"),
    ({"sensor_to_base": {"position": [np.nan, 0, 0]}}, InvalidPoseError, "finite"),
    ({"params": {"voxel_sise": 0.1}}, InvalidParameterError, "unknown parameter"),
    ({"params": {"voxel_size": -1}}, InvalidParameterError, "voxel_size"),
    ({"params": {"voxel_size": 1e-20}}, InvalidInputError, "too many voxels"),   # indices beyond int64
    ({"params": {"unknown_policy": "maybe"}}, InvalidParameterError, "unknown_policy"),
    ({"robot": {"modes": []}}, InvalidParameterError, "at least one mode"),
    ({"robot": [{"name": "walk", "size": [0.4, 0.7]}]}, InvalidParameterError, "size"),
    ({"direction": float("inf")}, InvalidPoseError, "direction"),
    ({"sensor": "lidar"}, InvalidParameterError, "unknown sensor 'lidar'; known: vlp16"),
    ({"sensor": 64}, InvalidParameterError, "unknown sensor 64"),
    ({"params": {"mesh_rule": "beta"}}, InvalidParameterError, "mesh_rule"),
    ({"params": {"alpha": 0}}, InvalidParameterError, "alpha"),
    ({"params": {"edge_steps": 0}}, InvalidParameterError, "edge_steps"),
    ({"params": {"edge_incidence_deg": 95}}, InvalidParameterError, "edge_incidence_deg"),
    ({"params": {"normal_scale": -1}}, InvalidParameterError, "normal_scale"),
    ({"params": {"sensor_height": -1.0}}, InvalidParameterError, "sensor_height"),
])
def test_bad_options(kwargs, error, match):
    with pytest.raises(error, match=match):
        sre.analyze(_floor(), grid=False, **kwargs)


def test_errors_are_value_errors_and_name_the_field():
    with pytest.raises(ValueError) as info:
        sre.analyze(_floor(), pose={"position": [0, 0, float("nan")]}, grid=False)
    assert info.value.field == "pose.position"


def test_extra_columns_are_ignored_and_nan_rows_dropped():
    pts = _floor()
    extra = np.hstack([pts, np.arange(len(pts))[:, None]])
    extra = np.vstack([extra, [np.nan, 0, 0, 1]])
    a = sre.analyze(extra, grid=False)
    b = sre.analyze(pts, grid=False)
    assert a.report["points"]["raw"] == len(pts) + 1
    assert a.report["points"]["finite"] == len(pts)
    assert a.report["mesh"] == b.report["mesh"]
