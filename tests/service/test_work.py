"""The worker's job in process: the answer-size estimate against sre's real layers, and the warm-up."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

import sre
from api import codec
from api.errors import APIError, InvalidRequestError
from service.work import Job, layer_bytes, run_job, warm_up, warm_up_points
from sre.layers import GridSpec, layer_names


@pytest.mark.parametrize("grid", [{"size": [3, 2], "resolution": 0.25, "yaw_bins": 6}, None])
def test_layer_bytes_matches_the_layers_sre_makes(grid):
    a = sre.analyze(warm_up_points(), grid=grid)
    names = layer_names(sre.default_robot())
    assert list(a.layers) == names
    assert layer_bytes(GridSpec.from_mapping(grid), names) == sum(a.layers[n].nbytes for n in names)


def _job(body: dict, limit: int = 2**30, response_type: str = codec.MSGPACK) -> Job:
    return Job(msgpack.packb(body), codec.MSGPACK, response_type, 10_000, limit, 1.5)


def test_answer_over_the_limit_is_refused_before_the_analysis():
    body = {"points": codec.encode_array(warm_up_points(), binary=True), "grid": {"size": [4, 4], "resolution": 0.1}}
    rows = cols = 40
    need = rows * cols * (8 * 4 + 2) + 2 * (16 * rows * cols + 4 * rows * cols)   # 8 float + 2 uint8 + per mode
    assert run_job(_job(body, limit=need)).timings_ms["queue"] == 1.5
    with pytest.raises(InvalidRequestError, match=f"take {need} bytes") as info:
        run_job(_job(body, limit=need - 1))
    assert info.value.field == "grid"
    with pytest.raises(InvalidRequestError, match="take"):        # base64 is 4/3 larger
        run_job(_job(body, limit=need, response_type=codec.JSON))


def test_warm_up_lists_the_defaults():
    d = warm_up()
    assert d["layers"] == layer_names(sre.default_robot())
    assert d["grid"]["resolution"] == 0.1 and d["robot"]["modes"][0]["name"] == "walk"
    assert np.isfinite(d["warm_up_ms"])


def _extreme_body(params):
    pts = np.random.default_rng(0).uniform(-5, 5, (500, 3))
    pts[:, 2] = -1.7
    return msgpack.packb({"points": codec.encode_array(pts, binary=True), "params": params,
                          "grid": {"size": [4.0, 4.0], "resolution": 0.2, "yaw_bins": 4}})


@pytest.mark.parametrize("params", [{"plane_cell": 1e-9}, {"d_box": 1e12}, {"d_box": 3.3e16, "max_ground_gap": 3.3e16}])
def test_a_virtual_plane_too_large_to_allocate_is_a_parameter_error(params):
    """Found by the fuzzing: schema-valid parameters whose virtual plane cannot be allocated (a 413 until then)
    are refused before any work, naming the rule (a 422 from the app)."""
    with pytest.raises(sre.InvalidParameterError, match=r"the virtual plane would have about .* cells") as exc:
        run_job(Job(_extreme_body(params), codec.MSGPACK, codec.MSGPACK, 10_000, 10**8, 0.0))
    assert exc.value.field == "plane_cell"


@pytest.mark.parametrize("error", [MemoryError(), ValueError("array is too big; `arr.size * arr.dtype.itemsize` is "
                                                             "larger than the maximum possible size.")])
def test_an_allocation_that_cannot_be_made_is_a_413_not_a_crash(monkeypatch, error):
    def refuse(*args, **kwargs):
        raise error

    monkeypatch.setattr(sre, "analyze", refuse)
    with pytest.raises(APIError) as exc:
        run_job(Job(_extreme_body({}), codec.MSGPACK, codec.MSGPACK, 10_000, 10**8, 0.0))
    assert (exc.value.status, exc.value.code) == (413, "too_many_points")


def test_a_grid_side_beyond_any_cell_limit_is_a_422_before_sre_overflows():
    body = msgpack.packb({"points": codec.encode_array(np.zeros((3, 3)), binary=True), "grid": {"size": [1e308, 1.0]}})
    with pytest.raises(InvalidRequestError, match=r"`grid.size` must be at most 1e\+07 m"):
        run_job(Job(body, codec.MSGPACK, codec.MSGPACK, 10, 10**8, 0.0))
