"""Robot profiles: locomotion modes with body extents (SPEC §7) and traversal limits.

Extents are the body's min and max corners in the base frame B (REP-103: x forward,
y left, z up; metres). The default profile is the paper's humanoid with the base origin
on the ground between the feet: ``walk`` (0.4 x 0.72 x 1.72 m), then ``crawl``
(1.2 x 0.8 x 0.6 m). Order is preference: the recommended mode is the first feasible one.

Limits and cost weights are used by the gridded layers (``sre.layers``): a cell is
traversable for a mode when slope <= ``max_slope_deg``, roughness <= ``max_roughness``,
step <= ``max_step`` and clearance >= the body height. The cost of a traversable cell is
``w_slope*slope/max_slope + w_roughness*rough/max_rough + w_step*step/max_step +
w_clearance*(1 - margin)`` divided by the sum of the weights (0..1), see ``sre.layers``.

>>> walk = default_robot().modes[0]
>>> walk.name, walk.semi_axes, walk.center
('walk', (0.2, 0.36, 0.86), (0.0, 0.0, 0.86))
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

from .errors import InvalidParameterError

__all__ = ["Mode", "RobotProfile", "default_robot"]

_MODE_KEYS = {"name", "extents_min", "extents_max", "size", "max_slope_deg", "max_roughness",
              "max_step", "w_slope", "w_roughness", "w_step", "w_clearance"}


#: Smallest and largest body size along any axis [m]: an ellipse of a thousandth of a millimetre
#: or of kilometres is a mistyped unit, and divisions by its semi-axes overflow in the ellipse search.
MIN_BODY_SIZE_M = 1e-3
MAX_BODY_SIZE_M = 1e3


@dataclass(frozen=True, slots=True)
class Mode:
    """One locomotion mode: body extents in the base frame [m] and traversal limits."""

    name: str
    extents_min: tuple[float, float, float]
    extents_max: tuple[float, float, float]
    max_slope_deg: float = 30.0
    max_roughness: float = 0.2
    max_step: float = 0.2
    w_slope: float = 1.0
    w_roughness: float = 1.0
    w_step: float = 1.0
    w_clearance: float = 0.5

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or "/" in self.name:
            raise InvalidParameterError(f"mode name must be a non-empty string without '/', got {self.name!r}",
                                        field="robot.modes.name")
        try:
            lo = tuple(float(v) for v in self.extents_min)
            hi = tuple(float(v) for v in self.extents_max)
        except (TypeError, ValueError) as exc:
            raise InvalidParameterError(f"mode {self.name!r}: extents must be 3 finite numbers each",
                                        field="robot.modes.extents") from exc
        if any(isinstance(v, bool) for v in (*self.extents_min, *self.extents_max)) or len(lo) != 3 or len(hi) != 3 or not all(map(math.isfinite, lo + hi)):
            raise InvalidParameterError(f"mode {self.name!r}: extents must be 3 finite numbers each",
                                        field="robot.modes.extents")
        if not all(h > l for l, h in zip(lo, hi)):
            raise InvalidParameterError(f"mode {self.name!r}: extents_max must exceed extents_min on every axis",
                                        field="robot.modes.extents")
        size = [h - l for l, h in zip(lo, hi)]
        if not all(MIN_BODY_SIZE_M <= v <= MAX_BODY_SIZE_M for v in size):
            raise InvalidParameterError(f"mode {self.name!r}: the body must be {MIN_BODY_SIZE_M} to "
                                        f"{MAX_BODY_SIZE_M:g} m along every axis, got {size}", field="robot.modes.extents")
        object.__setattr__(self, "extents_min", lo)
        object.__setattr__(self, "extents_max", hi)
        for name in ("max_slope_deg", "max_roughness", "max_step"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InvalidParameterError(f"mode {self.name!r}: `{name}` must be > 0, got {v!r}",
                                            field=f"robot.modes.{name}")
        for name in ("w_slope", "w_roughness", "w_step", "w_clearance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InvalidParameterError(f"mode {self.name!r}: `{name}` must be >= 0, got {v!r}",
                                            field=f"robot.modes.{name}")

    @property
    def size(self) -> tuple[float, float, float]:
        """Body length, width, height [m] (x, y, z)."""
        return tuple(h - l for l, h in zip(self.extents_min, self.extents_max))  # type: ignore[return-value]

    @property
    def semi_axes(self) -> tuple[float, float, float]:
        """Ellipsoid semi-axes (a, b, c) [m] = size / 2 (SPEC §7)."""
        return tuple(round(s / 2.0, 12) for s in self.size)  # type: ignore[return-value]

    @property
    def center(self) -> tuple[float, float, float]:
        """Ellipsoid centre in the base frame [m]: the middle of the extents."""
        return tuple(round((l + h) / 2.0, 12) for l, h in zip(self.extents_min, self.extents_max))  # type: ignore

    @property
    def height(self) -> float:
        """Body height [m]."""
        return self.size[2]

    @classmethod
    def from_mapping(cls, m: Mapping[str, Any]) -> "Mode":
        """From ``{name, extents_min, extents_max}`` or ``{name, size}`` (size centred in x, y, from z = 0)."""
        if isinstance(m, Mode):
            return m
        if not isinstance(m, Mapping):
            raise InvalidParameterError("each mode must be a mapping", field="robot.modes")
        unknown = sorted(set(m) - _MODE_KEYS)
        if unknown:
            raise InvalidParameterError(f"unknown mode key(s): {', '.join(unknown)}", field="robot.modes")
        kw = dict(m)
        if "size" in kw:
            if "extents_min" in kw or "extents_max" in kw:
                raise InvalidParameterError("give either `size` or `extents_min`/`extents_max`", field="robot.modes")
            try:
                sx, sy, sz = (float(v) for v in kw.pop("size"))
            except (TypeError, ValueError) as exc:
                raise InvalidParameterError("`size` must be 3 numbers [m]", field="robot.modes.size") from exc
            kw["extents_min"] = (-sx / 2, -sy / 2, 0.0)
            kw["extents_max"] = (sx / 2, sy / 2, sz)
        if "name" not in kw or "extents_min" not in kw or "extents_max" not in kw:
            raise InvalidParameterError("a mode needs `name` and `size` or `extents_min`/`extents_max`",
                                        field="robot.modes")
        try:
            return cls(**kw)
        except TypeError as exc:
            raise InvalidParameterError(f"bad mode: {exc}", field="robot.modes") from exc

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "extents_min": list(self.extents_min), "extents_max": list(self.extents_max),
                "max_slope_deg": self.max_slope_deg, "max_roughness": self.max_roughness,
                "max_step": self.max_step, "w_slope": self.w_slope, "w_roughness": self.w_roughness,
                "w_step": self.w_step, "w_clearance": self.w_clearance}


@dataclass(frozen=True, slots=True)
class RobotProfile:
    """Locomotion modes in order of preference."""

    modes: tuple[Mode, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        modes = tuple(self.modes)
        if not modes:
            raise InvalidParameterError("a robot profile needs at least one mode", field="robot.modes")
        names = [m.name for m in modes]
        if len(set(names)) != len(names):
            raise InvalidParameterError(f"mode names must be unique, got {names}", field="robot.modes")
        object.__setattr__(self, "modes", modes)

    def mode(self, name: str) -> Mode:
        for m in self.modes:
            if m.name == name:
                return m
        raise InvalidParameterError(f"unknown mode {name!r}; modes: {[m.name for m in self.modes]}", field="mode")

    @property
    def names(self) -> list[str]:
        return [m.name for m in self.modes]

    @classmethod
    def from_any(cls, robot: "RobotProfile | Mapping[str, Any] | Sequence[Any] | None") -> "RobotProfile":
        """From a profile, ``{"modes": [...]}``, a list of modes, or None (the default humanoid)."""
        if robot is None:
            return default_robot()
        if isinstance(robot, RobotProfile):
            return robot
        if isinstance(robot, Mapping):
            unknown = sorted(set(robot) - {"modes"})
            if unknown:
                raise InvalidParameterError(f"unknown robot key(s): {', '.join(unknown)}", field="robot")
            robot = robot.get("modes", ())
        if isinstance(robot, (str, bytes)) or not isinstance(robot, Sequence):
            raise InvalidParameterError("`robot` must be a profile, a mapping with `modes`, or a list of modes",
                                        field="robot")
        return cls(tuple(Mode.from_mapping(m) for m in robot))

    def to_dict(self) -> dict[str, Any]:
        return {"modes": [m.to_dict() for m in self.modes]}


def default_robot() -> RobotProfile:
    """The paper's humanoid: walk 0.4 x 0.72 x 1.72 m, then crawl 1.2 x 0.8 x 0.6 m."""
    return RobotProfile((
        Mode("walk", (-0.2, -0.36, 0.0), (0.2, 0.36, 1.72),
             max_slope_deg=30.0, max_roughness=0.2, max_step=0.2),
        Mode("crawl", (-0.6, -0.4, 0.0), (0.6, 0.4, 0.6),
             max_slope_deg=20.0, max_roughness=0.3, max_step=0.15),
    ))
