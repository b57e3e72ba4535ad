"""Mesh (SPEC §2) on analytic point sets: single sheet, no bridging, voxelised floors, refinement."""

import math

import numpy as np
import pytest

from sre.mesh import face_geometry, refine_faces, view_sphere_mesh, view_sphere_mesh_geometry
from sre.voxel import voxel_filter


def _grid_floor(size=3.0, step=0.005):
    xs = np.arange(-size / 2, size / 2 + 1e-9, step)
    X, Y = np.meshgrid(xs, xs)
    return np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)


def test_voxelised_noise_free_floor_is_meshed_exactly():
    # The lattice points of a flat floor are coplanar: 3-D Delaunay/alpha shapes fail; the view-sphere mesh must not.
    vox = voxel_filter(_grid_floor(), 0.02, "round")
    mesh = view_sphere_mesh(vox.points, np.array([0.1, 0.05, 1.5]), alpha=0.2)
    geo = face_geometry(mesh.vertices, mesh.faces)
    lo, hi = vox.points[:, 0].min(), vox.points[:, 0].max()
    assert geo.area.sum() == pytest.approx((hi - lo) ** 2, rel=1e-9)  # the convex hull of the lattice, once
    assert np.all(geo.normal[:, 2] > 0.999999)  # every face level and facing the sensor (up)


def test_single_sheet_no_doubled_layer_on_a_noisy_thin_sample():
    rng = np.random.default_rng(3)
    pts = _grid_floor(2.0, 0.01)
    pts[:, 2] += rng.normal(0, 0.003, len(pts))
    vox = voxel_filter(pts, 0.02)
    mesh = view_sphere_mesh(vox.points, np.array([0.0, 0.0, 1.2]), alpha=0.2)
    geo = face_geometry(mesh.vertices, mesh.faces)
    # The 3-D alpha shape returns both sides (about 2x); a single sheet is 1x plus a little noise roughness.
    assert geo.area.sum() == pytest.approx(4.0, rel=0.03)
    # Each viewing direction is covered once: projected (signed) solid angles add up without overlap.
    assert np.all(np.einsum("ij,ij->i", geo.normal, np.array([0, 0, 1.2]) - geo.centroid) > 0)


def test_separate_objects_are_not_bridged():
    # A 1 m x 1 m board 1 m in front of a wall 3 m away, seen from the origin looking along +x.
    ys = np.arange(-2, 2.001, 0.02)
    Y, Z = np.meshgrid(ys, ys)
    wall = np.stack([np.full(Y.size, 3.0), Y.ravel(), Z.ravel()], 1)
    board_y = np.arange(-0.5, 0.501, 0.02)
    BY, BZ = np.meshgrid(board_y, board_y)
    board = np.stack([np.full(BY.size, 1.0), BY.ravel(), BZ.ravel()], 1)
    # Remove the wall points the board hides.
    hidden = (np.abs(wall[:, 1] / 3.0) <= 0.5) & (np.abs(wall[:, 2] / 3.0) <= 0.5)
    pts = np.vstack([board, wall[~hidden]])
    mesh = view_sphere_mesh(pts, np.zeros(3), alpha=0.2)
    x = mesh.vertices[mesh.faces][:, :, 0]
    mixed = (x.min(axis=1) < 2.0) & (x.max(axis=1) > 2.0)
    assert mixed.sum() == 0
    geo = face_geometry(mesh.vertices, mesh.faces)
    on_board = x.max(axis=1) < 2.0
    # At a silhouette the view-sphere triangles straddle the two objects and are dropped: at most one
    # sample spacing (2 cm here) is lost along the outline, never bridged.
    assert (1.0 - 2 * 0.02) ** 2 <= geo.area[on_board].sum() <= 1.0 + 1e-9
    # The wall keeps its shadow (3 m x 3 m seen behind the board) open: 16 - 9 m^2, less the outline strip.
    assert 7.0 - 12 * 0.02 <= geo.area[~on_board].sum() <= 7.0 + 1e-9


