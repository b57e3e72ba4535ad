"""sre.TerrainMap: the fusion rules by hand-computed cells, then ray-cast courses with known truth."""

from __future__ import annotations

import math
import pickle
from dataclasses import replace

import numpy as np
import pytest

import sre
from sre import scenes
from sre.errors import InvalidInputError, StaleScanError
from sre.layers import GridSpec, grid_metadata, layer_names, world_to_cell
from sre.mapping import MAP_LAYERS, MapState, Observation, TerrainMap, map_layer_names
from sre.mapping._rays import rays_below
from sre.mapping.fusion import MAX_OBSERVED_COUNT, fuse, observation_variance
from tests.courses import MAP_LIDAR, cells_where, corridor, drive, straight_poses

P = sre.Params()


# --------------------------------------------------------------------------- the measurement model

def test_observation_variance_follows_range_and_incidence():
    """sigma_z^2 = sigma_r^2 sin^2(e) + (r sigma_a)^2 cos^2(e), e the ray's angle below the horizon."""
    grid = {"origin": [0.0, 0.0], "resolution": 1.0, "shape": [1, 3]}
    sensor = np.array([0.5, 0.5, 3.0])                        # above the centre of cell (0, 0)
    elev = np.array([[0.0, 0.0, 0.0]])
    p = sre.Params(range_noise=0.02, angular_noise_deg=0.5)
    v = observation_variance(grid, elev, sensor, p)
    sa = math.radians(0.5)
    for j in range(3):
        d, h = float(j), 3.0
        r2 = d * d + h * h
        expect = 0.02 ** 2 * h * h / r2 + r2 * sa ** 2 * d * d / r2
        assert v[0, j] == pytest.approx(expect, rel=1e-12)
    assert v[0, 0] == pytest.approx(0.02 ** 2)                # straight down: range noise only
    assert v[0, 2] > v[0, 1] > v[0, 0]                        # grows with range and incidence


def test_observation_variance_has_a_floor():
    g = {"origin": [0.0, 0.0], "resolution": 1.0, "shape": [1, 1]}
    v = observation_variance(g, np.zeros((1, 1)), np.array([0.5, 0.5, 1.0]), sre.Params(range_noise=0.0,
                                                                                       angular_noise_deg=0.0))
    assert v[0, 0] == pytest.approx(1e-6)


# --------------------------------------------------------------------------- rays

@pytest.fixture(params=["fast", "reference"])
def implementation(request):
    return request.param


def _below(origin, points, shape, below_z, end_margin=0.0, r=0.1, grid_origin=(0.0, 0.0), implementation="fast"):
    return rays_below(np.asarray(origin, float), np.asarray(points, float), grid_origin, r, shape,
                      np.asarray(below_z, float).ravel(), end_margin, implementation).reshape(shape)


def test_a_level_ray_flags_the_cells_whose_surface_is_above_it(implementation):
    below_z = np.full((1, 10), 0.4)                 # surfaces at 0.5 m with the 0.1 m margin
    below_z[0, 3] = 0.6
    below_z[0, 7] = 0.55
    got = _below([0.05, 0.05, 0.5], [[0.95, 0.05, 0.5]], (1, 10), below_z, implementation=implementation)
    assert np.flatnonzero(got[0]).tolist() == [3, 7]


def test_the_end_of_a_ray_never_clears(implementation):
    below_z = np.full((1, 10), 0.9)                 # every surface above the ray
    got = _below([0.05, 0.05, 0.5], [[0.95, 0.05, 0.5]], (1, 10), below_z, end_margin=0.22,
                 implementation=implementation)
    # The ray stops 0.22 m short of x = 0.95, at x = 0.73: cells 0..7 are passed, 8 and 9 are not.
    assert np.flatnonzero(got[0]).tolist() == list(range(8))
    got = _below([0.05, 0.05, 0.5], [[0.95, 0.05, 0.5]], (1, 10), below_z, end_margin=0.25,
                 implementation=implementation)
    assert np.flatnonzero(got[0]).tolist() == list(range(7))   # ends on the edge of cell 7: not entered


def test_a_diagonal_ray_visits_exactly_the_cells_it_crosses(implementation):
    below_z = np.full((4, 4), np.inf)               # every visited cell is flagged
    got = _below([0.05, 0.05, 1.0], [[0.35, 0.25, 0.0]], (4, 4), below_z, implementation=implementation)
    # From (0.05, 0.05) to (0.35, 0.25): slope 2/3; crosses x = 0.1 at y = 0.083, y = 0.1 at x = 0.125,
    # x = 0.2 at y = 0.15, y = 0.2 at x = 0.275, x = 0.3 at y = 0.217.
    assert sorted(zip(*np.nonzero(got))) == [(0, 0), (0, 1), (1, 1), (1, 2), (2, 2), (2, 3)]


def test_rays_from_outside_the_grid_and_straight_down(implementation):
    below_z = np.full((2, 2), np.inf)
    got = _below([-1.0, 0.05, 1.0], [[0.15, 0.05, 0.0]], (2, 2), below_z,
                 implementation=implementation)                          # enters at x = 0
    assert got.tolist() == [[True, True], [False, False]]
    got = _below([0.15, 0.15, 1.0], [[0.15, 0.15, 0.0]], (2, 2), np.full((2, 2), 0.5),
                 implementation=implementation)
    assert got.tolist() == [[False, False], [False, True]]                # only the cell under it
    got = _below([5.0, 5.0, 1.0], [[6.0, 6.0, 0.0]], (2, 2), below_z,
                 implementation=implementation)                          # never over the grid
    assert not got.any()
    assert not _below([0.05, 0.05, 1.0], np.empty((0, 3)), (2, 2), below_z, implementation=implementation).any()


