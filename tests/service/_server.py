"""Start a real ``python -m service`` (uvicorn) on a free loopback port, bounded in time, and stop it."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import httpx

REPO = Path(__file__).resolve().parents[2]
START_TIMEOUT_S = 90.0      # spawn + imports + warm-up on a loaded 2-core machine
STOP_TIMEOUT_S = 20.0
_RUNNING = re.compile(rb"Uvicorn running on http://127\.0\.0\.1:(\d+)")


@dataclass
class Server:
    url: str
    proc: subprocess.Popen
    log_path: Path

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def client(self, timeout: float = 30.0) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=httpx.Timeout(timeout, connect=5.0))


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)     # its own session: the server and its worker processes
        try:
            proc.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)
    try:                                          # stray workers of a killed server
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


@contextmanager
def running_server(*, wait_ready: bool = True, **settings: object) -> Iterator[Server]:
    """A server with ``SRE_<NAME>`` = value for each keyword; ready (warm) when yielded unless not `wait_ready`."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("SRE_")}
    env.update({f"SRE_{k.upper()}": str(v) for k, v in settings.items()})
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    with tempfile.TemporaryDirectory(prefix="sre-test-server-") as tmp:
        log_path = Path(tmp) / "server.log"
        with open(log_path, "wb") as log:
            proc = subprocess.Popen([sys.executable, "-m", "service", "--host", "127.0.0.1", "--port", "0"],
                                    cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                    start_new_session=True)
        try:
            deadline = time.monotonic() + START_TIMEOUT_S
            port = None
            while port is None:
                m = _RUNNING.search(log_path.read_bytes())
                if m:
                    port = int(m.group(1))
                elif proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"server did not start:\n{log_path.read_text(errors='replace')}")
                else:
                    time.sleep(0.05)
            server = Server(f"http://127.0.0.1:{port}", proc, log_path)
            with server.client(timeout=5.0) as c:
                while wait_ready:
                    r = c.get("/v1/ready")
                    if r.status_code == 200:
                        break
                    if proc.poll() is not None or time.monotonic() > deadline:
                        raise RuntimeError(f"server not ready ({r.status_code} {r.text}):\n{server.log()}")
                    time.sleep(0.1)
            yield server
        finally:
            _stop(proc)
        text = log_path.read_text(errors="replace")
        # Nothing a test client sent may crash a handler (a 500 would log a traceback).
        assert "Traceback" not in text and '" 500 ' not in text, text[-5000:]
