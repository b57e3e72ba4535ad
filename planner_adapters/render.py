"""PNG rendering of SRE layers with a colour bar (axes in metres, unknown cells grey).

The implementation lives in :mod:`sre.layer_figures` so that the ``sre`` CLI can draw layers
without importing this package (``sre`` imports nothing outside itself); this module is the
planners' entry point to it.
"""

from sre.layer_figures import UNKNOWN_GREY, render_layer_png, render_layers

__all__ = ["render_layer_png", "render_layers", "UNKNOWN_GREY"]
