"""The benchmark's workloads: synthetic sweeps of an enclosed mixed scene, real scans, scaling.

Each :class:`Workload` is prepared once in the parent process (ray casting, file reading)
and saved as an ``.npz`` input file, so the child process that times it loads only an
array: the child's RSS baseline then excludes the ray caster and the file reader.

Frames (REP 103, metres): world W with the floor at z = 0; base B at the world origin;
sensor S as ``sre.scenes`` defines it (x forward, y left, z up) for the synthetic sweeps.

- ``enclosed_mixed()``: ``sre.scenes.mixed()`` plus four walls at |x|, |y| = 6 m and a
  ceiling at z = 3.5 m, so that (nearly) every ray of a lidar 1.7 m above the floor
  returns. The walls lie outside the default 10 x 10 m layer grid; the ceiling is above
  its 3 m ``max_clearance``.
- Kinect PCDs are in the camera optical frame (z forward, x right, y down):
  ``sensor_to_base`` = :data:`KINECT_SENSOR_TO_BASE`, the optical-to-body rotation with the
  camera 1.0 m above the base (an assumed mount; the files carry no pose).
- nuScenes (``.pcd.bin``, 5 columns) and KITTI (``.bin``, 4 columns) are already in a
  z-up lidar frame: ``sensor_to_base`` is a pure lift of 1.8 m / 1.73 m.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "Workload", "PreparedInput", "ENCLOSURE_HALF_SIDE_M", "CEILING_HEIGHT_M", "KINECT_SENSOR_TO_BASE",
    "SCALING_TARGETS", "SCALING_FOV_DEG", "PLANNER_PITCH_DEG", "enclosed_mixed", "planner_workload", "scaling_lidar", "synthetic_workloads",
    "real_workloads", "scaling_workloads", "save_input", "load_input", "repo_root", "data_dir", "select_workloads",
]

#: Half side of the square room around the mixed scene [m].
ENCLOSURE_HALF_SIDE_M = 6.0
#: Height of the walls and the ceiling of the room [m].
CEILING_HEIGHT_M = 3.5
#: Point counts of the scaling workloads (the 1M case is dropped by ``--quick``).
SCALING_TARGETS = (10_000, 30_000, 100_000, 300_000, 1_000_000)
#: Elevation range of the scaling lidars [deg] (the 128-ring sweep's).
SCALING_FOV_DEG = (-25.0, 15.0)
#: Nose-down pitch of the VLP-16 mount for the planner's input [deg].
PLANNER_PITCH_DEG = 20.0
#: Allowed relative deviation of a scaling workload's point count from its target.
SCALING_TOLERANCE = 0.10

# T_base_optical: columns are the optical x (right), y (down), z (forward) axes in the
# body frame (x forward, y left, z up); camera 1.0 m above the base.
KINECT_SENSOR_TO_BASE = np.array([[0.0, 0.0, 1.0, 0.0],
                                  [-1.0, 0.0, 0.0, 0.0],
                                  [0.0, -1.0, 0.0, 1.0],
                                  [0.0, 0.0, 0.0, 1.0]])
KINECT_HEIGHT_M = 1.0
NUSCENES_HEIGHT_M = 1.8
KITTI_HEIGHT_M = 1.73


def repo_root() -> Path:
    """The folder holding ``pyproject.toml`` above this file."""
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "pyproject.toml").is_file():
            return parent
    raise FileNotFoundError(f"no pyproject.toml above {here}")


def data_dir() -> Path:
    """``../shared/data`` relative to the repository root (may not exist)."""
    return (repo_root().parent / "shared" / "data").resolve()


@dataclass(frozen=True)
class PreparedInput:
    """What ``sre.analyze`` gets: points in the sensor frame and the poses."""

    points: NDArray[np.float64]                      # (N, 3) [m], sensor frame
    pose: NDArray[np.float64]                        # (4, 4) T_world_base
    sensor_to_base: NDArray[np.float64]              # (4, 4) T_base_sensor
    sensor_fov: dict[str, Any] | None = None         # {"elevation_deg", "azimuth_deg"} or None = from returns
    info: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Workload:
    """A named input and the group it belongs to.

    Attributes
    ----------
    name : str
        Row label, unique.
    group : {'synthetic', 'real', 'scaling'}
    describe : str
        One line for the JSON.
    build : callable
        Returns a :class:`PreparedInput` (runs in the parent).
    target_n : int or None
        Intended point count (scaling workloads).
    """

    name: str
    group: str
    describe: str
    build: Callable[[], PreparedInput] = field(repr=False)
    target_n: int | None = None


def _lift(height_m: float) -> NDArray[np.float64]:
    T = np.eye(4)
    T[2, 3] = height_m
    return T


def enclosed_mixed(half_side_m: float = ENCLOSURE_HALF_SIDE_M, ceiling_m: float = CEILING_HEIGHT_M):
    """``scenes.mixed()`` inside a closed room (walls at ±`half_side_m`, ceiling at `ceiling_m`)."""
    from sre import scenes

    base = scenes.mixed()
    h, c = float(half_side_m), float(ceiling_m)
    quads = [((h, -h, 0.0), (h, h, 0.0), (h, h, c), (h, -h, c)),
             ((-h, -h, 0.0), (-h, h, 0.0), (-h, h, c), (-h, -h, c)),
             ((-h, h, 0.0), (h, h, 0.0), (h, h, c), (-h, h, c)),
             ((-h, -h, 0.0), (h, -h, 0.0), (h, -h, c), (-h, -h, c)),
             ((-h, -h, c), (h, -h, c), (h, h, c), (-h, h, c))]
    n_parts = len(base.parts)
    parts = tuple(base.parts) + (scenes.Part("enclosure", "wall", 90.0), scenes.Part("ceiling", "overhang", 180.0))
    verts, faces, fpart = [base.vertices], [base.faces], [base.face_part]
    nv = base.vertices.shape[0]
    for k, q in enumerate(quads):
        verts.append(np.asarray(q, dtype=np.float64))
        faces.append(np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64) + nv)
        fpart.append(np.full(2, n_parts + (0 if k < 4 else 1), dtype=np.int64))
        nv += 4
    truth = dict(base.truth, enclosure={"half_side": h, "ceiling": c})
    return scenes.Scene(name="mixed_enclosed", vertices=np.concatenate(verts), faces=np.concatenate(faces),
                        face_part=np.concatenate(fpart), parts=parts, truth=truth)


def _scan_input(lidar, note: str, sensor_to_base: NDArray[np.float64] | None = None) -> PreparedInput:
    scene = enclosed_mixed()
    scan = scene.scan(lidar, sensor_to_base=sensor_to_base, seed=0, with_seen_area=False)
    rays = int(lidar.directions().shape[0])
    info = {"source": "sre.scenes", "scene": scene.name, "rays": rays, "returns": int(scan.points.shape[0]),
            "lidar": {"rings": lidar.rings, "fov_up_deg": lidar.fov_up_deg, "fov_down_deg": lidar.fov_down_deg,
                      "azimuth_step_deg": lidar.azimuth_step_deg, "noise_m": lidar.noise_m},
            "note": note}
    fov = {k: [float(v) for v in val] for k, val in scan.fov.items()}
    return PreparedInput(points=np.asarray(scan.points), pose=np.asarray(scan.base_pose),
                         sensor_to_base=np.asarray(scan.sensor_to_base), sensor_fov=fov, info=info)


def _vlp16() -> PreparedInput:
    from sre import scenes
    return _scan_input(scenes.SpinningLidar(rings=16, fov_up_deg=10.0, fov_down_deg=-10.0, azimuth_step_deg=0.2,
                                            noise_m=0.03, tilts_deg=(0.0,)), "VLP-16-like, 16 x 1800 rays")


def _vlp16_pitched() -> PreparedInput:
    from sre import scenes
    # A level VLP-16 1.7 m up first meets the floor 9.6 m away (its lowest ring is -10 deg),
    # outside the 10 m layer grid: no cell is feasible. Pitched down, it sees the floor ahead.
    mount = scenes.pose_matrix((0.0, 0.0, scenes.DEFAULT_SENSOR_HEIGHT_M), (0.0, math.radians(PLANNER_PITCH_DEG), 0.0))
    return _scan_input(scenes.SpinningLidar(rings=16, fov_up_deg=10.0, fov_down_deg=-10.0, azimuth_step_deg=0.2,
                                            noise_m=0.03, tilts_deg=(0.0,)),
                       f"VLP-16-like, mount pitched {PLANNER_PITCH_DEG:g} deg nose down", sensor_to_base=mount)


def planner_workload() -> Workload:
    """The planner's input: the VLP-16 sweep with the sensor pitched down (see ``_vlp16_pitched``)."""
    return Workload("vlp16_30k_pitched", "planner", f"VLP-16-like sweep, sensor pitched {PLANNER_PITCH_DEG:g} deg "
                    "down (a level one leaves no feasible cell in the grid)", _vlp16_pitched)


