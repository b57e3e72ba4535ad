"""The range-adaptive mesh (SPEC §2, ``sre.mesh``) on ray-cast vehicle lidars with their truth.

Each sensor is a named preset of :mod:`sre.sensors`, ray-cast by ``scenes.SpinningLidar.from_sensor``
(its ring elevations, azimuth step and range noise) over a 120° sector ahead, at its mounting height:
the HDL-64E at 1.73 m (KITTI's car), the VLP-16 at 1.7 m (the paper's humanoid head; a car roof
too), the OS1-128 at 1.8 m (a vehicle roof). The truths: the ground cells that hold returns; the
true range along every edge of a face (a depth jump is a step of more than 0.5 m between two rays
1e-4 rad apart) and the distance of the face from the true surfaces (a face spans a depth jump
when an edge crosses one and part of the face lies more than 0.1 m from every surface: a face
lying on the floor where a wall's corner cuts the view is no bridge); the ramp's angle.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

import sre
from sre import scenes
from sre.layers import cell_to_world, world_to_cell

SENSORS = [("hdl64", 1.73), ("vlp16", 1.7), ("os1_128", 1.8)]
GRID = {"size": [62.0, 62.0], "resolution": 0.1, "yaw_bins": 4}
SECTOR = {"azimuth_min_deg": -60.0, "azimuth_max_deg": 60.0}
JUMP_M = 0.5             # a depth jump: the true hit moves this far between two nearby rays
JUMP_STEP_RAD = 1e-4     # ... that are this far apart
OFF_SURFACE_M = 0.1      # a bridging face passes this far from every true surface


def _lidar(name, **kw):
    return scenes.SpinningLidar.from_sensor(name, **SECTOR, **kw)


def _analyse(scan, name, **kw):
    return sre.analyze(scan.points, pose=scan.base_pose, sensor_to_base=scan.sensor_to_base, sensor=name, grid=GRID,
                       **kw)


def _quad_floor(size):
    h = size / 2
    return np.array([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]], float), np.array([[0, 1, 2], [0, 2, 3]])


def _box(lo, hi):
    m = o3d.geometry.TriangleMesh.create_box(*np.subtract(hi, lo))
    m.translate(lo)
    return np.asarray(m.vertices), np.asarray(m.triangles)


def _compose(*pieces):
    """A Scene from (Part, vertices, faces) pieces."""
    verts, faces, fpart, n = [], [], [], 0
    for k, (_, v, f) in enumerate(pieces):
        verts.append(v)
        faces.append(f + n)
        fpart.append(np.full(len(f), k))
        n += len(v)
    return scenes.Scene(name="composed", vertices=np.vstack(verts), faces=np.vstack(faces),
                        face_part=np.concatenate(fpart), parts=tuple(p for p, _, _ in pieces), truth={})


def _ground_cells_with_returns(a, scan, max_range=30.0):
    w = scan.world_points()
    near = np.hypot(w[:, 0], w[:, 1]) <= max_range
    ij = np.unique(world_to_cell(a.grid, w[near, :2]), axis=0)
    return ij[ij[:, 0] >= 0]


@pytest.mark.parametrize("name,height", SENSORS)
def test_flat_ground_is_known_and_level_out_to_30_m(name, height):
    scan = scenes.flat_floor(size=100.0).scan(_lidar(name), sensor_to_base=scenes.pose_matrix((0, 0, height)),
                                               with_seen_area=False, seed=1)
    a = _analyse(scan, name)
    ij = _ground_cells_with_returns(a, scan)
    assert len(ij) > 1500
    known = a.layers["known"][ij[:, 0], ij[:, 1]] == 1
    level = known & (a.layers["slope_deg"][ij[:, 0], ij[:, 1]] < 2.0)
    assert level.mean() >= 0.95, (known.mean(), level.mean())
    # The far rings are joined too: cells beyond 15 m (metres between rings) are as known as near ones.
    far = np.hypot(*(cell_to_world(a.grid, ij).T)) > 15.0
    assert far.sum() > 300 and known[far].mean() >= 0.95
    # The paper's single alpha (0.2 m) joins none of a level lidar's ground rings that far out.
    paper = _analyse(scan, name, params={"mesh_rule": "alpha"})
    assert (paper.layers["known"][ij[far, 0], ij[far, 1]] == 1).mean() < 0.05


def _jump_on_edges(scene, origin, p, q):
    """(E,) True where the true surface jumps by more than JUMP_M along the view-sphere arc from p to q."""
    up = (p - origin) / np.linalg.norm(p - origin, axis=1, keepdims=True)
    uq = (q - origin) / np.linalg.norm(q - origin, axis=1, keepdims=True)
    angle = np.arccos(np.clip(np.einsum("ij,ij->i", up, uq), -1.0, 1.0))
    m = np.ceil(angle / JUMP_STEP_RAD).astype(np.int64) + 1
    edge = np.repeat(np.arange(len(p)), m)
    start = np.cumsum(m) - m
    s = (np.arange(m.sum()) - np.repeat(start, m)) / np.repeat(np.maximum(m - 1, 1), m)
    d = up[edge] * (1.0 - s[:, None]) + uq[edge] * s[:, None]        # chord interpolation: steps <= JUMP_STEP_RAD
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t, _ = scene._cast(origin, d)
    hit = origin + d * np.where(np.isfinite(t), t, 1e6)[:, None]
    step = np.linalg.norm(np.diff(hit, axis=0), axis=1)
    same = edge[1:] == edge[:-1]
    jump = np.zeros(len(p), dtype=bool)
    np.logical_or.at(jump, edge[1:][same], step[same] > JUMP_M)
    return jump


def _bridging(scene, a, faces):
    """Which of the mesh faces (rows) span a true depth jump through free space (module docstring)."""
    tri = a.mesh.vertices[a.mesh.faces[faces]]
    jump = np.zeros(len(faces), dtype=bool)
    for i, j in ((0, 1), (0, 2), (1, 2)):
        jump |= _jump_on_edges(scene, a.sensor_origin, tri[:, i], tri[:, j])
    rows = np.flatnonzero(jump)
    if rows.size == 0:
        return jump
    bary = np.array([[1, 1, 1], [1, 1, 0], [1, 0, 1], [0, 1, 1], [4, 1, 1], [1, 4, 1], [1, 1, 4]], float)
    bary /= bary.sum(axis=1, keepdims=True)
    pts = np.einsum("kb,fbd->fkd", bary, tri[rows]).reshape(-1, 3)
    rc = o3d.t.geometry.RaycastingScene()
    rc.add_triangles(o3d.core.Tensor(scene.vertices.astype(np.float32)), o3d.core.Tensor(scene.faces.astype(np.uint32)))
    closest = rc.compute_closest_points(o3d.core.Tensor(pts.astype(np.float32)))["points"].numpy()
    d = np.linalg.norm(closest - pts, axis=1).reshape(len(rows), -1)
    jump[rows] = d.max(axis=1) > OFF_SURFACE_M
    return jump


@pytest.mark.parametrize("name,height", SENSORS)
def test_no_support_face_spans_the_depth_jump_at_a_car_or_a_wall(name, height):
    floor_v, floor_f = _quad_floor(100.0)
    car_v, car_f = _box((7.0, -3.0, 0.0), (11.5, -1.2, 1.5))          # 4.5 x 1.8 x 1.5 m, on the ground
    wall_v, wall_f = _box((16.0, -2.0, 0.0), (16.3, 6.0, 3.0))         # 8 m wide, 3 m high
    scene = _compose((scenes.Part("floor", "ground", 0.0), floor_v, floor_f),
                     (scenes.Part("car", "obstacle", 90.0), car_v, car_f),
                     (scenes.Part("wall", "wall", 90.0), wall_v, wall_f))
    scan = scene.scan(_lidar(name), sensor_to_base=scenes.pose_matrix((0, 0, height)), with_seen_area=False, seed=2)

    def near_objects(a):
        tri = a.mesh.vertices[a.mesh.faces]
        lo, hi = tri.min(axis=1), tri.max(axis=1)
        near = np.zeros(len(tri), dtype=bool)
        for blo, bhi in (((7.0, -3.0), (11.5, -1.2)), ((16.0, -2.0), (16.3, 6.0))):
            near |= (hi[:, 0] > blo[0] - 1.5) & (lo[:, 0] < bhi[0] + 1.5) & (hi[:, 1] > blo[1] - 1.5) \
                & (lo[:, 1] < bhi[1] + 1.5)
        return near

    a = _analyse(scan, name)
    support = np.flatnonzero(near_objects(a) & (a.face_slope_deg < 90.0))   # the only places a jump can be
    assert support.size > 200
    bridges = _bridging(scene, a, support)
    assert bridges.sum() == 0, a.mesh.vertices[a.mesh.faces[support[bridges]]][:3]
    # The check can fail: the same scan meshed with a 3 m alpha joins the car and the wall to the ground.
    wide = _analyse(scan, name, params={"mesh_rule": "alpha", "alpha": 3.0, "max_incidence_deg": 90.0,
                                        "max_face_area": 100.0})
    support = np.flatnonzero(near_objects(wide) & (wide.face_slope_deg < 90.0))
    assert _bridging(scene, wide, support).sum() > 10


@pytest.mark.parametrize("name,height", SENSORS)
def test_a_15_degree_ramp_reads_15_degrees(name, height):
    scene = scenes.ramp(15.0, start_x=5.0, length=8.0, width=6.0, floor_size=100.0)
    scan = scene.scan(_lidar(name), sensor_to_base=scenes.pose_matrix((0, 0, height)), with_seen_area=False, seed=3)
    a = _analyse(scan, name)
    t = scene.truth
    on_ramp = scan.hit_part == scene.part_index("ramp")
    w = scan.world_points()[on_ramp]
    ij = np.unique(world_to_cell(a.grid, w[:, :2]), axis=0)
    ij = ij[ij[:, 0] >= 0]
    x, y = cell_to_world(a.grid, ij).T
    inner = (x > t["start_x"] + 0.5) & (x < t["start_x"] + t["length"] - 0.5) & (np.abs(y) < t["width"] / 2 - 0.5)
    ij = ij[inner]
    assert len(ij) > 300
    slope = a.layers["slope_deg"][ij[:, 0], ij[:, 1]]
    assert np.mean(np.abs(slope - 15.0) <= 1.0) >= 0.95, np.nanpercentile(slope, [5, 50, 95])
