"""Tests of sre.scenes against geometric truth (seeded, noise-free where geometry is checked)."""

from __future__ import annotations

import json
import math
import pickle
import time

import numpy as np
import pytest

from sre import scenes
from sre.errors import InvalidInputError
from sre.scenes import DepthCamera, SpinningLidar, look_at, pose_matrix

EXACT = SpinningLidar(noise_m=0.0)      # VLP-16 geometry without noise
NOD = SpinningLidar(noise_m=0.0, tilts_deg=(0.0, 20.0, 40.0))   # nodding head: sees the ground near by


def world(scan: scenes.Scan) -> np.ndarray:
    R, p = scan.sensor_pose[:3, :3], scan.sensor_pose[:3, 3]
    return scan.points @ R.T + p


def ray_world(scan: scenes.Scan) -> np.ndarray:
    return scan.sensor.directions()[scan.ray_index] @ scan.sensor_pose[:3, :3].T


def overhead(h: float, target=(0.0, 0.0)) -> np.ndarray:
    """sensor_to_base of a sensor at height h looking straight down at `target`."""
    return look_at((target[0], target[1], h), (target[0], target[1], 0.0))


# --------------------------------------------------------------------------- conventions

def test_pose_matrix_is_rz_ry_rx():
    roll, pitch, yaw = 0.1, -0.4, 2.0
    T = pose_matrix((1.0, 2.0, 3.0), (roll, pitch, yaw))
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    np.testing.assert_allclose(T[:3, :3], Rz @ Ry @ Rx, atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [1.0, 2.0, 3.0])


def test_look_at_points_x_at_target_with_z_up():
    T = look_at((0.0, 0.0, 1.0), (3.0, 4.0, 1.0))
    np.testing.assert_allclose(T[:3, 0], [0.6, 0.8, 0.0], atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)


def test_sensor_frames_are_x_forward_y_left_z_up():
    cam = DepthCamera(width=4, height=3)
    d = cam.directions()
    top_left, bottom_right = d[0], d[-1]
    assert top_left[0] > 0 and top_left[1] > 0 and top_left[2] > 0
    assert bottom_right[1] < 0 and bottom_right[2] < 0
    lidar = SpinningLidar(rings=3)
    az = lidar.azimuths_deg
    j = int(np.argmin(np.abs(az - 90.0)))
    middle_ring = lidar.directions()[1 * az.size + j]          # elevation 0, azimuth 90 deg
    np.testing.assert_allclose(middle_ring, [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(lidar.directions(), axis=1), 1.0)


def test_vlp16_model():
    lidar = SpinningLidar()
    assert lidar.directions().shape == (16 * 1800, 3)
    np.testing.assert_allclose(lidar.elevations_deg, np.linspace(-10, 10, 16))
    assert lidar.fov == {"elevation_deg": (-10.0, 10.0), "azimuth_deg": (-180.0, 180.0)}


# --------------------------------------------------------------------------- sampling

def test_same_seed_same_points_other_seed_other_noise():
    scene = scenes.doorway()
    a, b, c = scene.scan(seed=3), scene.scan(seed=3), scene.scan(seed=4)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.hit_part, c.hit_part)
    np.testing.assert_array_equal(a.ray_index, c.ray_index)
    assert not np.allclose(a.points, c.points)
    assert a.points.dtype == np.float64 and a.points.shape[1] == 3


@pytest.mark.parametrize("h, cam", [(1.5, DepthCamera()),
                                    (0.6, DepthCamera(width=64, height=48, hfov_deg=70.0, vfov_deg=40.0))])
