"""The server's terrain maps: committed states by id, their owners, their locks, TTL and persistence.

- A record holds a map's committed state (:meth:`sre.TerrainMap.to_state`), its layers when
  known, and an :class:`asyncio.Lock` that orders its updates: asyncio's lock wakes waiters
  first in, first out, so the scans of one map are applied one at a time in arrival order,
  while different maps update in parallel on different workers.
- Owners: with auth on, a map belongs to the token that created it (its identity, a sha256
  of the token; the token itself is never stored); any other caller gets 404 ``map_not_found``,
  exactly as for a map that does not exist.
- Limits: at most ``max_maps`` maps, together at most ``max_bytes`` of state and layers (409
  ``too_many_maps`` beyond); a map idle (no request) for ``ttl_s`` is deleted by
  :meth:`MapStore.evict_idle`, run periodically by the app.
- Persistence (``directory`` set, ``SRE_MAP_DIR``): every committed state is written to
  ``<id>.npz`` (numpy arrays plus one JSON metadata array, no pickle) through a temporary
  file, ``fsync`` and an atomic rename, before the request that changed it is answered; at
  start every file is read back. Without a directory maps live in memory only.

No fusion logic lives here: states are made and changed by :class:`sre.TerrainMap` in the workers.
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from api.errors import MapExistsError, MapNotFoundError, TooManyMapsError
from api.maps import valid_map_id
from sre.layers import GridSpec
from sre.mapping import TerrainMap, map_layer_names
from sre.robot import RobotProfile

from .work import layer_bytes

__all__ = ["MapRecord", "MapStore", "STATE_SUFFIX", "map_bytes"]

logger = logging.getLogger(__name__)

STATE_SUFFIX = ".npz"
_META_KEY = "__meta__"


@dataclass(eq=False)
class MapRecord:
    """One map held by the server."""

    id: str
    owner: str | None
    state: dict[str, Any]                   # committed TerrainMap.to_state()
    layers: dict[str, Any] | None = None    # its layers, when a worker (or a GET) computed them
    lock: asyncio.Lock = field(default_factory=asyncio.Lock)
    waiting: int = 0                        # requests queued on the lock
    last_used: float = field(default_factory=time.monotonic)
    deleted: bool = False

    @property
    def nbytes(self) -> int:
        """The map's state and layers [bytes] (:func:`map_bytes`)."""
        return _state_bytes(self.state)

    @property
    def frame(self) -> str:
        return str(self.state["meta"]["frame"])

    def terrain_map(self) -> TerrainMap:
        """The map as a :class:`sre.TerrainMap` (layers derived on first read when not cached)."""
        m = TerrainMap.from_state(self.state)
        if self.layers is not None:
            m._layers = self.layers          # noqa: SLF001 - the layers of exactly this state, from its worker
        return m


def _state_bytes(state: dict[str, Any]) -> int:
    meta = state["meta"]
    spec = GridSpec.from_mapping(meta["grid_spec"])
    robot = RobotProfile.from_any(meta["robot"])
    return sum(np.asarray(a).nbytes for a in state["arrays"].values()) + layer_bytes(spec, map_layer_names(robot))


def map_bytes(terrain_map: TerrainMap) -> int:
    """What a map held by the server takes: its state, plus its layers once derived [bytes]."""
    return _state_bytes(terrain_map.to_state())


