"""PNG rendering of SRE layers (used by the CLI's ``--out``; re-exported as ``planner_adapters.render``).

Pictures use matplotlib's Agg canvas directly (no pyplot, no global backend state, safe in
worker threads). Axes are world metres in the grid's frame, x to the right and y up
(cell (0, 0) at the bottom left); unknown cells (NaN) are grey and named in a legend;
``+inf`` (``clearance`` with nothing overhead) takes the colour bar's "over" colour (white).
A yaw-stacked layer (``feasible/<m>``, (n, rows, cols)) is drawn as the share of its yaw bins
that are 1, so "0" means the mode can stand there in no heading.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InvalidInputError
from .layers import LAYER_UNITS, UNKNOWN_MODE

__all__ = ["render_layer_png", "render_layers", "UNKNOWN_GREY", "default_cmap", "layer_unit", "fixed_range"]

UNKNOWN_GREY = (0.6, 0.6, 0.6)
"""RGB of unknown cells."""

_DEFAULT_CMAPS = {"cost": "RdYlGn_r", "elevation": "terrain", "clearance": "viridis", "known": "gray",
                  "mode": "tab10", "feasible": "RdYlGn", "step": "magma", "slope": "magma", "roughness": "magma"}


_MAP_LAYER_UNITS = {"observed_count": "scans", "last_seen": "s since the first scan"}


def default_cmap(name: str) -> str:
    """The matplotlib colour map a layer is drawn with (``cost*``: ``RdYlGn_r``, ...; else ``viridis``).

    >>> default_cmap("cost/walk"), default_cmap("elevation"), default_cmap("observed_count")
    ('RdYlGn_r', 'terrain', 'viridis')
    """
    for prefix, cmap in _DEFAULT_CMAPS.items():
        if name.startswith(prefix):
            return cmap
    return "viridis"


def layer_unit(name: str) -> str:
    """The unit shown on a layer's colour bar (a yaw stack ``feasible/<m>`` is drawn as a share of its bins)."""
    if name.startswith("feasible/"):
        return "share of yaw bins feasible"
    if name.startswith("cost/"):
        return LAYER_UNITS["cost/"]
    return LAYER_UNITS.get(name, _MAP_LAYER_UNITS.get(name, ""))


def fixed_range(name: str) -> tuple[float, float] | None:
    """``(0, 1)`` for the layers whose colour bar is fixed (costs, 0/1 layers, ``roughness``); None: data min..max."""
    if name.startswith(("cost", "known", "feasible", "roughness")) and name != "roughness_paper":
        return (0.0, 1.0)
    return None


