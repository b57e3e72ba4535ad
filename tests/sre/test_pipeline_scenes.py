"""sre.analyze on ray-cast scenes whose truth is known (SPEC §0-7)."""

import numpy as np
import open3d as o3d
import pytest

import sre
from sre import scenes
from sre.plane import FREE, OCCUPIED, UNKNOWN
from sre.report import weighted_median

import os
HEAD = scenes.pose_matrix((0.0, 0.0, 1.7))
NODDING = scenes.SpinningLidar(noise_m=0.01, tilts_deg=(0.0, 15.0, 30.0, 45.0))


def _analyze(scan, **kw):
    kw.setdefault("grid", False)
    if os.environ.get("SRE_TEST_PARAMS"):
        kw["params"] = {**eval(os.environ["SRE_TEST_PARAMS"]), **kw.get("params", {})}
    return sre.analyze(scan.points, pose=scan.base_pose, sensor_to_base=scan.sensor_to_base,
                       sensor_fov=scan.sensor.directions(), **kw)


def _camera_on(scene, angle_deg=0.0, seed=0):
    # A depth camera 1.5 m up, looking at the surface 1.2 m ahead: the whole frame lands on it, densely.
    target_z = 1.2 * np.tan(np.radians(angle_deg))
    mount = scenes.look_at([0.0, 0.0, 1.5], [1.2, 0.0, target_z])
    return scene.scan(scenes.DepthCamera(noise_m=0.003), sensor_to_base=mount, seed=seed)


def _median_slope(a, mask=None):
    mask = np.ones(len(a.face_area_m2), bool) if mask is None else mask
    return weighted_median(a.face_slope_deg[mask], a.face_area_m2[mask])


@pytest.mark.parametrize("angle_deg", [0.0, 10.0, 20.0, 30.0, 45.0])
def test_camera_mesh_area_and_median_slope_match_the_plane(angle_deg):
    scan = _camera_on(scenes.ramp_plane(angle_deg), angle_deg)
    a = _analyze(scan)
    assert a.report["mesh"]["area_m2"] == pytest.approx(scan.seen_area_m2, rel=0.03)
    assert _median_slope(a) == pytest.approx(angle_deg, abs=1.0)


def test_voxelised_noise_free_floor_works_in_the_pipeline():
    scan = scenes.flat_floor().scan(scenes.DepthCamera(noise_m=0.0), sensor_to_base=scenes.look_at([0, 0, 1.5], [1.2, 0, 0]))
    a = _analyze(scan, params={"voxel_mode": "round"})
    assert a.report["mesh"]["area_m2"] == pytest.approx(scan.seen_area_m2, rel=0.03)
    assert a.report["slope"]["deg"]["max"] < 1.0


@pytest.mark.parametrize("angle_deg", [0.0, 10.0, 20.0, 30.0])
def test_lidar_median_slope_within_2_degrees(angle_deg):
    lidar = scenes.SpinningLidar(noise_m=0.01, tilts_deg=(15.0, 30.0, 45.0))
    scan = scenes.ramp_plane(angle_deg).scan(lidar, sensor_to_base=HEAD, with_seen_area=False)
    a = _analyze(scan)
    assert _median_slope(a) == pytest.approx(angle_deg, abs=2.0)


def _raycaster(scene):
    rc = o3d.t.geometry.RaycastingScene()
    rc.add_triangles(o3d.core.Tensor(scene.vertices.astype(np.float32)), o3d.core.Tensor(scene.faces.astype(np.uint32)))
    return rc


def _closest_part_and_distance(scene, points):
    r = _raycaster(scene).compute_closest_points(o3d.core.Tensor(points.astype(np.float32)))
    part = scene.face_part[r["primitive_ids"].numpy().astype(np.int64)]
    return part, np.linalg.norm(r["points"].numpy() - points, axis=1)


def _box(lo, hi):
    m = o3d.geometry.TriangleMesh.create_box(*(np.subtract(hi, lo)))
    m.translate(lo)
    return np.asarray(m.vertices), np.asarray(m.triangles)


