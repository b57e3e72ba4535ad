"""The all-in service benchmark (tests/bench is not collected; this keeps it working): two real servers, the
arena and the pipe peer, every kind of request answered and its figures rendered."""

from tests.bench.bench_service import KINDS, PEERS, measure, render


def test_the_service_benchmark_times_every_kind_on_both_servers():
    r = measure(runs=1, warmup=0)
    assert r["points"] > 20_000
    for peer in PEERS:
        assert r["first_ms"][peer].keys() == set(KINDS)
        for kind in KINDS:
            m = r["median_ms"][peer][kind]
            assert 0 < m["worker"] < m["round_trip"] and m["overhead"] == m["round_trip"] - m["worker"]
    assert r["layer_bytes"]["analyze, all layers"] > 10 * r["layer_bytes"]["analyze"] > 0
    text = render(r)
    assert "| map scan |" in text and "first request of each kind" in text and "map update all in" in text
