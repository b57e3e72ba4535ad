"""The analysis report: the paper's statistics (§4.2-4.9, Table 1) as a plain, JSON-serialisable dict.

Keys are fixed (see :func:`build_report`); undefined statistics (e.g. of an empty mesh)
are ``None``, never NaN. Angles in degrees, lengths in metres, areas in m².
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .plane import FREE, OCCUPIED, UNKNOWN

if TYPE_CHECKING:  # pragma: no cover
    from .pipeline import Analysis

__all__ = ["build_report", "surface_report", "weighted_median", "weighted_median_sorted"]


def _f(x: Any) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def _stats(values: NDArray[np.float64], keys: tuple[str, ...] = ("mean", "std", "max", "min")) -> dict[str, float | None]:
    if len(values) == 0:
        return {k: None for k in keys}
    fn = {"mean": np.mean, "std": np.std, "max": np.max, "min": np.min}
    return {k: _f(fn[k](values)) for k in keys}


#: Inputs up to this length take the sorted reference (:func:`weighted_median_sorted`) in :func:`weighted_median`.
SORT_BELOW = 2048


def weighted_median_sorted(values: NDArray[np.float64], weights: NDArray[np.float64]) -> float:
    """The weighted median by a full sort: the first sorted value at which the cumulative weight reaches half
    the total (the reference of :func:`weighted_median`).

    >>> weighted_median_sorted(np.array([0.0, 10.0, 20.0]), np.array([1.0, 1.0, 5.0]))
    20.0
    """
    if len(values) == 0:
        return float("nan")
    order = np.argsort(values)
    cum = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cum, 0.5 * cum[-1])])


def weighted_median(values: NDArray[np.float64], weights: NDArray[np.float64]) -> float:
    """The weighted median (the value below which half the total weight lies), in O(n).

    The same value as :func:`weighted_median_sorted` (the first sorted value whose cumulative weight
    reaches half the total) up to floating-point summation order: the values are binned by a monotone
    map into n / 16 bins of equal width, the bins' weights summed, and only the bin where the
    cumulative weight reaches half is sorted. A full sort of the 260k sweep's 443k face slopes took
    21 ms, this 3.3 ms (BENCHMARKS.md). Short, non-finite or negatively weighted inputs take the sort.

    >>> weighted_median(np.array([0.0, 10.0, 20.0]), np.array([1.0, 1.0, 5.0]))
    20.0
    """
    v = np.asarray(values, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    if len(v) <= SORT_BELOW:
        return weighted_median_sorted(v, w)
    lo, hi = float(v.min()), float(v.max())
    if not (np.isfinite(lo) and np.isfinite(hi)) or float(w.min()) < 0.0 or not np.isfinite(w.sum()):
        return weighted_median_sorted(v, w)
    if hi == lo:
        return lo
    n_bins = len(v) // 16
    scale = n_bins / (hi - lo)
    if not np.isfinite(scale):          # a range too narrow (subnormal) to divide by
        return weighted_median_sorted(v, w)
    # floor((v - lo) * scale) is non-decreasing in v, so a lower bin holds only smaller or equal values
    x = v - lo
    x *= scale
    b = x.astype(np.int64)
    np.minimum(b, n_bins - 1, out=b)
    cum = np.cumsum(np.bincount(b, weights=w, minlength=n_bins))
    half = 0.5 * cum[-1]
    k = int(np.searchsorted(cum, half))
    below = float(cum[k - 1]) if k > 0 else 0.0
    in_bin = b == k
    sel, sw = v[in_bin], w[in_bin]
    order = np.argsort(sel)
    j = int(np.searchsorted(below + np.cumsum(sw[order]), half))
    return float(sel[order][min(j, len(sel) - 1)])


def surface_report(a: Any) -> dict[str, Any]:
    """The report's ``points``, ``mesh`` and ``slope`` sections: they need only the cloud, the mesh
    and its slopes (``counts``, ``voxel``, ``mesh``, ``face_area_m2``, ``face_slope_deg`` of an
    :class:`~sre.pipeline.Analysis` or any object with them), so the pipeline takes them while the
    centroid mesh is still being built."""
    n_in = int(a.counts["in_range"])
    n_filtered = int(len(a.voxel.points))
    area = a.face_area_m2
    total_area = float(area.sum())
    slope = a.face_slope_deg
    if total_area > 0:
        frac = {"lt10": _f(area[slope < 10].sum() / total_area),
                "10to30": _f(area[(slope >= 10) & (slope <= 30)].sum() / total_area),
                "gt30": _f(area[slope > 30].sum() / total_area)}
        deg = {"mean": _f(np.average(slope, weights=area)), "median": _f(weighted_median(slope, area)),
               "max": _f(slope.max())}
    else:
        frac = {"lt10": None, "10to30": None, "gt30": None}
        deg = {"mean": None, "median": None, "max": None}
    return {
        "points": {
            "raw": int(a.counts["raw"]), "finite": int(a.counts["finite"]), "in_range": n_in,
            "filtered": n_filtered,
            "removed_fraction": _f(1.0 - n_filtered / n_in) if n_in else None,
            "voxel_distance": _stats(a.voxel.distance, ("mean", "min", "max")),
        },
        "mesh": {"faces": a.mesh.n_faces, "area_m2": total_area,
                 "triangle_area": _stats(area, ("min", "max", "mean", "std"))},
        "slope": {"area_fraction": frac, "deg": deg},
    }


def build_report(a: "Analysis", surface: dict[str, Any] | None = None) -> dict[str, Any]:
    """The report of one analysis (keys exactly as the core issue and the wire format fix them).

    ``surface``: :func:`surface_report` of the same analysis, when already taken.
    """
    if surface is None:
        surface = surface_report(a)
    plane = a.plane
    state = plane.state
    modes = []
    for m in a.modes:
        best = m.best
        modes.append({
            "name": m.name, "feasible": m.feasible,
            "ellipse": best.to_dict() if best else None,
            "score": {"S": best.S, "F": best.F, "A": best.A, "G": best.G} if best else None,
            "candidates": len(m.candidates),
        })
    return {
        "points": surface["points"],
        "mesh": surface["mesh"],
        "centroid_mesh": {"faces": a.centroid_mesh.n_faces},
        "slope": surface["slope"],
        "roughness": _stats(a.face_roughness),
        "roughness_paper": _stats(a.face_roughness_paper),
        "virtual_plane": {
            "y_min": plane.y_min, "y_max": plane.y_max, "z_min": plane.z_min, "z_max": plane.z_max,
            "cell": plane.cell, "rows": plane.rows, "cols": plane.cols,
            "occupied_cells": int((state == OCCUPIED).sum()), "empty_cells": int((state != OCCUPIED).sum()),
            "free_cells": int((state == FREE).sum()), "unknown_cells": int((state == UNKNOWN).sum()),
            "points": int(len(plane.projected)),
        },
        "modes": modes,
        "recommended_mode": a.recommended_mode,
        "sensor": a.sensor.describe() if a.sensor is not None else None,
        "timings_ms": {k: round(v, 3) for k, v in a.timings_ms.items()},
    }