def _random_rays(rng, trial):
    """A random grid (some cells never seen, some tall surfaces) and rays over and beside it, a share of them
    grid-aligned or axis-parallel (crossings at exact ties)."""
    rows, cols = (int(v) for v in rng.integers(1, 40, 2))
    r = [0.1, 0.05, 0.25, 1.0][trial % 4]
    go = (float(rng.choice([0.0, -1.3, 0.35])), float(rng.choice([0.0, 2.2, -0.05])))
    below_z = rng.uniform(-0.5, 2.0, rows * cols)
    below_z[rng.random(rows * cols) < [0.3, 0.95][trial % 2]] = -np.inf
    if trial % 3 == 0:
        below_z = np.round(below_z, 1)
    origin = np.array([go[0] + rng.uniform(-1, cols * r + 1), go[1] + rng.uniform(-1, rows * r + 1), rng.uniform(0, 2)])
    if trial % 5 == 0:
        origin[:2] = np.round(origin[:2] / r) * r + go          # on a cell corner
    pts = np.column_stack([go[0] + rng.uniform(-1, cols * r + 1, 300), go[1] + rng.uniform(-1, rows * r + 1, 300),
                           rng.uniform(-0.5, 2.5, 300)])
    pts[:60, :2] = np.round(pts[:60, :2] / r) * r              # ends on cell corners
    pts[60:90, 0] = origin[0]                                  # along y
    pts[90:120, 1] = origin[1]                                 # along x
    return origin, pts, go, r, (rows, cols), below_z, float(rng.choice([0.0, 0.05, 0.2]))


def test_the_block_walk_flags_the_cells_the_cell_walk_flags():
    rng = np.random.default_rng(7)
    flagged = 0
    for trial in range(120):
        args = _random_rays(rng, trial)
        fast = rays_below(*args, "fast")
        assert np.array_equal(fast, rays_below(*args, "reference")), trial
        flagged += int(fast.sum())
    assert flagged > 500                    # the rays do pass under surfaces


def test_a_ray_under_one_tall_cell_in_an_unseen_block_flags_it(implementation):
    below_z = np.full((20, 20), -np.inf)
    below_z[13, 11] = 1.0                   # one surface in the block of rows and columns 8..15
    got = _below([0.05, 1.35, 0.5], [[1.95, 1.35, 0.5]], (20, 20), below_z, implementation=implementation)
    assert sorted(zip(*np.nonzero(got))) == [(13, 11)]
    below_z[13, 11] = 0.5                   # not above the ray (z_lo = 0.5): nothing
    assert not _below([0.05, 1.35, 0.5], [[1.95, 1.35, 0.5]], (20, 20), below_z, implementation=implementation).any()


@pytest.mark.parametrize("end, seen_block, first, n", [
    ((20.0, 10.0), (slice(0, 8), slice(8, 16)), (4, 8), 11),  # leaves block (0, 0) by its x side at the corner (8, 4)
    ((10.0, 20.0), (slice(8, 16), slice(0, 8)), (8, 3), 12)])  # by its y side at the corner (4, 8)
def test_a_ray_through_a_corner_leaves_an_unseen_block_as_the_cell_walk(implementation, end, seen_block, first, n):
    # 1 m cells: every crossing time is exact, and the ray meets cell corners at exact ties (y first).
    below_z = np.full((20, 20), -np.inf)
    below_z[seen_block] = np.inf                              # every visited cell of the next block is flagged
    got = _below([0.0, 0.0, 1.0], [[end[0], end[1], 0.0]], (20, 20), below_z, r=1.0, implementation=implementation)
    cells = sorted(zip(*np.nonzero(got)))
    # From the corner it leaves the unseen block by, up to the corner it leaves the next one by (y first at each).
    assert cells[0] == first and len(cells) == n


def test_rays_shared_between_threads_flag_the_same_cells():
    from sre.mapping._rays import RAYS_PER_CHUNK, RayWork

    rng = np.random.default_rng(3)
    below_z = rng.uniform(0.0, 1.0, 40 * 40)
    n = 3 * RAYS_PER_CHUNK + 5
    pts = np.column_stack([rng.uniform(0, 4, n), rng.uniform(0, 4, n), rng.uniform(0, 1, n)])
    args = (np.array([2.0, 2.0, 1.5]), pts, (0.0, 0.0), 0.1, (40, 40), below_z, 0.05)
    one = rays_below(*args, "fast", 1)
    assert 0 < one.sum() < one.size
    for threads in (2, 3, 8):
        assert np.array_equal(rays_below(*args, "fast", threads), one)
    job = RayWork(*args)                     # a thread that joins late finds the chunks taken: the same flags
    job.work()
    job.work()
    assert np.array_equal(job.result(), one)
    part = RayWork(args[0], pts[:RAYS_PER_CHUNK], *args[2:])
    assert not np.array_equal(part.result(), one)           # the last chunks' rays flag cells of their own
    with pytest.raises(ValueError, match="implementation"):
        rays_below(*args, "exact")


