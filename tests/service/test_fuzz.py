"""Schemathesis over the live server's ``/openapi.json``: JSON and msgpack bodies, over 2 000 generated cases.

Every case is sent to a real server on loopback; every answer, JSON or msgpack (a msgpack
deserializer is registered, so msgpack answers are validated too), must match the published
schema: no 5xx, documented status codes, content types and headers, response bodies valid
against their schemas, and no error message that leaks a path or a stack trace.

Schema-valid ("positive") requests that the server still refuses must be refused for a rule
that JSON Schema cannot state (listed in :data:`INEXPRESSIBLE`, each a relation between two
fields or between a field and the bytes of another): any other refusal means the schema and
the server disagree, and fails the test. Three in four positive cases get ``data`` of the
length their shape needs, so that they reach the analysis. Generation is seeded
(``derandomize``).
"""

from __future__ import annotations

import base64
import collections
import json
import re
import time

import msgpack
import numpy as np
import pytest

schemathesis = pytest.importorskip("schemathesis")
hypothesis = pytest.importorskip("hypothesis")

from hypothesis import HealthCheck, Phase, given, settings  # noqa: E402
from schemathesis import GenerationMode  # noqa: E402
from schemathesis.checks import (  # noqa: E402
    content_type_conformance,
    not_a_server_error,
    response_headers_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from ._server import running_server  # noqa: E402

ANALYZE_EXAMPLES = 520          # per media type and generation mode: 4 x 520 = 2 080 cases for /v1/analyze
BODY_EXAMPLES = 130             # the same for every other operation with a body (the map endpoints): 520 each
GET_EXAMPLES = 50               # operations without a body, per generation mode
MIN_CASES = 2000
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance,
          response_headers_conformance]

INEXPRESSIBLE = [re.compile(p) for p in (
    r"^`points\.data` has \d+ bytes but shape \[\d+, \d+\] of <f[48] needs \d+$",   # len(data) = N * k * itemsize
    r"^`cloud\.data` has \d+ bytes, height \* row_step is \d+$",
    r"^`cloud\.row_step` \(\d+\) is less than width \* point_step \(\d+\)$",
    r"^field .* ends at byte \d+, past point_step \d+$",                              # offset + size <= point_step
    r"^the cloud has \d+ points, more than the limit of \d+$",                       # height * width <= max_points
    r"^unknown layer\(s\): .*; layers for this robot: ",                             # names follow the robot's modes
    r"^mode .*: extents_max must exceed extents_min on every axis",
    r"^mode .*: the body must be .* to .* m along every axis",                         # extents_max - extents_min
    r"^mode .*: its footprint reaches .* m from the base, over \d+ cells of",         # body size / grid.resolution
    r"^this server holds its maximum of \d+ maps",                                     # state, not shape
    r"^this server's maps may hold \d+ bytes",
    r"^no map .* on this server",                                                       # ids the server never made
    r"^mode names must be unique",
    r"^`r_min` \(.*\) must be < `r_max`",
    r"^the virtual plane would have about .* cells of `plane_cell`",                   # (d_box, fov, ...) / plane_cell
    r"^the cloud spans too many voxels for this voxel size$",                         # the points' extent / voxel_size
    r"^`fov_deg` \+ `head_tilt_range_deg` must be < 180",
    r"^`grid\.clearance_gap` must be < max_clearance",
    r"^`grid\.sample_spacing` must be None or a number in \[resolution/8, resolution\]",
    r"^grid of \d+ x \d+ cells exceeds \d+ cells",
    r"^`grid\.size` .*",                                                             # size or size_x / size_y
    r"^`pose|^`sensor_to_base|^`direction",                                          # rigid, finite, unit quaternion
    r"the layers asked for take \d+ bytes, more than this server's limit",
    r"^no (usable|finite) point|^`points` has no|points? left|no point",            # content, not shape
)]
LEAKS = re.compile(r"Traceback|File \"|\.py\b|/work/|/usr/|/home/|site-packages")