def _ring32() -> PreparedInput:
    from sre import scenes
    # 32 rings over an HDL-32E's -30.67..10.67 deg, 500 azimuths (0.72 deg): 16,000 rays, the
    # "16k-point 32-ring sweep" of issue 14's round-two targets.
    return _scan_input(scenes.SpinningLidar(rings=32, fov_up_deg=10.67, fov_down_deg=-30.67, azimuth_step_deg=0.72,
                                            noise_m=0.03, tilts_deg=(0.0,)), "32-ring, 32 x 500 rays")


def _ring128() -> PreparedInput:
    from sre import scenes
    # 128 x 2034 = 260,352 rays (0.177 deg azimuth step) for "about 260k" returns.
    return _scan_input(scenes.SpinningLidar(rings=128, fov_up_deg=15.0, fov_down_deg=-25.0, azimuth_step_deg=0.177),
                       "128-ring, 128 x 2034 rays")


def scaling_lidar(target_n: int):
    """A lidar over :data:`SCALING_FOV_DEG` with about `target_n` rays, near-isotropic angular spacing.

    rings / azimuths = 40° / 360°, i.e. ``rings = round(sqrt(n / 9))``, ``azimuths = round(n / rings)``.
    """
    from sre import scenes

    lo, hi = SCALING_FOV_DEG
    aspect = 360.0 / (hi - lo)
    rings = max(2, round(math.sqrt(target_n / aspect)))
    n_az = max(8, round(target_n / rings))
    return scenes.SpinningLidar(rings=rings, fov_up_deg=hi, fov_down_deg=lo, azimuth_step_deg=360.0 / n_az)


