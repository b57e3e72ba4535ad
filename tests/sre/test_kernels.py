"""The kernels' two builds (:mod:`sre._numba`): argument keys, the ahead-of-time build's checks, rows on threads.

The ahead-of-time build (``scripts/build_kernels.py``, run by ``scripts/precompile.py`` as ``make
test`` does) is checked from a fresh process: an analysis there imports no numba, calls no kernel
through the JIT, and gives the same result, bit for bit, as the JIT.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from sre import _numba as kn

ROOT = Path(__file__).resolve().parents[2]


# --- argument keys: value_key (no numba) must say what numba.typeof says ---

def _values():
    a = np.arange(12.0).reshape(3, 4)
    ro = np.arange(5, dtype=np.int64)
    ro.flags.writeable = False
    unaligned = np.frombuffer(b"\0" + bytes(24), dtype=np.float64, offset=1)   # e.g. a decoded message
    return [unaligned,
        a, np.asfortranarray(a), a[:, ::2], a[0], a.T, np.zeros(0), np.zeros((0, 3), dtype=np.int64), ro,
        np.zeros(3, dtype=np.bool_), np.zeros(3, dtype=np.uint16), np.zeros(3, dtype=np.int32),
        np.zeros((2, 2), dtype=np.float32), np.zeros(4, dtype=np.uint8),
        True, False, 3, -(1 << 62), (1 << 63) + 5, 2.5, np.float64(1.0), np.float32(1.0), np.int64(3),
        np.int32(3), np.uint64(3), np.uint16(3), np.bool_(True),
        (1, 2), (1.0, 2), (a, a), None,
    ]


@pytest.mark.parametrize("value", _values(), ids=lambda v: type(v).__name__)
def test_value_key_is_numbas_type(value):
    numba = pytest.importorskip("numba")
    assert kn.value_key((value,)) == (kn.type_key(numba.typeof(value)),)
    assert kn.type_key(kn.key_type(kn.type_key(numba.typeof(value)))) == kn.type_key(numba.typeof(value))


def test_value_key_refuses_what_it_cannot_type():
    for value in ([1, 2], {"a": 1}, np.zeros(2, dtype=">f8"), np.zeros(2, dtype=[("x", "<f8")]), "text"):
        with pytest.raises(TypeError):
            kn.value_key((value,))


def test_a_kernel_fills_in_its_defaults():
    calls = []

    def f(a, b=2.0, c=3):  # pragma: no cover - never compiled here
        return a + b + c

    k = kn.Kernel(f, {})
    k._aot = {(("<f8", 1, "C", True), "float64", "int64"): lambda *args: calls.append(args) or 0.0}
    x = np.zeros(2)
    k(x)
    k(x, 5.0)
    assert [c[1:] for c in calls] == [(2.0, 3), (5.0, 3)]
    kn._REGISTRY.pop(k.name, None)


# --- the build's checks ---

@pytest.fixture
def fake_index(tmp_path, monkeypatch):
    """An index file of our own; the loaded build is forgotten before and after."""
    path = tmp_path / "_aot_index.json"
    monkeypatch.setattr(kn, "AOT_INDEX", path)
    kn._reset_for_tests()
    yield path
    kn._reset_for_tests()


def _status(monkeypatch, setting=None):
    if setting is None:
        monkeypatch.delenv("SRE_KERNELS", raising=False)
    else:
        monkeypatch.setenv("SRE_KERNELS", setting)
    kn._reset_for_tests()
    return kn.kernel_status()


def test_no_build_falls_back_to_the_jit(fake_index, monkeypatch):
    st = _status(monkeypatch)
    assert st["aot"] is False and st["reason"].startswith("not built")


@pytest.mark.parametrize("field", ["cpu", "numpy", "python", "format"])
def test_a_build_for_another_machine_or_python_is_not_used(fake_index, monkeypatch, field):
    index = {**kn.build_identity(), "kernels": {}}
    index[field] = "something else"
    fake_index.write_text(json.dumps(index))
    st = _status(monkeypatch)
    assert st["aot"] is False and field in st["reason"]


def test_a_build_of_other_sources_is_stale(fake_index, monkeypatch):
    index = {**kn.build_identity(), "kernels": {}}
    index["sources"] = {**index["sources"], "_delaunay.py": "0" * 32}
    fake_index.write_text(json.dumps(index))
    st = _status(monkeypatch)
    assert st["aot"] is False and st["reason"].startswith("stale") and "_delaunay.py" in st["reason"]
    with pytest.raises(RuntimeError, match="SRE_KERNELS=aot"):
        _status(monkeypatch, "aot")


def test_sre_kernels_jit_ignores_a_build(fake_index, monkeypatch):
    fake_index.write_text(json.dumps({**kn.build_identity(), "kernels": {}}))
    assert _status(monkeypatch, "jit")["aot"] is False
    st = _status(monkeypatch)                    # the same index without the setting: used if the module imports
    assert st["aot"] or st["reason"].startswith("the extension does not import")


def test_an_unknown_setting_is_taken_as_auto_with_a_warning(fake_index, monkeypatch):
    with pytest.warns(RuntimeWarning, match="SRE_KERNELS='atoa' is not one of auto, jit, aot"):
        st = _status(monkeypatch, "atoa")
    assert st["kernels"] == "auto" and st["reason"].startswith("not built")


def test_the_source_digest_follows_every_file():
    d = kn.source_digest()
    assert {"_numba.py", "_delaunay.py", "pipeline.py", "mapping/_rays.py"} <= set(d)
    assert all(len(v) == 32 for v in d.values())


# --- rows on several threads ---

@pytest.mark.parametrize("threads", ["1", "2", "3"])
@pytest.mark.parametrize("n", [0, 1, 7, 1000, 4097])
def test_parallel_for_covers_every_row_once(monkeypatch, threads, n):
    monkeypatch.setenv("NUMBA_NUM_THREADS", threads)
    seen = np.zeros(n, dtype=np.int64)
    ranges = []
    lock = threading.Lock()

    def rows(out, lo, hi):
        with lock:
            ranges.append((lo, hi))
        out[lo:hi] += 1

    kn.parallel_for(rows, n, seen, grain=2)
    assert (seen == 1).all()
    ranges.sort()
    assert ranges[0][0] == 0 and ranges[-1][1] == n
    assert all(a[1] == b[0] for a, b in zip(ranges, ranges[1:]))
    t = int(threads)
    assert len(ranges) == (1 if t == 1 else max(1, min(t * kn.RANGES_PER_THREAD, n // 2)))


def test_parallel_for_leaves_a_late_threads_ranges_to_the_caller(monkeypatch):
    monkeypatch.setenv("NUMBA_NUM_THREADS", "2")
    parts = 2 * kn.RANGES_PER_THREAD
    caller = threading.current_thread()
    by_caller: list[int] = []
    started, late = threading.Event(), threading.Event()

    def rows(lo, hi):
        if threading.current_thread() is caller:
            if lo == 0:
                assert started.wait(10.0)   # the pool thread has its first range
            by_caller.append(lo)
            if len(by_caller) == parts - 1:
                late.set()
        else:
            started.set()
            assert late.wait(10.0)          # and stalls in it

    kn.parallel_for(rows, parts * 100, grain=100)
    assert len(by_caller) == parts - 1


def test_parallel_for_raises_what_a_range_raised(monkeypatch):
    monkeypatch.setenv("NUMBA_NUM_THREADS", "3")

    def rows(lo, hi):
        if lo > 0:
            raise ValueError(f"rows {lo}..{hi}")

    with pytest.raises(ValueError, match="rows"):
        kn.parallel_for(rows, 300, grain=10)


def test_threaded_rows_give_the_same_numbers(monkeypatch):
    from sre._delaunay import edge_rule_table, face_angular_size
    from sre._face_roughness import face_roughness_kernel

    rng = np.random.default_rng(3)
    pts = rng.normal(size=(40_000, 3))
    normals = pts / np.linalg.norm(pts, axis=1)[:, None]
    faces = rng.integers(0, len(pts), size=(70_000, 3))
    origin = np.zeros(3)
    rings = np.sort(np.sin(np.radians(np.linspace(-15, 15, 16))))
    out = {}
    for threads in ("1", "3"):
        monkeypatch.setenv("NUMBA_NUM_THREADS", threads)
        out[threads] = (*face_roughness_kernel(normals, faces), face_angular_size(pts, faces, origin),
                        edge_rule_table(pts, origin, np.eye(3), 1.7, 100.0, 0.2, 0.05, rings,
                                        np.full(16, 0.03), 0.003, np.empty(0)))
    for a, b in zip(out["1"], out["3"]):
        assert np.array_equal(a, b)


def test_borrow_is_the_array_itself_in_python():
    a = np.arange(3)
    assert kn.borrow(a) is a


# --- the ahead-of-time build, from a fresh process ---

_CHILD = r"""
import json, sys
import numpy as np
import sre
from sre import _numba as kn
from api.example_scan import example_points
pts = example_points().astype(np.float64)
mount = {"position": [0.0, 0.0, 1.7], "rpy": [0.0, 0.0, 0.0]}
grid = {"size": [6.0, 6.0], "resolution": 0.1, "yaw_bins": 8}
out = {}
for kw in ({}, {"sensor": "vlp16"}, {"params": {"threads": 1}}):
    r = sre.analyze(pts, sensor_to_base=mount, grid=grid, **kw)
    out[json.dumps(kw)] = {k: np.asarray(v).tobytes().hex() for k, v in sorted(r.layers.items())}
