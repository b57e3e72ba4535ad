"""PNG figures of an analysis, like the paper's Figs. 10, 11 and 13 (and the layers, when present).

======================  ==============================================================
file                    content
======================  ==============================================================
``slope.png``           mesh faces seen from above (world x-y), coloured by slope
                        0..90 deg (green flat .. red steep, §4.4, Fig. 10)
``roughness.png``       centroid-mesh faces seen from above, coloured by roughness
                        0 .. its 99th percentile (green flat .. purple rough, §4.5,
                        Fig. 11); the title gives the maximum
``virtual_plane.png``   one panel per locomotion mode: the plane's cells (occupied
                        dark, free white, unknown grey hatched), the projected points,
                        every candidate ellipse (thin dashed) and the chosen one (thick
                        green), as in Fig. 13a
``report.json``         :attr:`Analysis.report <sre.pipeline.Analysis>` (see :mod:`sre.report`)
``layer_<name>.png``    each gridded layer, ``/`` in the name replaced by ``_``, drawn by
                        :mod:`sre.layer_figures` (also ``planner_adapters.render``)
======================  ==============================================================

Matplotlib is imported only when a figure is drawn (``import sre`` stays light), and
only through its object-oriented API on an Agg canvas: no ``pyplot``, no global backend
switch, nothing shown on screen.

The top views also mark the robot (base position and direction of motion) and the
footprint of the virtual box (SPEC §5). In ``virtual_plane.png`` the horizontal axis is
the heading frame's y drawn as seen from behind the robot, looking ahead: +y (left) is on
the left, so the axis runs from right to left.
"""

from __future__ import annotations

import json
import logging
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np
from numpy.typing import ArrayLike

from .errors import InvalidInputError
from .plane import OCCUPIED, UNKNOWN

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .mesh import Mesh
    from .pipeline import Analysis

__all__ = ["mesh_top_view", "virtual_plane_figure", "write_figures", "write_layer_figures", "write_report_json", "report_json",
           "SLOPE_MAX_DEG", "ROUGHNESS_SCALE_PERCENTILE", "FIGURE_DPI"]

logger = logging.getLogger(__name__)

#: Top of the slope colour scale [deg]; steeper faces (overhangs up to 180) get the top colour.
SLOPE_MAX_DEG = 90.0
#: ``roughness.png`` scales its colours 0 .. this percentile of the face roughness (a few
#: outlier faces would otherwise paint everything else the flat colour); beyond it the top colour.
ROUGHNESS_SCALE_PERCENTILE = 99.0
#: Resolution of every PNG [dots per inch].
FIGURE_DPI = 120

_SLOPE_COLOURS = ("#1a9641", "#a6d96a", "#ffffbf", "#fdae61", "#d7191c")   # green -> red (Fig. 10)
_ROUGHNESS_COLOURS = ("#1a9641", "#c2e699", "#c994c7", "#7a0177")          # green -> purple (Fig. 11)
_OCCUPIED_COLOUR = "#3a3a3a"
_UNKNOWN_COLOUR = "#c8c8c8"
_FREE_COLOUR = "#ffffff"
_POINT_COLOUR = "#d7191c"
_CHOSEN_COLOUR = "#1a9641"
_CANDIDATE_COLOUR = "#2c7bb6"
_MAX_CANDIDATES_DRAWN = 400   # beyond this, an evenly spaced subset (the count is in the title)


# ----------------------------------------------------------------------------- helpers


def _new_figure(width_in: float, height_in: float) -> "Figure":
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=FIGURE_DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: "Figure", path: str | os.PathLike) -> Path:
    out = Path(path)
    fig.savefig(out, format="png", dpi=FIGURE_DPI)
    return out


def _colormap(name: str, colours: Sequence[str]):
    from matplotlib.colors import LinearSegmentedColormap

    return LinearSegmentedColormap.from_list(name, list(colours))


