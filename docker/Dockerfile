# The SRE service image. Build from the repository root:
#
#   docker build -f docker/Dockerfile -t sre .
#   docker run --rm -p 8000:8000 sre            # then GET http://127.0.0.1:8000/v1/ready
#
# Build arguments (none needed):
#   BASE_IMAGE   python:3.11-slim (default) or any Debian bookworm image; without a Python
#                (e.g. a plain debian:bookworm) Debian's python3 (3.11) is installed.
#   PYTHON       the interpreter to build the venv with: python3 (default; /usr/local/bin in
#                python:*-slim, /usr/bin with Debian's python3).
#   PIP_INDEX_URL, PIP_EXTRA_INDEX_URL, PIP_TRUSTED_HOST, PIP_DEFAULT_TIMEOUT, and Docker's
#                predefined HTTP_PROXY / HTTPS_PROXY / NO_PROXY: used by the build stage only.
# Extra CA certificates (a TLS-intercepting corporate proxy): put PEM files named *.crt in
# docker/certs/ before building. They are trusted by apt and pip in the build stage only;
# the final image carries neither them nor any pip/proxy setting.
#
# Runtime: every SRE_* variable (service/README.md) is read from the environment; the image
# sets only SRE_HOST=0.0.0.0 and SRE_PORT=8000. SRE_WORKERS defaults to the CPUs the container
# may use (at most 8). tini is PID 1; SIGTERM shuts down cleanly with exit status 0.

ARG BASE_IMAGE=python:3.11-slim

# ---------------------------------------------------------------------------------------------
# base: Python and the shared libraries the wheels need at run time (shared by both stages, so
# the venv's interpreter path is the same in the build and the final image).
FROM ${BASE_IMAGE} AS base
ARG PYTHON=python3
# The wheels bundle their libraries; numba's OpenMP threading layer loads libgomp when present.
# open3d (and the GL, X11 and libusb libraries its wheel links) is not in the image: only
# sre.scenes and the benchmark's peer use it (the `scenes` extra), never serving.
RUN set -eux; \
    pkgs="libgomp1 tini"; \
    if ! command -v "$PYTHON" >/dev/null 2>&1; then pkgs="$pkgs python3"; fi; \
    apt-get update; \
    DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends $pkgs; \
    apt-get clean; rm -rf /var/lib/apt/lists/* /var/cache/apt/* /var/log/apt /var/log/dpkg.log; \
    "$PYTHON" -c 'import sys; assert sys.version_info >= (3, 11), sys.version; print(sys.executable, sys.version)'

# ---------------------------------------------------------------------------------------------
# build: a venv at /opt/sre/venv with the project and its dependencies (all wheels: no compiler).
FROM base AS build
ARG PYTHON=python3
ARG PIP_INDEX_URL
ARG PIP_EXTRA_INDEX_URL
ARG PIP_TRUSTED_HOST
ARG PIP_DEFAULT_TIMEOUT=120
COPY docker/certs/ /tmp/extra-certs/
RUN set -eux; \
    pkgs="ca-certificates"; \
    if ! "$PYTHON" -c 'import ensurepip, venv' >/dev/null 2>&1; then pkgs="$pkgs python3-venv"; fi; \
    apt-get update; \
    DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends $pkgs; \
    find /tmp/extra-certs -type f -name '*.crt' -exec cp {} /usr/local/share/ca-certificates/ \; ; \
    update-ca-certificates; \
    rm -rf /var/lib/apt/lists/*
ENV PIP_CERT=/etc/ssl/certs/ca-certificates.crt \
    SSL_CERT_FILE=/etc/ssl/certs/ca-certificates.crt \
    REQUESTS_CA_BUNDLE=/etc/ssl/certs/ca-certificates.crt \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1
RUN "$PYTHON" -m venv /opt/sre/venv
WORKDIR /src
# Dependencies first (read from pyproject.toml: the core and the `viewer` extra, i.e. /docs with
# its assets offline), so a source change does not re-download them.
COPY pyproject.toml README.md ./
RUN set -eux; \
    /opt/sre/venv/bin/python -c 'import tomllib; p = tomllib.load(open("pyproject.toml", "rb"))["project"]; \
print("\n".join(p["dependencies"] + p["optional-dependencies"]["viewer"]))' > /tmp/requirements.txt; \
    cat /tmp/requirements.txt; \
    /opt/sre/venv/bin/python -m pip install -r /tmp/requirements.txt
COPY sre ./sre
COPY service ./service
COPY api ./api
COPY planner_adapters ./planner_adapters
RUN set -eux; \
    /opt/sre/venv/bin/python -m pip install --no-deps . ; \
    /opt/sre/venv/bin/python -m pip check; \
    /opt/sre/venv/bin/python -m pip uninstall -y pip setuptools wheel; \
    # the test suites of the scientific wheels (~60 MB with their bytecode); nothing imports them
    find /opt/sre/venv/lib/python3*/site-packages/numpy /opt/sre/venv/lib/python3*/site-packages/scipy \
         /opt/sre/venv/lib/python3*/site-packages/numba /opt/sre/venv/lib/python3*/site-packages/matplotlib \
         -type d -name tests -prune -exec rm -rf {} +; \
    rm -rf /root/.cache

# ---------------------------------------------------------------------------------------------
# final: the venv, a non-root user, tini. No compiler, no pip, no caches but numba's (below).
FROM base AS final
ARG SRE_UID=10001
RUN groupadd --system --gid "$SRE_UID" sre \
 && useradd --system --uid "$SRE_UID" --gid "$SRE_UID" --home-dir /home/sre --create-home \
        --shell /usr/sbin/nologin sre
COPY --from=build /opt/sre/venv /opt/sre/venv
COPY docker/healthcheck.py /opt/sre/healthcheck.py
ENV PATH=/opt/sre/venv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    NUMBA_CACHE_DIR=/home/sre/.cache/numba \
    MPLCONFIGDIR=/home/sre/.cache/matplotlib \
    SRE_HOST=0.0.0.0 \
    SRE_PORT=8000
USER ${SRE_UID}:${SRE_UID}
WORKDIR /home/sre
# numba compiles on first use and caches to NUMBA_CACHE_DIR: compile every kernel here, as the
# runtime user (scripts/precompile.py: analysis, sensors, map update, A*, replanner), so that a
# worker's start, its warm-up before /v1/ready and a first map scan load machine code instead of
# compiling it. A CPU other than the build machine's recompiles once into the same (writable) folder.
COPY scripts/precompile.py /opt/sre/precompile.py
RUN python /opt/sre/precompile.py \
 && du -sh "$NUMBA_CACHE_DIR"
EXPOSE 8000
STOPSIGNAL SIGTERM
HEALTHCHECK --interval=15s --timeout=5s --start-period=60s --retries=3 \
    CMD ["python", "/opt/sre/healthcheck.py"]
# uvicorn re-raises the SIGTERM it handled after a clean shutdown (status 143): -e 143 maps it to 0.
ENTRYPOINT ["/usr/bin/tini", "-e", "143", "--"]
CMD ["sre", "serve"]