# --------------------------------------------------------------------------- fusion rules, cell by cell

def _state(**cells):
    """A 1 x n state; keyword = field name -> list of n values."""
    n = len(next(iter(cells.values())))
    s = MapState.unknown((1, n))
    for name, values in cells.items():
        getattr(s, name)[0] = values
    return s


def _obs(known, elevation, variance, clearance=None, below=None, through=None, **surface):
    n = len(known)
    row = lambda v, fill: np.array([v if v is not None else [fill] * n][0], dtype=float)[None]  # noqa: E731
    surf = {k: np.full((1, n), np.nan, np.float32) for k in
            ("slope_deg", "slope_max_deg", "roughness", "roughness_paper", "relief", "rise")}
    for k, v in surface.items():
        surf[k] = np.array(v, np.float32)[None]
    return Observation(known=np.array(known)[None], elevation=row(elevation, np.nan), variance=row(variance, np.nan),
                       clearance=row(clearance, np.inf), surface=surf,
                       below=np.array(below if below is not None else [False] * n)[None],
                       through=np.array(through if through is not None else [False] * n)[None])


@pytest.fixture(params=["fast", "reference"])
def fuse_with(request):
    """:func:`fuse` by one implementation (the numba pass or the numpy rules)."""
    return lambda state, obs, stamp, params: fuse(state, obs, stamp, replace(params, implementation=request.param))


def test_kalman_update_gate_and_process_noise(fuse_with):
    p = sre.Params(height_process_noise=1e-5, change_gate=3.0)
    # Cells: 0 unknown -> takes the observation; 1 consistent -> Kalman; 2 a 0.5 m jump -> replaced;
    # 3 not observed -> unchanged.
    s = _state(elevation=[np.nan, 0.0, 0.0, 0.2], variance=[np.inf, 1e-4, 1e-4, 1e-4],
               last_seen=[np.nan, 0.0, 0.0, 0.0], overhead_z=[np.nan, np.inf, np.inf, np.inf])
    o = _obs([True, True, True, False], [0.3, 0.01, 0.5, np.nan], [2e-4, 1e-4, 1e-4, np.nan])
    new = fuse_with(s, o, 10.0, p)
    v_m = 1e-4 + 1e-5 * 10.0                       # prior variance after 10 s of process noise
    v = 1.0 / (1.0 / v_m + 1.0 / 1e-4)
    assert new.elevation[0].tolist() == pytest.approx([0.3, v * (0.01 / 1e-4), 0.5, 0.2])
    assert new.variance[0].tolist() == pytest.approx([2e-4, v, 1e-4, 1e-4])
    assert new.observed_count[0].tolist() == [1, 1, 1, 0]
    assert new.last_seen[0, :3].tolist() == [10.0] * 3 and new.last_seen[0, 3] == 0.0
    # The gate is 3 sqrt(v_m + v_o) = 3 sqrt(2e-4 + 1e-4) = 0.052 m: a 4 cm change is averaged, 6 cm replaces.
    for dz, replaced in ((0.04, False), (0.06, True)):
        one = fuse_with(_state(elevation=[0.0], variance=[v_m - 1e-4], last_seen=[0.0], overhead_z=[np.inf]),
                   _obs([True], [dz], [1e-4]), 10.0, p)
        assert bool(one.elevation[0, 0] == pytest.approx(dz)) is replaced


def test_rays_under_a_surface_replace_or_drop_it(fuse_with):
    s = _state(elevation=[0.5, 0.5, 0.0], variance=[1e-4] * 3, last_seen=[0.0] * 3, overhead_z=[np.inf] * 3,
               slope_deg=[5.0] * 3, observed_count=[4] * 3)
    o = _obs([True, False, False], [0.49, np.nan, np.nan], [1e-4, np.nan, np.nan], below=[True, True, False],
             slope_deg=[1.0, np.nan, np.nan])
    new = fuse_with(s, o, 1.0, P)
    # 0: a ray passed under it and the scan sees a surface: replaced (not averaged, though within the gate).
    assert new.elevation[0, 0] == 0.49 and new.variance[0, 0] == 1e-4 and new.slope_deg[0, 0] == 1.0
    # 1: the surface is gone and nothing was seen instead: unknown, but seen (counted).
    assert math.isnan(new.elevation[0, 1]) and math.isnan(new.slope_deg[0, 1]) and math.isnan(new.overhead_z[0, 1])
    assert new.variance[0, 1] == math.inf and new.observed_count[0, 1] == 5
    # 2: not seen at all: unchanged.
    assert (new.elevation[0, 2], new.slope_deg[0, 2], new.observed_count[0, 2]) == (0.0, 5.0, 4)


def test_surface_fields_take_the_newest_finite_value(fuse_with):
    s = _state(elevation=[0.0, 0.0], variance=[1e-4] * 2, last_seen=[0.0] * 2, overhead_z=[np.inf] * 2,
               roughness=[0.2, 0.2], slope_deg=[3.0, 3.0])
    o = _obs([True, True], [0.0, 0.5], [1e-4] * 2, roughness=[np.nan, np.nan], slope_deg=[1.0, 2.0])
    new = fuse_with(s, o, 0.1, P)
    assert new.slope_deg[0].tolist() == [1.0, 2.0]
    assert new.roughness[0, 0] == np.float32(0.2)        # fused cell: a NaN in the scan keeps the map's value
    assert math.isnan(new.roughness[0, 1])               # replaced cell: the scan's value, NaN included


