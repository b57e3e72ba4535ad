"""Gridded layers (sre.layers) against analytic surfaces triangulated here.

Every surface is built from exact geometry (planes, vertical walls, a table with legs), so
each truth is closed-form: the slope of a 20° ramp, the height of a 0.15 m step, the 0.75 m
under a table top, the width of a 0.9 m corridor.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

import sre

from sre.errors import InvalidInputError, InvalidParameterError
from sre.layers import (LAYER_NAMES_BASE, UNKNOWN_MODE, GridSpec, cell_to_world, compute_layers,
                        footprint_kernels, grid_metadata, layer_names, world_to_cell, yaw_bin_centers,
                        yaw_to_bin)
from sre.robot import Mode, RobotProfile, default_robot

R = 0.1  # grid resolution of these tests [m]


# --------------------------------------------------------------------------- analytic surfaces

def plane_mesh(x0, x1, y0, y1, spacing, z=lambda x, y: 0.0 * x):
    """Grid of vertices over [x0, x1] x [y0, y1] at ``spacing``, two triangles per square."""
    nx = max(1, int(round((x1 - x0) / spacing)))
    ny = max(1, int(round((y1 - y0) / spacing)))
    xs, ys = np.meshgrid(np.linspace(x0, x1, nx + 1), np.linspace(y0, y1, ny + 1), indexing="xy")
    v = np.column_stack([xs.ravel(), ys.ravel(), z(xs, ys).ravel()])
    idx = np.arange((nx + 1) * (ny + 1)).reshape(ny + 1, nx + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    f = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return v, f


def wall_mesh(p0, p1, z0, z1, spacing):
    """Vertical rectangle from (x, y) ``p0`` to ``p1``, z in [z0, z1]."""
    length = math.dist(p0, p1)
    v, f = plane_mesh(0.0, length, z0, z1, spacing)
    t = v[:, 0] / length if length > 0 else v[:, 0]
    x = p0[0] + t * (p1[0] - p0[0])
    y = p0[1] + t * (p1[1] - p0[1])
    return np.column_stack([x, y, v[:, 1]]), f


def box_sides(cx, cy, half, z0, z1, spacing):
    """The four vertical sides of a square post (a table leg)."""
    c = [(cx - half, cy - half), (cx + half, cy - half), (cx + half, cy + half), (cx - half, cy + half)]
    return [wall_mesh(c[k], c[(k + 1) % 4], z0, z1, spacing) for k in range(4)]


def make_surface(parts, sensor, roughness=None, roughness_paper=None, cloud=None):
    """A ``surface`` with the attributes compute_layers reads, from (vertices, faces) parts.

    Normals are the exact face normals oriented towards ``sensor``. The centroid mesh is the
    mesh itself (same surface); its roughness is ``roughness(centroids)`` (default 0).
    """
    vs, fs, off = [], [], 0
    for v, f in parts:
        vs.append(v)
        fs.append(f + off)
        off += v.shape[0]
    v = np.concatenate(vs).astype(np.float64)
    f = np.concatenate(fs).astype(np.int64)
    p0, p1, p2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    n = np.cross(p1 - p0, p2 - p0)
    area = 0.5 * np.linalg.norm(n, axis=1)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    cen = (p0 + p1 + p2) / 3.0
    flip = np.einsum("ij,ij->i", n, np.asarray(sensor) - cen) < 0
    n[flip] *= -1
    slope = np.degrees(np.arccos(np.clip(n[:, 2], -1.0, 1.0)))
    rough = np.zeros(len(f)) if roughness is None else roughness(cen)
    rough_p = rough * 0.5 if roughness_paper is None else roughness_paper(cen)
    mesh = SimpleNamespace(vertices=v, faces=f)
    return SimpleNamespace(mesh=mesh, face_normal=n, face_slope_deg=slope, face_area_m2=area, face_centroid=cen,
                           centroid_mesh=SimpleNamespace(vertices=v, faces=f), face_roughness=rough,
                           face_roughness_paper=rough_p, cloud_world=v if cloud is None else cloud,
                           sensor_origin=np.asarray(sensor, dtype=np.float64))


def spec(size=(6.0, 6.0), **kw):
    return GridSpec.from_mapping({"size": list(size), "resolution": R, **kw})


def centres(res):
    """(rows, cols) arrays of cell-centre x and y."""
    rows, cols = res.grid["shape"]
    ox, oy = res.grid["origin"]
    r = res.grid["resolution"]
    x = ox + (np.arange(cols) + 0.5) * r
    y = oy + (np.arange(rows) + 0.5) * r
    return np.meshgrid(x, y, indexing="xy")


def mode(name, length, width, height, **kw):
    return Mode(name, (-length / 2, -width / 2, 0.0), (length / 2, width / 2, height), **kw)


# --------------------------------------------------------------------------- flat, ramp

def test_flat_floor_is_level_and_free():
    surf = make_surface([plane_mesh(-2, 2, -2, 2, 0.05)], sensor=(0, 0, 1.5))
    res = compute_layers(surf, default_robot(), spec(), (0.0, 0.0))
    L = res.layers
    known = L["known"] == 1
    x, y = centres(res)
    assert np.array_equal(known, (np.abs(x) < 2) & (np.abs(y) < 2))   # exactly the cells the floor covers
    assert np.all(L["step"][known] < 0.01)
    assert np.all(L["slope_deg"][known] < 0.01)
    assert np.all(np.abs(L["elevation"][known]) < 1e-6)
    assert np.all(np.isposinf(L["clearance"][known]))
    # Walk at the centre in every heading; cost 0 (level, smooth, no step, open sky).
    i, j = world_to_cell(res.grid, [[0.05, 0.05]])[0]
    assert L["feasible/walk"][:, i, j].all()
    assert L["cost/walk"][i, j] == pytest.approx(0.0, abs=1e-6)
    assert L["cost"][i, j] == pytest.approx(0.0, abs=1e-6)
    assert L["mode"][i, j] == 0                     # tie with crawl: the preferred (first) mode


@pytest.mark.parametrize("spacing", [0.05, 0.4])   # 0.4 m faces are larger than a cell: sampled, not binned
def test_ramp_20_deg_slope_elevation_step(spacing):
    t = math.tan(math.radians(20.0))
    surf = make_surface([plane_mesh(-2, 2, -2, 2, spacing, z=lambda x, y: t * x)], sensor=(0, 0, 3.0))
    res = compute_layers(surf, default_robot(), spec(), (0.0, 0.0))
    L = res.layers
    x, y = centres(res)
    known = L["known"] == 1
    assert np.array_equal(known, (np.abs(x) < 2) & (np.abs(y) < 2))
    assert np.all(np.abs(L["slope_deg"][known] - 20.0) < 1.0)
    assert np.all(np.abs(L["slope_max_deg"][known] - 20.0) < 1.0)
    assert np.all(np.abs(L["elevation"][known] - t * x[known]) < 0.01)
    interior = known & (np.abs(x) < 1.9) & (np.abs(y) < 1.9)
    assert np.all(np.abs(L["step"][interior] - R * t) < 0.003)       # neighbours one cell apart in x


def test_ramp_cost_is_the_documented_weighted_sum():
    t = math.tan(math.radians(20.0))
    surf = make_surface([plane_mesh(-2, 2, -2, 2, 0.05, z=lambda x, y: t * x)], sensor=(0, 0, 3.0))
    robot = RobotProfile((mode("steep", 0.4, 0.4, 1.0, max_slope_deg=25.0, max_roughness=0.2, max_step=0.2,
                               w_slope=2.0, w_roughness=1.0, w_step=1.0, w_clearance=0.5),
                          mode("flat", 0.4, 0.4, 1.0, max_slope_deg=15.0)))
    res = compute_layers(surf, robot, spec(), (0.0, 0.0))
    L = res.layers
    i, j = world_to_cell(res.grid, [[0.05, 0.05]])[0]
    truth = (2.0 * 20.0 / 25.0 + 1.0 * 0.0 + 1.0 * (R * t) / 0.2 + 0.5 * 0.0) / 4.5   # clearance inf: margin 1
    assert L["cost/steep"][i, j] == pytest.approx(truth, abs=2e-3)
    assert not L["feasible/flat"].any()                        # 20° > 15° everywhere
    assert L["cost/flat"][i, j] == 1.0                          # known and lethal for that mode
    assert L["cost"][i, j] == pytest.approx(truth, abs=2e-3) and L["mode"][i, j] == 0


# --------------------------------------------------------------------------- step

@pytest.mark.parametrize("edge_x", [0.0, 0.05])     # on a cell boundary, and inside a cell
def test_step_015(edge_x):
    h = 0.15
    parts = [plane_mesh(-2, edge_x, -2, 2, 0.05), plane_mesh(edge_x, 2, -2, 2, 0.05, z=lambda x, y: h + 0 * x),
             wall_mesh((edge_x, -2), (edge_x, 2), 0.0, h, 0.05)]
    surf = make_surface(parts, sensor=(-1.0, 0.0, 1.5))
    low = mode("low", 0.3, 0.3, 0.5, max_step=0.1)     # footprint radius 0.15 m
    high = mode("high", 0.3, 0.3, 0.5, max_step=0.2)
    res = compute_layers(surf, RobotProfile((low, high)), spec(), (0.0, 0.0))
    L = res.layers
    x, y = centres(res)
    known = L["known"] == 1
    inner = known & (np.abs(y) < 1.5)
    edge_cols = inner & (np.abs(x - edge_x) <= R / 2 + 1e-9)    # the cells whose x-range holds the edge
    assert edge_cols.any()
    assert np.all(np.abs(L["step"][edge_cols] - h) < 0.005)
    far = inner & (np.abs(x - edge_x) > 2 * R) & (np.abs(x) < 1.9)
    assert np.all(L["step"][far] < 0.01)
    expected_elev = np.where(x < edge_x, 0.0, h)
    assert np.all(np.abs(L["elevation"][far] - expected_elev[far]) < 1e-6)
    # "low" (max step 0.1) cannot stand anywhere its footprint (radius 0.15 m) covers an edge cell ...
    edge_x_centres = np.unique(x[edge_cols])
    dist = np.min(np.abs(x[..., None] - edge_x_centres), axis=-1)
    near = inner & (dist <= 0.15)
    assert not L["feasible/low"][:, near].any()
    # ... and stands everywhere else well inside the seen area; "high" crosses.
    clear = inner & (dist > 0.15 + R) & (np.abs(x) < 1.7)
    assert L["feasible/low"][:, clear].all()
    on_edge = edge_cols & (np.abs(y) < 1.0)
    assert L["feasible/high"][:, on_edge].all()


@pytest.mark.parametrize("edge_x", [0.05, 0.03])
def test_step_lower_than_the_support_band_inside_a_cell(edge_x):
    """A 0.1 m step (< sqrt(2) r = 0.141 m) inside a cell reads at least 0.8 of its height."""
    h = 0.1
    parts = [plane_mesh(-1, edge_x, -1, 1, 0.01), plane_mesh(edge_x, 1, -1, 1, 0.01, z=lambda x, y: h + 0 * x)]
    res = compute_layers(make_surface(parts, sensor=(0, 0, 2.0)), default_robot(), spec(size=(2, 2)), (0.0, 0.0))
    i, j = world_to_cell(res.grid, [[edge_x, 0.0]])[0]
    assert res.layers["step"][i, j] >= 0.8 * h
    assert np.nanmax(res.layers["step"]) <= h + 1e-6


def test_thin_post_lower_than_the_band_is_a_step():
    """A 0.12 m x 2 cm post inside one cell: its sides are terrain, step = its height."""
    parts = [plane_mesh(-1, 1, -1, 1, 0.05)] + box_sides(0.05, 0.05, 0.01, 0.0, 0.12, 0.05)
    res = compute_layers(make_surface(parts, sensor=(0, 0, 2.0)), default_robot(), spec(size=(2, 2)), (0.0, 0.0))
    i, j = world_to_cell(res.grid, [[0.05, 0.05]])[0]
    assert res.layers["step"][i, j] == pytest.approx(0.12, abs=0.01)
    assert res.layers["elevation"][i, j] == pytest.approx(0.0, abs=1e-9)


def test_noisy_flat_floor_step_below_1cm():
    """5 mm (sigma) of vertical noise on 2 cm vertices: step stays below 1 cm."""
    rng = np.random.default_rng(1234)
    v, f = plane_mesh(-1.5, 1.5, -1.5, 1.5, 0.02)
    v[:, 2] += rng.normal(0.0, 0.005, len(v))
    surf = make_surface([(v, f)], sensor=(0, 0, 2.0))
    surf.face_normal = np.tile([0.0, 0.0, 1.0], (len(f), 1))         # as if noise-smoothed
    surf.face_slope_deg = np.zeros(len(f))
    res = compute_layers(surf, default_robot(), spec(size=(3, 3)), (0.0, 0.0))
    known = res.layers["known"] == 1
    assert known.all() and np.all(res.layers["step"] < 0.01)
    assert np.all(np.abs(res.layers["elevation"]) < 0.003)


# --------------------------------------------------------------------------- table

@pytest.mark.parametrize("sensor_z", [2.0, 0.4])   # top seen from above (support) or from below (overhang)
def test_table_floor_under_it_and_clearance(sensor_z):
    top, half_x, half_y, leg = 0.75, 1.0, 0.7, 0.02
    parts = [plane_mesh(-2.5, 2.5, -2.5, 2.5, 0.05),
             plane_mesh(-half_x, half_x, -half_y, half_y, 10.0, z=lambda x, y: top + 0 * x)]  # 2 large faces
    for sx in (-1, 1):
        for sy in (-1, 1):
            parts += box_sides(sx * (half_x - leg), sy * (half_y - leg), leg, 0.0, top, 0.05)
    surf = make_surface(parts, sensor=(-2.0, 0.0, sensor_z),
                        roughness=lambda c: np.where(c[:, 2] > 0.5, 0.5, 0.05))
    res = compute_layers(surf, default_robot(), spec(), (0.0, 0.0))
    L = res.layers
    x, y = centres(res)
    under = (np.abs(x) < half_x - 0.15) & (np.abs(y) < half_y - 0.15)   # away from the legs
    assert under.sum() > 50
    assert np.all(np.abs(L["elevation"][under]) < 1e-6)                    # the floor, not the top
    assert np.all(np.abs(L["clearance"][under] - top) < 0.02)             # within one voxel
    assert np.all(np.abs(L["roughness"][under] - 0.05) < 1e-6)            # floor faces only
    assert not L["feasible/walk"][:, under].any()                          # 1.72 m body
    i, j = world_to_cell(res.grid, [[0.05, 0.05]])[0]
    assert L["feasible/crawl"][:, i, j].all()                               # 0.6 m body, 1.2 x 0.8 footprint
    # Crawl cost under the table: roughness 0.05 of 0.3, clearance margin (0.75 - 0.6) / 0.5 = 0.3.
    assert L["cost/crawl"][i, j] == pytest.approx((0.05 / 0.3 + 0.5 * (1 - 0.3)) / 3.5, abs=0.002)
    assert L["cost/walk"][i, j] == 1.0
    assert L["mode"][i, j] == 1 and L["cost"][i, j] == pytest.approx(L["cost/crawl"][i, j])
    # A leg's cell: the leg is terrain up to the gap (step) and overhead above it (clearance).
    li, lj = world_to_cell(res.grid, [[half_x - leg, half_y - leg]])[0]
    assert L["step"][li, lj] >= 0.25 and L["clearance"][li, lj] < 0.4
    assert not L["feasible/crawl"][:, li, lj].any()
    # Open floor beyond the table: free for walk.
    oi, oj = world_to_cell(res.grid, [[0.05, 1.85]])[0]
    assert np.isposinf(L["clearance"][oi, oj]) and L["feasible/walk"][:, oi, oj].all()


# --------------------------------------------------------------------------- corridor

def test_corridor_yaw_bins_matter():
    w = 0.45
    parts = [plane_mesh(-3, 3, -w, w, 0.05),
             wall_mesh((-3, -w), (3, -w), 0.0, 2.0, 0.25), wall_mesh((-3, w), (3, w), 0.0, 2.0, 0.25)]
    surf = make_surface(parts, sensor=(0.0, 0.0, 1.5))
    narrow = mode("narrow", 1.2, 0.5, 1.0)
    res = compute_layers(surf, RobotProfile((narrow,)), spec(size=(8, 4)), (0.0, 0.0))
    F = res.layers["feasible/narrow"]
    x, y = centres(res)
    n = res.grid["yaw_bins"]
    along, across = [0, n // 2], [n // 4, 3 * n // 4]
    middle = (np.abs(y) < 0.2) & (np.abs(x) < 2.0)
    assert F[along][:, middle].all()                           # facing along the corridor
    assert not F[across].any()                                  # facing across: 1.2 m > 0.9 m
    assert not F[:, np.abs(y) > 0.2].any()                      # 0.25 m half-width leaves <= 0.2 m
    wall_cells = np.abs(np.abs(y) - w) < R / 2
    assert np.all(res.layers["step"][wall_cells & (res.layers["known"] == 1)] >= 0.25)


# --------------------------------------------------------------------------- unknown, conventions

def test_cells_never_seen_stay_unknown():
    surf = make_surface([plane_mesh(-1, 1, -1, 1, 0.05)], sensor=(0, 0, 1.5))
    res = compute_layers(surf, default_robot(), spec(), (0.0, 0.0))
    L = res.layers
    unseen = L["known"] == 0
    assert unseen.sum() == 60 * 60 - 20 * 20
    for name in ("elevation", "slope_deg", "slope_max_deg", "roughness", "roughness_paper", "step", "clearance",
                 "cost", "cost/walk", "cost/crawl"):
        assert np.isnan(L[name][unseen]).all(), name
    assert np.all(L["mode"][unseen] == UNKNOWN_MODE)
    assert not L["feasible/walk"][:, unseen].any() and not L["feasible/crawl"][:, unseen].any()
    # Seen cells whose footprint reaches unseen cells are lethal, never free.
    edge = (L["known"] == 1) & (L["cost/walk"] == 1.0)
    assert edge.any() and not L["feasible/walk"][:, edge].any()


def test_layer_names_dtypes_shapes():
    surf = make_surface([plane_mesh(-1, 1, -1, 1, 0.1)], sensor=(0, 0, 1.5))
    robot = default_robot()
    res = compute_layers(surf, robot, spec(size=(4, 3), yaw_bins=8), (0.0, 0.0), frame="odom")
    assert list(res.layers) == layer_names(robot)
    assert tuple(res.layers)[:len(LAYER_NAMES_BASE)] == LAYER_NAMES_BASE
    assert res.grid == {"frame": "odom", "resolution": R, "origin": [-2.0, -1.5], "shape": [30, 40], "yaw_bins": 8}
    for name, a in res.layers.items():
        if name.startswith("feasible/"):
            assert a.dtype == np.uint8 and a.shape == (8, 30, 40)
        elif name in ("known", "mode"):
            assert a.dtype == np.uint8 and a.shape == (30, 40)
        else:
            assert a.dtype == np.float32 and a.shape == (30, 40), name


def test_cell_00_is_at_origin_and_rows_are_y():
    g = grid_metadata(spec(size=(2, 1)), (0.0, 0.0))
    ox, oy = g["origin"]
    rows, cols = g["shape"]
    assert (rows, cols) == (10, 20)
    # A patch inside cell (0, 0) and one inside the cell at max y, min x.
    p00 = plane_mesh(ox + 0.02, ox + 0.08, oy + 0.02, oy + 0.08, 0.06)
    p_top = plane_mesh(ox + 0.02, ox + 0.08, oy + (rows - 1) * R + 0.02, oy + (rows - 1) * R + 0.08, 0.06)
    res = compute_layers(make_surface([p00, p_top], sensor=(0, 0, 1)), default_robot(), spec(size=(2, 1)),
                         (0.0, 0.0))
    assert set(zip(*np.nonzero(res.layers["known"]))) == {(0, 0), (rows - 1, 0)}
    assert cell_to_world(g, [[0, 0]])[0] == pytest.approx([ox + R / 2, oy + R / 2])
    assert world_to_cell(g, [[ox + 1e-9, oy + 1e-9], [ox - 1e-9, oy]]).tolist() == [[0, 0], [-1, -1]]


@pytest.mark.parametrize("center,snapped", [((1.234, -0.56), (1.2, -0.6)), ((0.05, 0.149), (0.1, 0.1)),
                                            ((-7.0, 3.0), (-7.0, 3.0))])
def test_grid_centred_on_snapped_robot_position(center, snapped):
    for size in ((10.0, 10.0), (4.3, 2.1)):                   # even and odd cell counts
        g = grid_metadata(spec(size=size), center)
        rows, cols = g["shape"]
        mid = np.array(g["origin"]) + np.array([cols, rows]) * R / 2
        assert mid == pytest.approx(snapped, abs=1e-9)
    assert grid_metadata(GridSpec(), center)["shape"] == [100, 100]      # default 10 m x 10 m at 0.1 m


def test_yaw_bin_zero_faces_plus_x_and_bins_turn_counter_clockwise():
    # Floor with a thin post; modes whose body reaches only forward of the base (x in [0, 1.2]).
    def post_at(px, py):
        parts = [plane_mesh(-2, 2, -2, 2, 0.05)] + box_sides(px, py, 0.02, 0.0, 1.5, 0.05)
        return make_surface(parts, sensor=(0.0, 0.0, 2.0))

    forward = Mode("fwd", (0.0, -0.1, 0.0), (1.2, 0.1, 1.0))
    robot = RobotProfile((forward,))
    sp = spec(yaw_bins=8)
    cases = [((0.75, 0.05), 0), ((0.05, 0.75), 2), ((-0.65, 0.05), 4), ((0.05, -0.65), 6)]
    for (px, py), blocked in cases:
        res = compute_layers(post_at(px, py), robot, sp, (0.0, 0.0))
        i, j = world_to_cell(res.grid, [[0.05, 0.05]])[0]
        f = res.layers["feasible/fwd"][:, i, j]
        assert f[blocked] == 0, (px, py)
        assert f[(blocked + 4) % 8] == 1, (px, py)            # facing away from the post


def test_footprint_kernels_match_brute_force():
    m = Mode("odd", (-0.1, -0.3, 0.0), (0.9, 0.1, 1.0))          # offset centre (0.4, -0.1)
    k = footprint_kernels(m, 0.1, 16, inflation=0.05)
    h = k.shape[1] // 2
    a, b = 0.5 + 0.05, 0.2 + 0.05
    for bin_ in (0, 3, 8, 13):
        th = 2 * math.pi * bin_ / 16
        expect = np.zeros_like(k[0])
        for di in range(-h, h + 1):
            for dj in range(-h, h + 1):
                px, py = dj * 0.1, di * 0.1
                ex, ey = 0.4 * math.cos(th) + 0.1 * math.sin(th), 0.4 * math.sin(th) - 0.1 * math.cos(th)
                qx = (px - ex) * math.cos(th) + (py - ey) * math.sin(th)
                qy = -(px - ex) * math.sin(th) + (py - ey) * math.cos(th)
                expect[di + h, dj + h] = (qx / a) ** 2 + (qy / b) ** 2 <= 1 + 1e-9
        assert np.array_equal(k[bin_], expect), bin_
    assert footprint_kernels(Mode("tiny", (-0.01,) * 3, (0.01,) * 3), 0.1, 4).sum(axis=(1, 2)).tolist() == [1] * 4


def test_a_footprint_beyond_the_kernel_bound_is_refused_before_anything_is_allocated():
    from sre.layers import MAX_FOOTPRINT_CELLS, footprint_half_width

    reach = (MAX_FOOTPRINT_CELLS - 2.5) * 0.1                     # [m]: just inside the bound
    fits = Mode("fits", (-reach, -0.1, 0.0), (reach, 0.1, 1.0))
    h = footprint_half_width(fits, 0.1)
    assert h == MAX_FOOTPRINT_CELLS - 1
    assert footprint_kernels(fits, 0.1, 2).shape == (2, 2 * h + 1, 2 * h + 1)
    with pytest.raises(InvalidParameterError, match="footprint reaches") as e:
        footprint_kernels(fits, 0.1, 2, inflation=0.2)            # the inflation counts
    assert e.value.field == "robot.modes"
    fuzzed = {"modes": [{"name": "x", "size": [8.3e-20, 6.27e16, 6.18e16]}]}    # a fuzzed request's robot: no body
    with pytest.raises(InvalidParameterError, match="0.001 to 1000 m"):            # is that thin, or that wide
        sre.analyze(np.random.default_rng(0).uniform(-3, 3, (200, 3)), robot=fuzzed, grid={"size": 4})
    huge = {"modes": [{"name": "x", "size": [0.5, 627.0, 618.0]}]}              # within 1 km, far past 128 cells
    with pytest.raises(InvalidParameterError, match="footprint reaches 313.5"):
        sre.analyze(np.random.default_rng(0).uniform(-3, 3, (200, 3)), robot=huge, grid={"size": 4})
    with pytest.raises(InvalidParameterError, match="footprint reaches"):
        sre.TerrainMap(size=4, robot=huge)
    with pytest.raises(InvalidParameterError, match="cells of 0.01 m"):          # 2 m of body at 1 cm cells
        sre.TerrainMap(size=4, resolution=0.01, robot=[{"name": "w", "size": [2.6, 0.5, 0.5]}])


@pytest.mark.parametrize("shape", [(7, 9), (40, 31), (3, 2)])
@pytest.mark.parametrize("erode", ["_erode", "_erode_fft"])
@pytest.mark.parametrize("free_share", [0.9, 0.99])
def test_feasibility_is_erosion_by_the_footprint(shape, erode, free_share):
    """feasible[k, i, j] == all admissible under kernel k at (i, j), outside the grid not admissible."""
    import sre.layers
    rng = np.random.default_rng(1234)
    ok = rng.random(shape) < free_share
    kernels = footprint_kernels(Mode("odd", (-0.1, -0.3, 0.0), (0.9, 0.1, 1.0)), 0.1, 16)
    kernels[3, 0, :] = True                          # a row with two runs (not an ellipse): still exact
    kernels[3, 0, kernels.shape[2] // 2] = False
    h = kernels.shape[1] // 2
    padded = np.pad(ok, h, constant_values=False)
    for k, got in zip(kernels, getattr(sre.layers, erode)(ok, kernels)):
        expect = np.ones(shape, dtype=bool)
        for di, dj in zip(*np.nonzero(k)):
            expect &= padded[di:di + shape[0], dj:dj + shape[1]]
        assert np.array_equal(got, expect)


def test_yaw_helpers():
    assert np.degrees(yaw_bin_centers(16))[[0, 4, 8, 12]] == pytest.approx([0, 90, 180, 270])
    assert yaw_to_bin([-math.pi / 2, 2 * math.pi - 1e-9, math.radians(11.0), math.radians(12.0)], 16).tolist() \
        == [12, 0, 0, 1]


def test_roughness_is_area_weighted_on_the_support_surface():
    surf = make_surface([plane_mesh(-1, 1, -1, 1, 0.05)], sensor=(0, 0, 1.5),
                        roughness=lambda c: np.where(c[:, 0] < 0.0, 0.1, 0.3),
                        roughness_paper=lambda c: np.where(c[:, 1] < 0.0, 0.2, 0.4))
    res = compute_layers(surf, default_robot(), spec(size=(2, 2)), (0.0, 0.0))
    L = res.layers
    x, y = centres(res)
    assert np.allclose(L["roughness"], np.where(x < 0, 0.1, 0.3))
    assert np.allclose(L["roughness_paper"], np.where(y < 0, 0.2, 0.4))


def test_large_faces_cover_every_cell_they_span():
    surf = make_surface([plane_mesh(-1.0, 1.0, -1.0, 1.0, 2.0)], sensor=(0, 0, 1.5))   # two triangles, 2 m
    assert surf.mesh.faces.shape[0] == 2
    res = compute_layers(surf, default_robot(), spec(size=(3, 3)), (0.0, 0.0))
    x, y = centres(res)
    assert np.array_equal(res.layers["known"] == 1, (np.abs(x) < 1) & (np.abs(y) < 1))


# --------------------------------------------------------------------------- errors

@pytest.mark.parametrize("grid,field", [
    ({"cell": 0.2}, "grid.cell"),
    ({"resolution": 0}, "grid.resolution"),
    ({"resolution": "0.1"}, "grid.resolution"),
    ({"resolution": True}, "grid.resolution"),
    ({"size": [10]}, "grid.size"),
    ({"size": [10, -1]}, "grid.size"),
    ({"size": "big"}, "grid.size"),
    ({"size": [10, 10], "size_x": 3}, "grid.size"),
    ({"size": [1000, 1000], "resolution": 0.1}, "grid.size"),
    ({"yaw_bins": 0}, "grid.yaw_bins"),
    ({"yaw_bins": 2.5}, "grid.yaw_bins"),
    ({"yaw_bins": True}, "grid.yaw_bins"),
    ({"max_clearance": float("inf")}, "grid.max_clearance"),
    ({"clearance_gap": 3.0}, "grid.clearance_gap"),
    ({"sample_spacing": 0.001}, "grid.sample_spacing"),
    ({"support_band": -1}, "grid.support_band"),
    ({"footprint_inflation": -0.1}, "grid.footprint_inflation"),
])
def test_grid_spec_rejects_bad_values(grid, field):
    with pytest.raises(InvalidParameterError) as exc:
        GridSpec.from_mapping(grid)
    assert exc.value.field == field


def test_grid_spec_accepts_forms():
    assert GridSpec.from_mapping(None) == GridSpec()
    g = GridSpec(size_x=3.0)
    assert GridSpec.from_mapping(g) is g
    assert GridSpec.from_mapping({"size": 4, "yaw_bins": 8.0}).shape == (40, 40)
    assert GridSpec.from_mapping({"size_x": 4, "size_y": 2}).shape == (20, 40)
    assert GridSpec.from_mapping(GridSpec().to_dict()) == GridSpec()
    with pytest.raises(InvalidParameterError, match="must be a mapping"):
        GridSpec.from_mapping([1, 2])


def _good_surface():
    return make_surface([plane_mesh(-1, 1, -1, 1, 0.2)], sensor=(0, 0, 1.5))


@pytest.mark.parametrize("mutate,field,match", [
    (lambda s: delattr(s, "face_normal"), "surface.face_normal", "no attribute"),
    (lambda s: setattr(s, "face_slope_deg", s.face_slope_deg[:-1]), "surface.face_slope_deg", "shape"),
    (lambda s: setattr(s.mesh, "vertices", s.mesh.vertices[:, :2]), "surface.mesh.vertices", r"shape \(N, 3\)"),
    (lambda s: setattr(s.mesh, "faces", s.mesh.faces + 10_000), "surface.mesh.faces", "outside"),
    (lambda s: setattr(s.mesh, "faces", s.mesh.faces.astype(float)), "surface.mesh.faces", "integer"),
    (lambda s: s.mesh.vertices.__setitem__((0, 2), np.nan), "surface.mesh.vertices", "finite"),
    (lambda s: setattr(s, "face_roughness", np.zeros(3)), "surface.face_roughness", "shape"),
    (lambda s: setattr(s, "cloud_world", np.zeros((4, 2))), "surface.cloud_world", "shape"),
])
def test_compute_layers_rejects_malformed_surface(mutate, field, match):
    s = _good_surface()
    mutate(s)
    with pytest.raises(InvalidInputError, match=match) as exc:
        compute_layers(s, default_robot(), spec(), (0.0, 0.0))
    assert exc.value.field == field


@pytest.mark.parametrize("center,frame,field", [((0.0, np.nan), "world", "center_xy"), ((1.0,), "world", "center_xy"),
                                                ((0.0, 0.0), "", "frame")])
def test_compute_layers_rejects_bad_center_and_frame(center, frame, field):
    with pytest.raises(InvalidInputError) as exc:
        compute_layers(_good_surface(), default_robot(), spec(), center, frame=frame)
    assert exc.value.field == field


def test_empty_mesh_gives_all_unknown():
    s = _good_surface()
    s.mesh.faces = np.zeros((0, 3), dtype=np.int64)
    s.face_normal, s.face_slope_deg, s.face_area_m2 = np.zeros((0, 3)), np.zeros(0), np.zeros(0)
    s.centroid_mesh = SimpleNamespace(vertices=np.zeros((0, 3)), faces=np.zeros((0, 3), dtype=np.int64))
    s.face_roughness = s.face_roughness_paper = np.zeros(0)
    res = compute_layers(s, default_robot(), spec(size=(2, 2)), (0.0, 0.0))
    assert not res.layers["known"].any() and np.isnan(res.layers["cost"]).all()
    assert (res.layers["mode"] == UNKNOWN_MODE).all()


# --------------------------------------------------------------------------- face sampling kernel

def _reference_sliver(a, e0, e1, spacing, kk, ar):
    """Samples of one face by the sliver scheme of ``sre.layers`` (None if not a sliver); the grid choice is
    ``_sliver_grid_py`` itself (pure Python), the samples, weights and tops are recomputed here."""
    from sre.layers import _sliver_grid_py

    ku, kt, *pqx = _sliver_grid_py(*a, *e0, *e1, spacing, kk)
    if ku == 0:
        return None
    p, q, x = pqx[0:3], pqx[3:6], pqx[6:9]
    pts, tops, weights = [], [], []

    def at(k, u, t):
        return (1.0 - t) * ((1.0 - u) * p[k] + u * q[k]) + t * x[k]

    half = 0.5 / kt
    for ia in range(ku):
        u0, u1 = ia / ku, (ia + 1) / ku
        uc = 0.5 * (u0 + u1)
        for ib in range(kt + 1):
            tc = ib / kt
            t0, t1 = max(tc - half, 0.0), min(tc + half, 1.0)
            pts.append((at(0, uc, tc), at(1, uc, tc), at(2, uc, tc)))
            tops.append(max(max(at(2, u0, t0), at(2, u1, t0)), max(at(2, u0, t1), at(2, u1, t1))))
            weights.append(2.0 * ar * ((t1 - t0) - 0.5 * (t1 * t1 - t0 * t0)) / ku)
    return np.array(pts).T, np.array(tops), np.array(weights)


def _reference_samples(vertices, faces, spacing, area=None, with_top=True):
    """The vectorised numpy sampling that ``sre.layers._sample_cells`` replaced (all samples, in order),
    with long thin faces (slivers) sampled by the collapsed-square scheme of ``_sliver_grid_py``."""
    vt, ft = np.ascontiguousarray(vertices.T), np.ascontiguousarray(faces.T)
    a = np.take(vt, ft[0], axis=1)
    e0, e1 = np.take(vt, ft[1], axis=1) - a, np.take(vt, ft[2], axis=1) - a
    if area is None:
        cx, cy = e0[1] * e1[2] - e0[2] * e1[1], e0[2] * e1[0] - e0[0] * e1[2]
        cz = e0[0] * e1[1] - e0[1] * e1[0]
        area = 0.5 * np.sqrt(cx * cx + cy * cy + cz * cz)
    area = np.maximum(area, 1e-12)
    e2 = e1 - e0
    longest2 = np.maximum(np.maximum((e0 * e0).sum(0), (e1 * e1).sum(0)), (e2 * e2).sum(0))
    c = a + (e0 + e1) * (1.0 / 3.0)
    zmax = a[2] + np.maximum(np.maximum(e0[2], e1[2]), 0.0) if with_top else c[2]
    zmin = a[2] + np.minimum(np.minimum(e0[2], e1[2]), 0.0) if with_top else c[2]
    big = longest2 > spacing * spacing * (1.0 + 1e-9)
    one = np.flatnonzero(~big)
    parts, tops, idx, weight = [c[:, one]], [zmax[one]], [one], [area[one]]
    big = np.flatnonzero(big)
    k = np.minimum(np.ceil(np.sqrt(longest2[big]) / spacing - 1e-9), 256).astype(np.int64)
    for kk in np.unique(k):
        i, j = np.meshgrid(np.arange(kk), np.arange(kk), indexing="ij")
        up, down = (i + j) <= kk - 1, (i + j) <= kk - 2
        u = np.concatenate([(i[up] + 1 / 3) / kk, (i[down] + 2 / 3) / kk])
        w = np.concatenate([(j[up] + 1 / 3) / kk, (j[down] + 2 / 3) / kk])
        isup = np.arange(u.size) < kk * (kk + 1) // 2
        for f in big[k == kk]:                                       # faces of one k in index order
            sliver = _reference_sliver(a[:, f], e0[:, f], e1[:, f], spacing, int(kk), area[f])
            if sliver is not None:
                p, top, wt = sliver
                parts.append(p)
                tops.append(top if with_top else p[2])
                idx.append(np.full(wt.size, f))
                weight.append(wt)
                continue
            p = a[:, f, None] + u[None, :] * e0[:, f, None] + w[None, :] * e1[:, f, None]
            parts.append(p)
            rise = np.where(isup, zmax[f] - c[2, f], c[2, f] - zmin[f]) / kk
            tops.append(p[2] + rise)
            idx.append(np.full(u.size, f))
            weight.append(np.full(u.size, area[f] / (kk * kk)))
    pts = np.concatenate(parts, axis=1)
    return pts, np.concatenate(tops), np.concatenate(idx), np.concatenate(weight)


@pytest.mark.parametrize("spacing", [0.1, 0.025])
@pytest.mark.parametrize("given_area", [True, False])
@pytest.mark.parametrize("pass_one_rows", ["enough", "too few"])
def test_sample_cells_matches_the_numpy_reference_bit_for_bit(spacing, given_area, pass_one_rows, monkeypatch):
    import sre.layers
    from sre.layers import _flat_cells, _sample_cells

    if pass_one_rows == "too few":     # pass 1 writes the first 5 samples only: pass 2 places them all again
        monkeypatch.setattr(sre.layers, "_sample_rows", lambda n_faces: 5)

    rng = np.random.default_rng(7)
    corners = rng.uniform(-1.5, 1.5, (400, 1, 3)) + rng.normal(0.0, 0.1, (400, 3, 3))   # small faces
    corners[0] = [[-20.0, 0.0, 0.0], [20.0, 0.3, 0.5], [0.0, -0.4, 1.0]]               # k capped at 256
    corners[1:4] = rng.uniform(-2.0, 2.0, (3, 3, 3))                                   # a few long ones
    corners[4:24, 1] = corners[4:24, 0]                                                # degenerate faces
    corners[24] = [[-0.8, -0.5, 0.0], [1.2, 0.4, 0.3], [-0.78, -0.47, 0.01]]            # slivers: a lidar
    corners[25] = [[1.0, -0.9, 0.2], [-0.9, 0.5, -0.1], [-0.92, 0.51, -0.12]]          # ring gap, both ways
    corners[26] = [[0.3, -1.9, 0.0], [0.32, 1.9, 0.4], [0.35, 1.95, 0.41]]             # crossing the grid
    v = corners.reshape(-1, 3)
    f = np.arange(v.shape[0]).reshape(-1, 3)[rng.permutation(corners.shape[0])]
    area = rng.uniform(0.0, 0.05, f.shape[0]) if given_area else None
    g = grid_metadata(GridSpec(size_x=2.0, size_y=1.6, resolution=0.1), (0.05, -0.2))
    shape, origin = tuple(g["shape"]), g["origin"]
    pts, top, face, weight = _reference_samples(v, f, spacing, area)
    cell = _flat_cells(pts[0], pts[1], origin, 0.1, shape)
    keep = cell >= 0
    got = _sample_cells(v, f, spacing, origin, 0.1, shape, area=area)
    for name, want in (("cell", cell[keep]), ("x", pts[0][keep]), ("y", pts[1][keep]), ("z", pts[2][keep]),
                       ("top", top[keep]), ("face", face[keep]), ("weight", weight[keep])):
        assert getattr(got, name).tobytes() == want.tobytes(), name
    # Band filter around a per-cell z0, without x, y, top (the centroid-mesh use).
    z0 = np.where(rng.random(shape[0] * shape[1]) < 0.8, rng.uniform(-0.5, 0.5, shape[0] * shape[1]), np.inf)
    pts, _, face, weight = _reference_samples(v, f, spacing, area, with_top=False)
    cell = _flat_cells(pts[0], pts[1], origin, 0.1, shape)
    on = np.flatnonzero(cell >= 0)
    on = on[np.abs(pts[2][on] - z0[cell[on]]) <= 0.14]
    got = _sample_cells(v, f, spacing, origin, 0.1, shape, area=area, z0=z0, band=0.14, with_xy=False)
    assert got.cell.tobytes() == cell[on].tobytes() and got.face.tobytes() == face[on].tobytes()
    assert got.z.tobytes() == pts[2][on].tobytes() and got.weight.tobytes() == weight[on].tobytes()
    assert got.x.size == 0 and got.top.size == 0


def test_band_samples_copied_from_pass_one_equal_those_placed_again(monkeypatch):
    # With a band, pass 1 writes the samples it keeps and pass 2 copies them; when its rows run out,
    # pass 2 places them again. Both give the same samples, x, y and top included (the pipeline's band
    # sampling asks for no x, y, top, so the test above does not reach those columns of the copy).
    import sre.layers
    from sre.layers import _sample_cells

    rng = np.random.default_rng(3)
    v = (rng.uniform(-1.0, 1.0, (300, 1, 3)) + rng.normal(0.0, 0.1, (300, 3, 3))).reshape(-1, 3)
    f = np.arange(v.shape[0]).reshape(-1, 3)
    g = grid_metadata(GridSpec(size_x=2.0, size_y=1.6, resolution=0.1), (0.0, 0.0))
    shape, origin = tuple(g["shape"]), g["origin"]
    z0 = rng.uniform(-0.3, 0.3, shape[0] * shape[1])
    copied = _sample_cells(v, f, 0.1, origin, 0.1, shape, z0=z0, band=0.2)
    assert 5 < copied.cell.size <= sre.layers._sample_rows(len(f))     # the copy path was taken
    monkeypatch.setattr(sre.layers, "_sample_rows", lambda n_faces: 5)
    placed = _sample_cells(v, f, 0.1, origin, 0.1, shape, z0=z0, band=0.2)
    assert copied.x.size == copied.cell.size
    for name in ("cell", "x", "y", "z", "top", "face", "weight"):
        assert getattr(copied, name).tobytes() == getattr(placed, name).tobytes(), name


def test_sample_cells_of_an_empty_mesh():
    from sre.layers import _sample_cells

    got = _sample_cells(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), 0.1, [0.0, 0.0], 0.1, (4, 4))
    assert got.cell.size == got.z.size == got.weight.size == got.face.size == 0


def test_a_long_thin_face_is_sampled_along_its_length_not_in_k_squared_pieces():
    # A lidar ring gap on a slope: 3.015 m long, 2 cm wide. k = 31 sub-edges along it would give 961
    # sub-triangles; the sliver scheme gives ku * (kt + 1) = 1 * 32 samples, from its short edge to its
    # apex (both ends sampled: the returns of both rings), whose areas add up to the face's.
    from sre.layers import _sample_cells

    v = np.array([[-1.5, 0.0, 0.0], [-1.5, 0.02, 0.0], [1.5, 0.01, 0.3]])
    area = 0.5 * np.linalg.norm(np.cross(v[1] - v[0], v[2] - v[0]))
    got = _sample_cells(v, np.array([[0, 1, 2]]), 0.1, [-2.0, -1.0], 0.1, (20, 40))
    assert got.cell.size == 32
    assert got.x[0] == pytest.approx(-1.5) and got.x[-1] == pytest.approx(1.5)
    assert got.weight.sum() == pytest.approx(area, rel=1e-12)
    # Every sample lies on the face (z follows the plane through it) and in order along it.
    assert np.allclose(got.z, 0.3 * (got.x + 1.5) / 3.0, atol=1e-3) and np.all(np.diff(got.x) > 0)
    assert np.all(got.top >= got.z) and np.all(got.top - got.z <= 0.3 / 31 + 1e-12)


@pytest.mark.parametrize("case", ["scene", "random", "empty"])
def test_support_layer_kernel_equals_the_numpy_reference_bit_for_bit(case):
    from sre.layers import _sample_cells, support_layer

    if case == "scene":
        scan = sre.scenes.mixed().scan(sre.scenes.SpinningLidar(rings=16, azimuth_step_deg=0.4),
                                       sensor_to_base=sre.scenes.pose_matrix((0, 0, 1.7), (0, 0.3, 0)),
                                       with_seen_area=False)
        a = sre.analyze(scan.points, sensor_to_base=scan.sensor_to_base)
        verts, faces, slope, normal = a.mesh.vertices, a.mesh.faces, a.face_slope_deg, a.face_normal
        area = a.face_area_m2
    else:
        rng = np.random.default_rng(11)
        n = 0 if case == "empty" else 3000
        verts = rng.uniform(-3, 3, (max(3, n), 3)) * [1, 1, 0.1]
        faces = rng.integers(0, len(verts), (n // 2, 3))
        faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])]
        slope = rng.uniform(0, 120, len(faces))        # some beyond SUPPORT_MAX_SLOPE_DEG
        normal = rng.normal(size=(len(faces), 3))
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        area = None
    rows = cols = 60
    smp = _sample_cells(verts, faces, 0.05, (-3.0, -3.0), 0.1, (rows, cols), area=area)
    assert (len(smp.cell) > 1000) == (case != "empty")
    fast = support_layer(smp, slope, normal, rows * cols, 0.05)
    ref = support_layer(smp, slope, normal, rows * cols, 0.05, implementation="reference")
    for name in ("z0", "known", "elevation", "slope", "slope_max", "relief"):
        assert getattr(fast, name).tobytes() == getattr(ref, name).tobytes(), name
    if case != "empty":
        assert fast.known.sum() > 100 and np.isfinite(fast.elevation[fast.known]).all()
        assert np.isnan(fast.elevation[~fast.known]).all() and (fast.relief[~fast.known] == 0).all()


def _random_base(rng, shape):
    """Random float32 base layers: unknown cells, NaN and zero terms, infinite and missing clearance around
    a known middle whose terms lie around the default modes' limits (so that footprints fit in places)."""
    inner = (slice(5, shape[0] - 5), slice(8, shape[1] - 8))
    base = {"elevation": np.where(rng.random(shape) < 0.2, np.nan, rng.normal(0.0, 0.1, shape)).astype(np.float32)}
    base["elevation"][inner] = 0.0
    for name, hi, inner_hi in (("slope_deg", 60.0, 30.5), ("slope_max_deg", 60.0, 40.0), ("roughness", 0.3, 0.203),
                               ("step", 0.5, 0.203), ("roughness_paper", 0.3, 0.3)):
        v = rng.uniform(0.0, hi, shape)
        v[rng.random(shape) < 0.1] = np.nan
        v[inner] = rng.uniform(0.0, inner_hi, v[inner].shape)
        v[rng.random(shape) < 0.05] = 0.0
        base[name] = v.astype(np.float32)
    clear = rng.uniform(0.0, 2.5, shape)
    clear[rng.random(shape) < 0.3] = np.inf
    clear[rng.random(shape) < 0.1] = np.nan
    clear[inner] = np.where(rng.random(clear[inner].shape) < 0.98, np.inf, rng.uniform(0.3, 2.0, clear[inner].shape))
    base["clearance"] = clear.astype(np.float32)
    return base