def _draw_robot_and_box(ax: "Axes", analysis: "Analysis") -> None:
    """Base position, direction of motion and the virtual box's footprint, in world x-y."""
    from matplotlib.patches import Polygon

    H = analysis.heading
    plane = analysis.plane
    x0, x1 = plane.box_x
    corners_h = np.array([[x0, plane.y_min, 0.0], [x1, plane.y_min, 0.0],
                          [x1, plane.y_max, 0.0], [x0, plane.y_max, 0.0]])
    corners_w = corners_h @ H[:3, :3].T + H[:3, 3]
    ax.add_patch(Polygon(corners_w[:, :2], closed=True, fill=False, edgecolor="#0571b0", linewidth=1.2,
                         linestyle="--", label="virtual box"))
    ox, oy = float(H[0, 3]), float(H[1, 3])
    arrow = 0.5 * max(x0, 0.5)
    ax.annotate("", xy=(ox + arrow * H[0, 0], oy + arrow * H[1, 0]), xytext=(ox, oy),
                arrowprops={"arrowstyle": "-|>", "color": "black", "linewidth": 1.5})
    ax.plot([ox], [oy], marker="o", color="black", markersize=5, linestyle="none", label="robot")


# ----------------------------------------------------------------------------- top views


def mesh_top_view(path: str | os.PathLike, analysis: "Analysis", values: ArrayLike, label: str, *,
                  mesh: "Mesh | None" = None, vmin: float = 0.0, vmax: float | None = None,
                  colours: Sequence[str] = _SLOPE_COLOURS, title: str | None = None) -> Path:
    """Draw mesh faces from above (world x-y), coloured by a per-face value, with a colour bar.

    Faces are drawn lowest centroid first, so what a top view sees (the highest surface)
    ends up on top.

    Parameters
    ----------
    path : str or os.PathLike
        PNG file to write.
    analysis : Analysis
        Supplies the mesh (by default), the robot pose and the virtual box.
    values : (F,) array_like of float
        One value per face of `mesh`; NaN faces are drawn grey.
    label : str
        Colour-bar label, with its unit (e.g. ``"slope [deg]"``).
    mesh : Mesh, optional
        The mesh `values` belong to; default ``analysis.mesh``. Pass
        ``analysis.centroid_mesh`` for per-centroid-face values such as roughness.
    vmin, vmax : float, optional
        Colour scale; `vmax` defaults to the largest finite value (or ``vmin + 1`` if
        there is none). Values beyond it get the top colour (the colour bar says so).
    colours : sequence of str, optional
        Colours from `vmin` to `vmax` (default green -> red, as the paper's Fig. 10).
    title : str, optional
        Figure title; default `label`.

    Returns
    -------
    pathlib.Path
        `path`.

    Raises
    ------
    InvalidInputError
        If `values` is not one number per face, or ``vmax <= vmin``.
    """
    from matplotlib.collections import PolyCollection
    from matplotlib.colors import Normalize

    m = analysis.mesh if mesh is None else mesh
    vals = np.asarray(values, dtype=np.float64)
    if vals.shape != (m.n_faces,):
        raise InvalidInputError(f"`values` must have one entry per face, shape ({m.n_faces},), got {vals.shape}",
                                field="values")
    finite = vals[np.isfinite(vals)]
    top = float(vmax) if vmax is not None else (float(finite.max()) if len(finite) else vmin + 1.0)
    if not top > vmin:
        top = vmin + 1e-6 if vmax is None else top
    if not top > vmin:
        raise InvalidInputError(f"`vmax` ({vmax}) must be > `vmin` ({vmin})", field="vmax")

    base = analysis.heading[:2, 3]
    if m.n_faces:
        xy = m.vertices[m.faces][:, :, :2].reshape(-1, 2)
        lo, hi = np.minimum(xy.min(axis=0), base), np.maximum(xy.max(axis=0), base)
    else:
        lo = hi = base
    span = np.maximum(hi - lo, 1.0)
    fig = _new_figure(7.5, float(np.clip(5.2 * span[1] / span[0] + 1.3, 3.5, 9.0)))
    ax = fig.add_subplot()
    cmap = _colormap("sre_" + label, colours).with_extremes(bad="#9e9e9e")
    norm = Normalize(vmin=vmin, vmax=top)
    if m.n_faces:
        tri = m.vertices[m.faces]                       # (F, 3, 3)
        order = np.argsort(tri[:, :, 2].mean(axis=1), kind="stable")
        coll = PolyCollection(tri[order][:, :, :2], array=vals[order], cmap=cmap, norm=norm,
                              edgecolors="face", linewidths=0.05, antialiaseds=False)
        ax.add_collection(coll)
    else:
        from matplotlib.cm import ScalarMappable

        coll = ScalarMappable(norm=norm, cmap=cmap)
        ax.text(0.5, 0.5, "no mesh faces", transform=ax.transAxes, ha="center", va="center")
    _draw_robot_and_box(ax, analysis)
    pad = 0.03 * float(np.max(span))
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (world)")
    ax.set_ylabel("y [m] (world)")
    ax.set_title(title or label)
    fig.legend(loc="outside lower center", ncols=2, fontsize=8, frameon=False)
    ax.grid(True, linewidth=0.3, alpha=0.5)
    extend = "max" if len(finite) and finite.max() > top else "neither"
    fig.colorbar(coll, ax=ax, label=label, extend=extend, shrink=0.85)
    out = _save(fig, path)
    logger.debug("wrote %s (%d faces)", out, m.n_faces)
    return out