def test_camera_straight_down_floor_and_analytic_area(h, cam):
    scan = scenes.flat_floor().scan(cam, base_pose=np.eye(4), sensor_to_base=overhead(h), seed=1)
    assert scan.points.shape[0] == cam.width * cam.height
    z = world(scan)[:, 2]
    assert np.max(np.abs(z)) < 5 * cam.noise_m
    assert abs(z.mean()) < 5 * cam.noise_m / math.sqrt(z.size)
    # pixel-centre spans: tan(span / 2) = tan(fov / 2) * (n - 1) / n
    a = 2 * h * math.tan(math.radians(cam.hfov_deg) / 2) * (cam.width - 1) / cam.width
    b = 2 * h * math.tan(math.radians(cam.vfov_deg) / 2) * (cam.height - 1) / cam.height
    assert scan.seen_area_m2 == pytest.approx(a * b, rel=0.01)
    assert scan.seen_area_by_part == {"floor": pytest.approx(a * b, rel=0.01)}
    np.testing.assert_allclose(scan.hit_normal, np.tile([0.0, 0.0, 1.0], (z.size, 1)), atol=1e-9)


def _corner_quad_area(scan, plane_point, plane_normal):
    """Area of the plane region hit by the pixel-centre rectangle: the quadrilateral of its corner rays."""
    cam = scan.sensor
    W, H = cam.width, cam.height
    R, o = scan.sensor_pose[:3, :3], scan.sensor_pose[:3, 3]
    d = cam.directions()[[0, W - 1, H * W - 1, (H - 1) * W]] @ R.T
    t = ((plane_point - o) @ plane_normal) / (d @ plane_normal)
    assert np.all(t > 0) and np.all(t < cam.max_range_m)
    p = o + t[:, None] * d
    cross = sum(np.cross(p[i], p[(i + 1) % 4]) for i in range(4))
    return 0.5 * abs(cross @ plane_normal)


def test_tilted_camera_area_on_floor_is_corner_quadrilateral():
    T = pose_matrix((0.0, 0.0, 1.0), (0.0, math.radians(45.0), 0.3))
    scan = scenes.flat_floor().scan(DepthCamera(), base_pose=np.eye(4), sensor_to_base=T)
    truth = _corner_quad_area(scan, np.zeros(3), np.array([0.0, 0.0, 1.0]))
    assert scan.seen_area_m2 == pytest.approx(truth, rel=0.005)


@pytest.mark.parametrize("angle_deg", [20.0, 35.0])
def test_tilted_camera_area_on_ramp_plane_is_corner_quadrilateral(angle_deg):
    scene = scenes.ramp_plane(angle_deg, size=30.0)
    T = look_at((-1.0, 0.3, 1.2), (1.0, 0.0, math.tan(math.radians(angle_deg))))
    scan = scene.scan(DepthCamera(width=120, height=90), base_pose=np.eye(4), sensor_to_base=T)
    a = math.radians(angle_deg)
    n = np.array([-math.sin(a), 0.0, math.cos(a)])
    assert scan.seen_area_m2 == pytest.approx(_corner_quad_area(scan, np.zeros(3), n), rel=0.005)
    slope = np.degrees(np.arccos(scan.hit_normal[:, 2]))
    np.testing.assert_allclose(slope, angle_deg, atol=1e-6)


def test_lidar_floor_area_is_the_annulus():
    h, lo, hi = 1.7, -30.0, -10.0
    lidar = SpinningLidar(rings=5, fov_down_deg=lo, fov_up_deg=hi, noise_m=0.0)
    scan = scenes.flat_floor(size=30.0).scan(lidar)
    r_in, r_out = h / math.tan(math.radians(-lo)), h / math.tan(math.radians(-hi))
    assert scan.seen_area_m2 == pytest.approx(math.pi * (r_out ** 2 - r_in ** 2), rel=0.01)


def test_lidar_on_floor_rings_elevations_and_noise():
    h = scenes.DEFAULT_SENSOR_HEIGHT_M
    lidar = SpinningLidar()
    scan = scenes.flat_floor(size=300.0).scan(lidar, seed=7, with_seen_area=False)
    el = lidar.elevations_deg
    expected = el[(el < 0) & (h / np.sin(np.radians(-np.minimum(el, -1e-9))) <= lidar.max_range_m)]
    assert expected.size == 7
    p = scan.points
    r = np.linalg.norm(p, axis=1)
    hit_el = np.degrees(np.arcsin(p[:, 2] / r))
    rings, counts = np.unique(np.round(hit_el, 6), return_counts=True)
    np.testing.assert_allclose(rings, expected, atol=1e-5)
    assert np.all(counts == lidar.azimuths_deg.size)
    true_range = h / (-p[:, 2] / r)                      # floor at z = -h in the level sensor frame
    resid = r - true_range
    assert np.std(resid) == pytest.approx(lidar.noise_m, rel=0.05)
    assert abs(resid.mean()) < 4 * lidar.noise_m / math.sqrt(resid.size)


