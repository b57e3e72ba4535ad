"""The live map page: ``GET /viewer`` and its static files (``service/web/``), plus the colour scales it draws with.

Static HTML + JS + CSS shipped in the package (no build step, nothing from a CDN). The page
reads the map endpoints (``GET /v1/maps``, ``GET /v1/maps/{id}?layers=...`` as JSON) and the
map's overlay (``GET /v1/maps/{id}/overlay``), polling once a second; with auth on it asks
for the token and sends it as a bearer token. ``GET /viewer/scales.json?layers=a,b`` gives,
per layer, the colour map, unit and fixed range of the PNG figures
(:mod:`sre.layer_figures`) and each colour map as a table of 8-bit RGB, so the page's
colours are the PNGs' colours, value for value.

The page itself needs no token: it holds no map data.
"""

from __future__ import annotations

from functools import lru_cache
from importlib import resources
from typing import Any

from fastapi import APIRouter
from fastapi.responses import FileResponse, JSONResponse, Response

from api.errors import InvalidRequestError, NotFoundError
from sre.layer_figures import UNKNOWN_GREY, default_cmap, fixed_range, layer_unit

__all__ = ["router", "WEB_DIR", "ASSETS", "scales"]

router = APIRouter(tags=["viewer"], include_in_schema=False)

WEB_DIR = resources.files("service") / "web"
"""The page's files (package data)."""
ASSETS = {"viewer.js": "text/javascript", "viewer.css": "text/css"}
"""Files served under ``/viewer/``: name -> media type."""
_NO_STORE = {"Cache-Control": "no-cache"}
_MAX_LAYERS = 64


def _rgb(values: Any) -> list[int]:
    return [int(v) for v in values[:3]]


@lru_cache(maxsize=32)
def _lut(cmap: str) -> list[list[int]]:
    import matplotlib

    cm = matplotlib.colormaps[cmap]
    return [_rgb(c) for c in cm(range(cm.N), bytes=True)]


def scales(names: list[str]) -> dict[str, Any]:
    """Colour map, unit and fixed range of each layer, and the tables of those colour maps (module docstring)."""
    layers = {n: {"cmap": default_cmap(n), "unit": layer_unit(n), "range": fixed_range(n),
                  "categorical": n == "mode"} for n in names}
    return {"unknown_rgb": [int(round(255 * c)) for c in UNKNOWN_GREY], "over_rgb": [255, 255, 255],
            "layers": layers, "colormaps": {c: _lut(c) for c in sorted({v["cmap"] for v in layers.values()})}}


@router.get("/viewer")
async def viewer_page() -> FileResponse:
    """The live map page (``?map=<id>&layer=cost&yaw=0`` preselect; see README "Live map page")."""
    return FileResponse(str(WEB_DIR / "index.html"), media_type="text/html", headers=_NO_STORE)


@router.get("/viewer/scales.json")
async def viewer_scales(layers: str = "") -> Response:
    names = [n.strip() for n in layers.split(",") if n.strip()]
    if len(names) > _MAX_LAYERS:
        raise InvalidRequestError(f"at most {_MAX_LAYERS} layers", field="layers")
    return JSONResponse(scales(names))


@router.get("/viewer/{name}")
async def viewer_asset(name: str) -> FileResponse:
    if name not in ASSETS:
        raise NotFoundError(f"no file {name!r} in the viewer")
    return FileResponse(str(WEB_DIR / name), media_type=ASSETS[name], headers=_NO_STORE)