def test_overhead_content_rules(fuse_with):
    # 0: the scan sees a table at 0.7 m; 1: sees nothing overhead, no line of sight through the old one;
    # 2: sees nothing overhead and saw through the old one; 3: replaced cell sees nothing; 4: not observed but
    # seen through.
    s = _state(elevation=[0.0] * 5, variance=[1e-4] * 5, last_seen=[0.0] * 5, overhead_z=[1.0] * 5)
    o = _obs([True, True, True, True, False], [0.0, 0.0, 0.0, 0.5, np.nan], [1e-4] * 4 + [np.nan],
             clearance=[0.7, np.inf, np.inf, np.inf, np.nan], through=[False, False, True, False, True])
    new = fuse_with(s, o, 0.1, P)
    assert new.overhead_z[0].tolist() == pytest.approx([0.7, 1.0, math.inf, math.inf, math.inf])


def test_observed_count_saturates(fuse_with):
    s = _state(elevation=[0.0], variance=[1e-4], last_seen=[0.0], overhead_z=[np.inf],
               observed_count=[MAX_OBSERVED_COUNT])
    assert fuse_with(s, _obs([True], [0.0], [1e-4]), 1.0, P).observed_count[0, 0] == MAX_OBSERVED_COUNT


def test_the_fast_fuse_gives_the_reference_bytes():
    # Random states and observations over every case of the rules: unknown / known cells, seen or not,
    # inside and outside the gate, rays under, lines of sight through, NaN surface values, a saturated count.
    rng = np.random.default_rng(11)
    shape = (30, 40)
    pick = lambda *choices: rng.choice(np.array(choices, dtype=float), shape)  # noqa: E731
    for trial in range(6):
        s = MapState.unknown(shape)
        s.elevation = np.where(rng.random(shape) < 0.3, np.nan, rng.normal(0.0, 0.05, shape))
        s.variance = np.where(np.isnan(s.elevation), np.inf, rng.uniform(1e-6, 1e-3, shape))
        s.last_seen = np.where(rng.random(shape) < 0.2, np.nan, rng.uniform(0.0, 8.0, shape))  # some after 6 s
        s.overhead_z = np.where(np.isnan(s.elevation), np.nan, pick(np.inf, 1.2, 0.8))
        s.observed_count = rng.choice(np.array([0, 3, MAX_OBSERVED_COUNT], dtype=np.uint16), shape)
        for name in ("slope_deg", "slope_max_deg", "roughness", "roughness_paper", "relief", "rise"):
            setattr(s, name, np.where(rng.random(shape) < 0.3, np.nan, rng.uniform(0, 30, shape)).astype(np.float32))
        known = rng.random(shape) < 0.6
        elevation = np.where(known, s.elevation + rng.normal(0.0, 0.04, shape), np.nan)
        elevation = np.where(known & np.isnan(elevation), 0.1, elevation)
        surface = {n: np.where(rng.random(shape) < 0.3, np.nan, rng.uniform(0, 30, shape)).astype(np.float32)
                   for n in ("slope_deg", "slope_max_deg", "roughness", "roughness_paper", "relief", "rise")}
        variance = np.where(known, rng.uniform(1e-6, 1e-3, shape), np.nan)
        o = Observation(known=known, elevation=elevation, variance=variance,
                        clearance=np.where(known, pick(np.inf, 0.6, np.nan), np.nan), surface=surface,
                        below=rng.random(shape) < 0.2, through=rng.random(shape) < 0.2)
        if trial == 0:      # a zero prior variance (a hand-made state): the Kalman weights divide by it, as numpy's
            s.elevation[0, :8], s.variance[0, :8], s.last_seen[0, :8] = 0.1, 0.0, 6.0
            known[0, :8], elevation[0, :8], variance[0, :8], o.below[0, :8] = True, 0.1, 1e-4, False
        p = replace(P, height_process_noise=[0.0, 1e-5][trial % 2])
        fast = fuse(s, o, 6.0, p).arrays()
        with np.errstate(divide="ignore", invalid="ignore"):
            ref = fuse(s, o, 6.0, replace(p, implementation="reference")).arrays()
        assert fast.keys() == ref.keys()
        for name in fast:
            assert fast[name].dtype == ref[name].dtype and fast[name].tobytes() == ref[name].tobytes(), name
    bad = replace(P)
    object.__setattr__(bad, "implementation", "exact")        # past Params' own check
    with pytest.raises(ValueError, match="implementation"):
        fuse(s, o, 6.0, bad)


def test_moving_shifts_by_whole_cells_and_drops_what_leaves():
    s = MapState.unknown((3, 4))
    s.elevation[:] = np.arange(12.0).reshape(3, 4)
    s.observed_count[:] = 1
    moved = s.shifted(1, -1)                  # new (i, j) = old (i + 1, j - 1)
    expect = np.full((3, 4), np.nan)
    expect[0:2, 1:4] = np.arange(12.0).reshape(3, 4)[1:3, 0:3]
    assert np.array_equal(moved.elevation, expect, equal_nan=True)
    assert moved.observed_count.tolist() == [[0, 1, 1, 1], [0, 1, 1, 1], [0, 0, 0, 0]]
    assert not np.isfinite(s.shifted(3, 0).elevation).any() and not np.isfinite(s.shifted(0, -4).elevation).any()
    assert np.array_equal(s.shifted(0, 0).elevation, s.elevation)