def test_doorway_opening_is_empty_and_wall_seen_on_both_sides():
    scene = scenes.doorway()
    tr = scene.truth
    w, h, x, t = tr["door_width"], tr["door_height"], tr["wall_x"], tr["thickness"]
    scan = scene.scan(EXACT)
    p = world(scan)
    eps = 1e-4
    on_wall_slab = np.abs(p[:, 0] - x) <= t / 2 + eps
    in_opening = (np.abs(p[:, 1] - tr["door_center_y"]) < w / 2 - eps) & (p[:, 2] < h - eps)
    assert not np.any(on_wall_slab & in_opening)
    wall = scan.hit_part == scene.part_index("wall")
    assert np.sum(wall & (p[:, 1] > w / 2)) > 50 and np.sum(wall & (p[:, 1] < -w / 2)) > 50
    assert np.sum(wall & (p[:, 2] > h)) > 50                            # the lintel
    through = (p[:, 0] > x + t) & (np.abs(p[:, 1]) < w / 2)
    assert np.sum(through) > 10                                         # floor beyond, seen through the door


@pytest.mark.parametrize("clearance", [0.6, 0.8])
def test_tunnel_ceiling_underside(clearance):
    scene = scenes.tunnel(clearance=clearance)
    low = scene.scan(EXACT, sensor_to_base=pose_matrix((0.0, 0.0, 0.35)), with_seen_area=False)
    ceil = low.hit_part == scene.part_index("ceiling")
    assert ceil.sum() > 100
    np.testing.assert_allclose(world(low)[ceil, 2], clearance, atol=1e-4)
    np.testing.assert_allclose(low.hit_normal[ceil, 2], -1.0, atol=1e-9)
    high = scene.scan(NOD, with_seen_area=False)                                              # head height: sees the top, not the underside
    assert not np.any(high.hit_part == scene.part_index("ceiling"))
    top = high.hit_part == scene.part_index("ceiling_top")
    assert top.sum() > 10
    np.testing.assert_allclose(world(high)[top, 2], clearance + scene.truth["thickness"], atol=1e-4)


def test_pitched_sensor_mount_gives_same_world_geometry():
    h, pitch = 1.7, 30.0
    scene = scenes.flat_floor()
    mount = pose_matrix((0.0, 0.0, h), (0.0, math.radians(pitch), 0.0))
    scan = scene.scan(EXACT, sensor_to_base=mount)
    p = world(scan)
    np.testing.assert_allclose(p[:, 2], 0.0, atol=1e-4)
    # nose down: the lowest ring ahead (az 0) looks down at 10 + 30 deg
    nearest = p[np.argmin(np.hypot(p[:, 0], p[:, 1]))]
    assert nearest[0] == pytest.approx(h / math.tan(math.radians(40.0)), abs=1e-3)
    assert nearest[1] == pytest.approx(0.0, abs=1e-3)
    base = pose_matrix((1.0, -2.0, 0.0), (0.0, 0.0, 0.7))
    a = scene.scan(EXACT, base_pose=base, sensor_to_base=mount)
    b = scene.scan(EXACT, base_pose=base @ mount, sensor_to_base=np.eye(4))
    np.testing.assert_allclose(a.points, b.points, atol=1e-9)
    np.testing.assert_allclose(a.sensor_pose, base @ mount)


