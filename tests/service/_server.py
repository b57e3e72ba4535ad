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


def proc_stats() -> Iterator[tuple[int, list[str]]]:
    """(pid, fields of ``/proc/<pid>/stat`` after the command name) of every process now (Linux).

    ``fields[0]`` is the state, ``[1]`` the parent, ``[2]`` the process group, ``[11]`` and
    ``[12]`` user and system time in clock ticks (man 5 proc, fields 3 onwards).
    """
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                yield int(entry), f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue


def children_of(pid: int) -> list[int]:
    """Pids whose parent is `pid` (from /proc), zombies excluded."""
    return sorted(child for child, fields in proc_stats() if fields[0] != "Z" and int(fields[1]) == pid)


def alive(pid: int) -> bool:
    """True while `pid` runs (a zombie counts as gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@contextmanager
def running_server(*, wait_ready: bool = True, module: str = "service", allow_tracebacks: bool = False,
                   extra_env: dict[str, str] | None = None, **settings: object) -> Iterator[Server]:
    """A server with ``SRE_<NAME>`` = value for each keyword; ready (warm) when yielded unless not `wait_ready`.

    `module` is run with ``python -m`` (a launcher of the tests may wrap the app); the log may
    hold a traceback only with `allow_tracebacks` (a test that makes a worker fail on purpose).
    """
    env = {k: v for k, v in os.environ.items() if not k.startswith("SRE_")}
    env.update({f"SRE_{k.upper()}": str(v) for k, v in settings.items()})
    env.update(extra_env or {})
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    with tempfile.TemporaryDirectory(prefix="sre-test-server-") as tmp:
        log_path = Path(tmp) / "server.log"
        with open(log_path, "wb") as log:
            proc = subprocess.Popen([sys.executable, "-m", module, "--host", "127.0.0.1", "--port", "0"],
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
        assert '" 500 ' not in text, text[-5000:]
        assert allow_tracebacks or "Traceback" not in text, text[-5000:]