def synthetic_workloads() -> list[Workload]:
    return [
        Workload("vlp16_30k", "synthetic", "mixed scene in a room, VLP-16-like sweep (16 rings, 0.2 deg)", _vlp16),
        Workload("ring32_16k", "synthetic", "mixed scene in a room, 32 rings -30.67..10.67 deg, 0.72 deg", _ring32),
        Workload("ring128_260k", "synthetic", "mixed scene in a room, 128 rings -25..15 deg, 0.177 deg", _ring128),
    ]


def scaling_workloads(targets: tuple[int, ...] = SCALING_TARGETS) -> list[Workload]:
    out = []
    for n in targets:
        label = f"{n // 1_000_000}M" if n >= 1_000_000 else f"{n // 1000}k"

        def build(n: int = n) -> PreparedInput:
            lidar = scaling_lidar(n)
            prepared = _scan_input(lidar, f"scaling, target {n}")
            got = prepared.points.shape[0]
            prepared.info["target_n"] = n
            prepared.info["within_tolerance"] = abs(got - n) <= SCALING_TOLERANCE * n
            return prepared

        out.append(Workload(f"scale_{label}", "scaling", f"mixed scene in a room, ~{n} rays over "
                            f"{SCALING_FOV_DEG[0]:g}..{SCALING_FOV_DEG[1]:g} deg", build, target_n=n))
    return out


