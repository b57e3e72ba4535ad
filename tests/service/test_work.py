"""The worker's job in process: the answer-size estimate against sre's real layers, and the warm-up."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

import sre
from api import codec
from api.errors import InvalidRequestError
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