@pytest.mark.parametrize("gap", [0.25, 0.5, 1.5])
def test_box_in_front_of_a_wall_is_never_bridged(gap):
    # Two separate objects, no floor joining them: a board 5 cm thick, then a wall `gap` metres behind it.
    bv, bf = _box((2.0, -0.5, 0.0), (2.05, 0.5, 1.5))
    wv, wf = _box((2.05 + gap, -4.0, -1.0), (2.15 + gap, 4.0, 3.0))
    scene = scenes.Scene(name="box_wall", vertices=np.vstack([bv, wv]), faces=np.vstack([bf, wf + len(bv)]),
                         face_part=np.repeat([0, 1], [len(bf), len(wf)]),
                         parts=(scenes.Part("box", "obstacle", 90.0), scenes.Part("wall", "wall", 90.0)), truth={})
    a = _analyze(scene.scan(scenes.DepthCamera(width=320, height=240, noise_m=0.003),
                            sensor_to_base=scenes.look_at([0, 0, 1.0], [2.5, 0, 1.0])))
    part, _ = _closest_part_and_distance(scene, a.mesh.vertices)
    fp = part[a.mesh.faces]
    assert (fp == 0).all(axis=1).sum() > 1000 and (fp == 1).all(axis=1).sum() > 1000
    assert np.sum(fp.min(axis=1) != fp.max(axis=1)) == 0


@pytest.mark.parametrize("make", [lambda: scenes.truss(), lambda: scenes.closet(), lambda: scenes.doorway(),
                                  lambda: scenes.curved_body(), lambda: scenes.table()])
def test_no_face_spans_empty_space_between_parts(make):
    # A face joining two parts across empty space has its centroid far from every true surface.
    scene = make()
    a = _analyze(scene.scan(NODDING, sensor_to_base=HEAD, with_seen_area=False))
    part, _ = _closest_part_and_distance(scene, a.mesh.vertices)
    fp = part[a.mesh.faces]
    _, d = _closest_part_and_distance(scene, a.face_centroid)
    bridging = (fp.min(axis=1) != fp.max(axis=1)) & (d > 0.05)
    # Where parts meet (a leg under a table top, a jamb on the floor) faces may cut a corner within α.
    assert a.face_area_m2[bridging].sum() < 1e-3 * a.face_area_m2.sum()
    assert np.quantile(d, 0.99) < 0.03


def test_walls_read_about_90_degrees():
    scene = scenes.wall(x=2.0, height=3.0)
    scan = scene.scan(scenes.DepthCamera(noise_m=0.003), sensor_to_base=scenes.look_at([0, 0, 1.5], [2.0, 0, 1.0]))
    a = _analyze(scan)
    on_wall = a.face_centroid[:, 2] > 0.3
    assert _median_slope(a, on_wall) == pytest.approx(90.0, abs=1.0)


def test_overhang_underside_reads_above_90_degrees():
    scene = scenes.tunnel(clearance=0.8)
    low_mount = scenes.look_at([0, 0, 0.35], [2.5, 0, 0.8])
    scan = scene.scan(scenes.DepthCamera(noise_m=0.003), sensor_to_base=low_mount)
    a = _analyze(scan)
    ceiling = np.abs(a.face_centroid[:, 2] - 0.8) < 0.03
    assert ceiling.sum() > 100
    assert _median_slope(a, ceiling) == pytest.approx(180.0, abs=2.0)


def test_flat_floor_roughness_is_low_and_grows_with_bump_amplitude():
    floor = _analyze(_camera_on(scenes.flat_floor()))
    assert floor.report["roughness"]["mean"] < 0.02
    means = []
    for amplitude in (0.01, 0.03, 0.06):
        scene = scenes.rough_patch(amplitude, center=(1.2, 0.0), size=3.0)
        a = _analyze(_camera_on(scene))
        c = a.face_centroid[a.centroid_mesh.faces].mean(axis=1)
        on_patch = (np.abs(c[:, 0] - 1.2) < 1.0) & (np.abs(c[:, 1]) < 1.0)
        means.append(a.face_roughness[on_patch].mean())
    assert means[0] < means[1] < means[2]
    assert means[0] > floor.report["roughness"]["mean"]