def render_layer_png(path: str | Path, grid: Mapping[str, Any], layer: ArrayLike, name: str, *,
                     cmap: str | None = None, title: str | None = None,
                     path_xy: ArrayLike | None = None, dpi: int = 100) -> Path:
    """Write one layer as a PNG with a colour bar and metre axes.

    Parameters
    ----------
    path : str or Path
        Output file (``.png``); its folder must exist.
    grid : dict
        SRE grid metadata (``frame``, ``resolution``, ``origin``, ``shape``).
    layer : (rows, cols) or (n, rows, cols) array_like
        The layer; NaN = unknown. For ``mode``, 255 (none) is shown as unknown too.
    name : str
        Layer name, used for the default colour map, the colour bar's unit and the title.
    cmap : str, optional
        A matplotlib colour map name.
    title : str, optional
        Default ``name``.
    path_xy : (P, 2) array_like of float, optional
        A planned path (x, y) [m, grid frame] drawn on top, start and goal marked.
    dpi : int
        Resolution of the picture.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    InvalidInputError
        If the layer's shape does not match the grid, or ``path_xy`` is not (P, 2).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch
    import matplotlib

    r = float(grid["resolution"])
    ox, oy = (float(v) for v in grid["origin"])
    rows, cols = (int(v) for v in grid["shape"])
    a = np.asarray(layer)
    if a.ndim == 3 and a.shape[1:] == (rows, cols):
        a = a.astype(np.float64).mean(axis=0)
    if a.shape != (rows, cols):
        raise InvalidInputError(f"layer {name!r} has shape {a.shape}; the grid is {(rows, cols)}", field="layer")
    data = a.astype(np.float64)
    if name == "mode":
        data[a == UNKNOWN_MODE] = np.nan
    unknown = np.isnan(data)
    finite = data[np.isfinite(data)]
    fixed = fixed_range(name)
    if fixed is not None:
        vmin, vmax = fixed
    elif finite.size:
        vmin, vmax = float(finite.min()), float(finite.max())
    else:
        vmin, vmax = 0.0, 1.0
    if vmax <= vmin:
        vmax = vmin + 1.0
    has_inf = bool(np.isposinf(data).any())
    shown = np.ma.masked_invalid(np.where(np.isposinf(data), vmax + 1.0, data))
    cm = matplotlib.colormaps[cmap or default_cmap(name)]
    if name == "mode":
        n = max(2, int(np.nanmax(data)) + 1) if finite.size else 2
        cm = ListedColormap(cm(np.arange(n) % cm.N), name="modes")
        vmin, vmax = -0.5, n - 0.5
    cm = cm.with_extremes(bad=UNKNOWN_GREY, over="white")

    fig = Figure(figsize=(6.4, 5.6), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    im = ax.imshow(shown, origin="lower", extent=(ox, ox + cols * r, oy, oy + rows * r), cmap=cm,
                   vmin=vmin, vmax=vmax, interpolation="nearest")
    bar = fig.colorbar(im, ax=ax, extend="max" if has_inf else "neither")
    unit = layer_unit(name)
    label = f"{name} [{unit}]" if unit else name
    bar.set_label(label + (" (white: +inf)" if has_inf else ""))
    frame = grid.get("frame", "")
    ax.set_xlabel(f"x [m] ({frame})" if frame else "x [m]")
    ax.set_ylabel(f"y [m] ({frame})" if frame else "y [m]")
    ax.set_aspect("equal")
    ax.set_title(title if title is not None else name)
    handles = []
    if unknown.any():
        handles.append(Patch(facecolor=UNKNOWN_GREY, edgecolor="none", label="unknown"))
    if path_xy is not None:
        p = np.asarray(path_xy, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] == 0:
            raise InvalidInputError(f"`path_xy` must have shape (P, 2), got {p.shape}", field="path_xy")
        (line,) = ax.plot(p[:, 0], p[:, 1], "-", color="deepskyblue", linewidth=2, label="path")
        ax.plot(p[0, 0], p[0, 1], "o", color="deepskyblue")
        ax.plot(p[-1, 0], p[-1, 1], "*", color="deepskyblue", markersize=12)
        handles.append(line)
    if handles:
        ax.legend(handles=handles, loc="upper right", fontsize="small")
    out = Path(path)
    fig.savefig(out, format="png")
    return out


def render_layers(out_dir: str | Path, grid: Mapping[str, Any], layers: Mapping[str, NDArray[Any]],
                  names: Iterable[str] | None = None, **kwargs: Any) -> list[Path]:
    """Write ``<out_dir>/<name>.png`` for each layer (``/`` in names becomes ``_``).

    Parameters
    ----------
    out_dir : str or Path
        Created if missing.
    grid, layers
        SRE grid metadata and layers.
    names : iterable of str, optional
        Default every layer. Unknown names raise :class:`~sre.errors.InvalidInputError`.
    **kwargs
        Passed to :func:`render_layer_png` (``path_xy``, ``dpi``).

    Returns
    -------
    list of Path
    """
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    written = []
    for name in (list(layers) if names is None else list(names)):
        if name not in layers:
            raise InvalidInputError(f"no layer named {name!r}", field="names")
        safe = name.replace("/", "_")
        if not safe or safe.startswith("."):
            raise InvalidInputError(f"bad layer name {name!r}", field="names")
        written.append(render_layer_png(d / f"{safe}.png", grid, layers[name], name, **kwargs))
    return written
