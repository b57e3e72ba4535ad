"""Terrain maps that remember: successive scans fused into one rolling, robot-centred cost map (SPEC §9).

- :mod:`sre.mapping.terrain_map`: :class:`TerrainMap` (the window, its moves, ``update``, the
  state round trip).
- :mod:`sre.mapping.fusion`: the fusion rules, cell by cell, written out exactly.
- :mod:`sre.mapping._rays`: which cells the rays of a scan pass through (numba).

``sre.analyze`` stays the one-scan path; a map calls it on its own grid and fuses the layers.
"""

from .fusion import MapState, Observation
from .terrain_map import MAP_LAYERS, STATE_VERSION, TerrainMap, map_layer_names

__all__ = ["TerrainMap", "MapState", "Observation", "map_layer_names", "MAP_LAYERS", "STATE_VERSION"]