def _base64(obj):
    if isinstance(obj, dict):
        return {k: _base64(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_base64(v) for v in obj]
    if isinstance(obj, (bytes, bytearray)):
        return base64.b64encode(bytes(obj)).decode("ascii")
    return obj


def _fit_msgpack(obj):
    """msgpack has no integers beyond 64 bits: such a generated JSON number is sent as a float."""
    if isinstance(obj, dict):
        return {k: _fit_msgpack(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_fit_msgpack(v) for v in obj]
    if isinstance(obj, int) and not isinstance(obj, bool) and not -2**63 <= obj < 2**64:
        return float(obj)
    return obj


@schemathesis.serializer("application/msgpack")
def _to_msgpack(ctx, value):
    return msgpack.packb(_fit_msgpack(value), use_bin_type=True)


@schemathesis.deserializer("application/msgpack")
def _from_msgpack(ctx, response):
    """A msgpack answer as the JSON the schema describes (bin -> base64 string, as JSON answers carry it)."""
    return _base64(msgpack.unpackb(response.content, raw=False))


MAX_FILLED_BYTES = 1 << 20


def _consistent(case):
    """Most positive cases get `data` of the length their shape asks for (JSON Schema cannot say it), so that
    they reach the analysis: seeded floats in [-10, 10] m for points, seeded bytes for a cloud."""
    body = case.body
    if not isinstance(body, dict):
        return case
    pts, cloud = body.get("points"), body.get("cloud")
    if isinstance(pts, dict) and pts.get("dtype") in ("<f4", "<f8") and isinstance(pts.get("shape"), list) \
            and len(pts["shape"]) == 2:
        n, k = (int(v) for v in pts["shape"])
        nbytes = n * k * (4 if pts["dtype"] == "<f4" else 8)
        if n % 4 and nbytes <= MAX_FILLED_BYTES:
            values = np.random.default_rng(n * 7919 + k).uniform(-10.0, 10.0, n * k).astype(pts["dtype"])
            pts["data"] = base64.b64encode(values.tobytes()).decode("ascii")
    elif isinstance(cloud, dict) and all(isinstance(cloud.get(key), (int, float)) for key in ("height", "row_step")):
        nbytes = int(cloud["height"]) * int(cloud["row_step"])
        if nbytes <= MAX_FILLED_BYTES and int(cloud["height"]) % 4:
            data = np.random.default_rng(nbytes).integers(0, 256, nbytes, dtype=np.uint8).tobytes()
            cloud["data"] = base64.b64encode(data).decode("ascii")
    return case


def _error_of(response) -> dict | None:
    """The ``error`` map of an error answer, msgpack or JSON."""
    for decode in (lambda b: msgpack.unpackb(b, raw=False), json.loads):
        try:
            body = decode(response.content)
        except (ValueError, msgpack.UnpackException):
            continue
        return body.get("error") if isinstance(body, dict) else None
    return None


@pytest.fixture(scope="module")
def fuzz_server(tmp_path_factory):
    hypothesis.configuration.set_hypothesis_home_dir(str(tmp_path_factory.mktemp("hypothesis")))
    with running_server(workers=2, queue_size=32, request_timeout_s=30, max_points=20_000) as s:
        yield s


def test_schemathesis_over_the_openapi_schema(fuzz_server):
    url = fuzz_server.url
    schema = schemathesis.openapi.from_url(f"{url}/openapi.json")
    counts: collections.Counter[str] = collections.Counter()
    problems: list[str] = []
    refused: collections.Counter[str] = collections.Counter()
    ok = [0]
    seconds: collections.Counter[str] = collections.Counter()

    def fuzz(op, media_type, mode, examples):
        strategy = op.as_strategy(mode, media_type=media_type)
        if mode == GenerationMode.POSITIVE:
            strategy = strategy.map(_consistent)

        @given(strategy)
        @settings(max_examples=examples, deadline=None, derandomize=True, database=None,
                  phases=[Phase.explicit, Phase.generate], suppress_health_check=list(HealthCheck))
        def run_case(case):
            counts[f"{op.label} {media_type or ''} {mode.value}".replace("  ", " ")] += 1
            response = case.call(base_url=url, timeout=60)
            label = f"{op.label} [{media_type}, {mode.value}] -> {response.status_code}"
            ok[0] += response.status_code == 200 and media_type is not None
            try:
                case.validate_response(response, checks=CHECKS)
            except (Exception, BaseExceptionGroup) as exc:  # noqa: BLE001 - collected, then asserted
                problems.append(f"{label}: {str(exc).splitlines()[0]}: {response.content[:200]!r} "
                                f"(body {str(case.body)[:400]})")
            err = _error_of(response) if response.status_code >= 400 else None
            if err is not None and LEAKS.search(str(err.get("message", ""))):
                problems.append(f"{label}: the error leaks a path or a trace: {err}")
            if mode == GenerationMode.POSITIVE and 400 <= response.status_code < 500 and response.status_code != 429:
                message = str((err or {}).get("message", response.content[:200]))
                if any(p.search(message) for p in INEXPRESSIBLE):
                    refused[re.sub(r"\d+", "#", message)[:70]] += 1
                else:
                    problems.append(f"{label}: schema-valid request refused for an expressible rule: {message} "
                                    f"(body {str(case.body)[:300]})")

        try:
            run_case()
        except hypothesis.errors.Unsatisfiable:
            assert mode == GenerationMode.NEGATIVE and media_type is None   # a GET without parameters

    for result in schema.get_all_operations():
        op = result.ok()
        for media_type in op.get_request_payload_content_types() or [None]:
            for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
                t0 = time.perf_counter()
                fuzz(op, media_type, mode, GET_EXAMPLES if media_type is None
                     else ANALYZE_EXAMPLES if op.path.endswith("/analyze") else BODY_EXAMPLES)
                seconds[op.label] += time.perf_counter() - t0
    total = sum(counts.values())
    print(f"\nschemathesis: {total} cases: {dict(counts)}; answered 200: {ok[0]}\n"
          f"seconds per operation: { {k: round(v, 1) for k, v in seconds.items()} }\n"
          f"positive cases refused for inexpressible rules: {sum(refused.values())}: {dict(refused.most_common(8))}")
    assert total >= MIN_CASES, counts
    assert not problems, "\n".join(problems[:20])
