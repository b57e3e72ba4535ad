"""Benchmark of the SRE pipeline: ``python -m tests.bench`` (``make bench``); see BENCHMARKS.md.

Not part of the test suite: pytest skips this folder (``norecursedirs`` in pyproject.toml)
and no module here is named ``test_*``.
"""
