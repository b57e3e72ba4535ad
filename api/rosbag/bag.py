"""rosbag2 files in and out (sqlite3 and MCAP storage, through ``rosbags``; no ROS install).

Reading (:class:`InputBag`): the bag's topics, its TF tree (``/tf``, ``/tf_static`` and an
optional pose topic, read in one pass before the clouds, so that every cloud's stamp can be
interpolated between the samples around it), and its ``sensor_msgs/PointCloud2`` messages as
:class:`Cloud` (the PointCloud2 map of :mod:`api.pointcloud2` plus header stamp and frame).
A path is a rosbag2 folder (``metadata.yaml`` and its storage files) or one ``.mcap`` /
``.db3`` file.

Writing (:class:`OutputBag`): a new rosbag2 folder (version 8) in either storage, messages
given as plain dicts (:mod:`api.rosbag.messages`) or as raw CDR bytes copied from the input.

Times: a bag stores each message at its log time (integer nanoseconds, when it was
recorded); headers carry the acquisition stamp. Lookups use the header stamps, as tf2 does.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

from . import messages as msgs
from .tf import TfError, TransformTree, normalize_frame

__all__ = ["InputBag", "OutputBag", "Cloud", "BagError", "STORAGES", "storage_of", "TF_TOPIC", "TF_STATIC_TOPIC",
           "POSE_TYPES", "LATCHED", "OUTPUT_VERSION"]

TF_TOPIC, TF_STATIC_TOPIC = "/tf", "/tf_static"
STORAGES = ("sqlite3", "mcap")
POSE_TYPES = (msgs.ODOMETRY, msgs.POSE_STAMPED, msgs.POSE_WITH_COVARIANCE_STAMPED)
"""Types a pose topic may have: its header frame is the parent, the child is ``child_frame_id``
(Odometry) or the base frame (the two pose types)."""
OUTPUT_VERSION = 8
"""rosbag2 metadata version written (ROS 2 Iron and later, rosbags, Foxglove read it)."""


class BagError(ValueError):
    """A bag cannot be read as asked: no such path, no such topic, a topic of another type."""


def storage_of(path: str | Path) -> str:
    """``"mcap"`` or ``"sqlite3"``: the storage of a bag folder or file (by its files' suffixes)."""
    p = Path(path)
    files = [p] if p.is_file() else list(p.glob("*"))
    suffixes = {f.suffix for f in files}
    if ".mcap" in suffixes:
        return "mcap"
    if ".db3" in suffixes:
        return "sqlite3"
    raise BagError(f"{path}: neither a .mcap nor a .db3 storage file found")


@dataclass(frozen=True)
class Cloud:
    """One ``PointCloud2`` of the bag."""

    topic: str
    frame_id: str               # header.frame_id (normalised: no leading '/')
    stamp_ns: int               # header.stamp [ns]
    log_ns: int                 # when it was recorded [ns]
    cloud: dict[str, Any]       # the PointCloud2 map read by api.pointcloud2.xyz_of (data as bytes)

    @property
    def stamp_s(self) -> float:
        return self.stamp_ns * 1e-9


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class InputBag:
    """A rosbag2 opened for reading (a context manager).

    Raises
    ------
    BagError
        The path does not exist or is not a rosbag2 folder / storage file.
    """

    def __init__(self, path: str | Path) -> None:
        from rosbags.rosbag2 import Reader

        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f"{self.path}: no such bag (a rosbag2 folder or a .mcap / .db3 file)")
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except Exception as exc:  # noqa: BLE001 - rosbags raises several kinds; the cause is kept
            raise BagError(f"{self.path}: not a readable rosbag2: {type(exc).__name__}: {exc}") from exc
        self.storage = storage_of(self.path)

    def __enter__(self) -> "InputBag":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._reader.is_open:
            self._reader.close()

    @property
    def topics(self) -> dict[str, str]:
        """Topic name -> message type (``sensor_msgs/msg/PointCloud2``)."""
        return {c.topic: c.msgtype for c in self._reader.connections}

    def count(self, topic: str) -> int:
        """Messages on ``topic``."""
        return sum(c.msgcount for c in self._reader.connections if c.topic == topic)

    def connections(self, topic: str) -> list[Any]:
        return [c for c in self._reader.connections if c.topic == topic]

    def topics_of_type(self, msgtype: str) -> list[str]:
        return sorted(t for t, m in self.topics.items() if m == msgtype)

    def cloud_topic(self, topic: str | None) -> str:
        """``topic`` checked, or the bag's only PointCloud2 topic.

        Raises
        ------
        BagError
            No such topic, not a PointCloud2, or none / several PointCloud2 topics and none named.
        """
        clouds = self.topics_of_type(msgs.POINT_CLOUD2)
        if topic is None:
            if len(clouds) != 1:
                found = ", ".join(clouds) if clouds else "none"
                raise BagError(f"{self.path}: name the cloud topic (--cloud-topic); PointCloud2 topics: {found}")
            return clouds[0]
        self._check_topic(topic, (msgs.POINT_CLOUD2,))
        return topic

    def _check_topic(self, topic: str, types: Sequence[str]) -> str:
        if topic not in self.topics:
            raise BagError(f"{self.path}: no topic {topic!r} (topics: {', '.join(sorted(self.topics))})")
        if self.topics[topic] not in types:
            raise BagError(f"{self.path}: topic {topic!r} is {self.topics[topic]}, not {' or '.join(types)}")
        return self.topics[topic]

    def raw(self, topics: Sequence[str]) -> Iterator[tuple[str, int, bytes]]:
        """``(topic, log_ns, cdr bytes)`` of the topics' messages, in log-time order."""
        conns = [c for c in self._reader.connections if c.topic in topics]
        if not conns:
            return
        for conn, log_ns, raw in self._reader.messages(connections=conns):
            yield conn.topic, int(log_ns), bytes(raw)

    def transforms(self, *, pose_topic: str | None = None, base_frame: str = "base_link",
                   tolerance_s: float = 0.0) -> TransformTree:
        """The bag's TF tree: ``/tf`` and ``/tf_static`` (if present) and the pose topic's poses.

        A pose topic's messages become the dynamic edge ``header.frame_id -> child``
        (``child_frame_id`` of an Odometry, else ``base_frame``); ``/tf`` samples of that same
        edge are then ignored.

        Raises
        ------
        BagError
            The pose topic is missing or of another type.
        TfError
            Inconsistent transforms (a frame with two parents, ...).
        """
        tree = TransformTree(tolerance_s=tolerance_s)
        pose_type = self._check_topic(pose_topic, POSE_TYPES) if pose_topic is not None else None
        pose_child: str | None = None
        pose_samples: list[tuple[str, str, int, Any]] = []
        tf_topics = [t for t in (TF_STATIC_TOPIC, TF_TOPIC) if self.topics.get(t) == msgs.TF_MESSAGE]
        for topic, _, raw in self.raw(tf_topics + ([pose_topic] if pose_topic else [])):
            if topic == pose_topic:
                m = msgs.deserialize(raw, pose_type)
                child = m.child_frame_id if pose_type == msgs.ODOMETRY else base_frame
                pose = m.pose.pose if pose_type != msgs.POSE_STAMPED else m.pose
                pose_child = normalize_frame(child)
                pose_samples.append((m.header.frame_id, child, _ns(m.header.stamp), pose))
                continue
            for t in msgs.deserialize(raw, msgs.TF_MESSAGE).transforms:
                if pose_topic is not None and normalize_frame(t.child_frame_id) == normalize_frame(base_frame):
                    continue                 # the pose topic gives this edge
                tr, q = t.transform.translation, t.transform.rotation
                tree.add(t.header.frame_id, t.child_frame_id, _ns(t.header.stamp), [tr.x, tr.y, tr.z],
                         [q.x, q.y, q.z, q.w], static=topic == TF_STATIC_TOPIC)
        for parent, child, stamp_ns, pose in pose_samples:
            p, q = pose.position, pose.orientation
            tree.add(parent, child, stamp_ns, [p.x, p.y, p.z], [q.x, q.y, q.z, q.w])
        if pose_topic is not None and pose_child is not None and pose_child != normalize_frame(base_frame):
            raise TfError(f"pose topic {pose_topic!r} gives frame {pose_child!r}, not the base frame "
                          f"{normalize_frame(base_frame)!r} (--base-frame)", frame=pose_child)
        return tree

    def clouds(self, topic: str) -> Iterator[Cloud]:
        """The topic's clouds in log-time order."""
        for _, log_ns, raw in self.raw([topic]):
            m = msgs.deserialize(raw, msgs.POINT_CLOUD2)
            cloud = {"fields": [{"name": f.name, "offset": int(f.offset), "datatype": int(f.datatype),
                                 "count": int(f.count)} for f in m.fields],
                     "point_step": int(m.point_step), "row_step": int(m.row_step), "height": int(m.height),
                     "width": int(m.width), "is_bigendian": bool(m.is_bigendian), "is_dense": bool(m.is_dense),
                     "data": m.data.tobytes()}
            yield Cloud(topic=topic, frame_id=normalize_frame(m.header.frame_id), stamp_ns=_ns(m.header.stamp),
                        log_ns=log_ns, cloud=cloud)


