"""The builders of a street's things, in the world frame of sim/scene.py (x along the street, y to the
left, z up): flat strips, curbs, terrain, trees, bushes, hedges, lamps, signs, buildings, fences,
vehicles, two-wheelers and people, each a few boxes or height fields of the mesh with its materials and
labels. sim/scene.py decides where they go; this module only how each looks.
"""

from __future__ import annotations

import numpy as np

from epmf_ros.core.labels import RAW_ID
from epmf_ros.sim import materials as M
from epmf_ros.sim.mesh import MeshBuilder

TILE = 6.0  # metres: the longest edge of a ground triangle


def jitter(rng: np.random.Generator, color, amount: float = 0.08, hue: float = 0.015) -> np.ndarray:
    """A colour varied in brightness by `amount` and per channel by `hue` (class looks stay consistent)."""
    c = np.asarray(color, dtype=np.float64)
    return np.clip(c * rng.uniform(1 - amount, 1 + amount) + rng.normal(0, hue, 3), 0, 1)


WALLS = [(0.78, 0.70, 0.55), (0.86, 0.85, 0.82), (0.60, 0.30, 0.22), (0.55, 0.55, 0.56), (0.85, 0.76, 0.48),
         (0.62, 0.70, 0.80), (0.38, 0.35, 0.32), (0.72, 0.58, 0.48)]
PAINTS = [(0.86, 0.86, 0.86), (0.06, 0.06, 0.07), (0.62, 0.63, 0.65), (0.38, 0.39, 0.41), (0.66, 0.08, 0.07),
          (0.12, 0.20, 0.50), (0.12, 0.28, 0.18), (0.70, 0.64, 0.52), (0.80, 0.45, 0.08)]
CLOTHES = [(0.1, 0.1, 0.12), (0.2, 0.25, 0.45), (0.7, 0.1, 0.1), (0.85, 0.85, 0.8), (0.3, 0.45, 0.25),
           (0.55, 0.45, 0.3), (0.9, 0.6, 0.1), (0.35, 0.35, 0.38), (0.5, 0.2, 0.5)]
SKIN = [(0.85, 0.67, 0.55), (0.62, 0.45, 0.33), (0.4, 0.28, 0.2), (0.92, 0.78, 0.68)]
SIGNS = [((0.80, 0.08, 0.08), (0.95, 0.95, 0.95), 0), ((0.08, 0.25, 0.70), (0.95, 0.95, 0.95), 0),
         ((0.95, 0.95, 0.95), (0.80, 0.08, 0.08), 0), ((0.95, 0.78, 0.10), (0.10, 0.10, 0.10), 1),
         ((0.08, 0.25, 0.70), (0.95, 0.95, 0.95), 1), ((0.10, 0.50, 0.20), (0.95, 0.95, 0.95), 1)]


