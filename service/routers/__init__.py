"""One router per resource: ``analyze`` (POST /v1/analyze), ``maps`` (/v1/maps...), ``health`` (/v1/health, /v1/ready,
/v1/info) and ``metrics`` (/metrics)."""
