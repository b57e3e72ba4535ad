"""The benchmark's timeline tool (tests/bench is not collected; its helpers are tested here)."""

import sre._delaunay
import sre.pipeline
from sre import scenes
from tests.bench.bench_timeline import record, render


def test_timeline_records_each_thread_stages_within_the_call_and_unwraps():
    scan = scenes.doorway().scan(scenes.SpinningLidar(noise_m=0.01), sensor_to_base=scenes.pose_matrix((0, 0, 1.7)),
                                 seed=0, with_seen_area=False)
    stage, tri = sre.pipeline._Clock.stage, sre._delaunay.view_sphere_triangles
    runs = record(scan.points, {"sensor_to_base": scan.sensor_to_base, "params": {"threads": 2}}, runs=2, warmup=1)
    assert sre.pipeline._Clock.stage is stage and sre._delaunay.view_sphere_triangles is tri   # unwrapped
    assert len(runs) == 2
    for wall, events in runs:
        threads = {th for th, *_ in events}
        assert "Main" in threads and len(threads) == 2                   # the calling thread and the worker
        names = {(th, name) for th, name, _, _ in events}
        assert ("Main", "mesh") in names and ("Main", ".triangulation") in names
        assert sum(1 for _, name, _, _ in events if name == ".triangulation") == 2   # the surface and centroid meshes
        assert all(0.0 <= a <= b <= wall for _, _, a, b in events)
    text = render("doorway", runs)
    assert "Main: " in text and "outside them" in text


def test_timeline_counts_overlapping_stages_once_and_steps_not_at_all():
    from tests.bench.bench_timeline import _busy

    events = [("Main", "a", 0.0, 5.0), ("Main", ".step", 1.0, 2.0), ("Main", "b", 4.0, 8.0),
              ("Main", "c", 10.0, 11.0), ("sre_0", "d", 0.0, 30.0)]
    assert _busy(events, "Main") == 9.0           # [0, 8] and [10, 11]
    assert _busy(events, "sre_0") == 30.0


def test_workloads_are_selected_by_substring_in_the_benchmark_and_the_timeline():
    from tests.bench.bench_workloads import select_workloads

    known = ["vlp16_30k", "vlp16_pitched", "ring32_16k", "ring128_260k"]
    assert select_workloads("ring128", known) == (["ring128_260k"], [])
    assert select_workloads("vlp16, ring32_16k", known) == (["vlp16_30k", "vlp16_pitched", "ring32_16k"], [])
    assert select_workloads("ring128,nope", known) == (["ring128_260k"], ["nope"])
