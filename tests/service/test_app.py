"""The app in process (no lifespan, so no workers): not-ready answers, CORS, auth wiring."""

from __future__ import annotations

import asyncio

import httpx
import msgpack
import pytest

from api import codec
from service.app import create_app
from service.settings import Settings


class InProcess:
    """Sync calls into the ASGI app through httpx's ASGI transport (lifespan not run: the pool never starts)."""

    def __init__(self, **settings):
        self.app = create_app(Settings(workers=1, executor="thread", **settings))

    def request(self, method, url, **kw):
        async def go():
            transport = httpx.ASGITransport(app=self.app)
            async with httpx.AsyncClient(transport=transport, base_url="http://app.test", timeout=10.0) as c:
                return await c.request(method, url, **kw)

        return asyncio.run(go())

    def get(self, url, **kw):
        return self.request("GET", url, **kw)

    def post(self, url, **kw):
        return self.request("POST", url, **kw)

    def options(self, url, **kw):
        return self.request("OPTIONS", url, **kw)


@pytest.fixture
def cold_client():
    """The app before start-up: the pool is not started and nothing is warm."""
    return InProcess()


def test_health_answers_before_ready(cold_client):
    assert cold_client.get("/v1/health").status_code == 200
    r = cold_client.get("/v1/ready")
    assert r.status_code == 503 and r.json()["error"]["code"] == "not_ready" and r.headers["retry-after"] == "1"
    assert cold_client.get("/v1/info").status_code == 503


def test_analyze_before_ready_is_503_in_the_requests_format(cold_client):
    r = cold_client.post("/v1/analyze", content=msgpack.packb({}), headers={"Content-Type": codec.MSGPACK})
    assert r.status_code == 503 and r.headers["content-type"] == codec.MSGPACK
    assert msgpack.unpackb(r.content)["error"]["code"] == "not_ready"


def test_cors_is_off_by_default_and_on_when_configured(cold_client):
    preflight = {"Origin": "http://ui.local", "Access-Control-Request-Method": "POST"}
    r = cold_client.options("/v1/analyze", headers=preflight)
    assert "access-control-allow-origin" not in r.headers
    client = InProcess(cors_origins=["http://ui.local"])
    r = client.options("/v1/analyze", headers=preflight)
    assert r.status_code == 200 and r.headers["access-control-allow-origin"] == "http://ui.local"


def test_auth_is_checked_before_anything_else():
    client = InProcess(auth_tokens=["k"])
    r = client.post("/v1/analyze", content=b"x", headers={"Content-Type": "text/plain"})
    assert r.status_code == 401 and r.json()["error"]["field"] == "authorization"
    r = client.post("/v1/analyze", content=b"x", headers={"Content-Type": "text/plain", "Authorization": "Bearer k"})
    assert r.status_code == 415
    assert client.get("/v1/health").status_code == 200