# ----------------------------------------------------------------------------- virtual plane


def _draw_plane(ax: "Axes", analysis: "Analysis") -> None:
    from matplotlib.collections import PolyCollection
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Rectangle

    plane = analysis.plane
    g = plane.cell
    y1, z1 = plane.y_min + plane.cols * g, plane.z_min + plane.rows * g
    occupied = (plane.state == OCCUPIED).astype(np.uint8)
    ax.imshow(occupied, origin="lower", extent=(plane.y_min, y1, plane.z_min, z1), interpolation="nearest",
              cmap=ListedColormap([_FREE_COLOUR, _OCCUPIED_COLOUR]), vmin=0, vmax=1, alpha=0.85, zorder=0)
    um, un = np.nonzero(plane.state == UNKNOWN)
    if len(um):
        y0s, z0s = plane.y_min + un * g, plane.z_min + um * g
        quads = np.stack([np.c_[y0s, z0s], np.c_[y0s + g, z0s], np.c_[y0s + g, z0s + g], np.c_[y0s, z0s + g]], 1)
        ax.add_collection(PolyCollection(quads, facecolors=_UNKNOWN_COLOUR, edgecolors="#8c8c8c", linewidths=0.0,
                                         hatch="///", zorder=1))
    ax.add_patch(Rectangle((plane.y_min, plane.z_min), plane.y_max - plane.y_min, plane.z_max - plane.z_min,
                           fill=False, edgecolor=_POINT_COLOUR, linewidth=1.2, zorder=2))
    if len(plane.projected):
        ax.scatter(plane.projected[:, 0], plane.projected[:, 1], s=1.0, c=_POINT_COLOUR, linewidths=0,
                   alpha=0.7, zorder=3, rasterized=True)


def _mode_title(mode: Any) -> str:
    best = mode.best
    if best is None:
        return f"{mode.name}: not feasible (0 candidates)"
    return (f"{mode.name}: feasible, {len(mode.candidates)} candidates\n"
            f"best S = {best.S:.3f} (F {best.F:.3f}, A {best.A:.0f}, G {best.G:.3f})")