# --------------------------------------------------------------------------- the map's contract

@pytest.fixture(scope="module")
def short_course():
    return drive(corridor(), straight_poses(0.0, 1.0, 0.5))


def _map(**kw):
    kw = {"size": (12.0, 12.0), "resolution": 0.1, "yaw_bins": 8, **kw}
    return TerrainMap(**kw)


def _fill(m, course, upto=None):
    last = None
    for points, kw in list(course.updates())[:upto]:
        last = m.update(points, **kw)
    return last


def test_layers_have_the_analysis_names_dtypes_and_grid(short_course):
    m = _map()
    a = _fill(m, short_course)
    names = map_layer_names(m.robot)
    assert list(m.layers) == names
    assert set(names) == set(layer_names(m.robot)) | set(MAP_LAYERS)
    for name in layer_names(m.robot):
        assert m.layers[name].dtype == a.layers[name].dtype and m.layers[name].shape == a.layers[name].shape, name
    assert m.layers["observed_count"].dtype == np.uint16 and m.layers["last_seen"].dtype == np.float32
    assert m.grid == {**a.grid, "frame": "world"}
    spec = GridSpec.from_mapping({"size": [12.0, 12.0], "resolution": 0.1, "yaw_bins": 8})
    assert m.grid == grid_metadata(spec, (1.0, 0.0))     # centred on the latest base position, snapped
    counts = m.layers["observed_count"]
    assert counts.max() == 3 and set(np.unique(counts)) <= {0, 1, 2, 3}
    seen = counts > 0
    assert np.all(np.isnan(m.layers["last_seen"][~seen]))
    assert set(np.unique(m.layers["last_seen"][seen]).tolist()) <= {0.0, np.float32(0.1), np.float32(0.2)}
    known = m.layers["known"] == 1
    assert np.all(np.isfinite(m.layers["elevation"][known])) and np.all(np.isnan(m.layers["elevation"][~known]))
    assert np.all(m.layers["mode"][~known] == 255) and np.all(np.isnan(m.layers["cost"][~known]))
    assert m.stamp == pytest.approx(0.2) and m.stamp_origin == 0.0 and m.scans == 3


def test_a_new_map_is_unknown_everywhere():
    m = _map()
    assert m.stamp is None and m.scans == 0 and m.grid["origin"] == [-6.0, -6.0]
    assert not m.layers["known"].any() and np.all(m.layers["mode"] == 255)


def test_last_seen_is_relative_to_the_first_stamp(short_course):
    m = _map()
    epoch = 1.7e9                                           # a ROS stamp: float32 alone would keep 128 s steps
    for points, kw in short_course.updates():
        m.update(points, **{**kw, "stamp": epoch + kw["stamp"]})
    assert m.stamp_origin == epoch
    assert np.nanmax(m.layers["last_seen"]) == pytest.approx(0.2, abs=1e-6)


def test_a_stale_scan_is_refused_and_the_map_is_unchanged(short_course):
    m = _map()
    _fill(m, short_course, 2)
    before = {n: a.copy() for n, a in m.layers.items()}
    points, kw = list(short_course.updates())[2]
    with pytest.raises(StaleScanError, match="older than the newest") as info:
        m.update(points, **{**kw, "stamp": 0.05})
    assert isinstance(info.value, ValueError) and info.value.field == "stamp"
    assert all(np.array_equal(before[n], m.layers[n], equal_nan=True) for n in before) and m.scans == 2
    m.update(points, **{**kw, "stamp": 0.1})                # the same stamp as the newest: two sensors at once
    assert m.scans == 3
    for bad in (float("nan"), "1.0", None, True):
        with pytest.raises(InvalidInputError, match="`stamp`"):
            m.update(points, **{**kw, "stamp": bad})


def test_bad_scans_leave_the_map_unchanged(short_course):
    m = _map()
    _fill(m, short_course, 1)
    with pytest.raises(sre.EmptyCloudError):
        m.update(np.full((5, 3), np.nan), stamp=1.0)
    with pytest.raises(InvalidInputError):
        m.update(np.zeros((5, 2)), stamp=1.0)
    assert m.scans == 1 and m.stamp == 0.0


def test_same_scans_same_bytes(short_course):
    maps = [_map(), _map()]
    for m in maps:
        _fill(m, short_course)
    for name in maps[0].layers:
        assert maps[0].layers[name].tobytes() == maps[1].layers[name].tobytes(), name