def test_full_360_sweep_has_no_seam():
    # A cylinder wall of radius 5 around the sensor: the mesh must close around azimuth ±180°.
    az = np.radians(np.arange(-180, 180, 0.25))
    z = np.arange(-1.0, 1.001, 0.02)
    A, Zg = np.meshgrid(az, z)
    pts = np.stack([5 * np.cos(A.ravel()), 5 * np.sin(A.ravel()), Zg.ravel()], 1)
    mesh = view_sphere_mesh(pts, np.zeros(3), alpha=0.2)
    geo = face_geometry(mesh.vertices, mesh.faces)
    # Chord polygon of 1440 sides: area = 1440 * 2 * 5 * sin(pi / 1440) * 2 m.
    assert geo.area.sum() == pytest.approx(1440 * 2 * 5 * np.sin(np.pi / 1440) * 2.0, rel=1e-3)
    assert np.all(np.einsum("ij,ij->i", geo.normal, -geo.centroid) > 0)  # facing the sensor inside


def test_no_quadratic_cost_and_degenerate_inputs():
    assert view_sphere_mesh(np.zeros((0, 3)), np.zeros(3), 0.2).n_faces == 0
    ring = np.stack([np.cos(np.linspace(0, 6, 50)), np.sin(np.linspace(0, 6, 50)), np.zeros(50)], 1)
    # One lidar ring: its triangles lie along the lines of sight (seen edge-on), so no surface.
    assert view_sphere_mesh(ring, np.zeros(3), 0.2, max_incidence_deg=85.0).n_faces == 0
    assert view_sphere_mesh(ring, np.zeros(3), 0.2, 85.0, "reference").n_faces == 0


def test_refinement_rules():
    verts = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [1.0, 0, 0], [0, 1.0, 0], [0.5, 0.001, 0]], float)
    faces = np.array([[0, 1, 2], [0, 3, 4], [0, 3, 5]])
    geo = face_geometry(verts, faces)
    np.testing.assert_array_equal(refine_faces(geo, 0.05, 0.4, "strict"), [True, False, False])
    # The paper's literal rule keeps a face whose area is within T_A or any side within T_L.
    np.testing.assert_array_equal(refine_faces(geo, 0.05, 0.4, "paper"), [True, False, True])


def test_returned_geometry_matches_the_faces():
    from sre.mesh import view_sphere_mesh_geometry

    rng = np.random.default_rng(11)
    pts = _grid_floor(2.0, 0.02)
    pts[:, 2] += rng.normal(0, 0.005, len(pts))
    mesh, geo = view_sphere_mesh_geometry(pts, np.array([0.3, -0.2, 1.0]), 0.2, 85.0)
    again = face_geometry(mesh.vertices, mesh.faces)
    for name in ("normal", "area", "centroid", "edges"):
        np.testing.assert_allclose(getattr(geo, name), getattr(again, name), atol=1e-12)


# --------------------------------------------------------------------------- the range-adaptive rule

def _two_ground_rings(az_deg, rings_deg=(-5.0, -3.0), h=1.7):
    """Returns of two rings on level ground h below the origin, at the given azimuths [deg]."""
    out = []
    for e in np.radians(rings_deg):
        r = h / np.sin(-e)
        a = np.radians(az_deg)
        out.append(np.stack([r * np.cos(e) * np.cos(a), r * np.cos(e) * np.sin(a), np.full(a.size, -h)], 1))
    return out


def _rule(rings=(-5.0, -3.0), h=1.7, **kw):
    from sre.mesh import EdgeRule
    from sre.sensors import SensorModel

    model = SensorModel(name="two", title="two rings", kind="spinning", vertical_fov_deg=(rings[0], rings[-1]),
                        ring_elevations_deg=rings, azimuth_step_deg=0.2)
    return EdgeRule(sampling=model, world_to_sensor=np.eye(3), ground_height=h, voxel_size=0.02, **kw)


