"""service.memory: the limit from cgroup v1 / v2 trees (built in tmp_path), the budget, the estimate's inputs."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from api import codec
from api.errors import PayloadTooLargeError
from service.memory import CGROUP_SHARE, HOST_SHARE, MODEL, default_budget, memory_limit
from service.work import estimate_job_bytes, layer_bytes
from sre.layers import GridSpec


def _write(path, text):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def test_cgroup_v2_limit_is_the_smallest_on_the_path(tmp_path):
    root = tmp_path / "cg"
    _write(root / "cgroup.controllers", "cpu memory\n")
    _write(root / "kubepods" / "memory.max", "2147483648\n")
    _write(root / "kubepods" / "pod1" / "memory.max", "max\n")
    _write(tmp_path / "self_cgroup", "0::/kubepods/pod1\n")
    _write(tmp_path / "meminfo", "MemTotal:       24000000 kB\n")
    assert memory_limit(root, tmp_path / "self_cgroup", tmp_path / "meminfo") == (2**31, "cgroup")


def test_cgroup_v1_limit_inside_a_container_whose_hierarchy_is_mounted_at_its_own_group(tmp_path):
    root = tmp_path / "cg"
    _write(root / "memory" / "memory.limit_in_bytes", "1073741824\n")     # the container's own group
    _write(tmp_path / "self_cgroup", "4:memory:/docker/abc\n2:cpu:/docker/abc\n")
    assert memory_limit(root, tmp_path / "self_cgroup", tmp_path / "nowhere") == (2**30, "cgroup")


def test_no_cgroup_limit_falls_back_to_the_host(tmp_path):
    root = tmp_path / "cg"
    _write(root / "memory" / "memory.limit_in_bytes", "9223372036854771712\n")   # v1's "unlimited"
    _write(tmp_path / "self_cgroup", "4:memory:/\n")
    _write(tmp_path / "meminfo", "MemTotal:       1000 kB\nMemFree: 5 kB\n")
    assert memory_limit(root, tmp_path / "self_cgroup", tmp_path / "meminfo") == (1024000, "host")
    assert memory_limit(root, tmp_path / "self_cgroup", tmp_path / "nowhere") == (None, "unknown")


def test_default_budget_is_a_share_of_the_limit_less_the_idle_footprint():
    idle = [100]
    budget = default_budget(10_000, "cgroup", lambda: idle[0])
    assert budget() == int(CGROUP_SHARE * 10_000) - 100
    idle[0] = 500                                   # the workers grew: the budget follows
    assert budget() == int(CGROUP_SHARE * 10_000) - 500
    assert default_budget(10_000, "host", lambda: 0)() == int(HOST_SHARE * 10_000)
    assert default_budget(None, "unknown", lambda: 0)() is None


def _body(n, binary=True, **extra):
    req = {"points": codec.encode_array(np.zeros((n, 3), "<f4"), binary=binary), **extra}
    return msgpack.packb(req) if binary else codec.dumps(req, codec.JSON)


def test_the_estimate_uses_the_peeked_points_grid_modes_and_layers():
    grid = {"size": [20.0, 10.0], "resolution": 0.1, "yaw_bins": 8}
    body = _body(1000, grid=grid, layers=["cost"], robot=[{"name": "a", "size": [1, 1, 1]}])
    n, est = estimate_job_bytes(body, codec.MSGPACK, codec.MSGPACK, max_points=10**6)
    spec = GridSpec.from_mapping(grid)
    expected = MODEL.estimate(points=1000, cells=200 * 100, yaw_bins=8, modes=1, body_bytes=len(body),
                              json_body=False, answer_bytes=layer_bytes(spec, ["cost"]))
    assert n == 1000 and est == expected
    # More points, a bigger grid, JSON: each costs more.
    assert estimate_job_bytes(_body(2000, grid=grid, layers=["cost"]), codec.MSGPACK, codec.MSGPACK,
                              max_points=10**6)[1] > est
    _, big = estimate_job_bytes(_body(1000, grid={"size": [100.0, 100.0], "resolution": 0.1}), codec.MSGPACK,
                                codec.MSGPACK, max_points=10**6)
    assert big > est + 1_000_000 * MODEL.per_cell


def test_invalid_small_keys_are_estimated_with_the_defaults():
    good = estimate_job_bytes(_body(10), codec.MSGPACK, codec.MSGPACK, max_points=100)[1]
    bad = estimate_job_bytes(_body(10, grid={"resolution": -1}, robot="walk", layers=[1]), codec.MSGPACK,
                             codec.MSGPACK, max_points=100)[1]
    assert abs(bad - good) < 100      # the same but for the body's few bytes


def test_too_many_points_is_refused_from_the_peek_as_the_worker_would():
    with pytest.raises(PayloadTooLargeError, match="`points` has 101 points, more than the limit of 100") as exc:
        estimate_job_bytes(_body(101, binary=False), codec.JSON, codec.JSON, max_points=100)
    assert exc.value.code == "too_many_points" and exc.value.field == "points"


def test_a_worker_trims_at_its_first_job_and_after_a_large_one_only(monkeypatch):
    # service.worker.JobMemory: freed memory stays for the next job; the heap goes back to the system
    # (keeping the triangulations' lent buffers) only when the anonymous memory grew past the slack.
    from service import worker

    anon = [100 * 2**20]
    trims = []
    monkeypatch.setattr(worker.JobMemory, "status", staticmethod(lambda: {"RssAnon": anon[0]}))
    monkeypatch.setattr(worker, "release_freed_memory", lambda keep, *, scratch: trims.append((keep, scratch)))
    mem = worker.JobMemory()
    assert mem.settle() and trims == [(worker.DEFAULT_PAD_BYTES, False)]
    anon[0] += worker.SETTLE_SLACK_BYTES                       # at the slack: kept
    assert not mem.settle() and len(trims) == 1
    anon[0] += 1                                               # past it: trimmed, and the new level counts
    assert mem.settle() and len(trims) == 2 and mem.settled == anon[0]
    anon[0] -= 10 * 2**20
    assert not mem.settle() and len(trims) == 2


def test_release_can_keep_the_lent_buffers():
    from sre import allocator

    allocator.release_freed_memory()
    with allocator.scratch(1000):
        pass
    allocator.release_freed_memory(0, scratch=False)
    assert len(allocator._scratch) == 1
    allocator.release_freed_memory(0)
    assert allocator._scratch == []