def test_state_round_trip_and_pickle(short_course):
    m = _map()
    _fill(m, short_course)
    for other in (TerrainMap.from_state(m.to_state()), pickle.loads(pickle.dumps(m))):
        assert other.grid == m.grid and other.stamp == m.stamp and other.scans == m.scans
        assert all(other.layers[n].tobytes() == m.layers[n].tobytes() for n in m.layers)
    # Fusing the next scan into the copy gives what fusing it into the original gives.
    copy = TerrainMap.from_state(m.to_state())
    scan = short_course.scans[-1]
    for x in (m, copy):
        x.update(scan.points, pose=scan.base_pose, sensor_to_base=scan.sensor_to_base, stamp=0.3)
    assert all(copy.layers[n].tobytes() == m.layers[n].tobytes() for n in m.layers)
    state = m.to_state()
    state["meta"]["version"] = 99
    with pytest.raises(InvalidInputError, match="version"):
        TerrainMap.from_state(state)
    state = m.to_state()
    state["arrays"]["elevation"] = state["arrays"]["elevation"][:5]
    with pytest.raises(InvalidInputError):
        TerrainMap.from_state(state)
    with pytest.raises(InvalidInputError, match="not a terrain map state"):
        TerrainMap.from_state({"meta": {}})


def test_a_named_sensor_sets_the_scans_noise_model(short_course):
    from sre.sensors import get_sensor, params_for

    m = _map(sensor="OS1-128")
    assert m.sensor == "os1_128"
    points, kw = next(short_course.updates())
    a = m.update(points, **kw)
    expect = params_for(get_sensor("os1_128"), None)
    assert a.params.range_noise == expect.range_noise and a.sensor.name == "os1_128"
    known = m.layers["known"] == 1
    v = observation_variance(m.grid, m.state.elevation, a.sensor_origin, expect)
    assert np.allclose(m.state.variance[known], v[known], rtol=1e-12)
    assert TerrainMap.from_state(m.to_state()).sensor == "os1_128" and m.summary()["sensor"] == "os1_128"
    b = _map(sensor="os1_128").update(points, **kw, sensor="hdl32")     # one scan of another sensor
    assert b.sensor.name == "hdl32"
    with pytest.raises(sre.InvalidParameterError, match="unknown sensor"):
        _map(sensor="lidar")


def test_bad_construction_is_refused():
    with pytest.raises(sre.InvalidParameterError, match="grid.resolution"):
        TerrainMap(resolution=0.0)
    with pytest.raises(sre.InvalidParameterError, match="unknown parameter"):
        TerrainMap(params={"alpah": 0.3})
    with pytest.raises(InvalidInputError, match="`frame`"):
        TerrainMap(frame="")
    assert TerrainMap.from_spec({"size": 4, "resolution": 0.2, "clearance_gap": 0.25}).spec.clearance_gap == 0.25


# --------------------------------------------------------------------------- courses with known truth

@pytest.fixture(scope="module")
def corridor_drive():
    """Drive 6 m down a 3 m corridor, a scan every 0.5 m."""
    course = drive(corridor(), straight_poses(0.0, 6.0, 0.5))
    m = TerrainMap(size=(16.0, 16.0), resolution=0.1, yaw_bins=16)
    last = _fill(m, course)
    return m, last


def test_the_blind_zone_under_the_robot_is_filled_by_earlier_scans(corridor_drive):
    m, last = corridor_drive
    path = cells_where(m.grid, (0.0, 6.0), (-0.3, 0.3))
    near = cells_where(m.grid, (4.0, 6.0), (-0.3, 0.3))       # within 2 m of the final pose
    assert last.layers["known"][near].mean() == 0.0          # one scan sees no floor there
    assert m.layers["known"][path].mean() >= 0.98
    assert np.nanmax(np.abs(m.layers["elevation"][path])) < 0.03     # the floor, at z = 0
    slope = m.layers["slope_deg"][path]                      # the newest scan's, as one scan reads a level floor
    assert np.nanmedian(slope) < 2.5 and np.nanpercentile(slope, 95) < 5.0
    assert (m.layers["cost"][path] < 1.0).mean() >= 0.98     # and walkable
    i, j = world_to_cell(m.grid, [[6.0, 0.0]])[0]
    assert m.layers["feasible/walk"][0, i, j] == 1           # the robot's own cell


def test_walls_stay_lethal_along_the_corridor(corridor_drive):
    m, _ = corridor_drive
    wall = cells_where(m.grid, (0.0, 6.0), (1.52, 1.58)) | cells_where(m.grid, (0.0, 6.0), (-1.58, -1.52))
    known = m.layers["known"][wall] == 1
    assert known.mean() > 0.9
    assert np.all(m.layers["cost"][wall][known] == 1.0)


def test_fused_heights_are_less_noisy_than_one_scan():
    """A level floor seen 6 times from one place (turning in place): the fused error shrinks."""
    floor = scenes.flat_floor(size=30.0)
    lidar = scenes.SpinningLidar(rings=32, fov_down_deg=-30.0, fov_up_deg=10.0, azimuth_step_deg=0.4, noise_m=0.03)
    poses = [scenes.pose_matrix((0.0, 0.0, 0.0), (0.0, 0.0, 0.1 * k)) for k in range(6)]
    m = TerrainMap(size=(10.0, 10.0), resolution=0.1, yaw_bins=4)
    rms_one = []
    for points, kw in drive(floor, poses, lidar).updates():
        a = m.update(points, **kw)
        both = (a.layers["known"] == 1) & (m.layers["known"] == 1)
        rms_one.append(float(np.sqrt(np.mean(a.layers["elevation"][both] ** 2))))
    rms_map = float(np.sqrt(np.mean(m.layers["elevation"][both] ** 2)))
    assert both.sum() > 5000
    assert rms_map < 0.7 * min(rms_one), (rms_map, rms_one)
    assert np.median(m.state.variance[both]) < 0.5 * np.median(
        observation_variance(m.grid, m.layers["elevation"], a.sensor_origin, m.params)[both])


