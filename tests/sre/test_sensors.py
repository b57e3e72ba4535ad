"""Sensor models (``sre.sensors``): presets, the parameters they set, and what is estimated from the returns."""

from __future__ import annotations

import json
import math

import numpy as np
import open3d as o3d
import pytest

import sre
from sre import scenes, sensors
from sre.errors import InvalidInputError, InvalidParameterError
from sre.params import Params


def _room(half=15.0, height=8.0):
    """The inside of a closed box around the origin: every ray of a sensor inside it returns."""
    m = o3d.geometry.TriangleMesh.create_box(2 * half, 2 * half, height)
    m.translate((-half, -half, -2.0))
    return scenes.Scene(name="room", vertices=np.asarray(m.vertices), faces=np.asarray(m.triangles),
                        face_part=np.zeros(len(m.triangles), dtype=np.int64),
                        parts=(scenes.Part("room", "wall", 90.0),), truth={})


def _returns(sensor, scene=None, **scan_kw):
    scan = (scene or _room()).scan(sensor, with_seen_area=False, **scan_kw)
    return scan.points


# --------------------------------------------------------------------------- presets

def test_every_preset_is_a_valid_model_with_a_reference():
    assert set(sensors.SENSOR_NAMES) == {"vlp16", "hdl32", "hdl64", "os1_64", "os1_128", "os0_64", "os0_128",
                                         "mid360", "kinect_v1", "d435"}
    for name, m in sensors.PRESETS.items():
        assert m.name == name and m.source == "preset" and m.reference and m.max_range_m > 0
        json.dumps(m.describe())                                        # plain values only


@pytest.mark.parametrize("name,rings,lo,hi", [("vlp16", 16, -15.0, 15.0), ("hdl32", 32, -30.67, 10.67),
                                             ("hdl64", 64, -24.33, 2.0), ("os1_64", 64, -22.5, 22.5),
                                             ("os1_128", 128, -22.5, 22.5), ("os0_128", 128, -45.0, 45.0)])
def test_spinning_presets_have_their_datasheet_rings(name, rings, lo, hi):
    m = sensors.get_sensor(name)
    el = np.array(m.ring_elevations_deg)
    assert m.kind == "spinning" and len(el) == rings
    assert el[0] == pytest.approx(lo) and el[-1] == pytest.approx(hi) and np.all(np.diff(el) > 0)
    assert m.vertical_span_deg == pytest.approx(hi - lo)


def test_hdl64_has_two_blocks_of_different_spacing():
    gaps = np.diff(sensors.get_sensor("hdl64").ring_elevations_deg)
    np.testing.assert_allclose(gaps[:31], 0.5, atol=1e-6)               # lower block, bottom first
    np.testing.assert_allclose(gaps[-31:], 1.0 / 3.0, atol=1e-6)        # upper block
    assert gaps[31] == pytest.approx(0.5, abs=0.01)                     # -8.83 -> -8.33 between the blocks


def test_angular_steps_follow_the_ring_gaps_and_the_pixel_pitch():
    hdl = sensors.get_sensor("hdl64")
    el = np.radians([0.0, -5.0, -20.0])
    u = np.stack([np.cos(el), np.zeros(3), np.sin(el)], axis=1)
    da, de = hdl.angular_steps(u)
    np.testing.assert_allclose(np.degrees(da), 0.17)
    np.testing.assert_allclose(np.degrees(de), [1 / 3, 1 / 3, 0.5], atol=1e-6)
    cam = sensors.get_sensor("kinect_v1")
    da, de = cam.angular_steps(u)
    np.testing.assert_allclose(np.degrees(da), 57.0 / 640) and np.testing.assert_allclose(da, de)


@pytest.mark.parametrize("text,name", [("hdl64", "hdl64"), ("HDL-64", "hdl64"), ("OS1-128", "os1_128"),
                                       ("Velodyne VLP-16", "vlp16"), ("kinect v1", "kinect_v1"), ("D435", "d435")])
def test_names_ignore_case_dashes_and_spaces(text, name):
    assert sensors.get_sensor(text).name == name


@pytest.mark.parametrize("bad", ["lidar", "", 16, None])
def test_unknown_sensor_is_an_invalid_parameter_listing_the_names(bad):
    with pytest.raises(InvalidParameterError, match="unknown sensor.*known: vlp16, hdl32") as err:
        sensors.get_sensor(bad)
    assert err.value.field == "sensor"


