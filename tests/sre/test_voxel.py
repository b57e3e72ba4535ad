import numpy as np
import pytest

from sre.errors import EmptyCloudError, InvalidInputError
from sre import voxel as vx
from sre.voxel import range_filter, range_mask, voxel_filter


def test_round_mode_gives_lattice_points_and_dedupes():
    v = 0.02
    pts = np.array([[0.011, 0.0, 0.0], [0.029, 0.001, 0.0], [0.1, 0.1, 0.1]])
    r = voxel_filter(pts, v, "round")
    np.testing.assert_allclose(r.points, [[0.02, 0.0, 0.0], [0.1, 0.1, 0.1]], atol=1e-12)
    np.testing.assert_array_equal(r.counts, [2, 1])
    np.testing.assert_array_equal(r.voxel_of_point, [0, 0, 1])


def test_centroid_mode_is_the_mean_of_each_voxel():
    pts = np.array([[0.011, 0.0, 0.0], [0.029, 0.004, 0.0], [0.5, 0.5, 0.5]])
    r = voxel_filter(pts, 0.02, "centroid")
    np.testing.assert_allclose(r.points[0], [0.02, 0.002, 0.0])
    np.testing.assert_allclose(r.distance[:2], np.linalg.norm(pts[:2] - r.points[0], axis=1))


@pytest.mark.parametrize("v", [0.02, 0.05])
def test_uniform_points_round_distance_statistics(v):
    # SPEC §1: for uniform points, the mean distance to the lattice point is about 0.48 v, max <= 0.87 v.
    rng = np.random.default_rng(1234)
    pts = rng.uniform(-1, 1, size=(200_000, 3))
    r = voxel_filter(pts, v, "round")
    assert r.distance.mean() == pytest.approx(0.4803 * v, rel=0.01)
    assert r.distance.max() <= np.sqrt(3) / 2 * v + 1e-12
    assert r.distance.min() >= 0
    # Lattice: every representative is a multiple of v.
    np.testing.assert_allclose(r.points / v, np.round(r.points / v), atol=1e-9)
    assert len(np.unique(np.round(r.points / v).astype(int), axis=0)) == len(r.points)


@pytest.mark.parametrize("mode", ["centroid", "round"])
def test_the_fast_path_equals_the_reference_bit_for_bit(mode):
    rng = np.random.default_rng(11)
    clouds = [rng.uniform(-3, 3, size=(20_000, 3)) * [1, 1, 0.2],             # several points per voxel
              rng.normal(0, 5, size=(3_000, 3)) + [100.0, -40.0, 2.0],        # sparse, far from the origin
              np.repeat(rng.uniform(-1, 1, size=(50, 3)), 7, axis=0),         # exact duplicates
              np.array([[0.3, -0.2, 1.0]]),                                   # one point
              rng.uniform(-1e3, 1e3, size=(5_000, 3)),                        # 2^42 keys: 4 radix passes
              np.vstack([rng.uniform(-1, 1, size=(4_000, 3)), [[40.0, 0, 0]]])]  # one far outlier
    for pts in clouds:
        fast = voxel_filter(pts, 0.05, mode, "fast")
        ref = voxel_filter(pts, 0.05, mode, "reference")
        for name in ("points", "counts", "voxel_of_point", "distance"):
            got, want = getattr(fast, name), getattr(ref, name)
            assert got.dtype == want.dtype and got.tobytes() == want.tobytes(), name
    with pytest.raises(ValueError, match="implementation"):
        voxel_filter(clouds[-1], 0.05, mode, "slow")


@pytest.mark.parametrize("n_keys", [1, 2, 2047, 2048, 2049, 3 * 2**22 + 5, 2**40, 2**62 - 1])
def test_the_radix_order_is_numpys_stable_argsort(n_keys):
    rng = np.random.default_rng(n_keys % 1000)
    for n in (0, 1, 5, 3000):
        key = rng.integers(0, n_keys, size=n, dtype=np.int64)
        key[: n // 3] = key[0] if n else 0                      # many equal keys: stability matters
        np.testing.assert_array_equal(vx._stable_order_kernel(key, n_keys), np.argsort(key, kind="stable"))


@pytest.mark.parametrize("pts, v", [
    (np.array([[0.0, 0.0, 0.0], [1e4, 1e4, 1e4]]), 1e-4),        # the keys' span
    (np.array([[1e3, 0.0, 0.0], [0.0, 0.0, 0.0]]), 1e-20),       # an index beyond int64 (it wrapped, merging voxels)
    (np.array([[1e-300, 0.0, 0.0]]), 5e-324),
])
def test_a_cloud_spanning_too_many_voxels_is_refused_on_both_paths(pts, v):
    for implementation in ("fast", "reference"):
        with pytest.raises(InvalidInputError, match="too many voxels") as err:
            voxel_filter(pts, v, implementation=implementation)
        assert err.value.field == "voxel_size"


def test_range_filter_equals_the_reference_bit_for_bit():
    rng = np.random.default_rng(3)
    pts = rng.normal(0.0, 40.0, size=(20_000, 3))
    pts[rng.integers(0, len(pts), 200), rng.integers(0, 3, 200)] = np.nan
    pts[rng.integers(0, len(pts), 50), 1] = -np.inf
    pts[:4] = [[3.0, 4.0, 0.0], [0.0, 0.0, 50.0], [0.6, 0.8, 0.0], [0.0, 0.0, 0.0]]   # r = 5, 50, 1, 0: the limits
    c, s = np.cos(0.7), np.sin(0.7)
    T = np.array([[c, -s, 0.0, 1.7], [s * 0.9, c * 0.9, -0.43589, -3.1], [s * 0.43589, c * 0.43589, 0.9, 0.4],
                  [0, 0, 0, 1.0]])
    for r_min, r_max in ((1.0, 50.0), (5.0, 5.0), (0.0, np.inf)):
        fast, ref = range_filter(pts, r_min, r_max, T), range_filter(pts, r_min, r_max, T, "reference")
        finite, kept = range_mask(pts, r_min, r_max)
        assert fast[2] == ref[2] == int(finite.sum())
        assert len(fast[0]) == int(kept.sum())
        for got, want in zip(fast[:2], ref[:2]):
            assert got.shape == want.shape and got.tobytes() == want.tobytes()
        np.testing.assert_array_equal(fast[0], pts[kept])
        np.testing.assert_allclose(fast[1], pts[kept] @ T[:3, :3].T + T[:3, 3], rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="implementation"):
        range_filter(pts, 1.0, 2.0, T, "slow")


def test_range_mask_counts_nonfinite_and_out_of_range():
    pts = np.array([[1.0, 0, 0], [np.nan, 0, 0], [0.01, 0, 0], [200.0, 0, 0], [np.inf, 1, 1]])
    finite, kept = range_mask(pts, 0.1, 100.0)
    np.testing.assert_array_equal(finite, [True, False, True, True, False])
    np.testing.assert_array_equal(kept, [True, False, False, False, False])


def test_errors():
    with pytest.raises(InvalidInputError, match=r"shape \(N, 3\)"):
        voxel_filter(np.zeros((5, 2)), 0.1)
    with pytest.raises(InvalidInputError, match="voxel_size"):
        voxel_filter(np.zeros((5, 3)), 0.0)
    with pytest.raises(EmptyCloudError):
        voxel_filter(np.zeros((0, 3)), 0.1)
    with pytest.raises(InvalidInputError, match="mode"):
        voxel_filter(np.zeros((5, 3)), 0.1, "median")