class MapStore:
    """The maps of one server process (see the module docstring)."""

    def __init__(self, *, max_maps: int, ttl_s: float, directory: str | os.PathLike[str] | None = None,
                 max_bytes: int | None = None) -> None:
        self.max_maps = max_maps
        self.max_bytes = max_bytes
        self.ttl_s = ttl_s
        self.directory = None if directory is None else Path(directory)
        self._maps: dict[str, MapRecord] = {}

    def __len__(self) -> int:
        return len(self._maps)

    @property
    def held_bytes(self) -> int:
        """What the maps held take, state and layers (:func:`map_bytes`) [bytes]."""
        return sum(r.nbytes for r in self._maps.values())

    # ------------------------------------------------------------------ lookup
    def get(self, map_id: str, owner: str | None) -> MapRecord:
        """The record of `map_id` if `owner` may see it, else :class:`MapNotFoundError`."""
        rec = self._maps.get(map_id)
        if rec is None or rec.deleted or rec.owner != owner:
            raise MapNotFoundError(f"no map {map_id!r} on this server (never created, deleted, idle longer than "
                                   f"{self.ttl_s:g} s, or created with another token)", field="id")
        rec.last_used = time.monotonic()
        return rec

    def owned_by(self, owner: str | None) -> list[MapRecord]:
        return [r for r in self._maps.values() if r.owner == owner and not r.deleted]

    # ------------------------------------------------------------------ changes
    async def create(self, map_id: str, owner: str | None, terrain_map: TerrainMap) -> MapRecord:
        """Hold a new map (written to the folder first when there is one)."""
        if map_id in self._maps:
            raise MapExistsError(f"a map {map_id!r} exists already", field="x-sre-map-id")
        if len(self._maps) >= self.max_maps:
            raise TooManyMapsError(f"this server holds its maximum of {self.max_maps} maps; delete one "
                                   f"(DELETE /v1/maps/{{id}}) or let idle ones expire ({self.ttl_s:g} s)")
        need = map_bytes(terrain_map)
        if self.max_bytes is not None and self.held_bytes + need > self.max_bytes:
            raise TooManyMapsError(f"this server's maps may hold {self.max_bytes} bytes and hold {self.held_bytes}; "
                                   f"this map would need {need} (a smaller `grid` needs less); delete a map or let "
                                   f"idle ones expire ({self.ttl_s:g} s)", field="grid")
        rec = MapRecord(id=map_id, owner=owner, state=terrain_map.to_state())
        self._maps[map_id] = rec
        try:
            await self._persist(rec)
        except BaseException:
            del self._maps[map_id]
            raise
        return rec

    async def commit(self, rec: MapRecord, state: dict[str, Any], layers: dict[str, Any]) -> None:
        """Make `state` the map's committed state (persisted first). Call with ``rec.lock`` held."""
        old = rec.state, rec.layers
        rec.state, rec.layers = state, layers
        try:
            await self._persist(rec)
        except BaseException:
            rec.state, rec.layers = old
            raise
        rec.last_used = time.monotonic()

    async def delete(self, map_id: str, owner: str | None) -> None:
        rec = self.get(map_id, owner)
        self._drop(rec)
        await asyncio.to_thread(self._unlink, map_id)

    def evict_idle(self, now: float | None = None) -> list[str]:
        """Delete the maps idle for more than ``ttl_s`` that no request is using; their ids."""
        now = time.monotonic() if now is None else now
        gone = [r for r in self._maps.values()
                if now - r.last_used > self.ttl_s and not r.lock.locked() and r.waiting == 0]
        for rec in gone:
            self._drop(rec)
            self._unlink(rec.id)
        if gone:
            logger.info("evicted %d idle map(s) (idle > %g s)", len(gone), self.ttl_s)
        return [r.id for r in gone]

    def _drop(self, rec: MapRecord) -> None:
        rec.deleted = True
        self._maps.pop(rec.id, None)

    # ------------------------------------------------------------------ persistence
    def _path(self, map_id: str) -> Path:
        assert self.directory is not None and valid_map_id(map_id)
        return self.directory / f"{map_id}{STATE_SUFFIX}"

    async def _persist(self, rec: MapRecord) -> None:
        if self.directory is not None:
            await asyncio.to_thread(self._write, rec.id, rec.owner, rec.state)

    def _write(self, map_id: str, owner: str | None, state: dict[str, Any]) -> None:
        assert self.directory is not None
        self.directory.mkdir(parents=True, exist_ok=True)
        meta = json.dumps({"id": map_id, "owner": owner, "state": state["meta"]}, allow_nan=False).encode()
        arrays = {name: np.asarray(a) for name, a in state["arrays"].items()}
        arrays[_META_KEY] = np.frombuffer(meta, dtype=np.uint8)
        fd, tmp = tempfile.mkstemp(prefix=f".{map_id}.", suffix=".tmp", dir=self.directory)
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, **arrays)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self._path(map_id))
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        dir_fd = os.open(self.directory, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)

    def _unlink(self, map_id: str) -> None:
        if self.directory is not None:
            self._path(map_id).unlink(missing_ok=True)

    def load(self) -> int:
        """Read every map of the folder (at start); unreadable files are logged and left alone."""
        if self.directory is None or not self.directory.is_dir():
            return 0
        loaded = 0
        for path in sorted(self.directory.glob(f"*{STATE_SUFFIX}")):
            try:
                with np.load(path, allow_pickle=False) as npz:
                    meta = json.loads(bytes(npz[_META_KEY]).decode())
                    arrays = {name: npz[name] for name in npz.files if name != _META_KEY}
                state = {"meta": meta["state"], "arrays": arrays}
                TerrainMap.from_state(state)           # validates
                map_id = str(meta["id"])
                if not valid_map_id(map_id) or path.name != f"{map_id}{STATE_SUFFIX}":
                    raise ValueError(f"file name does not match the map id {map_id!r}")
            except Exception as exc:  # noqa: BLE001 - one bad file must not stop the server; it is reported
                logger.error("cannot read map file %s (left in place): %s: %s", path.name, type(exc).__name__, exc)
                continue
            self._maps[map_id] = MapRecord(id=map_id, owner=meta.get("owner"), state=state)
            loaded += 1
        for tmp in self.directory.glob(".*.tmp"):           # a write cut short by a crash
            tmp.unlink(missing_ok=True)
        return loaded