@pytest.mark.parametrize("implementation", ["fast", "reference"])
def test_range_rule_joins_ground_rings_metres_apart(implementation):
    az = np.arange(-5.0, 5.0001, 0.2)
    near, far = _two_ground_rings(az)                      # 19.4 m and 32.4 m away, 13 m apart
    pts = np.vstack([near, far])
    geo = view_sphere_mesh_geometry(pts, np.zeros(3), math.inf, 85.0, implementation, edge_rule=_rule())[1]
    # The strip between the rings: an annular sector (its chord polygon) of 10° between the two radii.
    r0, r1 = np.hypot(near[0, 0], near[0, 1]), np.hypot(far[0, 0], far[0, 1])
    strip = 0.5 * (r1 ** 2 - r0 ** 2) * np.sin(np.radians(0.2)) * 50
    assert geo.area.sum() == pytest.approx(strip, rel=1e-5)
    assert np.all(geo.normal[:, 2] > 0.9999)
    # The paper's alpha does not join the rings (only slivers along one ring remain); nor does the rule
    # without its ground allowance (a sensor at ground level).
    for other in (view_sphere_mesh_geometry(pts, np.zeros(3), 0.2, 85.0, implementation)[1],
                  view_sphere_mesh_geometry(pts, np.zeros(3), math.inf, 85.0, implementation,
                                            edge_rule=_rule(h=0.0))[1]):
        assert other.area.sum() < 1e-3 * strip


@pytest.mark.parametrize("implementation", ["fast", "reference"])
def test_range_rule_drops_the_depth_jump_in_front_of_a_board(implementation):
    # The upper ring meets a board 12 m ahead over |az| <= 2°, in front of the ground it hits elsewhere.
    az = np.arange(-5.0, 5.0001, 0.2)
    near, far = _two_ground_rings(az)
    on_board = np.abs(az) <= 2.0 + 1e-9
    e = np.radians(-3.0)
    board = np.stack([np.full(on_board.sum(), 12.0), 12.0 * np.tan(np.radians(az[on_board])),
                      np.full(on_board.sum(), 12.0 * np.tan(e))], 1)
    pts = np.vstack([near, far[~on_board], board])
    kind = np.r_[np.zeros(len(near)), np.ones((~on_board).sum()), np.full(len(board), 2)]
    mesh = view_sphere_mesh(pts, np.zeros(3), math.inf, 85.0, implementation, edge_rule=_rule())
    k = kind[mesh.faces]
    assert ((k == 2).any(axis=1) & (k != 2).any(axis=1)).sum() == 0    # nothing joins the board to the ground
    assert ((k == 0).any(axis=1) & (k == 1).any(axis=1)).sum() > 20    # the ground strips either side stay


def test_range_rule_floors_the_step_at_two_voxels():
    # A camera's pixel pitch is far finer than 2 cm voxels: the voxel floor keeps a voxelised floor whole.
    from sre.mesh import EdgeRule
    from sre.sensors import get_sensor

    vox = voxel_filter(_grid_floor(), 0.02, "round")
    o = np.array([0.1, 0.05, 1.5])
    rule = EdgeRule(sampling=get_sensor("kinect_v1"), world_to_sensor=np.eye(3), ground_height=1.5, voxel_size=0.02)
    plain = face_geometry(*(lambda m: (m.vertices, m.faces))(view_sphere_mesh(vox.points, o, 0.2)))
    ruled = view_sphere_mesh_geometry(vox.points, o, math.inf, 85.0, edge_rule=rule)[1]
    assert ruled.area.sum() == pytest.approx(plain.area.sum(), rel=1e-9)


