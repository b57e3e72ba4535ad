"""A lean asyncio HTTP/1.1 client for load tests on loopback: h11 over asyncio streams, keep-alive connections.

Why not httpx here: under an open loop of about 150 requests/s with hundreds in flight,
httpcore 1.0.9's connection pool became the bottleneck, not the server. Its
``_assign_requests_to_connections`` scans every queued request against every connection on
each request and response (quadratic), and it closes an idle connection whenever the pool
holds more than ``max_keepalive_connections`` connections in all, idle or not (encode/httpcore
PR #1000, open), so nearly every request opened a new connection; requests waited 20-48 s in
the pool before their TCP connect started while the server answered a fresh connection's
``/v1/health`` in under 0.5 s and had nothing unread on its sockets (measured 2026-12-21, 160
requests/s for 30 s: overload phase 54 s instead of 30, p99 46 s; this client: 30.1 s, p99
0.25 s). Robots send one scan at a time and are not affected; a load generator is.

This client keeps idle connections last-in first-out, drops one idle for over `idle_s`
(below uvicorn's 5 s keep-alive timeout, so the server's close does not race a reuse), and
retries a request once on a fresh connection when a reused one fails before any answer
arrived. One request per connection at a time; no pipelining, TLS, proxies or redirects.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Sequence
from urllib.parse import urlsplit

import h11

__all__ = ["LoopbackClient", "TRANSPORT_ERRORS"]

TRANSPORT_ERRORS = (OSError, h11.ProtocolError)
"""What :meth:`LoopbackClient.request` raises for a failed exchange (``TimeoutError`` is an OSError)."""


class _Connection:
    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader, self.writer = reader, writer
        self.h11 = h11.Connection(h11.CLIENT)
        self.idle_since = time.perf_counter()

    def close(self) -> None:
        self.writer.close()


class LoopbackClient:
    """Requests to one ``http://host:port`` origin; `opened` counts the TCP connections it opened."""

    def __init__(self, url: str, *, connect_timeout_s: float = 5.0, idle_s: float = 2.0) -> None:
        parts = urlsplit(url)
        if parts.scheme != "http" or parts.hostname is None or parts.port is None:
            raise ValueError(f"need http://host:port, got {url!r}")
        self.host, self.port = parts.hostname, parts.port
        self.connect_timeout_s, self.idle_s = connect_timeout_s, idle_s
        self.opened = 0
        self._idle: list[_Connection] = []

    async def request(self, method: str, path: str, body: bytes = b"", headers: Sequence[tuple[str, str]] = (),
                      *, timeout_s: float = 60.0) -> tuple[int, bytes]:
        """(status, body) of one exchange, within `timeout_s` in all; raises one of :data:`TRANSPORT_ERRORS`."""
        async with asyncio.timeout(timeout_s):
            conn, reused = await self._acquire()
            try:
                return await self._exchange(conn, method, path, body, headers)
            except _NoAnswer:
                if not reused:
                    raise
            conn = await self._open()            # the server closed an idle connection as we reused it
            return await self._exchange(conn, method, path, body, headers)

    async def aclose(self) -> None:
        while self._idle:
            self._idle.pop().close()

    async def __aenter__(self) -> LoopbackClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def _open(self) -> _Connection:
        reader, writer = await asyncio.wait_for(asyncio.open_connection(self.host, self.port),
                                                self.connect_timeout_s)
        self.opened += 1
        return _Connection(reader, writer)

    async def _acquire(self) -> tuple[_Connection, bool]:
        now = time.perf_counter()
        while self._idle:
            conn = self._idle.pop()
            if now - conn.idle_since <= self.idle_s:
                return conn, True
            conn.close()
        return await self._open(), False

    async def _exchange(self, conn: _Connection, method: str, path: str, body: bytes,
                        headers: Sequence[tuple[str, str]]) -> tuple[int, bytes]:
        done = False
        answered = False
        try:
            h = conn.h11
            head = [("Host", f"{self.host}:{self.port}"), ("Content-Length", str(len(body))), *headers]
            try:
                conn.writer.write(h.send(h11.Request(method=method, target=path, headers=head)))
                if body:
                    conn.writer.write(h.send(h11.Data(data=body)))
                conn.writer.write(h.send(h11.EndOfMessage()))
                await conn.writer.drain()
            except ConnectionError as exc:
                raise _NoAnswer(str(exc)) from exc
            status, chunks = 0, []
            while True:
                event = h.next_event()
                if event is h11.NEED_DATA:
                    try:
                        data = await conn.reader.read(65536)
                    except ConnectionError as exc:
                        if answered:
                            raise
                        raise _NoAnswer(str(exc)) from exc
                    if not data and not answered:
                        raise _NoAnswer("the server closed the connection without an answer")
                    h.receive_data(data)
                elif isinstance(event, h11.Response):
                    status, answered = event.status_code, True
                elif isinstance(event, h11.Data):
                    chunks.append(bytes(event.data))
                elif isinstance(event, h11.EndOfMessage):
                    break
                elif isinstance(event, h11.ConnectionClosed):
                    raise ConnectionResetError("the server closed the connection mid-answer")
            if h.our_state is h11.DONE and h.their_state is h11.DONE:
                h.start_next_cycle()
                conn.idle_since = time.perf_counter()
                self._idle.append(conn)
                done = True
            return status, b"".join(chunks)
        finally:
            if not done:                  # failed, timed out, cancelled, or the server ends the connection
                conn.close()


class _NoAnswer(ConnectionResetError):
    """The connection failed before any byte of an answer: safe to repeat on a fresh one."""