@pytest.fixture(scope="module")
def box_course():
    """A 0.6 x 0.6 x 0.5 m box 5 m ahead in the corridor for 4 scans, then taken away."""
    hall = corridor()
    box = hall.with_box("box", (5.0, -0.3, 0.0), (5.6, 0.3, 0.5))
    return drive([box] * 4 + [hall] * 4, straight_poses(0.0, 1.4, 0.2))


def test_a_box_taken_away_becomes_traversable_and_the_wall_stays_lethal(box_course):
    m = TerrainMap(size=(16.0, 16.0), resolution=0.1, yaw_bins=16)
    box = cells_where(m.grid, (5.0, 5.6), (-0.3, 0.3))        # the grid will move, recomputed below
    for k, (points, kw) in enumerate(box_course.updates()):
        m.update(points, **kw)
        box = cells_where(m.grid, (5.0, 5.6), (-0.3, 0.3))
        if k == 3:                          # the box stands: the part of its top in view, lethal for both modes
            seen = m.layers["known"][box] == 1
            assert seen.mean() > 0.5
            assert np.median(m.layers["elevation"][box][seen]) == pytest.approx(0.5, abs=0.02)
            assert np.all(m.layers["cost"][box][seen] == 1.0)
    wall = cells_where(m.grid, (4.5, 6.0), (1.52, 1.58))
    assert m.layers["known"][box].all()
    assert np.nanmax(np.abs(m.layers["elevation"][box])) < 0.03
    assert np.all(m.layers["cost"][box] < 1.0)
    i, j = world_to_cell(m.grid, [[5.3, 0.0]])[0]
    assert m.layers["feasible/walk"][:, i, j].all()           # a walking body fits where the box was
    assert m.layers["known"][wall].mean() > 0.9 and np.all(m.layers["cost"][wall][m.layers["known"][wall] == 1] == 1)


def test_a_box_put_down_becomes_lethal(box_course):
    m = TerrainMap(size=(16.0, 16.0), resolution=0.1, yaw_bins=16)
    scans = list(box_course.updates())
    for points, kw in scans[4:] + scans[:4]:                 # the empty corridor first, then the box
        m.update(points, **{**kw, "stamp": m.scans * 0.1})
    lethal = m.layers["cost"] == 1.0
    # Its front and the part of its top in view are lethal: no line along x crosses where it stands.
    for y in np.arange(-0.25, 0.26, 0.1):
        row = cells_where(m.grid, (4.9, 5.7), (y - 0.04, y + 0.04))
        assert lethal[row].any(), y
    top = cells_where(m.grid, (5.0, 5.6), (-0.3, 0.3)) & (m.layers["elevation"] > 0.4)
    assert top.sum() >= 10 and np.all(lethal[top])


def test_a_drive_longer_than_the_map_keeps_it_bounded_and_centred():
    """30 m through a 20 m map: constant memory, always centred on the robot, old cells dropped."""
    lidar = scenes.SpinningLidar(rings=24, fov_down_deg=-30.0, fov_up_deg=0.0, azimuth_step_deg=1.0, noise_m=0.01)
    course = drive(corridor(length=40.0), straight_poses(0.0, 30.0, 2.0), lidar)
    m = TerrainMap(size=(20.0, 20.0), resolution=0.2, yaw_bins=4)
    sizes = set()
    for points, kw in course.updates():
        m.update(points, **kw)
        x = kw["pose"][0, 3]
        sizes.add(m.nbytes)
        assert m.grid == grid_metadata(m.spec, (x, 0.0))
        start = cells_where(m.grid, (-0.5, 0.5), (-1.0, 1.0))
        if x >= 12.0:                                        # the start has left the window
            assert not start.any()
    assert len(sizes) == 1 and sizes.pop() < 64 * 2 ** 20
    assert m.layers["known"][cells_where(m.grid, (20.0, 30.0), (-1.0, 1.0))].mean() > 0.95
    assert m.scans == 16 and m.grid["origin"] == [20.0, -10.0]


def test_seen_through_tests_centres_first_with_the_same_cells_as_all_five():
    """``_seen_through`` tests the four quarter-cell points only where the centre passes: same cells as all five."""
    from sre._visibility import cone_counts

    scene = scenes.table(height=2.0, size=(3.0, 3.0))          # a top above the sensor: overhead content
    scan = scene.scan(MAP_LIDAR, seed=3, with_seen_area=False)
    m = _map()
    for k in range(4):                       # one scan from moving poses: tables (overhead content) all over
        pose = scenes.pose_matrix((0.3 * k, 0.1 * k, 0.0), (0.0, 0.0, 0.2 * k))
        m.update(scan.points, pose=pose, sensor_to_base=scan.sensor_to_base, stamp=float(k))
    before = pickle.loads(pickle.dumps(m))
    gone = scene.without("table_top", "table_legs").scan(MAP_LIDAR, seed=4, with_seen_area=False)
    a = m.update(gone.points, pose=np.eye(4), sensor_to_base=gone.sensor_to_base, stamp=5.0)   # and then none
    state = before._moved_to(a.grid["origin"])
    ask = np.isfinite(state.overhead_z) & np.isfinite(state.elevation)
    got = before._seen_through(a, state, ask)
    ii, jj = np.nonzero(ask)
    r, (ox, oy), q = m.spec.resolution, a.grid["origin"], 0.025
    offsets = np.array([[0.0, 0.0], [-q, -q], [-q, q], [q, -q], [q, q]])
    pts = np.stack([ox + (jj[:, None] + 0.5) * r + offsets[None, :, 0],
                    oy + (ii[:, None] + 0.5) * r + offsets[None, :, 1],
                    np.repeat(state.overhead_z[ii, jj][:, None], 5, axis=1)], axis=-1)
    n, _, far, _ = cone_counts(a.cloud_world, a.sensor_origin, pts.reshape(-1, 3), P.visibility_cone_deg,
                               P.visibility_tolerance, "reference")
    past = ((n > 0) & (far > 0.5 * n)).reshape(-1, 5).all(axis=1)
    want = np.zeros_like(got)
    want[ii[past], jj[past]] = True
    assert 0 < want.sum() < ask.sum() and np.array_equal(got, want)


