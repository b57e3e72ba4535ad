"""PointCloud2 maps: x, y, z read out past extra fields, point padding and row padding."""

from __future__ import annotations

import numpy as np
import pytest

from api.errors import InvalidRequestError, PayloadTooLargeError
from api.pointcloud2 import to_pointcloud2, xyz_of

RNG = np.random.default_rng(7)
PTS = RNG.uniform(-5, 5, size=(12, 3))


@pytest.mark.parametrize("dtype", ["<f4", "<f8"])
@pytest.mark.parametrize("point_step, height, row_padding, big", [
    (None, 1, 0, False), (32, 1, 0, False), (48, 3, 7, False), (32, 2, 4, True),
])
def test_xyz_round_trip(dtype, point_step, height, row_padding, big):
    if point_step is not None and dtype == "<f8":
        point_step *= 2
    cloud = to_pointcloud2(PTS, intensity=np.arange(12.0), point_step=point_step, dtype=dtype, height=height,
                           row_padding=row_padding, is_bigendian=big)
    assert len(cloud["data"]) == cloud["height"] * cloud["row_step"]
    expected = PTS.astype(dtype).astype(np.float64)
    assert np.array_equal(xyz_of(cloud), expected)


def test_hand_built_cloud_with_fields_out_of_order():
    # point_step 16: intensity (f4) at 0, z at 4, x at 8, y at 12; 2 points.
    rec = np.array([(9.0, 3.0, 1.0, 2.0), (8.0, 6.0, 4.0, 5.0)],
                   dtype=[("i", "<f4"), ("z", "<f4"), ("x", "<f4"), ("y", "<f4")])
    cloud = {"height": 1, "width": 2, "point_step": 16, "row_step": 32, "is_bigendian": False, "is_dense": True,
             "fields": [{"name": "intensity", "offset": 0, "datatype": 7, "count": 1},
                        {"name": "z", "offset": 4, "datatype": 7, "count": 1},
                        {"name": "x", "offset": 8, "datatype": 7, "count": 1},
                        {"name": "y", "offset": 12, "datatype": 7, "count": 1}],
             "data": rec.tobytes()}
    assert xyz_of(cloud).tolist() == [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]


def _cloud(**changes):
    c = to_pointcloud2(PTS, intensity=np.zeros(12), point_step=20)
    c.update(changes)
    return c


@pytest.mark.parametrize("changes, field, match", [
    ({"fields": [{"name": "x", "offset": 0, "datatype": 7}, {"name": "y", "offset": 4, "datatype": 7}]},
     "cloud.fields", "lacks z"),
    ({"fields": [{"name": "x", "offset": 0, "datatype": 7}, {"name": "y", "offset": 4, "datatype": 7},
                 {"name": "z", "offset": 18, "datatype": 7}]}, "cloud.fields.2.offset", "past point_step"),
    ({"fields": [{"name": "x", "offset": 0, "datatype": 9}]}, "cloud.fields.0.datatype", "must be one of"),
    ({"row_step": 100}, "cloud.row_step", "less than width"),
    ({"data": bytes(10)}, "cloud.data", "height \\* row_step"),
    ({"width": -1}, "cloud.width", ">= 0"),
    ({"colour": 1}, "cloud.colour", "unknown"),
])
def test_bad_clouds(changes, field, match):
    with pytest.raises(InvalidRequestError, match=match) as info:
        xyz_of(_cloud(**changes))
    assert info.value.field == field


def test_too_many_points_is_413_before_reading_data():
    cloud = _cloud(height=1000, width=1000, row_step=20_000, data=b"")
    with pytest.raises(PayloadTooLargeError) as info:
        xyz_of(cloud, max_points=100_000)
    assert info.value.status == 413 and info.value.code == "too_many_points"
