"""Every analysis parameter, with its default, unit and the SPEC section it comes from.

One name everywhere: the ``params`` key of :func:`sre.analyze`, the field of
:class:`Params`, the wire format and the docs use the same word. Unknown names are an
error (:class:`~sre.errors.InvalidParameterError`), never silently ignored.

>>> p = Params.from_mapping({"voxel_size": 0.05})
>>> p.voxel_size, p.face_edge_limit
(0.05, 0.4)
>>> Params().h_box_m  # Eq. 8 with the defaults: 2 * 2.0 * tan((20 + 63.5) / 2 deg)
3.5701...
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any, Literal, Mapping

from .errors import InvalidParameterError

__all__ = ["Params", "PARAM_DOCS"]


def _p(default: Any, unit: str, spec: str, doc: str) -> Any:
    return field(default=default, metadata={"unit": unit, "spec": spec, "doc": doc})


@dataclass(frozen=True, slots=True)
class Params:
    """Analysis parameters (SPEC §0-7; §9 for terrain maps). Metres; degrees where named ``_deg``."""

    implementation: Literal["fast", "reference"] = _p(
        "fast", "", "-", "'fast': numba Delaunay (incremental insertion) and cell-bucketed sums; 'reference': qhull "
        "and k-d trees (slower; the same results up to ties between equally valid triangulations).")
    threads: int = _p(
        2, "", "-", "Threads for independent stages (the virtual plane and ellipses beside the mesh, the centroid "
        "mesh beside the normal averaging; >= 3: also two halves of each triangulation at once); 1 = one after the "
        "other. 1 and 2 give identical results; >= 3 the same up to equally valid diagonals at exact ties.")
    # §0 / §1: range filter and voxel filter
    r_min: float = _p(0.1, "m", "§0", "Drop points nearer than this to the sensor origin.")
    r_max: float = _p(100.0, "m", "§0", "Drop points farther than this from the sensor origin.")
    voxel_size: float = _p(0.02, "m", "§1", "Voxel edge length v of Eq. 2.")
    voxel_mode: Literal["centroid", "round"] = _p(
        "centroid", "", "§1", "'centroid': mean of a voxel's points; 'round': the paper's lattice point.")
    # §2: mesh and face refinement
    alpha: float = _p(0.2, "m", "§2", "Largest enclosing-ball radius of a kept triangle (the α of the α-complex).")
    max_incidence_deg: float = _p(
        85.0, "deg", "§2", "Drop faces seen more obliquely than this (angle between normal and line of sight): "
        "depth-discontinuity 'veils' between objects; 90 keeps all.")
    max_face_area: float = _p(0.05, "m^2", "§2", "Face refinement threshold T_A (Eq. 4).")
    max_face_edge: float | None = _p(None, "m", "§2", "Face refinement threshold T_L (Eq. 5); None = 2·alpha.")
    refine_rule: Literal["strict", "paper"] = _p(
        "strict", "", "§2", "'strict': keep iff A <= T_A and max(L) <= T_L; 'paper': A <= T_A or min(L) <= T_L.")
    # §3: slope
    normal_radius: float = _p(0.1, "m", "§3", "Radius of the area-weighted normal average; 0 = raw face normals.")
    # §4: centroid mesh and roughness
    centroid_alpha: float | None = _p(None, "m", "§4", "α of the centroid mesh; None = alpha.")
    # §5: virtual box
    d_box: float = _p(2.0, "m", "§5", "Distance from the base to the virtual box's front face, along the heading.")
    l_box: float = _p(0.6, "m", "§5", "Depth of the virtual box along the heading (about one step).")
    h_box: float | None = _p(None, "m", "§5", "Height of the virtual box; None = Eq. 8.")
    w_box: float | None = _p(None, "m", "§5", "Width of the virtual box; None = h_box.")
    fov_deg: float = _p(20.0, "deg", "§5", "Sensor's vertical field of view in Eq. 8 (VLP-16: 20).")
    head_tilt_range_deg: float = _p(63.5, "deg", "§5", "Head tilt range R_head in Eq. 8.")
    # §6: virtual plane cells
    plane_cell: float = _p(0.1, "m", "§6", "Cell size G of the virtual plane.")
    visibility_cone_deg: float = _p(2.0, "deg", "§6", "Half-angle of the line-of-sight cone for unknown cells.")
    visibility_tolerance: float = _p(0.1, "m", "§6", "A return blocks a cell if nearer than the cell by more than this.")
    unknown_policy: Literal["block", "ignore"] = _p(
        "block", "", "§6-7", "'block': an ellipse may not cover unknown cells; 'ignore': the paper's behaviour.")
    # §7: ellipse placement
    safety_margin: float = _p(0.1, "m", "§7", "Radius δ of the safety disc around each projected point (Eq. 20).")
    max_ground_gap: float = _p(0.3, "m", "§7", "Largest G_score of a supported placement.")
    max_step: float = _p(0.3, "m", "§7", "Largest ground height change from the robot's own ground to a seed placement.")
    # §9: successive scans fused into a terrain map (sre.mapping); the one-scan analysis ignores them
    range_noise: float = _p(
        0.03, "m", "§9", "Range noise sigma_r of the sensor (1 sigma) in the height variance of a map observation.")
    angular_noise_deg: float = _p(
        0.1, "deg", "§9", "Angular noise sigma_a of the sensor's beams (1 sigma) in the height variance of a map "
        "observation.")
    height_process_noise: float = _p(
        1e-5, "m^2/s", "§9", "Process noise q: a fused height's variance grows by q per second since it was last "
        "seen, so that old heights can yield.")
    change_gate: float = _p(
        3.0, "sigma", "§9", "An observation farther than this many sigma (sqrt(var_map + var_obs)) from the fused "
        "height replaces the cell's state instead of being averaged with it.")
    ray_clear_margin: float = _p(
        0.1, "m", "§9", "A ray of the newest scan that passes a cell this far below its fused height (or through "
        "its overhead content) shows the surface is gone.")
    ray_end_margin: float = _p(
        0.3, "m", "§9", "The last part of each ray before its return never clears a cell (noise at the hit).")

    def __post_init__(self) -> None:
        positive = ["voxel_size", "alpha", "max_face_area", "l_box", "plane_cell",
                    "visibility_cone_deg", "r_max", "change_gate"]
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and not isinstance(value, bool)
                    and math.isfinite(value) and value > 0):
                raise InvalidParameterError(f"`{name}` must be a finite number > 0, got {value!r}", field=name)
        non_negative = ["r_min", "normal_radius", "d_box", "safety_margin", "max_ground_gap",
                        "max_step", "fov_deg", "head_tilt_range_deg", "visibility_tolerance",
                        "range_noise", "angular_noise_deg", "height_process_noise", "ray_clear_margin",
                        "ray_end_margin"]
        for name in non_negative:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and not isinstance(value, bool)
                    and math.isfinite(value) and value >= 0):
                raise InvalidParameterError(f"`{name}` must be a finite number >= 0, got {value!r}", field=name)
        for name in ["max_face_edge", "centroid_alpha", "h_box", "w_box"]:
            value = getattr(self, name)
            if value is not None and not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InvalidParameterError(f"`{name}` must be None or a finite number > 0, got {value!r}", field=name)
        if self.r_min >= self.r_max:
            raise InvalidParameterError(f"`r_min` ({self.r_min}) must be < `r_max` ({self.r_max})", field="r_min")
        if self.fov_deg + self.head_tilt_range_deg >= 180.0 and self.h_box is None:
            raise InvalidParameterError("`fov_deg` + `head_tilt_range_deg` must be < 180 for Eq. 8", field="fov_deg")
        if not (isinstance(self.threads, int) and not isinstance(self.threads, bool) and 1 <= self.threads <= 64):
            raise InvalidParameterError(f"`threads` must be an integer in 1..64, got {self.threads!r}", field="threads")
        if not (isinstance(self.max_incidence_deg, (int, float)) and 0 < self.max_incidence_deg <= 90):
            raise InvalidParameterError(f"`max_incidence_deg` must be in (0, 90], got {self.max_incidence_deg!r}",
                                        field="max_incidence_deg")
        choices = {"voxel_mode": ("centroid", "round"), "refine_rule": ("strict", "paper"),
                   "unknown_policy": ("block", "ignore"),
                   "implementation": ("fast", "reference")}
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise InvalidParameterError(
                    f"`{name}` must be one of {', '.join(map(repr, allowed))}, got {getattr(self, name)!r}", field=name)

    # Derived values (the None defaults resolved).
    @property
    def face_edge_limit(self) -> float:
        """T_L in metres: ``max_face_edge`` or 2·alpha."""
        return self.max_face_edge if self.max_face_edge is not None else 2.0 * self.alpha

    @property
    def centroid_alpha_m(self) -> float:
        """α of the centroid mesh in metres."""
        return self.centroid_alpha if self.centroid_alpha is not None else self.alpha

    @property
    def h_box_m(self) -> float:
        """Box height in metres: ``h_box`` or Eq. 8, ``2 d_box tan((fov + R_head) / 2)``."""
        if self.h_box is not None:
            return self.h_box
        return 2.0 * self.d_box * math.tan(math.radians(self.fov_deg + self.head_tilt_range_deg) / 2.0)

    @property
    def w_box_m(self) -> float:
        """Box width in metres: ``w_box`` or the box height."""
        return self.w_box if self.w_box is not None else self.h_box_m

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any] | "Params" | None) -> "Params":
        """Build from a flat mapping of parameter names; unknown names raise."""
        if values is None:
            return cls()
        if isinstance(values, Params):
            return values
        if not isinstance(values, Mapping):
            raise InvalidParameterError(f"`params` must be a mapping, got {type(values).__name__}", field="params")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise InvalidParameterError(
                f"unknown parameter(s): {', '.join(unknown)}; known: {', '.join(sorted(known))}", field=unknown[0])
        return cls(**dict(values))

    def replace(self, **changes: Any) -> "Params":
        """A copy with some parameters changed (validated again)."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """All parameters as a plain dict (JSON-serialisable)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


PARAM_DOCS: dict[str, dict[str, Any]] = {
    f.name: {"default": f.default, **f.metadata} for f in fields(Params)
}
"""name -> {default, unit, spec, doc}: for the CLI, the service's /v1/info and the README."""