m = sre.TerrainMap.from_spec(grid)
m.update(pts, pose={"position": [0.0, 0.0, 0.0], "rpy": [0.0, 0.0, 0.0]}, sensor_to_base=mount, stamp=0.0)
out["map"] = {k: np.asarray(v).tobytes().hex() for k, v in sorted(m.layers.items())}
from api import codec                       # a request as a worker gets it: read-only points from the wire
from service.work import Job, run_job
body = codec.dumps({"points": codec.encode_array(pts, binary=True), "sensor_to_base": mount, "grid": grid,
                    "layers": ["cost"]}, codec.MSGPACK)
out["wire"] = codec.loads(run_job(Job(body, codec.MSGPACK, codec.MSGPACK, 10**7, 1 << 30, 0.0)).body,
                          codec.MSGPACK)["layers"]["cost"]["data"].hex()
print(json.dumps({"status": kn.kernel_status(), "numba": "numba" in sys.modules,
                  "jit_calls": sorted(map(repr, kn.JIT_CALLS)), "out": out}))
"""


def _run_child(kernels: str) -> dict:
    env = {**os.environ, "SRE_KERNELS": kernels, "SRE_KERNELS_RECORD": "1"}
    run = subprocess.run([sys.executable, "-c", _CHILD], env=env, cwd=ROOT, capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    return json.loads(run.stdout.strip().splitlines()[-1])


def _toolchain_missing() -> str | None:
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        from precompile import _missing_toolchain
    finally:
        sys.path.pop(0)
    return _missing_toolchain()


def test_importing_precompile_sets_no_environment():
    """scripts/precompile.py switches itself to the JIT in main() only (this process's later tests and their
    children would otherwise run the JIT)."""
    before = dict(os.environ)
    _toolchain_missing()
    assert dict(os.environ) == before


def test_the_ahead_of_time_build_imports_no_numba_and_agrees_with_the_jit():
    """With a C compiler here, ``make test`` has built the kernels: a stale or missing build is a failure
    (after editing sre, run ``scripts/precompile.py``, or set SRE_KERNELS=jit to test the JIT alone)."""
    if os.environ.get("SRE_KERNELS", "").lower() == "jit":
        pytest.skip("SRE_KERNELS=jit: the JIT alone is tested")
    why = _toolchain_missing()
    aot = _run_child("auto")
    if why is not None and not aot["status"]["aot"]:
        pytest.skip(f"no ahead-of-time build here ({why})")
    assert aot["status"]["aot"], f"the ahead-of-time kernels are not used: {aot['status']['reason']}"
    assert aot["numba"] is False, "an analysis with the ahead-of-time kernels imported numba"
    assert aot["jit_calls"] == [], "these calls had no ahead-of-time signature (rebuild: scripts/precompile.py)"
    jit = _run_child("jit")
    assert jit["status"]["aot"] is False and jit["numba"] is True
    assert aot["out"].keys() == jit["out"].keys()
    for case in jit["out"]:
        assert aot["out"][case] == jit["out"][case], f"{case}: the two builds' layers differ"
