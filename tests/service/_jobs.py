"""Jobs for the pool tests: small top-level functions a spawned worker can unpickle (no numpy)."""

from __future__ import annotations

import importlib
import os
import time

MARKER_ENV = "SRE_TEST_FAIL_START_MARKER"
"""While the file this variable names exists, :func:`warm_up_or_fail` raises an ImportError."""


def echo(value: object, queued_ms: float) -> tuple[object, float]:
    return value, queued_ms


def pid() -> int:
    return os.getpid()


def sleep_then(seconds: float, value: object) -> object:
    time.sleep(seconds)
    return value


def die(status: int) -> None:          # a native crash in a worker, as open3d could have
    os._exit(status)


def raise_value_error(message: str) -> None:
    raise ValueError(message)


def warm_up() -> str:
    return f"warm {os.getpid()}"


def warm_up_or_fail() -> str:
    """An import failure in the spawned process, while the marker file exists."""
    marker = os.environ.get(MARKER_ENV, "")
    if marker and os.path.exists(marker):
        importlib.import_module("sre_test_module_that_does_not_exist")   # ModuleNotFoundError
    return warm_up()


def allocate(nbytes: int) -> int:
    """Touch `nbytes` of fresh memory (its peak shows in the worker's measurement)."""
    block = bytearray(nbytes)
    for i in range(0, nbytes, 4096):
        block[i] = 1
    return len(block)
