"""The SRE wire contract (``/v1``): array codec, request / response schemas, errors, Python client.

Shared by the server (:mod:`service`) and clients, so the two cannot drift. See
``api/README.md`` for the contract in prose, with curl examples.
"""

from .errors import APIError
from .schema import API_VERSION

__all__ = ["API_VERSION", "APIError"]
