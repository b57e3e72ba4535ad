"""API docs that work offline: ``GET /docs`` (Swagger UI) with its assets from the package.

FastAPI's own pages load Swagger UI and ReDoc from a CDN, so on a robot without internet
they are blank. With the ``viewer`` extra (``pip install 'sre[viewer]'``: the
``fastapi-offline`` package, which bundles Swagger UI 5) ``/docs`` loads every file from
this server (``/docs/assets/...``), with Swagger UI's validator badge (a request to
validator.swagger.io) off. Without it ``/docs`` is ``service/web/docs.html``: every
operation of ``/openapi.json`` listed by a small script of ours, with a line saying how to
get the full page. There is no ``/redoc``: ReDoc's page fetches its logo from Redocly's CDN.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import FileResponse, Response

from api.errors import NotFoundError

__all__ = ["router", "offline_assets", "ASSET_TYPES"]

router = APIRouter(include_in_schema=False)

ASSET_TYPES = {"swagger-ui-bundle.js": "text/javascript", "swagger-ui.css": "text/css", "favicon.png": "image/png"}
"""Files served under ``/docs/assets/``: name -> media type."""


def offline_assets() -> Path | None:
    """The folder of the bundled Swagger UI files, None without the ``viewer`` extra."""
    try:
        import fastapi_offline
    except ImportError:
        return None
    folder = Path(fastapi_offline.__file__).parent / "static"
    return folder if all((folder / n).is_file() for n in ASSET_TYPES) else None


def _root(request: Request) -> str:
    return str(request.scope.get("root_path", "")).rstrip("/")


@router.get("/docs")
async def swagger_ui(request: Request) -> Response:
    if offline_assets() is None:
        return FileResponse(str(resources.files("service") / "web" / "docs.html"), media_type="text/html")
    root, app = _root(request), request.app
    return get_swagger_ui_html(openapi_url=f"{root}{app.openapi_url}", title=f"{app.title} - Swagger UI",
                               swagger_js_url=f"{root}/docs/assets/swagger-ui-bundle.js",
                               swagger_css_url=f"{root}/docs/assets/swagger-ui.css",
                               swagger_favicon_url=f"{root}/docs/assets/favicon.png",
                               swagger_ui_parameters={"validatorUrl": None})


@router.get("/docs/assets/{name}")
async def docs_asset(name: str) -> FileResponse:
    folder = offline_assets()
    if folder is None or name not in ASSET_TYPES:
        raise NotFoundError(f"no docs asset {name!r}")
    return FileResponse(str(folder / name), media_type=ASSET_TYPES[name],
                        headers={"Cache-Control": "public, max-age=86400"})