def test_doorway_1m_walk_feasible_centred_in_the_door():
    a = _analyze(scenes.doorway(width=1.0, height=2.0).scan(NODDING, sensor_to_base=HEAD, with_seen_area=False))
    walk = a.mode("walk")
    assert walk.feasible and a.recommended_mode == "walk"
    assert abs(walk.best.y) <= a.params.plane_cell / 2 + 1e-9
    for c in walk.candidates:  # every candidate inside the door's opening
        assert abs(c.y) + c.b <= 0.5 + 1e-9 and c.z + c.c <= 2.0 + a.params.plane_cell


def test_doorway_half_metre_no_mode_feasible():
    a = _analyze(scenes.doorway(width=0.5, height=2.0).scan(NODDING, sensor_to_base=HEAD, with_seen_area=False))
    assert [m.feasible for m in a.modes] == [False, False]
    assert a.recommended_mode is None


def test_tunnel_walk_infeasible_crawl_feasible():
    a = _analyze(scenes.tunnel(clearance=0.8).scan(NODDING, sensor_to_base=HEAD, with_seen_area=False))
    assert not a.mode("walk").feasible
    crawl = a.mode("crawl")
    assert crawl.feasible and a.recommended_mode == "crawl"
    assert all(c.z + c.c <= 0.8 + 1e-9 for c in crawl.candidates)


def test_no_placement_floats_or_stands_on_a_wall_top():
    # A 1 m wall across the whole path: its top is 1 m above the robot's ground, out of reach.
    a = _analyze(scenes.wall(x=2.1, height=1.0).scan(NODDING, sensor_to_base=HEAD, with_seen_area=False))
    assert [m.feasible for m in a.modes] == [False, False]
    # On open floor, every candidate stands on the floor: ground gap within the limit, support beneath.
    a = _analyze(scenes.flat_floor().scan(NODDING, sensor_to_base=HEAD, with_seen_area=False))
    for mode in a.modes:
        assert mode.candidates
        for c in mode.candidates:
            s = sre.score_ellipse((c.y, c.z), (c.b, c.c), a.plane.bounds, a.plane.projected, a.params.safety_margin)
            assert 0 <= s.G <= a.params.max_ground_gap + 1e-9
            assert abs(s.z_ground) < 0.05  # the floor, not something else


def test_cells_hidden_behind_a_nearer_obstacle_are_unknown():
    scene = scenes.closet(size=(0.3, 0.8, 2.5), center=(1.2, 0.0))
    scan = scene.scan(NODDING, sensor_to_base=HEAD, with_seen_area=False)
    a = _analyze(scan)
    plane = a.plane
    # Truth: cast from the sensor to each cell centre on the box's front face.
    m, n = np.meshgrid(np.arange(plane.rows), np.arange(plane.cols), indexing="ij")
    centres_h = np.stack([np.full(m.size, plane.box_x[0]), plane.cell_y[n.ravel()], plane.cell_z[m.ravel()]], 1)
    centres_w = centres_h @ a.heading[:3, :3].T + a.heading[:3, 3]
    rc = _raycaster(scene)
    d = centres_w - a.sensor_origin
    dist = np.linalg.norm(d, axis=1)
    rays = np.hstack([np.repeat(a.sensor_origin[None], len(d), 0), d / dist[:, None]]).astype(np.float32)
    t_hit = rc.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    hidden = (t_hit < dist - 0.3).reshape(plane.rows, plane.cols)
    state = plane.state
    assert hidden.sum() > 50
    # No hidden cell is called free (occupied ones are fine: the closet's own points may project there).
    assert not np.any(hidden & (state == FREE))
    assert np.all(state[hidden] != FREE)
    assert (hidden & (state == UNKNOWN)).sum() >= 0.9 * (hidden & (state != OCCUPIED)).sum()


