"""Synthetic terrains for the planning chain, as :class:`sre.scenes.Scene` meshes with their truth.

Every scene is built from planar quads and triangles whose geometry is known in closed
form, so each test can ask the truth (the true ground slope under a point, where the
rough patch or the tunnel lies) independently of the layers. World frame REP-103, z up,
metres; floors at z = 0.

Scans come from one depth camera (:func:`drone_scan`), far above the middle looking
straight down with a wide field of view, so the whole area is densely seen, or, for the
tunnel, from below the slab (:func:`tunnel_scan`), so the floor under it is seen too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sre import scenes

FLOOR_HALF_M = 8.0
"""Half side of every scene's floor [m]."""


class _Mesh:
    """Triangles grouped into named parts (a minimal builder on top of ``scenes.Scene``)."""

    def __init__(self) -> None:
        self.v: list[np.ndarray] = []
        self.f: list[np.ndarray] = []
        self.fp: list[np.ndarray] = []
        self.parts: list[scenes.Part] = []
        self.n = 0

    def part(self, name: str, kind: str, slope_deg: float | None) -> int:
        self.parts.append(scenes.Part(name, kind, slope_deg))
        return len(self.parts) - 1

    def add(self, part: int, vertices, faces) -> None:
        v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
        f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        area = np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
        f = f[area > 1e-12]
        if len(f):
            self.v.append(v)
            self.f.append(f + self.n)
            self.fp.append(np.full(len(f), part))
            self.n += len(v)

    def quad(self, part: int, a, b, c, d) -> None:
        self.add(part, [a, b, c, d], [[0, 1, 2], [0, 2, 3]])

    def tri(self, part: int, a, b, c) -> None:
        self.add(part, [a, b, c], [[0, 1, 2]])

    def rect_z(self, part: int, x0, x1, y0, y1, z) -> None:
        if x1 - x0 > 1e-9 and y1 - y0 > 1e-9:
            self.quad(part, (x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z))

    def heightfield(self, part: int, x0, x1, y0, y1, z, step) -> None:
        """z(x, y) on a regular grid over [x0, x1] x [y0, y1]."""
        nx, ny = max(1, round((x1 - x0) / step)), max(1, round((y1 - y0) / step))
        X, Y = np.meshgrid(np.linspace(x0, x1, nx + 1), np.linspace(y0, y1, ny + 1), indexing="ij")
        V = np.stack([X, Y, z(X, Y)], axis=-1).reshape(-1, 3)
        i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
        a = (i * (ny + 1) + j).ravel()
        tris = [np.stack([a, a + ny + 1, a + ny + 2], 1), np.stack([a, a + ny + 2, a + 1], 1)]
        self.add(part, V, np.concatenate(tris))

    def floor_around(self, part: int, holes) -> None:
        """The floor z = 0 over [-FLOOR_HALF_M, FLOOR_HALF_M]^2 minus axis-aligned holes (x0, x1, y0, y1).

        Cut into the rectangles of the grid of all hole edges; cells inside a hole are left out.
        """
        h = FLOOR_HALF_M
        xs = sorted({-h, h, *[c for hole in holes for c in hole[:2]]})
        ys = sorted({-h, h, *[c for hole in holes for c in hole[2:]]})
        for xa, xb in zip(xs[:-1], xs[1:]):
            for ya, yb in zip(ys[:-1], ys[1:]):
                cx, cy = 0.5 * (xa + xb), 0.5 * (ya + yb)
                if not any(x0 < cx < x1 and y0 < cy < y1 for x0, x1, y0, y1 in holes):
                    self.rect_z(part, xa, xb, ya, yb, 0.0)

    def build(self, name: str, truth: dict) -> scenes.Scene:
        return scenes.Scene(name, np.concatenate(self.v), np.concatenate(self.f), np.concatenate(self.fp),
                            tuple(self.parts), truth)


# --------------------------------------------------------------------------- scenes

@dataclass(frozen=True)
class Terrain:
    """A scene, where to plan from and to, and the grid to analyse it on."""

    scene: scenes.Scene
    start: tuple[float, float, float]
    goal: tuple[float, float, float]
    center: tuple[float, float]      # grid centre (the robot's base position) [m]
    size: tuple[float, float]        # grid size x, y [m]
    resolution: float = 0.1          # grid cell [m]

    @property
    def grid(self) -> dict:
        """The ``grid`` argument of ``sre.analyze`` / the service (16 yaw bins)."""
        return {"size": list(self.size), "resolution": self.resolution, "yaw_bins": 16}


