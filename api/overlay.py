"""The wire contract of a map's overlay (``/v1/maps/{id}/overlay``): the robot's pose and a plan to draw.

The live map page (``GET /viewer``) draws a map's layers; what the map itself does not hold,
the robot's current pose and a planned path, a client may attach to the map with
``PUT /v1/maps/{id}/overlay`` (``sre replay --server`` does, after each scan). The server
keeps the latest overlay of each map in memory only, for as long as the map lives; nothing
in it changes the map or its layers.

Body of ``PUT`` (every field optional; the body replaces the whole overlay)::

    pose   {x, y, yaw}                     the robot's base [m, m, rad] in the map's frame
    plan   {waypoints: [[x, y, yaw], ...], modes?: [str, ...], solved?: bool, cost?: float}
    stamp  seconds or {sec, nanosec}       what the overlay refers to (e.g. the scan's stamp)

Answer of ``PUT`` and ``GET``: ``{id, revision, pose, plan, stamp}`` (null where not given;
``revision`` counts the PUTs, 0 before the first), so a page polls cheaply.

>>> parse_overlay({"pose": {"x": 1.0, "y": 2.0, "yaw": 0.5}, "plan": {"waypoints": [[0, 0, 0], [1, 0, 0]]}})["plan"]
{'waypoints': [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], 'modes': None, 'solved': None, 'cost': None}
>>> parse_overlay({"pose": {"x": 1.0, "y": 2.0}})
Traceback (most recent call last):
...
api.errors.InvalidRequestError: `pose.yaw`: Field required
"""

from __future__ import annotations

import math
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from .errors import InvalidRequestError
from .maps import stamp_seconds
from .schema import Stamp, _first_error

__all__ = ["Overlay", "OverlayPose", "OverlayPlan", "OverlayAnswer", "parse_overlay", "MAX_WAYPOINTS",
           "openapi_components"]

MAX_WAYPOINTS = 100_000
"""Longest plan an overlay holds."""

_STRICT = ConfigDict(extra="forbid", strict=True)
_Number = float | int


class OverlayPose(BaseModel):
    """The robot's base in the map's frame."""

    model_config = _STRICT
    x: _Number = Field(description="[m]")
    y: _Number = Field(description="[m]")
    yaw: _Number = Field(description="Heading [rad], 0 = +x.")


class OverlayPlan(BaseModel):
    """A path to draw over the map (e.g. ``planner_adapters.plan``'s waypoints)."""

    model_config = _STRICT
    waypoints: list[list[_Number]] = Field(max_length=MAX_WAYPOINTS,
                                           description="[[x, y, yaw], ...] [m, m, rad] in the map's frame.")
    modes: list[str] | None = Field(None, description="The mode at each waypoint.")
    solved: bool | None = None
    cost: _Number | None = None

    @model_validator(mode="after")
    def _shapes(self) -> "OverlayPlan":
        if any(len(w) != 3 for w in self.waypoints):
            raise ValueError("`plan.waypoints` must be [[x, y, yaw], ...]")
        if self.modes is not None and len(self.modes) != len(self.waypoints):
            raise ValueError("`plan.modes` must have one mode per waypoint")
        return self


class Overlay(BaseModel):
    """Body of ``PUT /v1/maps/{id}/overlay``."""

    model_config = _STRICT
    pose: OverlayPose | None = None
    plan: OverlayPlan | None = None
    stamp: Stamp | None = None


class OverlayAnswer(BaseModel):
    """Answer of the overlay endpoints."""

    id: str
    revision: int = Field(description="PUTs so far (0: none).")
    pose: OverlayPose | None
    plan: OverlayPlan | None
    stamp: float | None = Field(description="[s]")


def _finite(values: list[Any], field: str) -> list[float]:
    out = [float(v) for v in values]
    if not all(math.isfinite(v) for v in out):
        raise InvalidRequestError(f"`{field}` must be finite numbers", field=field)
    return out


def parse_overlay(obj: Any) -> dict[str, Any]:
    """A validated overlay as plain Python (``pose``, ``plan``, ``stamp`` [s]; None where absent).

    Raises
    ------
    InvalidRequestError
        Not a map, unknown keys, missing coordinates, non-finite numbers, ragged waypoints.
    """
    if not isinstance(obj, dict):
        raise InvalidRequestError(f"the body must be a map, got {type(obj).__name__}", field=None)
    try:
        Overlay.model_validate(obj)
    except ValidationError as exc:
        raise _first_error(exc, obj) from exc
    pose = plan = None
    if obj.get("pose") is not None:
        x, y, yaw = _finite([obj["pose"][k] for k in ("x", "y", "yaw")], "pose")
        pose = {"x": x, "y": y, "yaw": yaw}
    if obj.get("plan") is not None:
        p = obj["plan"]
        waypoints = [_finite(w, f"plan.waypoints.{k}") for k, w in enumerate(p["waypoints"])]
        cost = p.get("cost")
        plan = {"waypoints": waypoints, "modes": p.get("modes"), "solved": p.get("solved"),
                "cost": None if cost is None else float(cost)}
    stamp = None if obj.get("stamp") is None else stamp_seconds(obj["stamp"])
    return {"pose": pose, "plan": plan, "stamp": stamp}


def openapi_components() -> dict[str, Any]:
    """JSON schemas of the overlay models, for ``#/components/schemas``."""
    from pydantic.json_schema import models_json_schema

    _, top = models_json_schema([(m, "validation") for m in (Overlay, OverlayAnswer)],
                                ref_template="#/components/schemas/{model}")
    return top.get("$defs", {})