def test_a_bad_model_is_refused():
    with pytest.raises(InvalidParameterError, match="increasing `ring_elevations_deg`"):
        sensors.SensorModel(name="x", title="x", kind="spinning", vertical_fov_deg=(-1, 1),
                            ring_elevations_deg=(1.0, 0.0), azimuth_step_deg=0.2)
    with pytest.raises(InvalidParameterError, match="kind"):
        sensors.SensorModel(name="x", title="x", kind="radar", vertical_fov_deg=(-1, 1))


# --------------------------------------------------------------------------- what a named sensor sets

def test_a_named_sensor_sets_ranges_noise_and_fov_unless_the_caller_does():
    vlp = sensors.get_sensor("vlp16")
    p = sensors.params_for(vlp, None)
    assert (p.r_max, p.range_noise, p.fov_deg) == (100.0, 0.03, 30.0)
    assert p.normal_radius == pytest.approx(sensors.NOISE_RADIUS_FACTOR * 0.03)
    assert p.r_min == Params().r_min and p.angular_noise_deg == Params().angular_noise_deg   # not stated
    mine = sensors.params_for(vlp, {"range_noise": 0.01, "r_max": 40.0})
    assert (mine.range_noise, mine.r_max, mine.fov_deg) == (0.01, 40.0, 30.0)
    # A Params object: the fields the caller changed from their defaults win.
    obj = sensors.params_for(vlp, Params(r_max=60.0))
    assert (obj.r_max, obj.range_noise) == (60.0, 0.03)
    os1 = sensors.params_for(sensors.get_sensor("os1_128"), {})
    assert (os1.r_min, os1.r_max, os1.angular_noise_deg) == (0.8, 120.0, 0.01)
    kin = sensors.params_for(sensors.get_sensor("kinect_v1"), {})
    assert kin.range_noise_at(5.0) == pytest.approx(0.0375) and kin.normal_radius == Params().normal_radius
    # An estimated model sets nothing; bad names in params still raise, naming the caller's key.
    est = sensors.estimate_sensor(np.random.default_rng(0).normal(size=(50, 3)))
    assert sensors.params_for(est, {"voxel_size": 0.05}) == Params(voxel_size=0.05)
    with pytest.raises(InvalidParameterError, match="unknown parameter"):
        sensors.params_for(vlp, {"noise": 0.1})


def test_analyze_with_a_named_sensor_uses_its_range_limits():
    pts = np.array([[0.5, 0, 0], [2.0, 0.1, 0], [2.0, -0.1, 0], [2.0, 0.0, 0.1], [3.0, 0, 0]], float)
    a = sre.analyze(pts, sensor="os1_128", grid=False)
    assert a.counts["in_range"] == 4 and a.params.r_min == 0.8       # 0.5 m is inside the OS1's minimum range
    assert sre.analyze(pts, sensor="os1_128", params={"r_min": 0.1}, grid=False).counts["in_range"] == 5
    assert a.report["sensor"]["name"] == "os1_128" and a.sensor.title == "Ouster OS1-128"


# --------------------------------------------------------------------------- estimated from the returns

def test_estimate_recovers_the_hdl64_layout_from_a_ray_cast_sweep():
    truth = sensors.get_sensor("hdl64")
    lidar = scenes.SpinningLidar.from_sensor(truth, azimuth_min_deg=-90.0, azimuth_max_deg=90.0, noise_m=0.0)
    m = sensors.estimate_sensor(_returns(lidar))
    assert m.kind == "spinning" and m.source == "estimated"
    assert set(m.estimated) == {"ring elevations", "azimuth step"}
    assert m.azimuth_step_deg == pytest.approx(0.17, rel=0.01)
    assert len(m.ring_elevations_deg) == 64
    np.testing.assert_allclose(m.ring_elevations_deg, truth.ring_elevations_deg, atol=0.02)


@pytest.mark.parametrize("lidar,rings,step", [
    (scenes.SpinningLidar(rings=16, fov_down_deg=-15, fov_up_deg=15, azimuth_step_deg=0.4, noise_m=0.03), 16, 0.4),
    (scenes.SpinningLidar(rings=32, fov_down_deg=-30, fov_up_deg=10, azimuth_step_deg=0.33, noise_m=0.02), 32, 0.33),
])
def test_estimate_recovers_uniform_rings_and_the_azimuth_step_with_noise(lidar, rings, step):
    m = sensors.estimate_sensor(_returns(lidar))
    assert m.kind == "spinning" and len(m.ring_elevations_deg) == rings
    assert m.azimuth_step_deg == pytest.approx(step, rel=0.01)
    np.testing.assert_allclose(m.ring_elevations_deg, lidar.elevations_deg, atol=0.02)