class Street:
    """The generator's state: the mesh, the materials and the instance counter."""

    def __init__(self, rng: np.random.Generator, length: float):
        self.rng = rng
        self.mesh = MeshBuilder()
        self.mats = M.MaterialTable()
        self.instance = 0
        self.x0, self.x1 = -50.0, length
        self.lamps: list[tuple[float, float, float]] = []

    def label(self, name: str, thing: bool = False) -> int:
        if not thing:
            return RAW_ID[name]
        self.instance += 1
        return RAW_ID[name] | (self.instance << 16)

    def pick(self, palette: list, amount: float = 0.08) -> np.ndarray:
        return jitter(self.rng, palette[self.rng.integers(len(palette))], amount)

    def reflect(self, base: float) -> float:
        return float(base * self.rng.uniform(0.8, 1.2))

    # ---- stuff ------------------------------------------------------------------------------------------
    def strip(self, y0: float, y1: float, z: float, material: int, label: int, x0=None, x1=None) -> None:
        """A flat strip, in tiles: long thin triangles would make every ray's BVH traversal test them."""
        x0 = self.x0 if x0 is None else x0
        x1 = self.x1 if x1 is None else x1
        n = max(1, int(np.ceil((x1 - x0) / TILE)))
        self.mesh.heightfield(x0, x1, min(y0, y1), max(y0, y1), n, 1, np.full((2, n + 1), z), material, label)

    def curb(self, y: float, z0: float, z1: float, material: int, label: int, x0=None, x1=None) -> None:
        x0 = self.x0 if x0 is None else x0
        x1 = self.x1 if x1 is None else x1
        for a in np.arange(x0, x1, TILE):
            b = min(x1, a + TILE)
            self.mesh.quad([[a, y, z0], [b, y, z0], [b, y, z1], [a, y, z1]], material, label)

    def terrain(self, y0: float, y1: float, z: float, material: int, cell: float = 3.0) -> None:
        """Grass and soil with small bumps, cells of `cell` metres."""
        rng = self.rng
        nx = max(1, int((self.x1 - self.x0) / cell))
        ny = max(1, int(abs(y1 - y0) / cell))
        heights = z + rng.uniform(0, 0.12, (ny + 1, nx + 1))
        heights[0 if y0 < y1 else -1] = z  # meet the sidewalk edge
        lo, hi = (y0, y1) if y0 < y1 else (y1, y0)
        if y0 > y1:
            heights = heights[::-1]
        self.mesh.heightfield(self.x0, self.x1, lo, hi, nx, ny, heights, material, self.label("terrain"))

    # ---- things -----------------------------------------------------------------------------------------
    def tree(self, x: float, y: float, z: float, foliage: int, bark: int) -> None:
        rng = self.rng
        h = rng.uniform(1.0, 2.6)
        r = rng.uniform(0.08, 0.22)
        self.mesh.prism([x, y, z], r, h + 0.6, bark, self.label("trunk"), sides=6)
        cr = rng.uniform(1.5, 3.5)
        self.mesh.blob([x, y, z + h + cr * 0.6], [cr, cr * rng.uniform(0.8, 1.2), cr * rng.uniform(0.7, 1.1)],
                       foliage, self.label("vegetation"), rng, 0.25)

    def bush(self, x: float, y: float, z: float, foliage: int, low: bool) -> None:
        rng = self.rng
        rx, ry = rng.uniform(0.6, 2.2), rng.uniform(0.5, 1.6)
        rz = rng.uniform(0.15, 0.4) if low else rng.uniform(0.5, 1.2)
        self.mesh.blob([x, y, z - rz * 0.35], [rx, ry, rz], foliage, self.label("vegetation"), rng, 0.2,
                       subdivisions=0 if low else 1)

    def hedge(self, x0: float, x1: float, y: float, z: float, foliage: int) -> None:
        rng = self.rng
        self.mesh.box([(x0 + x1) / 2, y, z], [x1 - x0, rng.uniform(0.6, 1.2), rng.uniform(0.7, 1.8)], foliage,
                      self.label("vegetation"))

    def lamp(self, x: float, y: float, z: float, side: int, material: int) -> None:
        rng = self.rng
        h = rng.uniform(5.5, 8.5)
        label = self.label("pole")
        self.mesh.prism([x, y, z], rng.uniform(0.07, 0.12), h, material, label, sides=6)
        reach = rng.uniform(0.8, 2.0)
        self.mesh.box([x, y - side * reach / 2, z + h - 0.1], [0.3, reach, 0.15], material, label)
        self.lamps.append((x, y - side * reach, z + h - 0.2))

    def sign(self, x: float, y: float, z: float) -> None:
        """A pole with a sign plate (one of SIGNS) at (x, y), standing on height z."""
        rng = self.rng
        field, border, shape = SIGNS[rng.integers(len(SIGNS))]
        h = rng.uniform(2.0, 2.8)
        pole = self.mats.add(M.METAL, jitter(rng, (0.55, 0.56, 0.58)), reflectivity=self.reflect(0.3))
        self.mesh.prism([x, y, z], rng.uniform(0.035, 0.06), h + 0.1, pole, self.label("pole"), sides=6)
        radius = rng.uniform(0.3, 0.45)
        centre = (x - 0.06, y, z + h + radius * 0.6)
        plate = self.mats.add(M.SIGN, jitter(rng, field, 0.05), jitter(rng, border, 0.05),
                              params=(*centre, radius, shape), reflectivity=self.reflect(0.3))
        label = self.label("traffic-sign")
        if shape == 0:  # round: an octagonal disc facing the traffic (-x)
            self.mesh.prism([centre[0], centre[1], centre[2]], radius, 0.03, plate, label, sides=12, axis="y",
                            yaw=np.pi / 2)
        else:
            self.mesh.box([centre[0], centre[1], centre[2] - radius], [0.03, 2 * radius, 2 * radius],
                          plate, label)

    def building(self, x0: float, x1: float, y: float, side: int, z: float) -> None:
        """A building along [x0, x1) whose facade is at y, reaching away from the street on `side`."""
        rng = self.rng
        wall = jitter(rng, WALLS[rng.integers(len(WALLS))])
        floor = rng.uniform(2.8, 3.5)
        spacing = rng.uniform(1.8, 3.5)
        params = (spacing * rng.uniform(0.35, 0.6), floor * rng.uniform(0.35, 0.55), spacing, floor,
                  z + rng.uniform(0.0, 1.5))
        mat = self.mats.add(M.FACADE, wall, jitter(rng, (0.14, 0.18, 0.25), 0.2), params=params,
                            reflectivity=self.reflect(0.3), noise=0.04)
        depth = rng.uniform(8, 16)
        height = floor * rng.integers(1, 7) + rng.uniform(0.3, 1.5)
        self.mesh.box([(x0 + x1) / 2, y + side * depth / 2, z], [x1 - x0, depth, height], mat,
                      self.label("building"))

    def fence(self, x0: float, x1: float, y: float, z: float) -> None:
        """A fence of posts and slats along [x0, x1) at y."""
        rng = self.rng
        if rng.random() < 0.5:
            a, b = (0.36, 0.40, 0.38), (0.14, 0.17, 0.15)
        else:
            a, b = (0.52, 0.37, 0.22), (0.22, 0.16, 0.10)
        mat = self.mats.add(M.SLATS, jitter(rng, a), jitter(rng, b),
                            params=(rng.uniform(0.1, 0.3), rng.uniform(0.4, 0.8), rng.uniform(0.5, 1.2)),
                            reflectivity=self.reflect(0.25))
        self.mesh.box([(x0 + x1) / 2, y, z], [x1 - x0, rng.uniform(0.04, 0.1), rng.uniform(0.9, 2.0)], mat,
                      self.label("fence"))

    def car(self, x: float, y: float, yaw: float, z: float = 0.0) -> None:
        """A car centred at (x, y), heading `yaw` (radians), one instance label."""
        rng = self.rng
        label = self.label("car", thing=True)
        length, width = rng.uniform(3.8, 4.9), rng.uniform(1.68, 1.95)
        paint = self.mats.add(M.FLAT, self.pick(PAINTS, 0.05),
                              reflectivity=self.reflect(0.35), noise=0.02)
        glass = self.mats.add(M.GLASS, (0.07, 0.09, 0.12), reflectivity=self.reflect(0.08))
        rubber = self.mats.add(M.FLAT, (0.05, 0.05, 0.05), reflectivity=self.reflect(0.1))
        body = rng.uniform(0.65, 0.85)
        c, s = np.cos(yaw), np.sin(yaw)
        self.mesh.box([x, y, z + 0.28], [length, width, body], paint, label, yaw)
        cab = length * rng.uniform(0.45, 0.6)
        off = -length * rng.uniform(0.0, 0.1)
        self.mesh.box([x + c * off, y + s * off, z + 0.28 + body],
                      [cab, width * 0.86, rng.uniform(0.45, 0.6)], glass, label, yaw)
        for fx in (-0.32, 0.32):
            for fy in (-0.5, 0.5):
                lx, ly = fx * length, fy * (width - 0.1)
                self.mesh.prism([x + c * lx - s * ly, y + s * lx + c * ly, z + 0.32], 0.32, 0.22, rubber,
                                label, sides=8, axis="y", yaw=yaw)

    def big_vehicle(self, x: float, y: float, yaw: float, kind: str) -> None:
        """A truck or other-vehicle (`kind`, the label) centred at (x, y), heading `yaw`."""
        rng = self.rng
        label = self.label(kind, thing=True)
        c, s = np.cos(yaw), np.sin(yaw)
        rubber = self.mats.add(M.FLAT, (0.05, 0.05, 0.05), reflectivity=self.reflect(0.1))
        glass = self.mats.add(M.GLASS, (0.07, 0.09, 0.12), reflectivity=self.reflect(0.08))
        width = rng.uniform(2.3, 2.55)
        if kind == "truck":
            cab_len, box_len = rng.uniform(1.8, 2.4), rng.uniform(4.5, 8.0)
            length = cab_len + box_len + 0.3
            cab = self.mats.add(M.FLAT, self.pick(PAINTS), reflectivity=self.reflect(0.35))
            cargo = self.mats.add(M.FLAT, jitter(rng, [(0.85, 0.85, 0.85), (0.6, 0.6, 0.62), (0.2, 0.3, 0.6)][
                rng.integers(3)]), reflectivity=self.reflect(0.4))
            fx = length / 2 - cab_len / 2
            self.mesh.box([x + c * fx, y + s * fx, 0.5], [cab_len, width, rng.uniform(1.9, 2.4)], cab,
                          label, yaw)
            self.mesh.box([x + c * (fx + cab_len * 0.5 - 0.05), y + s * (fx + cab_len * 0.5 - 0.05), 1.4],
                          [0.1, width * 0.85, 0.9], glass, label, yaw)
            bx = fx - cab_len / 2 - 0.3 - box_len / 2
            self.mesh.box([x + c * bx, y + s * bx, 0.9], [box_len, width + 0.05, rng.uniform(2.4, 3.0)],
                          cargo, label, yaw)
        else:  # other-vehicle: a bus, or a caravan / trailer
            bus = rng.random() < 0.6
            length = rng.uniform(10, 12.5) if bus else rng.uniform(4.5, 7)
            height = rng.uniform(2.8, 3.2) if bus else rng.uniform(2.2, 2.7)
            color = [(0.9, 0.75, 0.1), (0.85, 0.85, 0.85), (0.75, 0.12, 0.1), (0.2, 0.45, 0.3)][
                rng.integers(4)]
            paint = self.mats.add(M.FLAT, jitter(rng, color, 0.05), reflectivity=self.reflect(0.4))
            self.mesh.box([x, y, 0.35], [length, width, height], paint, label, yaw)
            if bus:
                self.mesh.box([x, y, 0.35 + height * 0.45], [length * 0.96, width + 0.04, height * 0.35],
                              glass, label, yaw)
        for fx in (-0.35, 0.3):
            for fy in (-0.5, 0.5):
                lx, ly = fx * length, fy * (width - 0.15)
                self.mesh.prism([x + c * lx - s * ly, y + s * lx + c * ly, 0.5], 0.5, 0.3, rubber, label,
                                sides=8, axis="y", yaw=yaw)

    def two_wheeler(self, x: float, y: float, yaw: float, motor: bool, rider: bool) -> None:
        """A motorcycle or bicycle at (x, y) heading `yaw`; with `rider`, a seated person labelled
        motorcyclist or bicyclist.
        """
        kind = "motorcycle" if motor else "bicycle"
        label = self.label(kind, thing=True)
        c, s = np.cos(yaw), np.sin(yaw)
        frame = self.mats.add(M.FLAT, self.pick(PAINTS), reflectivity=self.reflect(0.3))
        rubber = self.mats.add(M.FLAT, (0.05, 0.05, 0.05), reflectivity=self.reflect(0.1))
        radius, tyre = (0.32, 0.12) if motor else (0.34, 0.05)
        base = 0.55 if motor else 0.5
        for fx in (-base, base):
            self.mesh.prism([x + c * fx, y + s * fx, radius], radius, tyre, rubber, label, sides=10, axis="y",
                            yaw=yaw)
        if motor:
            self.mesh.box([x, y, 0.35], [1.2, 0.35, 0.5], frame, label, yaw)
            self.mesh.box([x + c * 0.45, y + s * 0.45, 0.85], [0.1, 0.7, 0.06], frame, label, yaw)
        else:
            self.mesh.box([x, y, radius + 0.15], [1.0, 0.05, 0.06], frame, label, yaw)
            self.mesh.box([x - c * 0.2, y - s * 0.2, radius], [0.05, 0.05, 0.55], frame, label, yaw)
            self.mesh.box([x + c * 0.42, y + s * 0.42, radius], [0.05, 0.05, 0.65], frame, label, yaw)
            self.mesh.box([x + c * 0.42, y + s * 0.42, radius + 0.62], [0.05, 0.55, 0.04], frame, label, yaw)
        if rider:
            self.person(x - c * 0.1, y - s * 0.1, yaw, "motorcyclist" if motor else "bicyclist", z=0.45,
                        seated=True)

    def person(self, x: float, y: float, yaw: float, kind: str = "person", z: float = 0.0,
               seated: bool = False) -> None:
        """A person (or `kind`: a rider's label) standing at (x, y, z), facing `yaw`, or seated."""
        rng = self.rng
        label = self.label(kind, thing=True)
        height = rng.uniform(1.5, 1.95)
        shirt = self.mats.add(M.FLAT, self.pick(CLOTHES), reflectivity=self.reflect(0.25))
        pants = self.mats.add(M.FLAT, self.pick(CLOTHES), reflectivity=self.reflect(0.2))
        skin = self.mats.add(M.FLAT, self.pick(SKIN, 0.04), reflectivity=self.reflect(0.3))
        c, s = np.cos(yaw), np.sin(yaw)
        leg = height * 0.47
        torso = height * 0.33
        width = rng.uniform(0.36, 0.48)
        hip = z + (0.25 if seated else leg)
        for side in (-1, 1):
            ly = side * width * 0.25
            if seated:
                self.mesh.box([x - s * ly + c * 0.15, y + c * ly + s * 0.15, z - 0.15],
                              [0.14, 0.14, hip - z + 0.2], pants, label, yaw)
            else:
                self.mesh.box([x - s * ly, y + c * ly, z], [0.16, 0.15, leg], pants, label, yaw)
            ay = side * (width / 2 + 0.05)
            self.mesh.box([x - s * ay, y + c * ay, hip + torso * 0.3], [0.1, 0.09, torso * 0.75], shirt,
                          label, yaw)
        self.mesh.box([x, y, hip], [0.24, width, torso], shirt, label, yaw)
        head = height * 0.13
        self.mesh.box([x, y, hip + torso + 0.03], [head * 1.1, head * 0.9, head * 1.15], skin, label, yaw)