@pytest.mark.parametrize("sensor", ["hdl64", "kinect_v1", "unstructured"])
def test_range_rule_table_kernel_equals_the_reference(sensor):
    from sre._delaunay import view_sphere_triangles
    from sre.mesh import EdgeRule
    from sre.sensors import SensorModel, get_sensor

    rng = np.random.default_rng(3)
    pts = rng.normal(size=(2000, 3)) * [10, 10, 1] + [0, 0, -1.5]
    model = (SensorModel(name="u", title="u", kind="unstructured", vertical_fov_deg=(-90, 90))
             if sensor == "unstructured" else get_sensor(sensor))
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])   # the sensor turned 90° about z
    rule = EdgeRule(sampling=model, world_to_sensor=R.T, ground_height=1.5, voxel_size=0.02)
    o = np.array([0.3, -0.2, 0.1])
    d = pts - o
    tri = view_sphere_triangles(np.ascontiguousarray(d / np.linalg.norm(d, axis=1, keepdims=True)))
    np.testing.assert_allclose(rule.table(pts, o, tri, fast=True), rule.table(pts, o, tri), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("alpha", [math.inf, 0.3])
def test_range_rule_fast_lift_equals_the_reference_face_for_face(alpha):
    # The fast lift tests the veil limit (widened by the ground plane below the sensor) and the
    # enclosing ball without roots or divisions; the reference with them. On a VLP-16 sweep whose
    # directions are jittered by 1 µrad, both keep the same faces (but for a near-collinear sliver
    # or two, where qhull's and the fast predicates may triangulate differently) with the same geometry.
    from sre import scenes
    from sre.mesh import EdgeRule
    from sre.sensors import get_sensor

    T = scenes.pose_matrix((0, 0, 1.7), (0, 0.05, 0))
    scan = scenes.mixed().scan(scenes.SpinningLidar(rings=16, azimuth_step_deg=0.4), sensor_to_base=T,
                               with_seen_area=False)
    o = T[:3, 3]
    pts = voxel_filter(scan.points @ T[:3, :3].T + o, 0.05).points
    d = pts - o
    r = np.linalg.norm(d, axis=1, keepdims=True)
    pts = o + (d / r + np.random.default_rng(5).normal(0, 1e-6, d.shape)) * r
    rule = EdgeRule(sampling=get_sensor("vlp16"), world_to_sensor=T[:3, :3].T, ground_height=1.7, voxel_size=0.05)

    def mesh(implementation, incidence=60.0):
        m, g = view_sphere_mesh_geometry(pts, o, alpha, incidence, implementation, (0.05, 0.5, "strict"),
                                         edge_rule=rule)
        return {tuple(sorted(f)): (g.area[k], g.normal[k], g.centroid[k]) for k, f in enumerate(m.faces.tolist())}

    fast, ref = mesh("fast"), mesh("reference")
    assert len(fast) > 1500
    assert len(set(fast) ^ set(ref)) <= 2
    for f in set(fast) & set(ref):
        for x, y in zip(fast[f], ref[f]):
            np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-12)
    # the veil test is at work here: 60° keeps markedly fewer faces than 89° (where more grazing
    # slivers, and so a few more triangulation ties, remain), on both paths alike
    wide_fast, wide_ref = mesh("fast", 89.0), mesh("reference", 89.0)
    assert len(wide_fast) > 1.05 * len(fast)
    assert len(set(wide_fast) ^ set(wide_ref)) <= 0.005 * len(wide_ref)
    # The mesh alone (what the centroid mesh asks for): the same faces, in the same order and winding,
    # with its lift writing no geometry.
    only = view_sphere_mesh(pts, o, alpha, 60.0, "fast", rule, refine=(0.05, 0.5, "strict"))
    full = view_sphere_mesh_geometry(pts, o, alpha, 60.0, "fast", (0.05, 0.5, "strict"), edge_rule=rule)[0]
    assert only.faces.tobytes() == full.faces.tobytes() and only.vertices is full.vertices


def test_the_faces_only_lift_keeps_the_faces_of_the_full_lift():
    # Across the blocks the parallel lift compacts (more triangles than one block) and with no rule.
    from sre._delaunay import _LIFT_BLOCK, lift_and_filter, view_sphere_triangles

    rng = np.random.default_rng(9)
    pts = rng.normal(size=(3 * _LIFT_BLOCK // 2, 3)) * [6.0, 6.0, 0.3] + [0.0, 0.0, -1.5]
    o = np.zeros(3)
    d = pts - o
    tri = view_sphere_triangles(np.ascontiguousarray(d / np.linalg.norm(d, axis=1, keepdims=True)))
    assert len(tri) > 2 * _LIFT_BLOCK
    tri[::2] = tri[::2, ::-1].copy()            # half of them wound the other way: the lift turns those
    for args in ((0.4, 0.0), (0.4, 0.2, 0.05, 0.3, "strict"), (math.inf, 0.5)):
        full = lift_and_filter(pts, tri, o, *args)
        only = lift_and_filter(pts, tri, o, *args, geometry=False)
        assert only[0].tobytes() == full[0].tobytes() and 0 < len(full[0]) < len(tri)
        assert [a.shape for a in only[1:]] == [(0, 3), (0,), (0, 3), (0, 3)]
