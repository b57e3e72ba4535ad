"""The worker frames (service.frames): large buffers through the shared-memory arena, the rest in the pickle."""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
from dataclasses import dataclass

import numpy as np
import pytest

from service import frames
from service.worker_handles import ProcessHandle
from tests.service import _jobs

pytestmark = pytest.mark.skipif(frames.Arena.create(1 << 20) is None, reason="no memfd_create on this system")


@dataclass(frozen=True)
class Reply:
    state: dict
    body: bytes
    note: str


def _reply(scale: float = 1.0) -> Reply:
    rng = np.random.default_rng(0)
    state = {"elevation": rng.normal(size=(200, 200)) * scale, "feasible": (rng.random((16, 200, 200)) > 0.5),
             "cost": rng.random((200, 200)).astype(np.float32), "every_other": np.arange(40_000.0)[::2],
             "small": np.arange(10)}
    return Reply(state=state, body=bytes(rng.integers(0, 255, 300_000, dtype=np.uint8)), note="ok")


def _equal(a: Reply, b: Reply) -> bool:
    return (a.note == b.note and a.body == b.body and a.state.keys() == b.state.keys()
            and all(x.dtype == b.state[k].dtype and np.array_equal(x, b.state[k]) for k, x in a.state.items()))


@pytest.fixture
def arena():
    a = frames.Arena.create(32 << 20)
    yield a
    a.close()


def test_large_buffers_cross_in_the_arena_and_the_result_owns_its_memory(arena):
    sent = _reply()
    frame = arena.dumps(sent, frames.TO_SERVER)
    big = sum(x.nbytes for x in sent.state.values()) + len(sent.body)
    assert big > 1_000_000
    # the arrays' data and the body are not in the frame; the strided array (20k of 40k) is
    assert frame[:1] == b"A" and len(frame) < 200_000
    got = arena.loads(frame, frames.TO_SERVER)
    assert _equal(got, sent) and type(got.body) is bytes
    assert all(x.flags.writeable for x in got.state.values())
    # the next message overwrites the half: what was received before is a copy, unchanged
    arena.loads(arena.dumps(_reply(scale=-3.0), frames.TO_SERVER), frames.TO_SERVER)
    assert _equal(got, sent)


def test_the_halves_do_not_overlap(arena):
    job, reply = _reply(), _reply(scale=2.0)
    to_worker = arena.dumps(job, frames.TO_WORKER)
    to_server = arena.dumps(reply, frames.TO_SERVER)      # written before the job is read
    assert _equal(arena.loads(to_worker, frames.TO_WORKER), job)
    assert _equal(arena.loads(to_server, frames.TO_SERVER), reply)


def test_what_does_not_fit_goes_in_the_pickle():
    small = frames.Arena.create(1 << 20)
    try:
        sent = {"a": np.arange(300_000.0), "b": np.arange(50_000.0)}      # 2.4 MB does not fit, 400 kB does
        frame = small.dumps(sent, frames.TO_WORKER)
        assert frame[:1] == b"A" and 2_400_000 < len(frame) < 2_500_000
        got = small.loads(frame, frames.TO_WORKER)
        assert all(np.array_equal(got[k], v) for k, v in sent.items())
        tiny = small.dumps({"x": np.arange(10.0), "s": b"abc"}, frames.TO_WORKER)   # nothing worth the arena
        assert tiny[:1] == b"\x80" and pickle.loads(tiny)["s"] == b"abc"
        reply = Reply(state={}, body=b"z" * 1_500_000, note="big")       # a body larger than the half
        frame = small.dumps(reply, frames.TO_SERVER)
        assert frame[:1] == b"\x80" and len(frame) > 1_500_000
        got = small.loads(frame, frames.TO_SERVER)
        assert type(got.body) is bytes and got.body == reply.body and got.note == "big"
    finally:
        small.close()


def test_without_an_arena_a_frame_is_a_plain_pickle_and_an_arena_frame_is_refused(arena):
    sent = _reply()
    assert _equal(pickle.loads(frames.dumps(sent, None, frames.TO_WORKER)), sent)
    with pytest.raises(ValueError, match="arena"):
        frames.loads(arena.dumps(sent, frames.TO_WORKER), None, frames.TO_WORKER)


def test_a_span_outside_its_half_is_refused(arena):
    frame = arena.dumps(_reply(), frames.TO_WORKER)
    with pytest.raises(ValueError, match="outside half"):
        arena.loads(frame, frames.TO_SERVER)


def test_pages_past_the_kept_part_are_released_after_a_large_message(arena):
    sent = {"a": np.ones(3_000_000)}                       # 24 MB
    frame = arena.dumps(sent, frames.TO_SERVER)
    held = os.fstat(arena.fd).st_blocks * 512
    assert held >= 24_000_000
    got = arena.loads(frame, frames.TO_SERVER)
    assert got["a"].sum() == 3_000_000
    assert os.fstat(arena.fd).st_blocks * 512 <= frames.KEEP_BYTES + (1 << 20)


@pytest.mark.parametrize("arena_bytes", [frames.ARENA_HALF_BYTES, 0])
def test_a_spawned_worker_answers_through_its_arena_or_its_pipe(arena_bytes):
    handle = ProcessHandle(mp.get_context("spawn"), 0, arena_bytes)
    try:
        assert (handle.arena is not None) == (arena_bytes > 0)
        sent = _reply()
        for _ in range(2):                                  # the arena is reused
            info, (value, queued) = handle.exchange(_jobs.echo, (sent, 1.5))
            assert info["ok"] and queued == 1.5 and _equal(value, sent)
        info, exc = handle.exchange(_jobs.raise_value_error, ("bad scan",))
        assert not info["ok"] and isinstance(exc, ValueError) and "bad scan" in str(exc)
    finally:
        handle.kill()
        handle.proc.join(10)
        handle.close()
    assert handle.arena is None or handle.arena.fd == -1