def test_nodding_lidar_points_in_untilted_frame_and_union_area():
    scene = scenes.flat_floor()
    nod = SpinningLidar(noise_m=0.0, tilts_deg=(0.0, 30.0))
    assert nod.directions().shape[0] == 2 * EXACT.directions().shape[0]
    lo, hi = nod.fov["elevation_deg"]
    assert lo == pytest.approx(-40.0, abs=1e-6) and hi == pytest.approx(40.0, abs=1e-6)
    scan = scene.scan(nod)
    np.testing.assert_allclose(world(scan)[:, 2], 0.0, atol=1e-4)
    n_single = EXACT.directions().shape[0]
    tilted = scan.ray_index >= n_single
    p = world(scan)[tilted]
    nearest = p[np.argmin(np.hypot(p[:, 0], p[:, 1]))]                 # nose down: ahead, at 10 + 30 deg
    assert nearest[0] == pytest.approx(1.7 / math.tan(math.radians(40.0)), abs=1e-3)
    single = scene.scan(EXACT).seen_area_m2
    twice = scene.scan(SpinningLidar(noise_m=0.0, tilts_deg=(0.0, 0.0))).seen_area_m2
    assert twice == pytest.approx(single, rel=1e-9)                    # overlapping sweeps are not counted twice
    tilted_only = scene.scan(SpinningLidar(noise_m=0.0, tilts_deg=(30.0,))).seen_area_m2
    assert max(single, tilted_only) < scan.seen_area_m2 < single + tilted_only


def test_hit_normals_are_unit_and_face_the_sensor():
    scan = scenes.mixed().scan(SpinningLidar(tilts_deg=(0.0, 35.0)), with_seen_area=False)
    np.testing.assert_allclose(np.linalg.norm(scan.hit_normal, axis=1), 1.0, atol=1e-12)
    assert np.all(np.einsum("ij,ij->i", scan.hit_normal, ray_world(scan)) < 0)
    assert set(np.unique(scan.hit_part)) == set(range(len(scenes.mixed().parts)))  # every part seen


def test_ranges_are_respected():
    cam = DepthCamera(noise_m=0.0, min_range_m=1.2, max_range_m=1.8)
    scan = scenes.flat_floor().scan(cam, base_pose=np.eye(4), sensor_to_base=overhead(1.0))
    r = np.linalg.norm(scan.points, axis=1)
    assert r.size > 0 and r.min() >= 1.2 - 1e-6 and r.max() <= 1.8 + 1e-6
    far = scenes.flat_floor().scan(DepthCamera(), base_pose=np.eye(4), sensor_to_base=overhead(12.0))
    assert far.points.shape[0] == 0 and far.seen_area_m2 == 0.0


# --------------------------------------------------------------------------- generators

GENERATORS = {
    "flat_floor": lambda: scenes.flat_floor(),
    "ramp": lambda: scenes.ramp(15.0),
    "ramp_plane": lambda: scenes.ramp_plane(25.0),
    "stairs": lambda: scenes.stairs(),
    "rough_patch": lambda: scenes.rough_patch(0.05),
    "doorway": lambda: scenes.doorway(),
    "tunnel": lambda: scenes.tunnel(),
    "table": lambda: scenes.table(),
    "step": lambda: scenes.step(),
    "corridor": lambda: scenes.corridor(),
    "corridor_y": lambda: scenes.corridor(axis="y"),
    "wall": lambda: scenes.wall(),
    "truss": lambda: scenes.truss(),
    "cylinder": lambda: scenes.curved_body(),
    "sphere": lambda: scenes.curved_body(shape="sphere"),
    "closet": lambda: scenes.closet(),
    "mixed": lambda: scenes.mixed(),
}


def _plain(v) -> bool:
    if isinstance(v, dict):
        return all(type(k) is str and _plain(x) for k, x in v.items())
    if isinstance(v, list):
        return all(_plain(x) for x in v)
    return type(v) in (float, int, str, bool)


@pytest.mark.parametrize("name", sorted(GENERATORS))
def test_generator_parts_slopes_and_truth(name):
    scene = GENERATORS[name]()
    assert _plain(scene.truth) and json.loads(json.dumps(scene.truth)) == scene.truth
    assert scene.faces.shape[0] == scene.face_part.shape[0]
    np.testing.assert_allclose(scene.base_pose, np.eye(4))
    np.testing.assert_allclose(scene.sensor_to_base, pose_matrix((0, 0, 1.7)))
    scan = scene.scan(NOD, with_seen_area=False)
    slope = np.degrees(np.arccos(np.clip(scan.hit_normal[:, 2], -1, 1)))
    checked = 0
    for i, part in enumerate(scene.parts):
        hits = scan.hit_part == i
        if part.slope_deg is None or hits.sum() < 20:
            continue
        assert np.median(slope[hits]) == pytest.approx(part.slope_deg, abs=0.5), part.name
        checked += 1
    assert checked >= 1