def ramps(steep_deg: float = 40.0, gentle_deg: float = 12.0, height: float = 0.4) -> Terrain:
    """A mesa (top at `height`) reached by a steep ramp straight ahead and a gentle one to the left.

    Start on the floor at (-2.5, 0), goal on the mesa at (2.5, 0). The mesa spans x in
    [0.5, 4], |y| <= 3, with vertical faces; the steep ramp rises along +x over |y| <= 1
    to its front edge, the gentle one over y in [1.2, 3]. Parts: ``floor``, ``mesa``,
    ``steep``, ``gentle``, ``cliff``. Truth: the angles, extents and :func:`ground_slope_deg`.
    """
    m = _Mesh()
    fl, top = m.part("floor", "ground", 0.0), m.part("mesa", "ground", 0.0)
    st, ge = m.part("steep", "ground", steep_deg), m.part("gentle", "ground", gentle_deg)
    cl = m.part("cliff", "wall", 90.0)
    xf, xb, yh, H = 0.5, 4.0, 3.0, height
    steep_y, gentle_y = (-1.0, 1.0), (1.2, 3.0)
    run_s, run_g = H / math.tan(math.radians(steep_deg)), H / math.tan(math.radians(gentle_deg))
    m.rect_z(top, xf, xb, -yh, yh, H)
    for (ya, yb), run, part in ((steep_y, run_s, st), (gentle_y, run_g, ge)):
        x0 = xf - run
        m.quad(part, (x0, ya, 0.0), (xf, ya, H), (xf, yb, H), (x0, yb, 0.0))
        for y in (ya, yb):                                   # the ramp's triangular sides
            m.tri(cl, (x0, y, 0.0), (xf, y, 0.0), (xf, y, H))
    # The mesa's front face where no ramp meets it, its sides and back.
    edges = sorted({-yh, yh, *steep_y, *gentle_y})
    for ya, yb in zip(edges[:-1], edges[1:]):
        if not (steep_y[0] <= ya and yb <= steep_y[1]) and not (gentle_y[0] <= ya and yb <= gentle_y[1]):
            m.quad(cl, (xf, ya, 0.0), (xf, yb, 0.0), (xf, yb, H), (xf, ya, H))
    for y in (-yh, yh):
        m.quad(cl, (xf, y, 0.0), (xb, y, 0.0), (xb, y, H), (xf, y, H))
    m.quad(cl, (xb, -yh, 0.0), (xb, yh, 0.0), (xb, yh, H), (xb, -yh, H))
    holes = [(xf, xb, -yh, yh), (xf - run_s, xf, *steep_y), (xf - run_g, xf, *gentle_y)]
    m.floor_around(fl, holes)
    truth = {"steep_deg": steep_deg, "gentle_deg": gentle_deg, "height": H, "mesa": [xf, xb, -yh, yh],
             "steep": [xf - run_s, xf, *steep_y], "gentle": [xf - run_g, xf, *gentle_y]}
    return Terrain(m.build("ramps", truth), (-2.5, 0.0, 0.0), (2.5, 0.0, 0.0), (0.5, 0.0), (8.4, 7.4))


def ground_slope_deg(terrain: Terrain, xy: np.ndarray) -> np.ndarray:
    """True slope [deg] of the walkable surface under points of the ramps scene (90 on a cliff line)."""
    t = terrain.scene.truth
    x, y = np.asarray(xy, dtype=np.float64).T
    out = np.zeros(len(x))
    for key, ang in (("steep", t["steep_deg"]), ("gentle", t["gentle_deg"])):
        x0, x1, y0, y1 = t[key]
        out[(x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)] = ang
    return out


def rough(amplitude: float = 0.08, wavelength: float = 0.6, size: float = 2.0) -> Terrain:
    """``scenes.rough_patch``: a square of egg-crate relief centred between start (-2.5, 0) and goal (2.5, 0).

    Traversable (its slope stays under the walk limit) but costly; the detour around it is
    about 20 % longer than the straight line.
    """
    sc = scenes.rough_patch(amplitude, wavelength=wavelength, size=size, center=(0.0, 0.0))
    return Terrain(sc, (-2.5, 0.0, 0.0), (2.5, 0.0, 0.0), (0.0, 0.0), (6.4, 5.2))


def in_rough_patch(terrain: Terrain, xy: np.ndarray) -> np.ndarray:
    """Whether points lie on the rough patch (truth: its centre and size)."""
    t = terrain.scene.truth
    half = 0.5 * t["size"]
    p = np.asarray(xy, dtype=np.float64) - np.asarray(t["center"])
    return (np.abs(p[:, 0]) <= half) & (np.abs(p[:, 1]) <= half)