def virtual_plane_figure(path: str | os.PathLike, analysis: "Analysis") -> Path:
    """Draw the virtual plane once per locomotion mode, like the paper's Fig. 13a.

    Each panel shows the cells (occupied dark, free white, unknown grey hatched), the
    plane's outline and projected points (red), the mode's start ``C_0`` (x), every
    candidate ellipse (thin dashed blue; an evenly spaced subset of at most 400 when
    there are more) and the chosen one (thick green, labelled with its S). Axes are the
    heading frame's y [m] (seen from behind the robot: +y, left, on the left) and z [m].

    Parameters
    ----------
    path : str or os.PathLike
        PNG file to write.
    analysis : Analysis

    Returns
    -------
    pathlib.Path
        `path`.
    """
    from matplotlib.patches import Ellipse, Patch
    from matplotlib.lines import Line2D

    plane = analysis.plane
    modes = list(analysis.modes)
    n = max(1, len(modes))
    ncols = min(n, 3)
    nrows = math.ceil(n / ncols)
    aspect = (plane.z_max - plane.z_min) / max(plane.y_max - plane.y_min, 1e-9)
    panel_w = 4.6
    fig = _new_figure(panel_w * ncols, (0.9 * panel_w * min(max(aspect, 0.4), 2.5) + 0.9) * nrows + 0.9)
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax in axes[len(modes):]:
        ax.set_axis_off()
    if not modes:
        axes[0].set_axis_on()
        _draw_plane(axes[0], analysis)
        axes[0].set_title("no locomotion modes")
    for ax, mode in zip(axes, modes):
        _draw_plane(ax, analysis)
        b, c = mode.semi_axes
        cands = mode.candidates
        if len(cands) > _MAX_CANDIDATES_DRAWN:
            keep = np.unique(np.linspace(0, len(cands) - 1, _MAX_CANDIDATES_DRAWN).round().astype(int))
            cands = tuple(cands[k] for k in keep)
        for p in cands:
            ax.add_patch(Ellipse((p.y, p.z), 2 * p.b, 2 * p.c, fill=False, edgecolor=_CANDIDATE_COLOUR,
                                 linewidth=0.5, linestyle="--", alpha=0.45, zorder=4))
        ax.plot([mode.start[0]], [mode.start[1]], marker="x", color="black", markersize=7, linestyle="none",
                zorder=6)
        if mode.best is not None:
            p = mode.best
            ax.add_patch(Ellipse((p.y, p.z), 2 * p.b, 2 * p.c, fill=False, edgecolor=_CHOSEN_COLOUR, linewidth=2.6,
                                 zorder=5))
            ax.plot([p.y], [p.z], marker="+", color=_CHOSEN_COLOUR, markersize=9, linestyle="none", zorder=6)
            ax.annotate(f"S = {p.S:.3f}", (p.y, p.z + p.c), textcoords="offset points", xytext=(0, 4),
                        ha="center", va="bottom", fontsize=9, color=_CHOSEN_COLOUR, fontweight="bold", zorder=7,
                        bbox={"boxstyle": "round,pad=0.15", "facecolor": "white", "alpha": 0.8, "linewidth": 0})
        else:
            ax.add_patch(Ellipse(mode.start, 2 * b, 2 * c, fill=False, edgecolor="#7b3294", linewidth=1.2,
                                 linestyle=":", zorder=5))
        pad = 0.05
        ax.set_xlim(plane.y_max + pad, plane.y_min - pad)   # seen from behind the robot: +y (left) on the left
        ax.set_ylim(plane.z_min - pad, plane.z_max + pad)
        ax.set_aspect("equal")
        ax.set_xlabel("y [m] (+ left, seen from the robot)")
        ax.set_ylabel("z [m]")
        ax.set_title(_mode_title(mode), fontsize=10)
    handles = [Patch(facecolor=_OCCUPIED_COLOUR, label="occupied"),
               Patch(facecolor=_FREE_COLOUR, edgecolor="#8c8c8c", label="free"),
               Patch(facecolor=_UNKNOWN_COLOUR, edgecolor="#8c8c8c", hatch="///", label="unknown"),
               Line2D([], [], marker="o", color=_POINT_COLOUR, linestyle="none", markersize=3,
                      label="projected points"),
               Line2D([], [], color=_CANDIDATE_COLOUR, linestyle="--", linewidth=0.8, label="candidates"),
               Line2D([], [], color=_CHOSEN_COLOUR, linewidth=2.6, label="chosen"),
               Line2D([], [], marker="x", color="black", linestyle="none", label="start $C_0$")]
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 7), fontsize=8, frameon=False)
    rec = analysis.recommended_mode
    fig.suptitle(f"Virtual plane {plane.y_max - plane.y_min:.2f} m x {plane.z_max - plane.z_min:.2f} m, "
                 f"cell {plane.cell:g} m, {plane.cols} x {plane.rows} cells; "
                 f"recommended mode: {rec if rec is not None else 'none'}", fontsize=11)
    out = _save(fig, path)
    logger.debug("wrote %s (%d modes)", out, len(modes))
    return out


