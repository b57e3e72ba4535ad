"""Sensor models: how a sensor samples directions, its range limits and noise (the mesh's and §6's input).

A :class:`SensorModel` says which directions a sensor samples and how finely, in the
sensor frame S (REP-103: x forward, y left, z up; elevation ``asin(z)`` positive up,
azimuth ``atan2(y, x)`` counter-clockwise from +x):

- ``"spinning"``: rings at fixed elevations (``ring_elevations_deg``, bottom first), each
  sampled every ``azimuth_step_deg`` around the axis. The angular step between adjacent
  samples is ``azimuth_step`` along a ring and the gap to the next ring across it.
- ``"camera"``: a pinhole frustum of ``width x height`` pixels over ``hfov x vfov``; one
  step (the pixel pitch) in every direction. The frustum is laid around +x (the body
  convention of REP-103 and :mod:`sre.scenes`) or around +z (the optical frame of ROS
  camera drivers and PCL files: x right, y down, z forward), whichever the returns'
  mean direction is nearer to.
- ``"non_repetitive"`` (Livox): a scan pattern that never repeats (rosette-like petals
  that fill the field of view over time). Within one frame the samples are spread like
  a random pattern, so it is modelled as an **unstructured** pattern of nominal step
  ``sqrt(solid angle / points per frame)``; the step actually used is the larger of that
  and the step measured from the frame's own returns (below), because the density of one
  frame varies across the field of view.
- ``"unstructured"``: anything else (a nodding or tilting head, several sweeps merged,
  an unknown pattern). Its step is measured from the returns: for each return, its
  longest Delaunay edge on the view sphere; the step is their 75th percentile
  (:func:`pattern_step`), one figure for the whole pattern.

Named presets (:data:`PRESETS`, :func:`get_sensor`) carry the datasheet values below.
Without a name, :func:`estimate_sensor` estimates the same quantities from the returns:
the azimuth step (the median azimuth gap between consecutive returns of one ring), the
ring spacing per elevation (the median elevation gap between consecutive returns in
azimuth slices one step wide) and from it the ring elevations; when the gaps do not form a
ring lattice (their interquartile ratio is below :data:`RING_LATTICE_MIN_IQR_RATIO`), the
pattern is ``"unstructured"``. Above :data:`SECTOR_SUBSAMPLE_ABOVE` returns the estimate reads
every 8th 2° sector of azimuth (the rings and steps are the same in every sector; it takes
about 1.5 ms for 30,000 returns). A depth camera's pixel rows look like rings to it, which
serves the mesh as well. The estimated model says what it estimated
(``SensorModel.estimated``) and the analysis report prints it. A named spinning sensor
also measures its azimuth step from the returns, because it depends on the rotation rate
the unit is set to (the datasheet range is kept for the report).

What a named sensor sets (:func:`params_for`): the range filter ``r_min``/``r_max`` (SPEC §0),
the noise figures ``range_noise`` [m] and ``range_noise_quadratic`` [1/m] (the mesh's noise
allowance and SPEC §9's height variance: ``sigma_r(r) = range_noise + range_noise_quadratic
* r**2``; depth cameras' error grows with the square of the depth), ``angular_noise_deg``
(SPEC §9) where the datasheet states one, ``fov_deg`` (the vertical field of view of
Eq. 8) and ``normal_radius`` (SPEC §3): at least :data:`NOISE_RADIUS_FACTOR` times the range
noise, the radius over which a lidar's noise averages out (0.3 m for 3 cm: then 95 % of the
cells of a level floor read under 2° and of a 15° ramp within 1°, for the lidars of
``tests/sre/test_range_mesh.py``; 0.1 m, the default, for the cameras). A value the caller
sets in ``params`` wins over the sensor's. An estimated model sets none of them: it only
informs the mesh (SPEC §2) and the report. The field of view of
SPEC §6 comes from a named model (:meth:`SensorModel.field_of_view`), else from the returns.

Datasheet values (as published by the manufacturers; "not stated" keeps the SRE default):

=========  ====================  ===================================  ===========  ========  ============
name       sensor                beams / vertical field of view       horizontal   range m   noise (1σ)
=========  ====================  ===================================  ===========  ========  ============
vlp16      Velodyne VLP-16       16 rings, -15° .. +15° at 2°         0.1-0.4° ¹   ≤ 100     3 cm ²
hdl32      Velodyne HDL-32E      32 rings, -30.67° .. +10.67°, 1.33°  0.08-0.33°   ≤ 100     2 cm
hdl64      Velodyne HDL-64E      64 rings, +2° .. -24.33° ³           0.08-0.35°   ≤ 120     2 cm
os1_64     Ouster OS1-64         64 rings, ±22.5°, uniform ⁴          512-2048 ⁸   0.8-120   3 cm ⁵
os1_128    Ouster OS1-128        128 rings, ±22.5°, uniform           512-2048     0.8-120   3 cm ⁵
os0_64     Ouster OS0-64         64 rings, ±45°, uniform              512-2048     0.3-50    3 cm ⁵
os0_128    Ouster OS0-128        128 rings, ±45°, uniform             512-2048     0.3-50    3 cm ⁵
mid360     Livox Mid-360         non-repetitive, -7° .. +52°          360°         0.1-70    2 cm, 0.15°
kinect_v1  Microsoft Kinect v1   640 x 480 px, 57° x 43°              (pixels)     0.8-8 ⁹   1.5e-3·z² ⁶
d435       Intel RealSense D435  848 x 480 px, 87° x 58° (depth)      (pixels)     0.3-10    1e-2·z² ⁷
=========  ====================  ===================================  ===========  ========  ============

¹ at 5-20 Hz; the step actually used is measured from the returns. ² "range accuracy up to
±3 cm (typical)", taken as 1σ. ³ nominal layout: upper block 32 lasers from +2° down at 1/3°,
lower block 32 from -8.83° down at 1/2° (the datasheet's span is +2° to about -24.8°; each
unit's calibration file differs by a few tenths of a degree). ⁴ OS1 revision 6 and later;
first-generation OS1-64 units span 33.2° (±16.6°): pass ``sensor_fov`` or no name for them.
⁵ "range repeatability (1σ) ±1.5 cm at SNR > 250, ±3 cm at SNR 100"; the larger is used.
⁶ the random error grows with the square of the depth, about 4 cm at 5 m (Khoshelham and
Oude Elberink 2012). ⁷ "depth RMS error < 2 % at 2 m", i.e. 4 cm at 2 m, growing with z².
⁸ columns per turn (512, 1024 or 2048 at 10 or 20 Hz), the preset assumes 1024; the Livox
Mid-360 gives 200,000 points/s, 20,000 per 10 Hz frame. ⁹ the SDK's recommended range is
0.8-4 m; the device reports depth to about 8 m (with about 10 cm of noise there), which the
preset keeps rather than dropping.

References
----------
.. [1] Velodyne LiDAR, "VLP-16 User Manual", 63-9243 Rev. D, 2018 (Table 9-1: laser elevations).
.. [2] Velodyne LiDAR, "HDL-32E User's Manual", 63-9113, and HDL-32E datasheet 97-0038.
.. [3] Velodyne LiDAR, "HDL-64E S3 User's Manual and Programming Guide", 63-HDL64ES3 Rev. K, 2019;
       HDL-64E S2 datasheet.
.. [4] Ouster, "OS1 High Resolution Imaging Lidar" datasheet (2019) and OS1/OS0 datasheets rev. 6.
.. [5] Livox, "Mid-360 User Manual" v1.0, 2023-01 (Specifications).
.. [6] K. Khoshelham and S. Oude Elberink, "Accuracy and resolution of Kinect depth data for indoor
       mapping applications", Sensors 12(2):1437-1454, 2012. :DOI:`10.3390/s120201437`
.. [7] Intel, "Intel RealSense D400 Series Product Family Datasheet", rev. 013, 2022.

Examples
--------
>>> m = get_sensor("hdl64")
>>> len(m.ring_elevations_deg), m.ring_elevations_deg[0], m.ring_elevations_deg[-1]
(64, -24.33, 2.0)
>>> get_sensor("OS1-128").name, params_for(get_sensor("vlp16"), {"r_max": 50.0}).r_max
('os1_128', 50.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any, Literal, Mapping

import numpy as np
from numpy.typing import NDArray

from .errors import InvalidParameterError
from .params import Params

__all__ = ["SensorModel", "PRESETS", "SENSOR_NAMES", "get_sensor", "estimate_sensor", "resolve_sensor",
           "params_for", "pattern_step", "edge_rule_for", "RING_LATTICE_MIN_IQR_RATIO"]

SensorKind = Literal["spinning", "camera", "non_repetitive", "unstructured"]

#: Smallest interquartile ratio (q25 / q75) of the normalised ring gaps for a ring lattice.
RING_LATTICE_MIN_IQR_RATIO = 0.5
#: A named sensor's ``normal_radius`` is at least this times its range noise (see the module docstring).
NOISE_RADIUS_FACTOR = 10.0
#: Quantile of the returns' longest Delaunay edges that is an unstructured pattern's step.
PATTERN_STEP_QUANTILE = 0.75
#: Fewest returns for an estimate of a ring lattice (fewer: unstructured).
MIN_RETURNS_FOR_RINGS = 200
#: Above this many returns, the estimate reads every 8th 2° sector of azimuth (the same rings and steps).
SECTOR_SUBSAMPLE_ABOVE = 20_000


@dataclass(frozen=True)
class SensorModel:
    """How a sensor samples directions, and its range limits and noise (see the module docstring).

    Angles in degrees (names end in ``_deg``), lengths in metres, all in the sensor frame.
    ``None`` means "not stated": the corresponding SRE parameter keeps its default.
    """

    name: str                                        # preset key, "estimated" or a caller's name
    title: str                                       # e.g. "Velodyne HDL-64E"
    kind: SensorKind
    vertical_fov_deg: tuple[float, float]            # (lowest, highest) elevation sampled [deg]
    horizontal_fov_deg: tuple[float, float] = (-180.0, 180.0)   # azimuth span [deg]
    ring_elevations_deg: tuple[float, ...] = ()      # spinning: ring elevations, bottom first [deg]
    azimuth_step_deg: float | None = None            # spinning: step along a ring [deg]
    azimuth_step_range_deg: tuple[float, float] | None = None   # the datasheet's range (rotation rates)
    angular_step_deg: float | None = None            # camera: pixel pitch; non-repetitive: nominal step
    image_size: tuple[int, int] | None = None        # camera: (width, height) [px]
    min_range_m: float | None = None
    max_range_m: float | None = None
    range_noise_m: float | None = None               # sigma_r at zero range [m]
    range_noise_quadratic: float = 0.0               # sigma_r grows by this * r**2 [1/m]
    angular_noise_deg: float | None = None           # sigma_a [deg]
    source: Literal["preset", "estimated", "custom"] = "custom"
    estimated: tuple[str, ...] = ()                  # what was measured from the returns
    reference: str = ""
    notes: str = ""

    def __post_init__(self) -> None:
        if self.kind not in ("spinning", "camera", "non_repetitive", "unstructured"):
            raise InvalidParameterError(f"sensor `kind` must be 'spinning', 'camera', 'non_repetitive' or "
                                        f"'unstructured', got {self.kind!r}", field="sensor")
        lo, hi = self.vertical_fov_deg
        if not (math.isfinite(lo) and math.isfinite(hi) and -90.0 <= lo <= hi <= 90.0):
            raise InvalidParameterError(f"sensor `vertical_fov_deg` must be -90 <= lo <= hi <= 90, got "
                                        f"{self.vertical_fov_deg!r}", field="sensor")
        if self.kind == "spinning":
            el = tuple(float(e) for e in self.ring_elevations_deg)
            if len(el) < 1 or any(b <= a for a, b in zip(el, el[1:])):
                raise InvalidParameterError("a spinning sensor needs increasing `ring_elevations_deg`",
                                            field="sensor")
            object.__setattr__(self, "ring_elevations_deg", el)
            if not (self.azimuth_step_deg is not None and 0.0 < self.azimuth_step_deg <= 10.0):
                raise InvalidParameterError(f"a spinning sensor needs `azimuth_step_deg` in (0, 10], got "
                                            f"{self.azimuth_step_deg!r}", field="sensor")
        elif self.kind in ("camera", "non_repetitive"):
            if not (self.angular_step_deg is not None and 0.0 < self.angular_step_deg <= 10.0):
                raise InvalidParameterError(f"a {self.kind} sensor needs `angular_step_deg` in (0, 10], got "
                                            f"{self.angular_step_deg!r}", field="sensor")
        for name in ("min_range_m", "max_range_m", "range_noise_m", "angular_noise_deg"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise InvalidParameterError(f"sensor `{name}` must be None or a finite number >= 0, got {v!r}",
                                            field="sensor")

    # ------------------------------------------------------------------ what the analysis reads

    @property
    def needs_triangles(self) -> bool:
        """Whether :meth:`angular_steps` needs the view-sphere triangles (a pattern measured from its returns)."""
        return self.kind in ("unstructured", "non_repetitive")

    @property
    def vertical_span_deg(self) -> float:
        """Vertical field of view [deg] (Eq. 8's ``fov_sensor``)."""
        return float(self.vertical_fov_deg[1] - self.vertical_fov_deg[0])

    def ring_gaps_deg(self) -> NDArray[np.float64]:
        """(R,) for each ring the larger of its gaps to the rings below and above [deg] (spinning)."""
        el = np.asarray(self.ring_elevations_deg, dtype=np.float64)
        if el.size < 2:
            return np.full(el.size, float(self.azimuth_step_deg or 1.0))
        g = np.diff(el)
        return np.maximum(np.r_[g[0], g], np.r_[g, g[-1]])

    def angular_steps(self, directions_sensor: NDArray[np.float64],
                      triangles: NDArray[np.int64] | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Angular step between adjacent samples at each direction: (along azimuth, across rings) [rad].

        Parameters
        ----------
        directions_sensor : (N, 3) ndarray
            Unit directions in the sensor frame.
        triangles : (T, 3) ndarray of int, optional
            Their view-sphere Delaunay triangles; needed by the unstructured and
            non-repetitive models (:func:`pattern_step`), ignored by the others.

        Returns
        -------
        (N,) ndarray, (N,) ndarray
            Spinning: the azimuth step, and the larger ring gap next to the nearest ring of
            each direction's elevation (nearest in its sine). Others: the same isotropic step twice.
        """
        u = np.asarray(directions_sensor, dtype=np.float64)
        n = len(u)
        if self.kind == "spinning":
            sz = u[:, 2] / np.maximum(np.linalg.norm(u, axis=1), 1e-300)      # nearest ring in sin(elevation)
            rings = np.sin(np.radians(np.asarray(self.ring_elevations_deg)))
            gaps = self.ring_gaps_deg()
            k = np.clip(np.searchsorted(rings, sz), 0, len(rings) - 1)
            k0 = np.clip(k - 1, 0, len(rings) - 1)
            nearer = np.where(np.abs(rings[k0] - sz) < np.abs(rings[k] - sz), k0, k)
            de = np.radians(gaps[nearer])
            return np.full(n, math.radians(float(self.azimuth_step_deg))), de
        if self.kind == "camera":
            step = np.full(n, math.radians(float(self.angular_step_deg)))
            return step, step
        step = pattern_step(u, triangles)
        if self.kind == "non_repetitive":
            step = max(step, math.radians(float(self.angular_step_deg)))
        out = np.full(n, step)
        return out, out

    def sampling_spec(self, directions_sensor: NDArray[np.float64], triangles: NDArray[np.int64] | None = None
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        """What :meth:`angular_steps` computes, for a kernel: (rings, gaps, step).

        Spinning: the sines of the ring elevations, each ring's larger adjacent gap [rad] and the
        azimuth step [rad] (a direction takes the gap of its nearest ring). Others: no rings and
        the isotropic step [rad].
        """
        if self.kind == "spinning":
            return (np.sin(np.radians(np.asarray(self.ring_elevations_deg))), np.radians(self.ring_gaps_deg()),
                    math.radians(float(self.azimuth_step_deg)))
        if self.kind == "camera":
            step = math.radians(float(self.angular_step_deg))
        else:
            step = pattern_step(directions_sensor, triangles)
            if self.kind == "non_repetitive":
                step = max(step, math.radians(float(self.angular_step_deg)))
        return np.empty(0), np.empty(0), step

    def field_of_view(self, returns_sensor: NDArray[np.float64] | None = None) -> Any:
        """The :class:`sre.plane.FieldOfView` the sensor scans (SPEC §6).

        ``returns_sensor`` (N, 3) places a camera's frustum (around +x or +z, see the module
        docstring) and fills an unstructured pattern's field of view from its returns.
        """
        from .plane import FieldOfView

        if self.kind == "camera":
            fov = FieldOfView.from_directions(self.camera_directions(returns_sensor))
            if not _optical_axis_is_z(returns_sensor):
                return fov
            # Around +z the frustum holds the sensor frame's pole, where the 1° azimuth bins of the mask are
            # narrower than the samples: fill the cap the frustum's inscribed cone covers.
            half = 0.5 * min(self.horizontal_fov_deg[1] - self.horizontal_fov_deg[0], self.vertical_span_deg)
            mask = fov.mask.copy()
            mask[:, int(np.floor(180.0 - half)):] = True
            return FieldOfView(mask=mask)
        if self.kind == "unstructured":
            if returns_sensor is None or len(returns_sensor) == 0:
                raise InvalidParameterError("an unstructured sensor's field of view needs its returns",
                                            field="sensor")
            return FieldOfView.from_returns(returns_sensor)
        lo, hi = self.vertical_fov_deg
        if self.kind == "spinning" and len(self.ring_elevations_deg) > 1:
            g = self.ring_gaps_deg()
            lo, hi = lo - 0.5 * g[0], hi + 0.5 * g[-1]
        return FieldOfView.from_mapping({"elevation_deg": (lo, hi), "azimuth_deg": self.horizontal_fov_deg})

    def camera_directions(self, returns_sensor: NDArray[np.float64] | None = None,
                          samples: tuple[int, int] = (96, 72)) -> NDArray[np.float64]:
        """(M, 3) unit directions on a grid over a camera's frustum, around +x or +z (module docstring)."""
        hfov, vfov = self.horizontal_fov_deg[1] - self.horizontal_fov_deg[0], self.vertical_span_deg
        tu, tv = math.tan(math.radians(hfov) / 2.0), math.tan(math.radians(vfov) / 2.0)
        U, V = np.meshgrid(np.linspace(-tu, tu, samples[0]), np.linspace(-tv, tv, samples[1]))
        U, V = U.ravel(), V.ravel()
        if _optical_axis_is_z(returns_sensor):
            d = np.stack([U, V, np.ones_like(U)], axis=1)      # x right, y down, z forward
        else:
            d = np.stack([np.ones_like(U), -U, -V], axis=1)    # x forward, y left, z up
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def range_noise_at(self, r: NDArray[np.float64] | float) -> NDArray[np.float64] | float:
        """sigma_r(r) = range_noise_m + range_noise_quadratic * r**2 [m] (0 where not stated)."""
        return (self.range_noise_m or 0.0) + self.range_noise_quadratic * np.square(r)

    def describe(self) -> dict[str, Any]:
        """The model as a plain JSON-serialisable dict (the report's ``sensor`` entry)."""
        out: dict[str, Any] = {"name": self.name, "title": self.title, "kind": self.kind, "source": self.source,
                               "summary": self.summary(), "estimated": list(self.estimated),
                               "vertical_fov_deg": [round(v, 4) for v in self.vertical_fov_deg],
                               "horizontal_fov_deg": [round(v, 4) for v in self.horizontal_fov_deg]}
        if self.kind == "spinning":
            out["rings"] = len(self.ring_elevations_deg)
            out["ring_elevations_deg"] = [round(v, 4) for v in self.ring_elevations_deg]
            out["azimuth_step_deg"] = round(float(self.azimuth_step_deg), 5)
            if self.azimuth_step_range_deg is not None:
                out["azimuth_step_range_deg"] = list(self.azimuth_step_range_deg)
        if self.angular_step_deg is not None:
            out["angular_step_deg"] = round(float(self.angular_step_deg), 5)
        if self.image_size is not None:
            out["image_size"] = list(self.image_size)
        for name in ("min_range_m", "max_range_m", "range_noise_m", "angular_noise_deg"):
            out[name] = getattr(self, name)
        out["range_noise_quadratic"] = self.range_noise_quadratic
        if self.reference:
            out["reference"] = self.reference
        return out

    def summary(self) -> str:
        """One line for people: which model, and what was estimated."""
        if self.kind == "spinning":
            el = self.ring_elevations_deg
            what = (f"{len(el)} rings {el[0]:.2f}° .. {el[-1]:.2f}°, azimuth step {self.azimuth_step_deg:.3f}°")
            if self.source == "preset" and "azimuth step" in self.estimated:
                lo, hi = self.azimuth_step_range_deg or (self.azimuth_step_deg, self.azimuth_step_deg)
                what += f" (measured; datasheet {lo:g}-{hi:g}°)"
        elif self.kind == "camera":
            w, h = self.image_size or (0, 0)
            what = f"{w} x {h} px, pixel pitch {self.angular_step_deg:.3f}°"
        elif self.kind == "non_repetitive":
            what = f"non-repetitive, nominal step {self.angular_step_deg:.2f}° (or the returns' own, if larger)"
        else:
            what = "no ring lattice: the pattern's angular step measured from the returns"
        head = (f"{self.title} (preset '{self.name}')" if self.source == "preset" else
                "not named, estimated from the returns" if self.source == "estimated" else self.title)
        return f"{head}: {what}"


def _optical_axis_is_z(returns_sensor: NDArray[np.float64] | None) -> bool:
    """True when the returns' mean direction is nearer to +z than to +x (an optical frame)."""
    if returns_sensor is None or len(returns_sensor) == 0:
        return False
    u = returns_sensor / np.maximum(np.linalg.norm(returns_sensor, axis=1, keepdims=True), 1e-12)
    m = u.mean(axis=0)
    return bool(m[2] > m[0])


# --------------------------------------------------------------------------- presets

def _uniform(lo: float, hi: float, n: int) -> tuple[float, ...]:
    return tuple(float(round(v, 6)) for v in np.linspace(lo, hi, n))


def _hdl64_rings() -> tuple[float, ...]:
    upper = [2.0 - k / 3.0 for k in range(32)]
    lower = [-8.83 - 0.5 * k for k in range(32)]
    return tuple(sorted(round(v, 6) for v in upper + lower))


def _spinning(name: str, title: str, rings: tuple[float, ...], az: float, az_range: tuple[float, float],
              max_range: float, noise: float, reference: str, min_range: float | None = None,
              angular_noise: float | None = None, notes: str = "") -> SensorModel:
    return SensorModel(name=name, title=title, kind="spinning", vertical_fov_deg=(rings[0], rings[-1]),
                       ring_elevations_deg=rings, azimuth_step_deg=az, azimuth_step_range_deg=az_range,
                       min_range_m=min_range, max_range_m=max_range, range_noise_m=noise,
                       angular_noise_deg=angular_noise, source="preset", reference=reference, notes=notes)


def _camera(name: str, title: str, size: tuple[int, int], fov: tuple[float, float], ranges: tuple[float, float],
            noise0: float, quadratic: float, reference: str) -> SensorModel:
    w, h = size
    return SensorModel(name=name, title=title, kind="camera", vertical_fov_deg=(-fov[1] / 2, fov[1] / 2),
                       horizontal_fov_deg=(-fov[0] / 2, fov[0] / 2), angular_step_deg=fov[0] / w, image_size=size,
                       min_range_m=ranges[0], max_range_m=ranges[1], range_noise_m=noise0,
                       range_noise_quadratic=quadratic, source="preset", reference=reference)


_OUSTER_REF = "Ouster OS1 datasheet (2019) and OS1/OS0 datasheets rev. 6"
_MID360_OMEGA_SR = 2.0 * math.pi * (math.sin(math.radians(52.0)) + math.sin(math.radians(7.0)))

PRESETS: dict[str, SensorModel] = {m.name: m for m in (
    _spinning("vlp16", "Velodyne VLP-16", _uniform(-15.0, 15.0, 16), 0.2, (0.1, 0.4), 100.0, 0.03,
              "Velodyne VLP-16 User Manual 63-9243 Rev. D (2018)"),
    _spinning("hdl32", "Velodyne HDL-32E", _uniform(-30.67, 10.67, 32), 0.16, (0.08, 0.33), 100.0, 0.02,
              "Velodyne HDL-32E User's Manual 63-9113 / datasheet 97-0038"),
    _spinning("hdl64", "Velodyne HDL-64E", _hdl64_rings(), 0.17, (0.08, 0.35), 120.0, 0.02,
              "Velodyne HDL-64E S3 User's Manual 63-HDL64ES3 Rev. K (2019); HDL-64E S2 datasheet",
              notes="nominal layout; each unit's calibration differs by a few tenths of a degree"),
    _spinning("os1_64", "Ouster OS1-64", _uniform(-22.5, 22.5, 64), 360.0 / 1024, (360.0 / 2048, 360.0 / 512),
              120.0, 0.03, _OUSTER_REF, min_range=0.8, angular_noise=0.01,
              notes="rev. 6 and later; first-generation OS1-64 units span 33.2 deg"),
    _spinning("os1_128", "Ouster OS1-128", _uniform(-22.5, 22.5, 128), 360.0 / 1024, (360.0 / 2048, 360.0 / 512),
              120.0, 0.03, _OUSTER_REF, min_range=0.8, angular_noise=0.01),
    _spinning("os0_64", "Ouster OS0-64", _uniform(-45.0, 45.0, 64), 360.0 / 1024, (360.0 / 2048, 360.0 / 512),
              50.0, 0.03, _OUSTER_REF, min_range=0.3, angular_noise=0.01),
    _spinning("os0_128", "Ouster OS0-128", _uniform(-45.0, 45.0, 128), 360.0 / 1024, (360.0 / 2048, 360.0 / 512),
              50.0, 0.03, _OUSTER_REF, min_range=0.3, angular_noise=0.01),
    SensorModel(name="mid360", title="Livox Mid-360", kind="non_repetitive", vertical_fov_deg=(-7.0, 52.0),
                angular_step_deg=math.degrees(math.sqrt(_MID360_OMEGA_SR / 20_000.0)), min_range_m=0.1,
                max_range_m=70.0, range_noise_m=0.02, angular_noise_deg=0.15, source="preset",
                reference="Livox Mid-360 User Manual v1.0 (2023-01), Specifications",
                notes="200,000 points/s at 10 Hz: 20,000 points per frame"),
    _camera("kinect_v1", "Microsoft Kinect v1", (640, 480), (57.0, 43.0), (0.8, 8.0), 0.0, 1.5e-3,
            "Kinect for Windows SDK; Khoshelham and Oude Elberink, Sensors 12(2):1437 (2012)"),
    _camera("d435", "Intel RealSense D435", (848, 480), (87.0, 58.0), (0.3, 10.0), 0.0, 1.0e-2,
            "Intel RealSense D400 Series Product Family Datasheet rev. 013 (2022)"),
)}
"""The named sensor models, by name (the ``sensor`` argument, the wire field and ``--sensor``)."""

SENSOR_NAMES: tuple[str, ...] = tuple(PRESETS)


def _key(name: str) -> str:
    return "".join(ch for ch in name.lower() if ch.isalnum())


_BY_KEY = {_key(n): n for n in PRESETS} | {_key(m.title): n for n, m in PRESETS.items()}


def get_sensor(name: str | SensorModel) -> SensorModel:
    """The preset called ``name`` (case, dashes, underscores and spaces ignored: "OS1-128" is "os1_128").

    A :class:`SensorModel` is returned as is. Raises :class:`~sre.errors.InvalidParameterError`
    (``field="sensor"``) for an unknown name, listing the known ones.
    """
    if isinstance(name, SensorModel):
        return name
    if not isinstance(name, str) or _key(name) not in _BY_KEY:
        raise InvalidParameterError(f"unknown sensor {name!r}; known: {', '.join(SENSOR_NAMES)} (or none: "
                                    "estimated from the returns)", field="sensor")
    return PRESETS[_BY_KEY[_key(name)]]


def params_for(model: SensorModel | None, params: Params | Mapping[str, Any] | None) -> Params:
    """:class:`~sre.params.Params` with the sensor's values (module docstring) where the caller set none.

    The caller's values win: the keys of a mapping, or the fields of a ``Params`` that differ
    from their defaults. An estimated model (``source == "estimated"``) sets nothing.
    """
    if model is None or model.source == "estimated":
        return Params.from_mapping(params)
    given: dict[str, Any]
    if isinstance(params, Params):
        given = {f.name: getattr(params, f.name) for f in fields(Params)
                 if getattr(params, f.name) != f.default}
    elif params is None:
        given = {}
    else:
        Params.from_mapping(params)        # unknown names and bad values raise here, naming the caller's key
        given = dict(params)
    own: dict[str, Any] = {"fov_deg": model.vertical_span_deg, "range_noise_quadratic": model.range_noise_quadratic}
    if model.min_range_m is not None:
        own["r_min"] = model.min_range_m
    if model.max_range_m is not None:
        own["r_max"] = model.max_range_m
    if model.range_noise_m is not None:
        own["range_noise"] = model.range_noise_m
        own["normal_radius"] = max(Params().normal_radius, NOISE_RADIUS_FACTOR * model.range_noise_m)
    if model.angular_noise_deg is not None:
        own["angular_noise_deg"] = model.angular_noise_deg
    return Params.from_mapping({**own, **given})


# --------------------------------------------------------------------------- estimation from the returns

def _angles_deg(u: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(elevation, azimuth) [deg] of (N, 3) directions (any length)."""
    r = np.sqrt(np.einsum("ij,ij->i", u, u))
    el = np.degrees(np.arcsin(np.clip(u[:, 2] / np.maximum(r, 1e-12), -1.0, 1.0)))
    return el, np.degrees(np.arctan2(u[:, 1], u[:, 0]))


def _azimuth_step_deg(az: NDArray[np.float64], el: NDArray[np.float64]) -> float | None:
    """Median azimuth gap between consecutive returns in 0.05° elevation slices [deg] (one ring each)."""
    from ._sensor_scan import slice_gaps

    d = slice_gaps(el, az, 0.05)[1]
    d = d[(d > 1e-6) & (d < 5.0)]
    return float(np.median(d)) if d.size >= 20 else None


def _sorted_median(x: NDArray[np.float64], a: int, b: int) -> float:
    """``np.median(x[a:b])`` of an ascending ``x`` (b > a): its middle element, or the mean of the middle two."""
    m = a + (b - a) // 2
    return float(x[m]) if (b - a) % 2 else float((x[m - 1] + x[m]) / 2.0)


def estimate_sensor(directions_sensor: NDArray[np.float64]) -> SensorModel:
    """A model of the sensor from its (N, 3) return directions (or positions) in the sensor frame.

    A ring lattice gives a ``"spinning"`` model whose ``ring_elevations_deg`` and
    ``azimuth_step_deg`` are estimated; anything else an ``"unstructured"`` one (module docstring).
    """
    from ._sensor_scan import band_medians, slice_gaps

    u = np.asarray(directions_sensor, dtype=np.float64).reshape(-1, 3)
    if len(u) > SECTOR_SUBSAMPLE_ABOVE:
        az = np.degrees(np.arctan2(u[:, 1], u[:, 0]))
        keep = (np.floor((az + 180.0) / 2.0).astype(np.int64) % 8) == 0
        if keep.sum() >= MIN_RETURNS_FOR_RINGS * 8:
            u = u[keep]
    el, az = _angles_deg(u)
    span = (float(el.min()), float(el.max())) if len(el) else (0.0, 0.0)
    unstructured = SensorModel(name="estimated", title="not named", kind="unstructured", vertical_fov_deg=span,
                               source="estimated", estimated=("angular step of the pattern",))
    if len(u) < MIN_RETURNS_FOR_RINGS:
        return unstructured
    step = _azimuth_step_deg(az, el)
    if step is None:
        return unstructured
    mid, gap = slice_gaps(az, el, step)          # elevation gaps in azimuth slices one step wide
    keep = gap > 0.02                            # not two returns of one ring in one slice
    mid, gap = mid[keep], gap[keep]
    if gap.size < 20:
        return unstructured
    # Median ring gap per 1° band of elevation (bands with fewer than 5 gaps take their neighbours').
    band = np.floor(mid).astype(np.int64)
    lo_b = int(band.min())
    med = band_medians(band - lo_b, gap, int(band.max()) - lo_b + 1, 5)
    norm = (gap / med[band - lo_b])[::4]         # every 4th gap is plenty for the quartiles
    ok = np.isfinite(norm)
    if ok.sum() < 20:
        return unstructured
    q25, q75 = np.percentile(norm[ok], [25.0, 75.0])
    if not q25 >= RING_LATTICE_MIN_IQR_RATIO * q75:
        return unstructured
    have = np.flatnonzero(np.isfinite(med))
    med = np.interp(np.arange(med.size), have, med[have])
    # Ring elevations: step through the span by the local gap, moving each to the median of its returns.
    el_sorted = np.sort(el)
    rings: list[float] = []
    e = span[0]
    while e <= span[1] + 1e-9 and len(rings) < 1024:
        g = float(med[min(max(math.floor(e) - lo_b, 0), med.size - 1)])
        a, b = np.searchsorted(el_sorted, [e - 0.5 * g, e + 0.5 * g])
        e_ring = _sorted_median(el_sorted, int(a), int(b)) if b > a else e
        if rings and e_ring <= rings[-1] + 0.25 * g:
            e_ring = e
        rings.append(e_ring)
        e = e_ring + g
    rings_t = tuple(round(v, 4) for v in rings)
    if len(rings_t) < 2 or any(b <= a for a, b in zip(rings_t, rings_t[1:])):
        return unstructured
    return SensorModel(name="estimated", title="not named", kind="spinning", vertical_fov_deg=(rings_t[0], rings_t[-1]),
                       ring_elevations_deg=rings_t, azimuth_step_deg=round(step, 5), source="estimated",
                       estimated=("ring elevations", "azimuth step"))


def resolve_sensor(sensor: str | SensorModel | None, directions_sensor: NDArray[np.float64]) -> SensorModel:
    """The model an analysis uses: the named one (its azimuth step measured) or one estimated from the returns.

    ``directions_sensor`` (N, 3): the returns' directions (or positions) in the sensor frame.
    """
    if sensor is None:
        return estimate_sensor(directions_sensor)
    model = get_sensor(sensor)
    if model.kind != "spinning" or len(directions_sensor) < MIN_RETURNS_FOR_RINGS:
        return model
    el, az = _angles_deg(np.asarray(directions_sensor, dtype=np.float64).reshape(-1, 3))
    step = _azimuth_step_deg(az, el)
    if step is None:
        return model
    return replace(model, azimuth_step_deg=round(step, 5), estimated=model.estimated + ("azimuth step",))


def pattern_step(directions: NDArray[np.float64], triangles: NDArray[np.int64] | None) -> float:
    """Angular step of an unstructured sample pattern [rad], from its view-sphere Delaunay triangles.

    ``directions`` (N, 3): the samples' directions, or their positions relative to the sensor.

    For each direction its longest incident edge (chord of the unit vectors); the step is
    the :data:`PATTERN_STEP_QUANTILE` quantile of those. The angular spacing of a scan
    pattern does not depend on range, so one figure serves the whole pattern; a quantile,
    not a local value, so that the few returns around a hole (sky, a doorway seen through,
    a wall's end against the far floor) cannot widen the step there. 0 without triangles.
    """
    from ._sensor_scan import longest_incident_chord

    u = np.asarray(directions, dtype=np.float64)
    if len(u) == 0 or triangles is None or len(triangles) == 0:
        return 0.0
    longest = longest_incident_chord(u, triangles)
    has = longest > 0
    return float(np.quantile(longest[has], PATTERN_STEP_QUANTILE)) if has.any() else 0.0


def edge_rule_for(model: SensorModel, params: Params, T_world_base: NDArray[np.float64],
                  T_world_sensor: NDArray[np.float64]) -> Any:
    """The :class:`sre.mesh.EdgeRule` of an analysis: the model's sampling and the params' figures.

    The ground plane is level (world z) through the base origin unless ``sensor_height`` is set:
    ``h = z(sensor) - z(base)``.
    """
    from .mesh import EdgeRule

    h = params.sensor_height
    if h is None:
        h = float(T_world_sensor[2, 3] - T_world_base[2, 3])
    return EdgeRule(sampling=model, world_to_sensor=np.asarray(T_world_sensor[:3, :3]).T, ground_height=float(h),
                    steps=params.edge_steps, ground_factor=params.edge_ground_factor,
                    ground_band=params.edge_ground_band, edge_incidence_deg=params.edge_incidence_deg,
                    noise_sigmas=params.edge_noise_sigmas, range_noise=params.range_noise,
                    range_noise_quadratic=params.range_noise_quadratic, voxel_size=params.voxel_size,
                    max_range=params.r_max)
