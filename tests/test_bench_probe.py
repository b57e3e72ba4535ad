"""The benchmark's memory probe (tests/bench is not collected; its helpers are tested here)."""

import numpy as np

from tests.bench.bench_probe import _cycle
from tests.bench.run import _probe_txt


def test_probe_walks_one_cycle_through_every_slot():
    nxt = _cycle(1000)
    seen = np.zeros(1000, dtype=bool)
    i = 0
    for _ in range(1000):
        assert not seen[i]          # no shorter cycle: every hop reaches a new slot
        seen[i] = True
        i = nxt[i]
    assert i == 0 and seen.all()


def test_probe_figures_print_before_and_after():
    assert _probe_txt({"memory_probe_ns": [31.4, 129.6]}) == "31-130"
    assert _probe_txt({"error": "x"}) == "-"
