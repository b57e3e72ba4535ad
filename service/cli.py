"""``sre serve``: run the service with uvicorn (registered with ``sre`` as a plug-in: :data:`SRE_COMMAND`).

Flags override the ``SRE_*`` environment (see :mod:`service.settings`); ``--workers`` is the
number of analyses run at once (``SRE_WORKERS``). The HTTP front is one uvicorn process: it
only moves bytes, and one process keeps one honest queue bound (several uvicorn processes
would each have their own pool and queue).
"""

from __future__ import annotations

import argparse
from types import SimpleNamespace
from typing import Sequence

__all__ = ["serve", "main", "build_parser", "SRE_COMMAND"]

GRACEFUL_SHUTDOWN_MARGIN_S = 5.0
"""Added to ``request_timeout_s`` for uvicorn's graceful shutdown bound."""


def serve(host: str | None = None, port: int | None = None, workers: int | None = None, *,
          executor: str | None = None, log_level: str | None = None) -> None:
    """Serve ``create_app(settings)`` on ``host:port`` until SIGINT / SIGTERM.

    None keeps the environment's value (or the default): ``SRE_HOST`` 127.0.0.1,
    ``SRE_PORT`` 8000, ``SRE_WORKERS`` the CPU count (at most 8).
    """
    import copy

    import uvicorn
    from uvicorn.config import LOGGING_CONFIG

    from .app import create_app
    from .settings import Settings

    overrides = {k: v for k, v in {"host": host, "port": port, "workers": workers, "executor": executor,
                                   "log_level": log_level}.items() if v is not None}
    settings = Settings(**overrides)
    app = create_app(settings)
    log_config = copy.deepcopy(LOGGING_CONFIG)   # uvicorn's format for our loggers too
    log_config["loggers"]["service"] = {"handlers": ["default"], "level": settings.log_level.upper(),
                                        "propagate": False}
    uvicorn.run(app, host=settings.host, port=settings.port, log_level=settings.log_level, log_config=log_config,
                timeout_graceful_shutdown=int(settings.request_timeout_s + GRACEFUL_SHUTDOWN_MARGIN_S),
                server_header=False)


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    """The ``serve`` flags, added to `parser` (e.g. ``sre``'s ``serve`` sub-parser) or a new one."""
    p = parser or argparse.ArgumentParser(prog="sre serve", description="Run the SRE HTTP service (uvicorn).")
    p.add_argument("--host", default=None, help="address to bind (SRE_HOST; default 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="port to bind, 0 = any free one (SRE_PORT; default 8000)")
    p.add_argument("--workers", type=int, default=None,
                   help="analyses run at once (SRE_WORKERS; default the CPU count, at most 8)")
    p.add_argument("--executor", choices=("process", "thread"), default=None,
                   help="worker kind (SRE_EXECUTOR; default process)")
    p.add_argument("--log-level", default=None, choices=("critical", "error", "warning", "info", "debug"),
                   help="log level (SRE_LOG_LEVEL; default info)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sre serve`` / ``python -m service``; returns the exit status."""
    import sys

    from pydantic import ValidationError

    args = build_parser().parse_args(argv)   # bad flags: argparse prints usage and exits 2
    try:
        serve(args.host, args.port, args.workers, executor=args.executor, log_level=args.log_level)
    except ValidationError as exc:
        sys.stderr.write(f"sre serve: invalid settings (flags or SRE_* variables):\n{exc}\n")
        return 2
    return 0


SRE_COMMAND = SimpleNamespace(help="run the HTTP service (sre serve --help)", main=main)
"""``sre serve``, found by ``sre`` through the ``sre.commands`` entry point in pyproject.toml (``sre.cli``)."""