def test_a_nodding_head_or_a_random_pattern_is_unstructured():
    nodding = scenes.SpinningLidar(noise_m=0.01, tilts_deg=(0.0, 15.0, 30.0, 45.0), azimuth_step_deg=0.8)
    assert sensors.estimate_sensor(_returns(nodding)).kind == "unstructured"
    rng = np.random.default_rng(5)
    assert sensors.estimate_sensor(rng.normal(size=(5000, 3))).kind == "unstructured"
    assert sensors.estimate_sensor(np.zeros((0, 3))).kind == "unstructured"


def test_an_unstructured_pattern_step_is_its_spacing():
    # A uniform lattice of directions 0.5 deg apart: the longest Delaunay edge of a vertex is a diagonal.
    az, el = np.meshgrid(np.radians(np.arange(-20, 20, 0.5)), np.radians(np.arange(-10, 10, 0.5)))
    u = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1).reshape(-1, 3)
    from sre._delaunay import view_sphere_triangles

    step = sensors.pattern_step(u, view_sphere_triangles(np.ascontiguousarray(u)))
    assert math.degrees(step) == pytest.approx(0.5 * math.sqrt(2), rel=0.05)


def test_a_named_spinning_sensor_measures_its_azimuth_step():
    lidar = scenes.SpinningLidar.from_sensor("vlp16", azimuth_step_deg=0.4)        # the unit runs at 20 Hz
    m = sensors.resolve_sensor("vlp16", _returns(lidar))
    assert m.azimuth_step_deg == pytest.approx(0.4, rel=0.01) and m.estimated == ("azimuth step",)
    assert m.ring_elevations_deg == sensors.get_sensor("vlp16").ring_elevations_deg
    assert sensors.resolve_sensor(None, _returns(lidar)).source == "estimated"


# --------------------------------------------------------------------------- fields of view

def test_a_spinning_preset_scans_its_rings_all_around():
    fov = sensors.get_sensor("vlp16").field_of_view()
    el = np.radians([-15.0, 0.0, 15.0, 20.0, -20.0])
    u = np.stack([np.cos(el) * np.cos(2.5), np.cos(el) * np.sin(2.5), np.sin(el)], 1)
    assert fov.contains(u).tolist() == [True, True, True, False, False]


@pytest.mark.parametrize("optical", [False, True])
def test_a_camera_frustum_is_laid_around_x_or_the_optical_z(optical):
    cam = sensors.get_sensor("kinect_v1")
    ahead = np.array([[0.0, 0.0, 1.0]]) if optical else np.array([[1.0, 0.0, 0.0]])
    returns = ahead + np.random.default_rng(1).normal(0.0, 0.1, (100, 3))
    fov = cam.field_of_view(returns)
    side = np.array([[1.0, 0.0, 0.0]]) if optical else np.array([[0.0, 1.0, 0.0]])
    tilt = np.array([[0.0, 0.3, 1.0]]) if optical else np.array([[1.0, 0.0, 0.3]])   # 16.7°: inside the 43° frustum
    assert fov.contains(ahead).all() and fov.contains(tilt).all() and not fov.contains(side).any()


def test_from_sensor_rays_and_its_errors():
    lidar = scenes.SpinningLidar.from_sensor("hdl64", azimuth_min_deg=-10.0, azimuth_max_deg=10.0)
    np.testing.assert_allclose(lidar.elevations_deg, sensors.get_sensor("hdl64").ring_elevations_deg)
    assert lidar.noise_m == 0.02 and lidar.max_range_m == 120.0
    with pytest.raises(InvalidInputError, match="spinning lidar"):
        scenes.SpinningLidar.from_sensor("d435")
    with pytest.raises(InvalidInputError, match="must not repeat"):
        scenes.SpinningLidar(ring_elevations_deg=(0.0, 0.0))
    with pytest.raises(InvalidInputError, match="non-empty tuple"):
        scenes.SpinningLidar(ring_elevations_deg=())