def _latched() -> Any:
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    zero = QosTime(0, 0)
    return Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, zero, zero,
               QosLiveliness.AUTOMATIC, zero, False)


LATCHED = "latched"
"""QoS of the map topics: reliable, transient local, depth 1 (what RViz's Map display asks for;
volatile subscribers accept it too)."""


class OutputBag:
    """A new rosbag2 folder (a context manager; closed and indexed on exit).

    Parameters
    ----------
    path : str or Path
        Must not exist.
    storage : {'sqlite3', 'mcap'}

    Raises
    ------
    FileExistsError
        ``path`` exists (nothing is overwritten).
    """

    def __init__(self, path: str | Path, storage: str) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        if storage not in STORAGES:
            raise ValueError(f"`storage` must be one of {', '.join(STORAGES)}, got {storage!r}")
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f"{self.path} exists; sre replay writes a new bag and overwrites nothing")
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self.storage = storage
        self._writer = Writer(self.path, version=OUTPUT_VERSION, storage_plugin=plugin)
        self._writer.open()
        self._conns: dict[str, tuple[Any, str]] = {}
        self.counts: dict[str, int] = {}

    def __enter__(self) -> "OutputBag":
        return self

    def __exit__(self, *exc: object) -> None:
        self._writer.close()

    def add_topic(self, topic: str, msgtype: str, *, qos: Sequence[Any] | str = ()) -> None:
        """Declare a topic; ``qos`` is the input's offered profiles, or :data:`LATCHED`."""
        profiles = [_latched()] if qos == LATCHED else list(qos)
        conn = self._writer.add_connection(topic, msgtype, typestore=msgs.typestore(),
                                           offered_qos_profiles=profiles)
        self._conns[topic] = (conn, msgtype)
        self.counts[topic] = 0

    def write(self, topic: str, log_ns: int, message: Mapping[str, Any] | bytes) -> None:
        """Write a plain-dict message (built by :func:`api.rosbag.messages.from_plain`) or raw CDR bytes."""
        conn, msgtype = self._conns[topic]
        raw = message if isinstance(message, (bytes, bytearray)) else \
            msgs.serialize(msgs.from_plain(msgtype, message), msgtype)
        self._writer.write(conn, int(log_ns), raw)
        self.counts[topic] += 1
