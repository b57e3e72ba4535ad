"""Docker HEALTHCHECK: exit 0 when ``GET /v1/health`` answers 200 (liveness, not readiness).

Uses the address and port the server binds (SRE_HOST, SRE_PORT); a wildcard host is
reached on loopback. Standard library only, so it costs one interpreter start (~50 ms).
"""

import os
import sys
import urllib.request

host = os.environ.get("SRE_HOST", "127.0.0.1").strip() or "127.0.0.1"
if host in ("0.0.0.0", "::", "[::]"):
    host = "127.0.0.1"
elif ":" in host and not host.startswith("["):
    host = f"[{host}]"
port = os.environ.get("SRE_PORT", "8000").strip() or "8000"
try:
    with urllib.request.urlopen(f"http://{host}:{port}/v1/health", timeout=4) as answer:
        sys.exit(0 if answer.status == 200 else 1)
except Exception as exc:  # noqa: BLE001 - any failure is "unhealthy"
    print(f"unhealthy: {exc}", file=sys.stderr)
    sys.exit(1)