def test_the_fast_mode_layers_give_the_reference_bytes():
    # Each mode's admissibility, its cost in float32 as numpy computes it, and the cheapest mode: the numba
    # passes against the numpy expressions, on random layers, for the default robot and one with zero
    # cost weights and a step limit exactly on the values.
    from sre.layers import mode_layers

    rng = np.random.default_rng(5)
    flat = RobotProfile([Mode("low", (-0.3, -0.2, 0.0), (0.3, 0.2, 0.5), max_step=0.25, w_slope=0.0,
                              w_roughness=0.0, w_step=0.0, w_clearance=0.0)])
    # Two equal modes (ties: the first is the cheapest), and a small footprint 0.5 m ahead of the base, whose
    # own cell's terms (NaN, past the limits: a cost clipped at its ceiling) count although it is not under it.
    twins = RobotProfile([Mode("a", (-0.1, -0.1, 0.0), (0.1, 0.1, 0.5)), Mode("b", (-0.1, -0.1, 0.0), (0.1, 0.1, 0.5))])
    ahead = RobotProfile([Mode("ahead", (0.4, -0.1, 0.0), (0.6, 0.1, 0.5), w_clearance=2.0)])
    for trial in range(16):
        base = _random_base(rng, (37, 53))
        base["step"][::7, ::5] = np.float32(0.25)
        spec = GridSpec.from_mapping({"size": [5.3, 3.7], "resolution": 0.1, "yaw_bins": [4, 8, 16][trial % 3]})
        robot = (default_robot(), flat, twins, ahead)[trial % 4]
        fast = mode_layers(base, robot, spec, "fast")
        ref = mode_layers(base, robot, spec, "reference")
        assert list(fast) == list(ref)
        for name in fast:
            assert fast[name].dtype == ref[name].dtype and fast[name].tobytes() == ref[name].tobytes(), name
        assert np.isfinite(fast[f"cost/{robot.modes[0].name}"]).any() and (fast["mode"] != UNKNOWN_MODE).any()
    as64 = {name: a.astype(np.float64) for name, a in base.items()}         # not float32: the numpy path
    assert all(mode_layers(as64, robot, spec, "fast")[n].tobytes() == mode_layers(as64, robot, spec, "reference")[n]
               .tobytes() for n in fast)
    with pytest.raises(ValueError, match="implementation"):
        mode_layers(base, robot, spec, "exact")


def test_the_fast_mode_layers_divide_as_numpy_does():
    # A clearance margin below float32's smallest number is 0 in float32: the margin term divides by zero.
    # numpy gives inf / NaN there; the numba pass must too (it raised ZeroDivisionError: a 500 found by the
    # service's fuzzing), with the same bytes.
    from sre.layers import mode_layers

    base = _random_base(np.random.default_rng(2), (37, 53))
    spec = GridSpec.from_mapping({"size": [5.3, 3.7], "resolution": 0.1, "yaw_bins": 4, "clearance_margin": 5e-324})
    fast = mode_layers(base, default_robot(), spec, "fast")
    with np.errstate(divide="ignore", invalid="ignore"):
        ref = mode_layers(base, default_robot(), spec, "reference")
    assert all(fast[n].tobytes() == ref[n].tobytes() for n in fast)
