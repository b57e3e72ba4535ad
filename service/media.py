"""Content negotiation: which format a request is read in and its answer or error written in.

- Success: msgpack unless ``Accept`` prefers ``application/json`` (the contract).
- Errors: the ``Accept`` preference if any, else the request's own format (msgpack for a
  msgpack body, JSON otherwise), so a client reads an error the way it reads answers.
"""

from __future__ import annotations

from typing import Any

from fastapi import Request
from fastapi.responses import Response

from api import codec

__all__ = ["answer_type", "error_type", "encoded_response"]


def answer_type(request: Request) -> str:
    """Media type of a successful answer."""
    return codec.preferred_media_type(request.headers.get("accept")) or codec.MSGPACK


def error_type(request: Request) -> str:
    """Media type of an error answer."""
    preferred = codec.preferred_media_type(request.headers.get("accept"))
    if preferred is not None:
        return preferred
    content_type = (request.headers.get("content-type") or "").split(";", 1)[0].strip().lower()
    return codec.MSGPACK if content_type in codec.MSGPACK_ALIASES else codec.JSON


def encoded_response(obj: Any, media_type: str, status_code: int = 200,
                     headers: dict[str, str] | None = None) -> Response:
    """A response with `obj` (plain Python) encoded as `media_type`."""
    return Response(codec.dumps(codec.plain(obj), media_type), status_code=status_code, media_type=media_type,
                    headers=headers)
