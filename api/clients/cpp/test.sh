#!/usr/bin/env bash
# Build the C++ client and run it against a live SRE server on a free loopback port.
#
#   bash api/clients/cpp/test.sh          (from anywhere; PYTHON defaults to the repo's .venv)
#
# 1. installs cmake, g++, pkg-config, libcurl4-openssl-dev and msgpack-c's -dev package when
#    missing (apt-get, as root); 2. builds with cmake in a temporary directory; 3. starts
#    `python -m service --port 0` (auth on, one worker) and waits until /v1/ready; 4. runs the
#    client (a scan, then an N x 2 scan that must come back 422, then a terrain map: create, two
#    scans, an older one that must come back 409, delete) and checks its summary;
#    5. stops the server. Every step is bounded by `timeout`; exit status 0 = pass.
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../../.." && pwd)"
PYTHON="${PYTHON:-$REPO/.venv/bin/python}"
TOKEN="cpp-client-test-token"
START_TIMEOUT_S=120

log() { echo "cpp-client-test: $*" >&2; }

# ---------------------------------------------------------------- 1. build dependencies
missing=()
command -v cmake >/dev/null || missing+=(cmake)
command -v c++ >/dev/null || missing+=(g++)
command -v pkg-config >/dev/null || missing+=(pkg-config)
command -v curl >/dev/null || missing+=(curl)
if ! command -v pkg-config >/dev/null || ! pkg-config --exists libcurl; then missing+=(libcurl4-openssl-dev); fi
if ! command -v pkg-config >/dev/null || ! { pkg-config --exists msgpack-c || pkg-config --exists msgpack; }; then
    missing+=(MSGPACK)
fi
if [ ${#missing[@]} -gt 0 ]; then
    if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null; then
        log "missing: ${missing[*]} (MSGPACK = libmsgpack-c-dev or libmsgpack-dev); install them and rerun"
        exit 1
    fi
    export DEBIAN_FRONTEND=noninteractive
    timeout 300 apt-get update -qq >/dev/null
    pkgs=()
    for p in "${missing[@]}"; do
        if [ "$p" = MSGPACK ]; then   # Debian 13 / Ubuntu 24.04: libmsgpack-c-dev; Debian 12: libmsgpack-dev
            if apt-cache show libmsgpack-c-dev >/dev/null 2>&1; then pkgs+=(libmsgpack-c-dev); else pkgs+=(libmsgpack-dev); fi
        else
            pkgs+=("$p")
        fi
    done
    log "installing ${pkgs[*]}"
    timeout 600 apt-get install -y -qq --no-install-recommends "${pkgs[@]}" >/dev/null
fi

# ---------------------------------------------------------------- 2. build
WORK="$(mktemp -d -t sre-cpp-client-XXXXXX)"
SERVER_PID=""
cleanup() {
    if [ -n "$SERVER_PID" ] && kill -0 "$SERVER_PID" 2>/dev/null; then
        kill -TERM -- "-$SERVER_PID" 2>/dev/null || kill -TERM "$SERVER_PID" 2>/dev/null || true
        for _ in $(seq 1 100); do kill -0 "$SERVER_PID" 2>/dev/null || break; sleep 0.2; done
        kill -KILL -- "-$SERVER_PID" 2>/dev/null || true
    fi
    rm -rf "$WORK"
}
trap cleanup EXIT

log "building in $WORK/build"
timeout 300 cmake -S "$HERE" -B "$WORK/build" -DCMAKE_BUILD_TYPE=Release >"$WORK/cmake.log" 2>&1 \
    || { cat "$WORK/cmake.log" >&2; exit 1; }
timeout 600 cmake --build "$WORK/build" -j 2 >>"$WORK/cmake.log" 2>&1 || { cat "$WORK/cmake.log" >&2; exit 1; }
CLIENT="$WORK/build/sre_client_demo"

# ---------------------------------------------------------------- 3. server on a free loopback port
cd "$REPO"
SRE_WORKERS=1 SRE_AUTH_TOKENS="$TOKEN" SRE_REQUEST_TIMEOUT_S=60 \
    setsid "$PYTHON" -m service --host 127.0.0.1 --port 0 >"$WORK/server.log" 2>&1 </dev/null &
SERVER_PID=$!
deadline=$((SECONDS + START_TIMEOUT_S))
PORT=""
while [ -z "$PORT" ]; do
    PORT="$(grep -o 'Uvicorn running on http://127.0.0.1:[0-9]*' "$WORK/server.log" | head -1 | sed 's/.*://' || true)"
    if [ -z "$PORT" ]; then
        if ! kill -0 "$SERVER_PID" 2>/dev/null || [ $SECONDS -ge $deadline ]; then
            log "server did not start:"; cat "$WORK/server.log" >&2; exit 1
        fi
        sleep 0.2
    fi
done
URL="http://127.0.0.1:$PORT"
until curl -sf --max-time 2 -o /dev/null "$URL/v1/ready"; do
    if ! kill -0 "$SERVER_PID" 2>/dev/null || [ $SECONDS -ge $deadline ]; then
        log "server not ready:"; cat "$WORK/server.log" >&2; exit 1
    fi
    sleep 0.2
done
log "server ready at $URL"

# ---------------------------------------------------------------- 4. run the client and check it
fail() { log "FAILED: $*"; echo "--- client output"; cat "$WORK/out.txt"; echo "--- server log"; tail -50 "$WORK/server.log"; exit 1; }

if timeout 60 "$CLIENT" --url "$URL" >"$WORK/out.txt" 2>&1; then fail "accepted without a token"; fi
grep -q "status=401 code=unauthorized" "$WORK/out.txt" || fail "no 401 without a token"

timeout 120 "$CLIENT" --url "$URL" --token "$TOKEN" --check-errors --map >"$WORK/out.txt" 2>&1 || fail "client exit status $?"
cat "$WORK/out.txt"
grep -q '^health: {"status":"alive"' "$WORK/out.txt" || fail "health"
grep -q "^recommended_mode: walk$" "$WORK/out.txt" || fail "walk not recommended in front of an open doorway"
grep -q "^grid: frame=world resolution=0.1 shape=100x100 origin=(-5, -5) yaw_bins=16$" "$WORK/out.txt" \
    || fail "default grid metadata"
grep -q "^layers: 14$" "$WORK/out.txt" || fail "layer count"
grep -Eq "^  feasible/walk +\|u1 16x100x100$" "$WORK/out.txt" || fail "feasible/walk layer"
grep -Eq "^cost: cells=10000 known=[1-9][0-9]* " "$WORK/out.txt" || fail "no known cost cell"
grep -q "^error check: status=422 code=invalid field=points.shape$" "$WORK/out.txt" || fail "422 for N x 2"
grep -Eq "^map: created id=[0-9a-f]{32} frame=odom scans=0$" "$WORK/out.txt" || fail "map creation"
grep -Eq "^map: scans=2 stamp=10.1 known=[1-9][0-9]* seen_twice=[1-9][0-9]* grid=200x200 origin=\(-9.8, -10\) layers=2$" \
    "$WORK/out.txt" || fail "map after two scans"
grep -q "^stale check: status=409 code=stale_scan field=stamp$" "$WORK/out.txt" || fail "409 for an older scan"
grep -q "^deleted: status=404 code=map_not_found$" "$WORK/out.txt" || fail "404 after delete"
curl -sf --max-time 5 "$URL/v1/health" >/dev/null || fail "health after the error"

# 5. (cleanup) stops the server.
echo "cpp-client-test: 1 passed, 0 failed"
