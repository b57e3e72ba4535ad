# One command, from the repository root:
#   docker compose -f docker/compose.yaml up --build        # then http://127.0.0.1:8000/v1/ready
# Every SRE_* setting may be set in the shell or an .env file beside this file (the variables
# below are passed through; add others, e.g. SRE_MAX_POINTS, to `environment:` the same way).
#   SRE_PUBLISH=0.0.0.0:8000 SRE_WORKERS=4 SRE_AUTH_TOKENS=secret docker compose -f docker/compose.yaml up -d
services:
  sre:
    image: ${SRE_IMAGE:-sre:latest}
    build:
      context: ..
      dockerfile: docker/Dockerfile
      args:
        BASE_IMAGE: ${SRE_BASE_IMAGE:-python:3.11-slim}
    ports:
      - "${SRE_PUBLISH:-127.0.0.1:8000}:8000"
    environment:
      SRE_WORKERS: ${SRE_WORKERS:-2}
      SRE_QUEUE_SIZE: ${SRE_QUEUE_SIZE:-1}
      SRE_REQUEST_TIMEOUT_S: ${SRE_REQUEST_TIMEOUT_S:-60}
      SRE_LOG_LEVEL: ${SRE_LOG_LEVEL:-info}
      SRE_AUTH_TOKENS: ${SRE_AUTH_TOKENS:-}
      SRE_CORS_ORIGINS: ${SRE_CORS_ORIGINS:-}
    deploy:
      resources:
        limits:          # keep cpus >= SRE_WORKERS; memory: ~170 MB per idle worker plus the scans in flight
          cpus: "2"
          memory: 3g
        reservations:
          memory: 1g
    # The image's HEALTHCHECK (GET /v1/health) applies; readiness is GET /v1/ready.
    stop_signal: SIGTERM
    stop_grace_period: 70s      # SRE_REQUEST_TIMEOUT_S + 10 s: requests in flight finish
    restart: unless-stopped
    cap_drop: [ALL]
    security_opt: ["no-new-privileges:true"]
