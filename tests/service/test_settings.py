"""Settings from SRE_* variables: defaults that work, lists, loud failures."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from service.cli import build_parser
from service.settings import DEFAULT_MAX_BODY_BYTES, Settings, default_workers


@pytest.fixture(autouse=True)
def _clean_env(monkeypatch):
    import os

    for k in list(os.environ):
        if k.startswith("SRE_"):
            monkeypatch.delenv(k)


def test_defaults_need_no_configuration():
    s = Settings()
    assert (s.host, s.port, s.executor, s.queue_size) == ("127.0.0.1", 8000, "process", (s.workers + 1) // 2)
    assert s.workers == default_workers() and 1 <= s.workers <= 8
    assert s.memory_budget_bytes is None and s.shutdown_grace_s == 10.0 and s.worker_start_timeout_s == 120.0
    assert s.worker_arena_mb == 64
    assert s.max_body_bytes == DEFAULT_MAX_BODY_BYTES == 64 * 2**20 and s.max_points == 2_000_000
    assert not s.auth_enabled and s.cors_origins == [] and s.capacity == s.workers + (s.workers + 1) // 2


def test_environment_is_read_with_the_prefix(monkeypatch):
    monkeypatch.setenv("SRE_WORKERS", "3")
    monkeypatch.setenv("SRE_QUEUE_SIZE", "0")
    monkeypatch.setenv("SRE_EXECUTOR", "thread")
    monkeypatch.setenv("SRE_AUTH_TOKENS", "alpha, beta")
    monkeypatch.setenv("SRE_CORS_ORIGINS", '["http://localhost:3000"]')
    monkeypatch.setenv("SRE_REQUEST_TIMEOUT_S", "2.5")
    monkeypatch.setenv("SRE_WORKER_ARENA_MB", "0")
    s = Settings()
    assert s.worker_arena_mb == 0
    assert (s.workers, s.queue_size, s.executor, s.request_timeout_s) == (3, 0, "thread", 2.5)
    assert s.auth_tokens == ["alpha", "beta"] and s.auth_enabled and s.cors_origins == ["http://localhost:3000"]
    assert "alpha" not in str(s.public())


@pytest.mark.parametrize("name, value", [("SRE_WORKERS", "0"), ("SRE_WORKERS", "many"), ("SRE_EXECUTOR", "fork"),
                                         ("SRE_MAX_BODY_BYTES", "-1"), ("SRE_REQUEST_TIMEOUT_S", "0"),
                                         ("SRE_AUTH_TOKENS", '["has space"]'), ("SRE_PORT", "70000"),
                                         ("SRE_WORKER_ARENA_MB", "-1"), ("SRE_WORKER_ARENA_MB", "5000")])
def test_bad_values_fail_loudly(monkeypatch, name, value):
    monkeypatch.setenv(name, value)
    with pytest.raises(ValidationError):
        Settings()


def test_cli_flags():
    args = build_parser().parse_args(["--host", "0.0.0.0", "--port", "0", "--workers", "2", "--executor", "thread"])
    assert (args.host, args.port, args.workers, args.executor) == ("0.0.0.0", 0, 2, "thread")
    assert build_parser().parse_args([]).workers is None


def test_serve_reports_bad_settings_without_starting(monkeypatch, capsys):
    from service.cli import main

    monkeypatch.setenv("SRE_QUEUE_SIZE", "-3")
    assert main(["--port", "0"]) == 2
    assert "queue_size" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--workers", "many"])


def test_the_queue_defaults_to_one_waiting_request_per_two_workers(monkeypatch):
    monkeypatch.setenv("SRE_WORKERS", "3")
    assert Settings().queue_size == 2 and Settings(queue_size=0).queue_size == 0
    assert Settings(workers=1).queue_size == 1 and Settings(workers=8).queue_size == 4
    monkeypatch.setenv("SRE_MEMORY_BUDGET_BYTES", "1000000")
    assert Settings().memory_budget_bytes == 1_000_000


def test_no_trace_log_level_it_would_log_tokens():
    with pytest.raises(ValidationError, match="log_level"):
        Settings(log_level="trace")
