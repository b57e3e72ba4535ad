"""The Kubernetes router of terrain maps (docker/k8s/maps) routes as the nginx configuration docker/test runs.

``docker/nginx-lb.conf``'s third server is proven live by ``docker/test`` (two replicas, maps
created, fused and read back through it); the cluster's router cannot run here, so its
routing rules are checked against that file line by line, and its upstreams against the
StatefulSet they name.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

DOCKER = Path(__file__).resolve().parents[2] / "docker"
TESTED = DOCKER / "nginx-lb.conf"
ROUTER = DOCKER / "k8s" / "maps" / "nginx.conf"
STATEFULSET = DOCKER / "k8s" / "maps" / "statefulset.yaml"


def _code(path: Path) -> str:
    return "\n".join(line.split("#", 1)[0].rstrip() for line in path.read_text().splitlines())


def _block(text: str, head: str, start: int = 0) -> str:
    """The body of the first ``head { ... }`` block from `start` (braces balanced)."""
    depth, i = 0, text.index("{", text.index(head, start))
    for j in range(i, len(text)):
        depth += {"{": 1, "}": -1}.get(text[j], 0)
        if depth == 0:
            return text[i + 1:j]
    raise AssertionError(f"unbalanced block {head!r}")


def _routing(server_body: str) -> list[str]:
    """The location lines of a server, upstream names normalised, whitespace collapsed."""
    body = re.sub(r"http://sre_(two|analyses)\b", "http://ANALYSES", server_body)
    return [" ".join(line.split()) for line in body.splitlines()
            if line.strip() and not line.strip().startswith(("listen", "location = /router-health"))]


def test_the_router_maps_a_request_to_a_map_key_exactly_as_the_tested_balancer():
    tested, router = _code(TESTED), _code(ROUTER)
    maps = [" ".join(line.split()) for line in tested.splitlines() if line.strip().startswith("map ")]
    assert len(maps) == 2 and all(m in [" ".join(x.split()) for x in router.splitlines()] for m in maps)
    assert "hash $sre_map_key consistent;" in _block(router, "upstream sre_maps")
    assert "least_conn;" in _block(router, "upstream sre_analyses")


def test_the_router_sends_each_route_where_the_tested_balancer_does():
    tested = _code(TESTED)
    third = tested.index("listen 127.0.0.1:@LB_MAPS_PORT@")
    maps_server = _block(tested, "server {", tested.rindex("server {", 0, third))
    router_server = _block(_code(ROUTER), "server {\n        listen 8080;")
    assert _routing(router_server) == _routing(maps_server)


def test_the_router_lists_every_statefulset_pod_once_in_each_upstream():
    replicas = int(re.search(r"^\s*replicas:\s*(\d+)", STATEFULSET.read_text(), re.M).group(1))
    name = re.search(r"^metadata:\n\s+name:\s*(\S+)", STATEFULSET.read_text(), re.M).group(1)
    service = re.search(r"^\s*serviceName:\s*(\S+)", STATEFULSET.read_text(), re.M).group(1)
    router = _code(ROUTER)
    for upstream in ("upstream sre_maps", "upstream sre_analyses"):
        servers = re.findall(r"server\s+(\S+?):8000\s+resolve;", _block(router, upstream))
        assert servers == [f"{name}-{k}.{service}.default.svc.cluster.local" for k in range(replicas)], upstream


@pytest.mark.parametrize("path", [TESTED, ROUTER])
def test_a_create_names_the_map_with_the_key_it_was_routed_by(path):
    create = _block(_code(path), "location = /v1/maps")
    assert "proxy_pass http://sre_maps;" in create and "proxy_set_header X-SRE-Map-Id $sre_new_map_id;" in create