def _file_input(path: Path, sensor_to_base: NDArray[np.float64], frame: str) -> PreparedInput:
    from sre import io

    scan = io.read_scan(path)
    pts = np.ascontiguousarray(scan.points[:, :3], dtype=np.float64)
    info = {"source": "file", "path": str(path), "fields": list(scan.fields), "frame": frame,
            "organized_shape": list(scan.organized_shape) if scan.organized_shape else None}
    return PreparedInput(points=pts, pose=np.eye(4), sensor_to_base=sensor_to_base, sensor_fov=None, info=info)


KINECT_FILES = ("pcl_office1.pcd", "pcl_five_people.pcd", "pcl_frame_20121214T142255.814212.pcd",
                "pcl_frame_20121214T142256.068683.pcd", "pcl_frame_20121214T142256.332395.pcd")


def real_workloads(folder: Path | None = None) -> tuple[list[Workload], list[str]]:
    """The real scans present in `folder` (default :func:`data_dir`) and "skipped: ..." lines for the rest."""
    folder = data_dir() if folder is None else folder
    skipped: list[str] = []
    out: list[Workload] = []
    if not folder.is_dir():
        return [], [f"skipped: real scans ({folder} absent)"]
    specs: list[tuple[str, str, NDArray[np.float64], str]] = []
    for fname in KINECT_FILES:
        stem = fname.removeprefix("pcl_").removesuffix(".pcd")
        stem = stem.replace("frame_20121214T", "seq_")
        specs.append((f"kinect_{stem}", fname, KINECT_SENSOR_TO_BASE,
                      f"Kinect, optical frame, camera {KINECT_HEIGHT_M} m above the base"))
    specs.append(("nuscenes_32beam", "nuscenes_lidar_top.pcd.bin", _lift(NUSCENES_HEIGHT_M),
                  f"nuScenes 32-beam sweep, lidar {NUSCENES_HEIGHT_M} m above the ground"))
    specs.append(("kitti_64beam_crop", "kitti_000008.bin", _lift(KITTI_HEIGHT_M),
                  f"KITTI HDL-64 crop, lidar {KITTI_HEIGHT_M} m above the ground"))
    for name, fname, s2b, what in specs:
        path = folder / fname
        if not path.is_file():
            skipped.append(f"skipped: {name} ({path} absent)")
            continue
        out.append(Workload(name, "real", what,
                            lambda path=path, s2b=s2b, what=what: _file_input(path, s2b, what)))
    return out, skipped


def save_input(prepared: PreparedInput, path: Path) -> None:
    np.savez(path, points=prepared.points, pose=prepared.pose, sensor_to_base=prepared.sensor_to_base,
             meta=np.array(json.dumps({"sensor_fov": prepared.sensor_fov, "info": prepared.info})))


def load_input(path: Path) -> PreparedInput:
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
        return PreparedInput(points=np.ascontiguousarray(z["points"]), pose=z["pose"].copy(),
                             sensor_to_base=z["sensor_to_base"].copy(), sensor_fov=meta["sensor_fov"],
                             info=meta["info"])


def select_workloads(only: str, known: Iterable[str]) -> tuple[list[str], list[str]]:
    """``--only``: the workload names that contain one of ``only``'s comma-separated keys, in ``known``'s
    order, and the keys that match none (``python -m tests.bench`` and ``bench_timeline`` select alike)."""
    keys = [k.strip() for k in only.split(",") if k.strip()]
    names = [n for n in known if any(k in n for k in keys)]
    return names, [k for k in keys if not any(k in n for n in known)]
