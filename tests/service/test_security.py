"""Security basics: auth on every route but the public ones, constant-time token checks, the caller's
identity, 405 with Allow, no path or trace in error bodies, and neither tokens nor bodies in the log."""

from __future__ import annotations

import hashlib
import hmac

import httpx
import msgpack
import numpy as np
from fastapi import APIRouter

from api import codec
from service import dependencies
from service.dependencies import CallerDep

from ._server import running_server
from .test_app import InProcess

PUBLIC = {"/v1/health", "/v1/ready", "/metrics", "/docs", "/docs/oauth2-redirect", "/redoc", "/openapi.json"}
"""Routes that answer without a token when auth is on (README: metrics and the docs are public)."""
TOKENS = ["tok-A-3f9c1e", "tok-B-77d2aa"]
MARKER = "BODY-MARKER-5b1d"


def _routes(app) -> list[tuple[str, str]]:
    """(method, path) of every operation the app publishes, plus its docs pages."""
    ops = [(m.upper(), path) for path, item in app.openapi()["paths"].items() for m in item]
    return ops + [("GET", p) for p in ("/docs", "/docs/oauth2-redirect", "/redoc", "/openapi.json")]


def test_every_route_but_the_public_ones_needs_the_token():
    """Behavioural, over every published operation: a router added without auth fails here."""
    client = InProcess(auth_tokens=TOKENS)
    routes = _routes(client.app)
    assert {p for _, p in routes} >= PUBLIC | {"/v1/analyze", "/v1/info"}
    for method, path in routes:
        r = client.request(method, path)
        if path in PUBLIC:
            assert r.status_code != 401, (method, path)
            continue
        assert r.status_code == 401, (method, path, r.status_code)
        assert r.headers["www-authenticate"].startswith("Bearer") and r.json()["error"]["code"] == "unauthorized"
        r = client.request(method, path, headers={"Authorization": f"Bearer {TOKENS[1]}"})
        assert r.status_code != 401, (method, path)


def test_every_token_is_compared_in_constant_time(monkeypatch):
    calls = []
    real = hmac.compare_digest

    def counting(a, b):
        calls.append((len(a), len(b)))
        return real(a, b)

    monkeypatch.setattr(dependencies.hmac, "compare_digest", counting)
    client = InProcess(auth_tokens=TOKENS + ["tok-C-000000"])
    assert client.get("/v1/info", headers={"Authorization": f"Bearer {TOKENS[0]}"}).status_code == 503   # not warm
    assert len(calls) == 3              # the first token matched, and the other two were still compared
    calls.clear()
    assert client.get("/v1/info", headers={"Authorization": "Bearer wrong"}).status_code == 401
    assert len(calls) == 3


def test_the_callers_identity_is_a_hash_of_its_token_none_without_auth():
    router = APIRouter()

    @router.get("/whoami")
    async def whoami(caller: CallerDep) -> dict:
        return {"caller": caller}

    for tokens, token, expected in [(TOKENS, TOKENS[0], hashlib.sha256(TOKENS[0].encode()).hexdigest()),
                                    (TOKENS, TOKENS[1], hashlib.sha256(TOKENS[1].encode()).hexdigest()),
                                    ([], None, None)]:
        client = InProcess(auth_tokens=tokens)
        client.app.include_router(router)
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        assert client.get("/whoami", headers=headers).json() == {"caller": expected}
    client = InProcess(auth_tokens=TOKENS)
    client.app.include_router(router)
    assert client.get("/whoami").status_code == 401


def test_405_names_the_allowed_methods():
    client = InProcess()
    r = client.request("TRACE", "/v1/info")
    assert r.status_code == 405 and r.json()["error"]["code"] == "method_not_allowed"
    assert set(r.headers["allow"].replace(" ", "").split(",")) >= {"GET"}
    r = client.post("/v1/health")
    assert r.status_code == 405 and "GET" in r.headers["allow"]
    r = client.get("/v1/analyze")
    assert r.status_code == 405 and r.headers["allow"] == "POST"


def test_an_unexpected_error_body_names_only_the_exception_class():
    client = InProcess()
    router = APIRouter()

    @router.get("/boom")
    async def boom() -> None:
        raise RuntimeError('File "/srv/secret/app.py", line 3')

    client.app.include_router(router)

    async def call():
        transport = httpx.ASGITransport(app=client.app, raise_app_exceptions=False)
        async with httpx.AsyncClient(transport=transport, base_url="http://app.test") as c:
            return await c.get("/boom")

    import asyncio

    r = asyncio.run(call())
    assert r.status_code == 500
    assert r.json() == {"error": {"code": "internal", "message": "internal error (RuntimeError); see the server log"}}


def test_neither_tokens_nor_bodies_reach_the_log(scan):
    body = msgpack.packb({"points": codec.encode_array(scan.points, binary=True), "frame_id": MARKER,
                          "grid": {"size": [2.0, 2.0], "resolution": 0.2, "yaw_bins": 4}})
    bad = msgpack.packb({"points": {"dtype": "<f4", "shape": [2, 3], "data": MARKER.encode()}, "frame_id": MARKER})
    with running_server(workers=1, auth_tokens=",".join(TOKENS), log_level="debug") as s:
        with s.client(30.0) as c:
            good = {"Content-Type": codec.MSGPACK, "Authorization": f"Bearer {TOKENS[0]}"}
            assert c.post("/v1/analyze", content=body, headers=good).status_code == 200
            assert c.post("/v1/analyze", content=bad, headers=good).status_code == 422
            assert c.post("/v1/analyze", content=MARKER.encode(), headers=good).status_code == 400
            assert c.post("/v1/analyze", content=body, headers={**good, "Authorization": "Bearer tok-wrong-9"}
                          ).status_code == 401
            assert c.get(f"/v1/info?{MARKER}=1", headers={"Authorization": f"Bearer {TOKENS[1]}"}).status_code == 200
        log = s.log()
    for secret in TOKENS + ["tok-wrong-9"]:
        assert secret not in log
    assert log.count(MARKER) == 1 and f"GET /v1/info?{MARKER}=1" in log     # only the query string of a GET
    assert np.isfinite(len(log)) and "POST /v1/analyze" in log