@pytest.mark.parametrize("make", [lambda: scenes.ramp_plane(20.0), lambda: scenes.stairs()])
def test_tilted_head_gives_the_same_slopes(make):
    scene = make()
    lidar = scenes.SpinningLidar(noise_m=0.01, tilts_deg=(15.0, 30.0, 45.0))
    level = _analyze(scene.scan(lidar, sensor_to_base=HEAD, with_seen_area=False))
    pitched_mount = scenes.pose_matrix((0.0, 0.0, 1.7), (0.0, np.radians(30.0), 0.0))
    pitched_lidar = scenes.SpinningLidar(noise_m=0.01, tilts_deg=(-15.0, 0.0, 15.0))  # same rays in the world
    pitched = _analyze(scene.scan(pitched_lidar, sensor_to_base=pitched_mount, with_seen_area=False))
    assert _median_slope(pitched) == pytest.approx(_median_slope(level), abs=1.0)
    for lo, hi in ((0, 10), (10, 30), (30, 180)):
        share = lambda a: a.face_area_m2[(a.face_slope_deg >= lo) & (a.face_slope_deg < hi)].sum() / a.face_area_m2.sum()
        assert share(pitched) == pytest.approx(share(level), abs=0.03)


def test_imu_roll_and_pitch_are_honoured():
    # The base stands pitched by 10° (IMU attitude); the sensor is rigidly mounted on it.
    scene = scenes.ramp_plane(0.0)
    base = scenes.pose_matrix((0.0, 0.0, 0.0), (0.05, np.radians(10.0), 0.0))
    scan = scene.scan(scenes.DepthCamera(noise_m=0.003), base_pose=base,
                      sensor_to_base=np.linalg.inv(base) @ scenes.look_at([0, 0, 1.5], [1.2, 0, 0]))
    a = _analyze(scan)
    assert _median_slope(a) == pytest.approx(0.0, abs=1.0)
    wrong = sre.analyze(scan.points, sensor_to_base=scan.sensor_to_base, grid=False)  # IMU attitude ignored
    assert _median_slope(wrong) > 8.0


def test_report_keys_and_json():
    import json

    a = _analyze(scenes.mixed().scan(NODDING, sensor_to_base=HEAD, with_seen_area=False))
    r = json.loads(json.dumps(a.report, allow_nan=False))
    assert set(r) == {"points", "mesh", "centroid_mesh", "slope", "roughness", "roughness_paper", "virtual_plane",
                      "modes", "recommended_mode", "sensor", "timings_ms"}
    assert set(r["points"]) == {"raw", "finite", "in_range", "filtered", "removed_fraction", "voxel_distance"}
    assert set(r["slope"]["area_fraction"]) == {"lt10", "10to30", "gt30"}
    assert sum(r["slope"]["area_fraction"].values()) == pytest.approx(1.0)
    vp = r["virtual_plane"]
    assert vp["free_cells"] + vp["unknown_cells"] == vp["empty_cells"]
    assert vp["occupied_cells"] + vp["empty_cells"] == vp["rows"] * vp["cols"]
    assert [m["name"] for m in r["modes"]] == ["walk", "crawl"]
    assert {"transform", "voxel", "mesh", "slope", "roughness", "plane", "ellipse", "total"} <= set(r["timings_ms"])


def test_box_points_lie_in_the_box_and_project_onto_the_front_face():
    a = _analyze(scenes.doorway().scan(NODDING, sensor_to_base=HEAD, with_seen_area=False))
    p, plane = a.box_points, a.plane
    assert len(p) == len(a.projected_points) > 100
    assert np.all((p[:, 0] >= plane.box_x[0]) & (p[:, 0] <= plane.box_x[1]))
    np.testing.assert_array_equal(p[:, 1:], a.projected_points)
    # The wall's face (x = 2.25 in the world) is inside the box, in the heading frame too (identity base pose).
    assert np.median(p[:, 0]) == pytest.approx(2.25, abs=0.05)
