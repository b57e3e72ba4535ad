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


_WIRE_CHILD = r"""
import json
import numpy as np
import sre
from sre import _numba as kn
from api import codec
from api.example_scan import example_points
from service.map_work import MapScanJob, run_map_scan
from service.work import Job, run_job, warm_up
warm_up()
warmed = set(kn.JIT_CALLS)
kn.JIT_CALLS.clear()
scan = {"points": codec.encode_array(example_points().astype(np.float64), binary=True),
        "sensor_to_base": {"position": [0.0, 0.0, 1.7], "rpy": [0.0, 0.0, 0.0]}}
grid = {"size": [6.0, 6.0], "resolution": 0.1, "yaw_bins": 8}
answer = codec.loads(run_job(Job(codec.dumps({**scan, "grid": grid}, codec.MSGPACK), codec.MSGPACK, codec.MSGPACK,
                                 10**7, 1 << 30, 0.0)).body, codec.MSGPACK)
state = sre.TerrainMap.from_spec(grid).to_state()
run_map_scan(MapScanJob("m", state, codec.dumps({**scan, "stamp": 0.0}, codec.MSGPACK), codec.MSGPACK, codec.MSGPACK,
                        10**7, 1 << 30, 0.0))
print(json.dumps({"new": sorted(map(repr, set(kn.JIT_CALLS) - warmed)), "warmed": len(warmed),
                  "mode": answer["recommended_mode"]}))
"""


def test_the_warm_up_calls_every_kernel_of_a_request_from_the_wire():
    """Found trying the service from outside: a request's points arrive read-only (decoded from the wire), a
    signature of their own that neither the warm-up (writeable points) nor the ahead-of-time build had, so every
    worker's first request imported numba and loaded the kernel: 340 ms instead of 30. On numba's JIT (no
    compiler for the ahead-of-time build) the warm-up must have called every (kernel, signature) a request calls."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    env = {**os.environ, "SRE_KERNELS": "jit", "SRE_KERNELS_RECORD": "1"}
    run = subprocess.run([sys.executable, "-c", _WIRE_CHILD], env=env, cwd=Path(__file__).resolve().parents[2],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    out = json.loads(run.stdout.strip().splitlines()[-1])
    assert out["warmed"] > 30 and out["mode"] == "walk"
    assert out["new"] == [], "a request called kernels the worker's warm-up did not"
