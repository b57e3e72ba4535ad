"""Every analysis parameter, with its default, unit and the SPEC section it comes from.

One name everywhere: the ``params`` key of :func:`sre.analyze`, the field of
:class:`Params`, the wire format and the docs use the same word. Unknown names are an
error (:class:`~sre.errors.InvalidParameterError`), never silently ignored.

>>> p = Params.from_mapping({"voxel_size": 0.05})
>>> p.voxel_size, p.mesh_rule, p.face_edge_limit    # the range-adaptive mesh: no fixed edge limit
(0.05, 'range', inf)
>>> p = Params.from_mapping({"mesh_rule": "alpha"})   # the paper's: alpha = 0.2 m, T_L = 2 alpha, T_A = 0.05 m^2
>>> p.alpha_m, p.face_edge_limit, p.face_area_limit
(0.2, 0.4, 0.05)
>>> Params().h_box_m  # Eq. 8 with the defaults: 2 * 2.0 * tan((20 + 63.5) / 2 deg)
3.5701...
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any, Literal, Mapping

from .errors import InvalidParameterError

__all__ = ["Params", "PARAM_DOCS", "PAPER_ALPHA_M", "PAPER_MAX_FACE_AREA_M2"]

#: The α of ``mesh_rule="alpha"`` when ``alpha`` is None [m] (SPEC §2's default).
PAPER_ALPHA_M = 0.2
#: T_A of ``mesh_rule="alpha"`` when ``max_face_area`` is None [m^2] (SPEC §2's default).
PAPER_MAX_FACE_AREA_M2 = 0.05


def _p(default: Any, unit: str, spec: str, doc: str) -> Any:
    return field(default=default, metadata={"unit": unit, "spec": spec, "doc": doc})


#: Most cells of the virtual plane (SPEC §6): about (h_box / plane_cell) x (w_box / plane_cell); the
#: defaults give about 37 x 37, and a 2000 x 2000 plane is already 100 m across at 5 cm.
MAX_PLANE_CELLS = 4_000_000


@dataclass(frozen=True, slots=True)
class Params:
    """Analysis parameters (SPEC §0-7; §9 for terrain maps). Metres; degrees where named ``_deg``."""

    implementation: Literal["fast", "reference"] = _p(
        "fast", "", "-", "'fast': numba Delaunay (incremental insertion), cell-bucketed sums and numba passes over "
        "the cells (mode layers, a map's fusion, its rays by blocks); 'reference': qhull, k-d trees, numpy and the "
        "cell-by-cell ray walk (slower; the same results up to ties between equally valid triangulations).")
    threads: int = _p(
        2, "", "-", "Threads for independent stages (the virtual plane and ellipses beside the mesh, the centroid "
        "mesh beside the normal averaging, a map's rays shared between them; >= 3: also two halves of each "
        "triangulation at once); 1 = one after the other. 1 and 2 give identical results; >= 3 the same up to "
        "equally valid diagonals at exact ties.")
    # §0 / §1: range filter and voxel filter
    r_min: float = _p(0.1, "m", "§0", "Drop points nearer than this to the sensor origin.")
    r_max: float = _p(100.0, "m", "§0", "Drop points farther than this from the sensor origin.")
    voxel_size: float = _p(0.02, "m", "§1", "Voxel edge length v of Eq. 2.")
    voxel_mode: Literal["centroid", "round"] = _p(
        "centroid", "", "§1", "'centroid': mean of a voxel's points; 'round': the paper's lattice point.")
    # §2: mesh and face refinement
    alpha: float | None = _p(
        None, "m", "§2", "Hard cap on a kept triangle's enclosing-ball radius (the α of the α-complex); None = no cap "
        "with mesh_rule 'range', 0.2 with mesh_rule 'alpha'.")
    max_incidence_deg: float = _p(
        85.0, "deg", "§2", "Drop faces seen more obliquely than this (angle between normal and line of sight): "
        "depth-discontinuity 'veils' between objects; 90 keeps all.")
    max_face_area: float | None = _p(
        None, "m^2", "§2", "Face refinement threshold T_A (Eq. 4); None = 0.05 with mesh_rule 'alpha', no limit with "
        "'range'.")
    max_face_edge: float | None = _p(
        None, "m", "§2", "Face refinement threshold T_L (Eq. 5); None = 2·alpha (no limit when alpha is None).")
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
    # §2-3 range-adaptive mesh (sre.mesh, sre.sensors): the per-edge rule and the normal footprint
    mesh_rule: Literal["range", "alpha"] = _p(
        "range", "", "§2", "'range': an edge is kept when it joins neighbouring samples of the sensor and its range "
        "step fits what a surface seen at that range and incidence gives (sre.mesh); 'alpha': the paper's single "
        "alpha (0.2 m unless set).")
    edge_steps: float = _p(
        2.5, "steps", "§2", "Largest angular extent of a kept edge, in the sensor's sampling steps (its azimuth "
        "step and ring gap, or pixel pitch), floored at 2·voxel_size / range.")
    edge_ground_factor: float = _p(
        1.5, "", "§2", "A kept edge's range step may be this many times what the level ground plane under the "
        "sensor would give between its two directions; 0 = no ground allowance.")
    edge_incidence_deg: float = _p(
        80.0, "deg", "§2", "Steepest an edge may run along the line of sight off the ground, as an incidence angle: "
        "|r_p - r_q| <= mean range · angle · tan(this) (plus the ground and noise allowances).")
    edge_ground_band: float = _p(
        0.5, "", "§2", "The ground allowance applies to samples at most this fraction of the sensor height above the "
        "ground plane (the ground and what lies near it, not a table at the sensor's own height).")
    edge_noise_sigmas: float = _p(
        3.0, "sigma", "§2", "Range noise allowance of an edge's range step, in sigma_r of the difference of two "
        "ranges (plus sqrt(3)·voxel_size).")
    sensor_height: float | None = _p(
        None, "m", "§2", "Height of the sensor origin above the ground plane of the edge rule; None = above the "
        "base origin (on the ground, SPEC §0), along world z.")
    range_noise_quadratic: float = _p(
        0.0, "1/m", "§2, §9", "Depth-dependent range noise: sigma_r(r) = range_noise + range_noise_quadratic·r² "
        "(depth cameras; 0 for lidars).")
    normal_scale: float = _p(
        0.25, "", "§3", "The normal-averaging radius of a face is at least this times its longest edge (rounded up "
        "to normal_radius·2^k), so that sparse far samples are averaged over their own footprint; 0 = "
        "normal_radius everywhere.")

    def __post_init__(self) -> None:
        positive = ["voxel_size", "l_box", "plane_cell", "visibility_cone_deg", "r_max", "change_gate",
                    "edge_steps"]
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and not isinstance(value, bool)
                    and math.isfinite(value) and value > 0):
                raise InvalidParameterError(f"`{name}` must be a finite number > 0, got {value!r}", field=name)
        non_negative = ["r_min", "normal_radius", "d_box", "safety_margin", "max_ground_gap",
                        "max_step", "fov_deg", "head_tilt_range_deg", "visibility_tolerance",
                        "range_noise", "angular_noise_deg", "height_process_noise", "ray_clear_margin",
                        "ray_end_margin", "edge_ground_factor", "edge_ground_band", "edge_noise_sigmas", "range_noise_quadratic",
                        "normal_scale"]
        for name in non_negative:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and not isinstance(value, bool)
                    and math.isfinite(value) and value >= 0):
                raise InvalidParameterError(f"`{name}` must be a finite number >= 0, got {value!r}", field=name)
        for name in ["alpha", "max_face_area", "max_face_edge", "centroid_alpha", "h_box", "w_box",
                     "sensor_height"]:
            value = getattr(self, name)
            if value is not None and not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InvalidParameterError(f"`{name}` must be None or a finite number > 0, got {value!r}", field=name)
        if self.r_min >= self.r_max:
            raise InvalidParameterError(f"`r_min` ({self.r_min}) must be < `r_max` ({self.r_max})", field="r_min")
        if self.fov_deg + self.head_tilt_range_deg >= 180.0 and self.h_box is None:
            raise InvalidParameterError("`fov_deg` + `head_tilt_range_deg` must be < 180 for Eq. 8", field="fov_deg")
        if not (isinstance(self.threads, int) and not isinstance(self.threads, bool) and 1 <= self.threads <= 64):
            raise InvalidParameterError(f"`threads` must be an integer in 1..64, got {self.threads!r}", field="threads")
        for name in ("max_incidence_deg", "edge_incidence_deg"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and not isinstance(value, bool) and 0 < value <= 90):
                raise InvalidParameterError(f"`{name}` must be in (0, 90], got {value!r}", field=name)
        # The cone's cubes (sre._visibility) number (2 / chord)^3: under 0.01 degrees they overflow int64.
        if not 0.01 <= self.visibility_cone_deg <= 90:
            raise InvalidParameterError("`visibility_cone_deg` must be in [0.01, 90], got "
                                        f"{self.visibility_cone_deg!r}", field="visibility_cone_deg")
        choices = {"voxel_mode": ("centroid", "round"), "refine_rule": ("strict", "paper"),
                   "unknown_policy": ("block", "ignore"), "mesh_rule": ("range", "alpha"),
                   "implementation": ("fast", "reference")}
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise InvalidParameterError(
                    f"`{name}` must be one of {', '.join(map(repr, allowed))}, got {getattr(self, name)!r}", field=name)
        cells = (self.h_box_m / self.plane_cell + 1.0) * (self.w_box_m / self.plane_cell + 2.0)
        if not cells <= MAX_PLANE_CELLS:      # a rule between parameters (the plane's size and its cell)
            raise InvalidParameterError(
                f"the virtual plane would have about {cells:.3g} cells of `plane_cell` {self.plane_cell} m, more than "
                f"{MAX_PLANE_CELLS}: use a smaller `d_box` (or `h_box`, `w_box`) or a larger `plane_cell`",
                field="plane_cell")

    # Derived values (the None defaults resolved).
    @property
    def alpha_m(self) -> float:
        """α in metres: ``alpha``, else 0.2 with ``mesh_rule="alpha"`` and +inf (no cap) with ``"range"``."""
        if self.alpha is not None:
            return self.alpha
        return PAPER_ALPHA_M if self.mesh_rule == "alpha" else math.inf

    @property
    def face_edge_limit(self) -> float:
        """T_L in metres: ``max_face_edge`` or 2·α (+inf without α)."""
        return self.max_face_edge if self.max_face_edge is not None else 2.0 * self.alpha_m

    @property
    def face_area_limit(self) -> float:
        """T_A in m²: ``max_face_area``, else 0.05 with ``mesh_rule="alpha"`` and +inf with ``"range"``."""
        if self.max_face_area is not None:
            return self.max_face_area
        return PAPER_MAX_FACE_AREA_M2 if self.mesh_rule == "alpha" else math.inf

    @property
    def centroid_alpha_m(self) -> float:
        """α of the centroid mesh in metres (+inf: no cap)."""
        return self.centroid_alpha if self.centroid_alpha is not None else self.alpha_m

    def range_noise_at(self, r: Any) -> Any:
        """sigma_r(r) = range_noise + range_noise_quadratic·r² [m] at range(s) r [m]."""
        return self.range_noise + self.range_noise_quadratic * r * r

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