def tunnel(clearance: float = 1.1, wall_half_length: float = 2.5, gap_half_width: float = 1.0,
           roof_half_length: float = 0.7, bar_spacing: float = 0.15) -> Terrain:
    """A thick wall across the way (x in [-0.25, 0.25], |y| <= `wall_half_length`) with a gap
    under a low slatted roof: walk cannot pass under the roof, crawl can.

    The roof is bars 4 cm wide (along x, over x in [-`roof_half_length`, `roof_half_length`])
    with their undersides at `clearance`, every `bar_spacing` m over the gap
    (|y| <= `gap_half_width` + 0.1); a camera above sees the floor between them and the bars as
    overhead. Start (-1.8, 0) and goal (1.8, 0) lie on either side; the long way, in walk,
    goes round a wall end (none within the grid when `wall_half_length` >= 4.2). The grid's
    cells are 0.2 m: each then holds a floor strip wider than a bar's shadow, so the floor
    under the roof is known. Parts: ``floor``, ``wall``, ``roof``.
    """
    m = _Mesh()
    fl, wl, rf = m.part("floor", "ground", 0.0), m.part("wall", "wall", 90.0), m.part("roof", "overhang", None)
    m.floor_around(fl, [])
    t, H = 0.25, 2.0       # 0.5 m thick: some 0.2 m cell lies wholly on its top (a thin wall seen from
    for y0, y1 in ((-wall_half_length, -gap_half_width), (gap_half_width, wall_half_length)):
        _box(m, wl, (-t, y0, 0.0), (t, y1, H))   # above reads as an overhang where cells also hold floor)
    yb = gap_half_width + 0.1
    for y in np.arange(-yb, yb + 1e-9, bar_spacing):
        _box(m, rf, (-roof_half_length, y - 0.02, clearance), (roof_half_length, y + 0.02, clearance + 0.05))
    truth = {"clearance": clearance, "roof": [-roof_half_length, roof_half_length, -yb, yb],
             "wall": [-t, t, wall_half_length], "gap_half_width": gap_half_width}
    return Terrain(m.build("tunnel", truth), (-1.8, 0.0, 0.0), (1.8, 0.0, 0.0), (0.0, 0.0), (5.2, 8.4), 0.2)


def under_roof(terrain: Terrain, xy: np.ndarray) -> np.ndarray:
    """Whether points lie under the tunnel's roof (truth)."""
    x0, x1, y0, y1 = terrain.scene.truth["roof"]
    p = np.asarray(xy, dtype=np.float64)
    return (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)


def full_wall() -> Terrain:
    """``scenes.wall``: a 0.3 m thick, 2 m high wall across the whole floor at x = 0, no gap."""
    sc = scenes.wall(x=0.0, width=2 * FLOOR_HALF_M, height=2.0, thickness=0.3, floor_size=2 * FLOOR_HALF_M)
    return Terrain(sc, (-1.8, 0.0, 0.0), (1.8, 0.0, 0.0), (0.0, 0.0), (5.2, 4.4))


def _box(m: _Mesh, part: int, lo, hi) -> None:
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    c = np.array([[x, y, z] for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)], dtype=np.float64)
    m.add(part, c, [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                    [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])


# --------------------------------------------------------------------------- scans

def drone_scan(terrain: Terrain, height_m: float = 20.0, px_per_m: float = 36.0, seed: int = 0):
    """A depth camera `height_m` above the grid centre looking straight down, seeing the whole grid.

    Returns ``(scan, pose, sensor_to_base)``: the base sits on the floor at the grid centre.
    Looking down (``scenes.look_at``), the image's width runs along world y and its height
    along world x; the field of view covers the grid with a 5 % margin.
    """
    sx, sy = terrain.size
    hfov = 2 * math.degrees(math.atan(0.55 * sy / height_m))
    vfov = 2 * math.degrees(math.atan(0.55 * sx / height_m))
    cam = scenes.DepthCamera(width=int(px_per_m * 1.1 * sy), height=int(px_per_m * 1.1 * sx), hfov_deg=hfov,
                             vfov_deg=vfov, noise_m=0.003, max_range_m=3 * height_m)
    pose = scenes.pose_matrix((terrain.center[0], terrain.center[1], 0.0))
    mount = scenes.look_at((0.0, 0.0, height_m), (0.0, 0.0, 0.0))
    scan = terrain.scene.scan(cam, base_pose=pose, sensor_to_base=mount, seed=seed, with_seen_area=False)
    return scan, pose, mount