def test_step_and_stairs_heights():
    scene = scenes.step(height=0.2, x=2.0)
    scan = scene.scan(NOD, with_seen_area=False)
    p = world(scan)
    np.testing.assert_allclose(p[scan.hit_part == scene.part_index("upper"), 2], 0.2, atol=1e-4)
    np.testing.assert_allclose(p[scan.hit_part == scene.part_index("riser"), 0], 2.0, atol=1e-4)
    st = scenes.stairs(step_height=0.15, step_depth=0.3, n_steps=5, start_x=1.5)
    s = st.scan(NOD, with_seen_area=False)
    q = world(s)[s.hit_part == st.part_index("treads")]
    levels = np.unique(np.round(q[:, 2] / 0.15, 3))
    np.testing.assert_allclose(levels, np.arange(1, 6), atol=1e-3)
    step_of = np.clip(np.floor((q[:, 0] - 1.5) / 0.3 + 1e-6), 0, 4)   # tread i spans [1.5 + 0.3 i, ...]
    np.testing.assert_allclose(q[:, 2], 0.15 * (step_of + 1), atol=1e-3)


def test_rough_patch_follows_its_formula():
    A, lam = 0.05, 0.4
    scene = scenes.rough_patch(A, wavelength=lam, size=3.0, center=(2.5, 0.0))
    T = look_at((1.5, 0.0, 1.5), (2.5, 0.0, 0.0))
    scan = scene.scan(DepthCamera(noise_m=0.0), base_pose=np.eye(4), sensor_to_base=T)
    p = world(scan)[scan.hit_part == scene.part_index("rough")]
    inner = np.all(np.abs(p[:, :2] - [2.5, 0.0]) < 1.5 - 0.02, axis=1)   # not the border skirts
    p = p[inner]
    assert p.shape[0] > 5000
    k = 2 * math.pi / lam
    np.testing.assert_allclose(p[:, 2], A * np.sin(k * p[:, 0]) * np.sin(k * p[:, 1]), atol=1.5e-3)
    assert np.ptp(p[:, 2]) > 1.8 * A


@pytest.mark.parametrize("axis", ["x", "y"])
def test_corridor_inner_faces_at_half_width(axis):
    scene = scenes.corridor(width=0.9, axis=axis)
    scan = scene.scan(NOD, with_seen_area=False)
    p = world(scan)
    lateral = 1 if axis == "x" else 0
    for name in ("wall_left", "wall_right"):
        part = scan.hit_part == scene.part_index(name)
        inner = part & (np.abs(scan.hit_normal[:, lateral]) > 0.99)       # not the end faces
        assert inner.sum() > 100 and inner.sum() > 0.8 * part.sum()
        hits = p[inner]
        np.testing.assert_allclose(np.abs(hits[:, lateral]), 0.45, atol=1e-4)


def test_table_top_height_and_clearance():
    scene = scenes.table(height=0.75, thickness=0.04)
    assert scene.truth["clearance"] == pytest.approx(0.71)
    low = scene.scan(EXACT, sensor_to_base=pose_matrix((0.0, 0.0, 0.4)), with_seen_area=False)
    p = world(low)
    top = low.hit_part == scene.part_index("table_top")
    under = top & (low.hit_normal[:, 2] < -0.99)
    assert under.sum() > 20
    np.testing.assert_allclose(p[under, 2], 0.71, atol=1e-4)
    high = scene.scan(NOD, with_seen_area=False)
    q = world(high)[(high.hit_part == scene.part_index("table_top")) & (high.hit_normal[:, 2] > 0.99)]
    assert q.shape[0] > 20
    np.testing.assert_allclose(q[:, 2], 0.75, atol=1e-4)