# ----------------------------------------------------------------------------- all files


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def report_json(report: dict[str, Any], *, indent: int | None = 2) -> str:
    """The report as JSON text (numpy scalars converted; NaN is an error, the report uses null)."""
    return json.dumps(report, indent=indent, allow_nan=False, default=_json_default)


def write_report_json(path: str | os.PathLike, analysis: "Analysis") -> Path:
    """Write ``analysis.report`` as JSON to `path`."""
    out = Path(path)
    out.write_text(report_json(analysis.report) + "\n", encoding="utf-8")
    return out


def _layer_file_name(name: str) -> str:
    safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)
    return f"layer_{safe}.png"


def write_figures(out_dir: str | os.PathLike, analysis: "Analysis", *, layers: bool = True) -> list[Path]:
    """Write every figure of an analysis, and its report, into `out_dir` (created if needed).

    Files: ``slope.png``, ``roughness.png``, ``virtual_plane.png``, ``report.json``, then
    ``layer_<name>.png`` per layer when `layers` is true and the analysis has layers.

    Returns
    -------
    list of pathlib.Path
        The files written, in that order.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rough = analysis.face_roughness
    finite_rough = rough[np.isfinite(rough)]
    rough_max = float(finite_rough.max()) if len(finite_rough) else 0.0
    rough_top = float(np.percentile(finite_rough, ROUGHNESS_SCALE_PERCENTILE)) if len(finite_rough) else 1.0
    slope_share = analysis.report.get("slope", {}).get("area_fraction", {})

    def pct(key: str) -> str:
        v = slope_share.get(key)
        return "n/a" if v is None else f"{100 * v:.0f} %"

    written = [
        mesh_top_view(out / "slope.png", analysis, analysis.face_slope_deg, "slope [deg]", vmin=0.0,
                      vmax=SLOPE_MAX_DEG, colours=_SLOPE_COLOURS,
                      title=f"Slope of {analysis.mesh.n_faces} mesh faces (top view)\n"
                            f"area <10°: {pct('lt10')}, 10-30°: {pct('10to30')}, >30°: {pct('gt30')}"),
        mesh_top_view(out / "roughness.png", analysis, rough, "roughness [0..1]", mesh=analysis.centroid_mesh,
                      vmin=0.0, vmax=max(rough_top, 1e-6), colours=_ROUGHNESS_COLOURS,
                      title=f"Roughness of {analysis.centroid_mesh.n_faces} centroid-mesh faces (top view)\n"
                            f"colour scale 0 .. {rough_top:.3g} ({ROUGHNESS_SCALE_PERCENTILE:g}th percentile), "
                            f"max {rough_max:.3g}"),
        virtual_plane_figure(out / "virtual_plane.png", analysis),
        write_report_json(out / "report.json", analysis),
    ]
    if layers:
        written += write_layer_figures(out, analysis)
    return written


def write_layer_figures(out_dir: str | os.PathLike, analysis: "Analysis") -> list[Path]:
    """Write ``layer_<name>.png`` for every layer of `analysis` (:func:`sre.layer_figures.render_layer_png`).

    Nothing is written (and an empty list returned) when the analysis has no layers.
    ``/`` in a layer name becomes ``_`` in the file name
    (``feasible/walk`` -> ``layer_feasible_walk.png``).
    """
    if not analysis.layers:
        return []
    from .layer_figures import render_layer_png as render

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, layer in analysis.layers.items():
        path = out / _layer_file_name(name)
        render(path, analysis.grid, layer, name)
        written.append(path)
    return written