def test_seen_through_needs_the_centre_and_all_four_quarter_points():
    """By hand: returns 3 m beyond a cell's overhead content straight through its centre, and returns short of it
    2.5 deg to one side, inside the cone of the quarter point on that side only: the centre alone would pass."""
    from types import SimpleNamespace

    m = _map()
    ox, oy = m.grid["origin"]
    i, j = world_to_cell(m.grid, np.array([[2.05, 0.05]]))[0]
    centre = np.array([ox + (j + 0.5) * 0.1, oy + (i + 0.5) * 0.1, 2.0])
    origin = np.array([0.0, 0.0, 1.7])
    u = (centre - origin) / np.linalg.norm(centre - origin)
    side = np.cross(u, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    off = np.cos(np.radians(2.5)) * u + np.sin(np.radians(2.5)) * side
    if side @ [1.0, 1.0, 0.0] < 0:                                 # any side works; keep it deterministic
        off = np.cos(np.radians(2.5)) * u - np.sin(np.radians(2.5)) * side
    cloud = np.concatenate([np.repeat([origin + 5.0 * u], 3, axis=0), np.repeat([origin + 1.0 * off], 5, axis=0)])
    overhead = np.full(m.spec.shape, np.inf)
    overhead[i, j] = 2.0
    ask = np.zeros(m.spec.shape, dtype=bool)
    ask[i, j] = True
    state = SimpleNamespace(overhead_z=overhead)
    for pts, want in ((cloud[:3], True), (cloud, False)):
        a = SimpleNamespace(grid=m.grid, cloud_world=pts, sensor_origin=origin, params=P)
        assert bool(m._seen_through(a, state, ask)[i, j]) is want


def test_threads_do_not_change_a_map_with_overhead_content(monkeypatch):
    # With threads > 1 the rays under surfaces run beside the lines of sight to overhead content: the same map.
    import sre.mapping.terrain_map as tm

    side = []
    real = tm.ThreadPoolExecutor
    monkeypatch.setattr(tm, "ThreadPoolExecutor", lambda *a, **k: side.append(1) or real(*a, **k))
    scene = scenes.table(height=2.0, size=(3.0, 3.0))          # a top above the sensor: overhead content
    scan = scene.scan(MAP_LIDAR, seed=3, with_seen_area=False)
    gone = scene.without("table_top", "table_legs").scan(MAP_LIDAR, seed=4, with_seen_area=False)
    maps = {t: _map(params={"threads": t}) for t in (1, 2)}
    for t, m in maps.items():
        for k in range(4):
            pose = scenes.pose_matrix((0.3 * k, 0.1 * k, 0.0), (0.0, 0.0, 0.2 * k))
            m.update(scan.points, pose=pose, sensor_to_base=scan.sensor_to_base, stamp=float(k))
        m.update(gone.points, pose=np.eye(4), sensor_to_base=gone.sensor_to_base, stamp=5.0)
    one, two = (maps[t].to_state()["arrays"] for t in (1, 2))
    assert np.isfinite(one["overhead_z"]).any() and side     # a side thread shared the rays at least once
    assert one.keys() == two.keys() and all(one[k].tobytes() == two[k].tobytes() for k in one)


def test_a_map_fused_without_the_scans_own_mode_layers_is_the_same(short_course):
    # scan_layers=False (the service's map endpoint): each scan's analysis skips the modes' feasibility
    # and costs, which fusion does not read; the map's state and layers are the same bytes.
    from sre.layers import SURFACE_LAYER_NAMES

    full, lean = _map(), _map()
    for points, kw in short_course.updates():
        a = full.update(points, **kw)
        b = lean.update(points, **kw, scan_layers=False)
        assert tuple(b.layers) == SURFACE_LAYER_NAMES and "feasible/walk" in a.layers
        assert all(a.layers[n].tobytes() == b.layers[n].tobytes() for n in SURFACE_LAYER_NAMES)
        assert b.recommended_mode == a.recommended_mode and b.layer_terms.keys() == a.layer_terms.keys()
    one, two = full.to_state()["arrays"], lean.to_state()["arrays"]
    assert one.keys() == two.keys() and all(one[k].tobytes() == two[k].tobytes() for k in one)
    assert all(full.layers[n].tobytes() == lean.layers[n].tobytes() for n in full.layers)