def test_cylinder_hits_lie_on_the_cylinder():
    scene = scenes.curved_body(radius=0.4, center=(2.3, 0.0), axis="y", segments=256)
    scan = scene.scan(NOD, with_seen_area=False)
    p = world(scan)[scan.hit_part == scene.part_index("body")]
    side = np.abs(p[:, 1]) < 0.7
    r = np.hypot(p[side, 0] - 2.3, p[side, 2] - 0.4)
    assert r.size > 100
    assert np.all(r <= 0.4 + 1e-4) and np.all(r >= 0.4 * math.cos(math.pi / 256) - 1e-4)


def test_mixed_is_seeded():
    a, b, c = scenes.mixed(seed=0), scenes.mixed(seed=0), scenes.mixed(seed=1)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    assert a.truth == b.truth and a.truth != c.truth
    assert a.truth["door_width"] == 1.0 and a.truth["door_height"] == 2.0
    assert a.truth["parts"] == [p.name for p in a.parts]


def test_scene_pickles_and_rescans_identically():
    scene = scenes.doorway()
    first = scene.scan(seed=2)
    again = pickle.loads(pickle.dumps(scene)).scan(seed=2)
    np.testing.assert_array_equal(first.points, again.points)


def test_scan_speed_and_128_ring_lidar():
    scene = scenes.mixed()
    scene.scan()                                                       # builds the ray-casting scene
    cam_pose = look_at((0.0, 0.0, 1.2), (2.3, 0.0, 0.5))
    for sensor, kw in ((SpinningLidar(), {}), (DepthCamera(), {"sensor_to_base": cam_pose})):
        best = math.inf
        for _ in range(2):
            t0 = time.perf_counter()
            scene.scan(sensor, **kw)
            best = min(best, time.perf_counter() - t0)
        assert best < 0.5, type(sensor).__name__
    big = SpinningLidar(rings=128, fov_up_deg=15, fov_down_deg=-25, azimuth_step_deg=0.2)
    scan = scene.scan(big, with_seen_area=False)
    assert big.directions().shape[0] == 128 * 1800
    assert scan.points.shape[0] > 100_000
    el = np.degrees(np.arcsin(scan.points[:, 2] / np.linalg.norm(scan.points, axis=1)))
    assert el.min() >= -25 - 0.5 and el.max() <= 15 + 0.5


# --------------------------------------------------------------------------- bad input

@pytest.mark.parametrize("make", [
    lambda: SpinningLidar(rings=0),
    lambda: SpinningLidar(fov_up_deg=-20.0),
    lambda: SpinningLidar(azimuth_step_deg=0.0),
    lambda: SpinningLidar(tilts_deg=()),
    lambda: SpinningLidar(min_range_m=5.0, max_range_m=1.0),
    lambda: DepthCamera(width=-1),
    lambda: DepthCamera(hfov_deg=180.0),
    lambda: DepthCamera(noise_m=-0.1),
    lambda: scenes.doorway(width=-1.0),
    lambda: scenes.doorway(width=9.0),
    lambda: scenes.corridor(width=0.0),
    lambda: scenes.corridor(axis="z"),
    lambda: scenes.ramp(90.0),
    lambda: scenes.stairs(n_steps=0),
    lambda: scenes.tunnel(clearance=-0.5),
    lambda: scenes.table(height=0.03, thickness=0.04),
    lambda: scenes.step(height=0.0),
    lambda: scenes.flat_floor(size=float("nan")),
    lambda: scenes.wall(x=12.0),
    lambda: scenes.curved_body(shape="cube"),
    lambda: scenes.rough_patch(-0.01),
    lambda: scenes.flat_floor().scan(base_pose=np.eye(3)),
    lambda: scenes.flat_floor().scan(sensor_to_base=np.diag([2.0, 1.0, 1.0, 1.0])),
    lambda: scenes.flat_floor().scan(sensor="lidar"),
    lambda: scenes.flat_floor().scan(seed=-1),
    lambda: look_at((1.0, 1.0, 1.0), (1.0, 1.0, 1.0)),
])
def test_bad_input_raises(make):
    with pytest.raises(InvalidInputError):
        make()
