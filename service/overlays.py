"""The overlays of the server's maps (:mod:`api.overlay`): the latest pose and plan a client attached to each map.

Held in memory only, keyed weakly by the map's record (:class:`service.maps.MapRecord`), so an
overlay lives exactly as long as its map: deleted or evicted with it, never written to
``SRE_MAP_DIR``. Nothing here reads or changes a map.
"""

from __future__ import annotations

import weakref
from typing import Any

__all__ = ["OverlayStore"]


class OverlayStore:
    """Overlay of each live map record."""

    def __init__(self) -> None:
        self._by_record: weakref.WeakKeyDictionary[Any, dict[str, Any]] = weakref.WeakKeyDictionary()

    def get(self, record: Any) -> dict[str, Any]:
        """``{id, revision, pose, plan, stamp}`` of the record's map (revision 0, nulls: none posted)."""
        held = self._by_record.get(record)
        if held is None:
            return {"id": record.id, "revision": 0, "pose": None, "plan": None, "stamp": None}
        return {"id": record.id, **held}

    def put(self, record: Any, overlay: dict[str, Any]) -> dict[str, Any]:
        """Replace the record's overlay with ``overlay`` (:func:`api.overlay.parse_overlay`); the new answer."""
        revision = self._by_record.get(record, {}).get("revision", 0) + 1
        self._by_record[record] = {"revision": revision, **overlay}
        return self.get(record)
