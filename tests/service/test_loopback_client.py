"""The load test's HTTP/1.1 client against a hand-written server: keep-alive reuse, idle expiry, a stale connection."""

from __future__ import annotations

import asyncio

import pytest

from .loopback_client import TRANSPORT_ERRORS, LoopbackClient


async def _serve(close_after_answer: bool, answers: list[bytes], writers: list[asyncio.StreamWriter]):
    """A server that answers each request with its body length, and closes the connection after each answer if asked."""
    async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        writers.append(writer)
        try:
            while True:
                head = await reader.readuntil(b"\r\n\r\n")
                length = next(int(line.split(b":")[1]) for line in head.split(b"\r\n")
                              if line.lower().startswith(b"content-length"))
                body = await reader.readexactly(length)
                text = str(len(body)).encode()
                answers.append(body)
                writer.write(b"HTTP/1.1 200 OK\r\nContent-Length: %d\r\n\r\n%s" % (len(text), text))
                await writer.drain()
                if close_after_answer:       # no "Connection: close": the client learns only on reuse
                    break
        except (asyncio.IncompleteReadError, ConnectionError):
            pass
        writer.close()

    server = await asyncio.start_server(handle, "127.0.0.1", 0)
    return server, f"http://127.0.0.1:{server.sockets[0].getsockname()[1]}"


async def _closed(writers: list[asyncio.StreamWriter]) -> None:
    for w in writers:
        w.close()
        await w.wait_closed()


def _run(close_after_answer: bool, idle_s: float, bodies: list[bytes]) -> tuple[list[tuple[int, bytes]], int, int]:
    async def main():
        answers: list[bytes] = []
        writers: list[asyncio.StreamWriter] = []
        server, url = await _serve(close_after_answer, answers, writers)
        async with server, LoopbackClient(url, idle_s=idle_s) as c:
            out = []
            for b in bodies:
                out.append(await c.request("POST", "/x", b, timeout_s=5.0))
                await asyncio.sleep(0.01)
        await _closed(writers)
        return out, c.opened, len(answers)
    return asyncio.run(main())


def test_requests_reuse_one_keep_alive_connection():
    out, opened, served = _run(False, 2.0, [b"a" * 10, b"b" * 200_000, b""])
    assert out == [(200, b"10"), (200, b"200000"), (200, b"0")]
    assert (opened, served) == (1, 3)


def test_a_connection_idle_too_long_is_not_reused():
    out, opened, _ = _run(False, 0.0, [b"a", b"b", b"c"])
    assert [s for s, _ in out] == [200, 200, 200] and opened == 3


def test_a_reused_connection_the_server_closed_is_retried_once_on_a_fresh_one():
    out, opened, served = _run(True, 2.0, [b"a", b"bb", b"ccc"])
    assert out == [(200, b"1"), (200, b"2"), (200, b"3")]
    assert (opened, served) == (3, 3)                          # each request answered once, never twice


def test_a_fresh_connection_refused_or_silent_is_an_error_within_the_timeout():
    async def main():
        writers: list[asyncio.StreamWriter] = []

        async def mute(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            writers.append(writer)
        server = await asyncio.start_server(mute, "127.0.0.1", 0)
        url = f"http://127.0.0.1:{server.sockets[0].getsockname()[1]}"
        async with server, LoopbackClient(url) as c:
            loop = asyncio.get_running_loop()
            t = loop.time()
            with pytest.raises(TimeoutError):
                await c.request("GET", "/", timeout_s=0.3)
            assert loop.time() - t < 2.0
        await _closed(writers)
        with pytest.raises(TRANSPORT_ERRORS):
            await LoopbackClient(url).request("GET", "/", timeout_s=2.0)   # nothing listens there now
    asyncio.run(main())
