"""Procedural street scenes: a straight street segment in a world frame (x along the street, y to the left,
z up, ground at z = 0), with every SemanticKITTI class a car meets, labelled with raw label ids.

A cross-section is drawn per side: road lanes with painted lines, an optional parking strip flush with the
road, a sidewalk with a curb (sometimes flush), then a green strip of terrain and low vegetation with trees,
fences and buildings behind. Then poles, signs, parked and moving vehicles, two-wheelers and people.

`Placement` sets how often the rare classes appear (1 = the default streets, the draws of which it leaves
unchanged). Things are placed uniformly along the street (0 to about 100 m ahead of the ego) and the light
is drawn apart from them, so a knob adds its class at every distance and in every light.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from epmf_ros.labels import RAW_ID
from epmf_ros.sim import materials as M
from epmf_ros.sim.mesh import MeshBuilder

LIGHTINGS = ("day", "dusk", "night")
LIGHTING_WEIGHTS = (0.6, 0.25, 0.15)
TILE = 6.0  # metres: the longest edge of a ground triangle


@dataclass(frozen=True)
class Placement:
    """Rates of the rare classes, as multiples of the default streets' (multipliers) or as chances.

    riders: bicyclists and motorcyclists in the lanes (8 % of the traffic by default) and cyclists along
    the kerb; motor_share / kerb_motor_share: the share of those on motorcycles (0.5 and 0);
    two_wheelers: parked motorcycles and bicycles (no rider); pedestrians: people on the sidewalks;
    group_chance / group_size_max: the chance a pedestrian walks with others and the largest group;
    signs: sign plates on their posts; poles: street lamps (the spacing divided by it); fences: fence lines
    in the green strips and between buildings (chances multiplied, at most 1).
    """

    riders: float = 1.0
    motor_share: float = 0.5
    kerb_motor_share: float = 0.0
    two_wheelers: float = 1.0
    pedestrians: float = 1.0
    group_chance: float = 0.3
    group_size_max: int = 3
    signs: float = 1.0
    poles: float = 1.0
    fences: float = 1.0

    def __post_init__(self) -> None:
        limits = {"riders": 10.0, "two_wheelers": 8.0, "pedestrians": 20.0, "signs": 20.0, "poles": 10.0,
                  "fences": 10.0}
        for name, top in limits.items():
            if not 0.0 <= getattr(self, name) <= top:
                raise ValueError(f"placement {name} must be in [0, {top:g}], got {getattr(self, name)}")
        if self.poles <= 0.0:
            raise ValueError("placement poles must be above 0 (it divides the street lamps' spacing)")
        if not (0.0 <= self.motor_share <= 1.0 and 0.0 <= self.kerb_motor_share <= 1.0):
            raise ValueError("placement motor_share and kerb_motor_share must be in [0, 1]")
        if not 0.0 <= self.group_chance <= 1.0 or not 2 <= self.group_size_max <= 12:
            raise ValueError("placement group_chance must be in [0, 1] and group_size_max in [2, 12]")

    @classmethod
    def rare(cls, factor: float) -> Placement:
        """Every rare class `factor` times as often; above 1, pedestrians in groups of up to 5 more often and
        half the kerb's riders on motorcycles (motorcyclists are the rarest class)."""
        if factor == 1.0:
            return cls()
        more = factor > 1
        return cls(riders=factor, two_wheelers=factor, pedestrians=factor, signs=factor, poles=factor,
                   fences=factor, group_chance=min(1.0, 0.3 * factor), group_size_max=5 if more else 3,
                   kerb_motor_share=0.5 if more else 0.0)


def _chance(base: float, factor: float) -> float:
    return min(1.0, base * factor)


@dataclass(frozen=True)
class Lighting:
    name: str  # day | dusk | night
    sun: np.ndarray  # unit vector towards the sun (world frame)
    sun_color: np.ndarray  # irradiance of direct light, RGB
    ambient: np.ndarray  # sky light, RGB
    sky_top: np.ndarray
    sky_horizon: np.ndarray
    noise: float  # read noise, in 8-bit counts
    exposure: float


@dataclass(frozen=True)
class Scene:
    vertices: np.ndarray  # V x 3 float64, world frame
    faces: np.ndarray  # F x 3 int32
    face_material: np.ndarray  # F int32
    face_label: np.ndarray  # F uint32: raw label | instance << 16
    materials: M.Materials
    marks: np.ndarray  # K x 4: painted road lines (y, half width, dash period, duty)
    lamps: np.ndarray  # L x 3: street-lamp heads (night lights)
    lighting: Lighting
    ego_y: float  # lateral position of the ego lane centre
    length: float  # the street runs from x = -50 to x = length
    velocities: np.ndarray  # V x 3 m/s: traffic moves, the rest is still

    def vertices_at(self, seconds: float) -> np.ndarray:
        return self.vertices + self.velocities * seconds if seconds else self.vertices


def _jitter(rng: np.random.Generator, color, amount: float = 0.08, hue: float = 0.015) -> np.ndarray:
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


class _Street:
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
        return _jitter(self.rng, palette[self.rng.integers(len(palette))], amount)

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
        rng = self.rng
        field, border, shape = SIGNS[rng.integers(len(SIGNS))]
        h = rng.uniform(2.0, 2.8)
        pole = self.mats.add(M.METAL, _jitter(rng, (0.55, 0.56, 0.58)), reflectivity=self.reflect(0.3))
        self.mesh.prism([x, y, z], rng.uniform(0.035, 0.06), h + 0.1, pole, self.label("pole"), sides=6)
        radius = rng.uniform(0.3, 0.45)
        centre = (x - 0.06, y, z + h + radius * 0.6)
        plate = self.mats.add(M.SIGN, _jitter(rng, field, 0.05), _jitter(rng, border, 0.05),
                              params=(*centre, radius, shape), reflectivity=self.reflect(0.3))
        label = self.label("traffic-sign")
        if shape == 0:  # round: an octagonal disc facing the traffic (-x)
            self.mesh.prism([centre[0], centre[1], centre[2]], radius, 0.03, plate, label, sides=12, axis="y",
                            yaw=np.pi / 2)
        else:
            self.mesh.box([centre[0], centre[1], centre[2] - radius], [0.03, 2 * radius, 2 * radius], plate, label)

    def building(self, x0: float, x1: float, y: float, side: int, z: float) -> None:
        rng = self.rng
        wall = _jitter(rng, WALLS[rng.integers(len(WALLS))])
        floor = rng.uniform(2.8, 3.5)
        spacing = rng.uniform(1.8, 3.5)
        params = (spacing * rng.uniform(0.35, 0.6), floor * rng.uniform(0.35, 0.55), spacing, floor,
                  z + rng.uniform(0.0, 1.5))
        mat = self.mats.add(M.FACADE, wall, _jitter(rng, (0.14, 0.18, 0.25), 0.2), params=params,
                            reflectivity=self.reflect(0.3), noise=0.04)
        depth = rng.uniform(8, 16)
        height = floor * rng.integers(1, 7) + rng.uniform(0.3, 1.5)
        self.mesh.box([(x0 + x1) / 2, y + side * depth / 2, z], [x1 - x0, depth, height], mat, self.label("building"))

    def fence(self, x0: float, x1: float, y: float, z: float) -> None:
        rng = self.rng
        if rng.random() < 0.5:
            a, b = (0.36, 0.40, 0.38), (0.14, 0.17, 0.15)
        else:
            a, b = (0.52, 0.37, 0.22), (0.22, 0.16, 0.10)
        mat = self.mats.add(M.SLATS, _jitter(rng, a), _jitter(rng, b),
                            params=(rng.uniform(0.1, 0.3), rng.uniform(0.4, 0.8), rng.uniform(0.5, 1.2)),
                            reflectivity=self.reflect(0.25))
        self.mesh.box([(x0 + x1) / 2, y, z], [x1 - x0, rng.uniform(0.04, 0.1), rng.uniform(0.9, 2.0)], mat,
                      self.label("fence"))

    def car(self, x: float, y: float, yaw: float, z: float = 0.0) -> None:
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
        self.mesh.box([x + c * off, y + s * off, z + 0.28 + body], [cab, width * 0.86, rng.uniform(0.45, 0.6)],
                      glass, label, yaw)
        for fx in (-0.32, 0.32):
            for fy in (-0.5, 0.5):
                lx, ly = fx * length, fy * (width - 0.1)
                self.mesh.prism([x + c * lx - s * ly, y + s * lx + c * ly, z + 0.32], 0.32, 0.22, rubber, label,
                                sides=8, axis="y", yaw=yaw)

    def big_vehicle(self, x: float, y: float, yaw: float, kind: str) -> None:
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
            cargo = self.mats.add(M.FLAT, _jitter(rng, [(0.85, 0.85, 0.85), (0.6, 0.6, 0.62), (0.2, 0.3, 0.6)][
                rng.integers(3)]), reflectivity=self.reflect(0.4))
            fx = length / 2 - cab_len / 2
            self.mesh.box([x + c * fx, y + s * fx, 0.5], [cab_len, width, rng.uniform(1.9, 2.4)], cab, label, yaw)
            self.mesh.box([x + c * (fx + cab_len * 0.5 - 0.05), y + s * (fx + cab_len * 0.5 - 0.05), 1.4],
                          [0.1, width * 0.85, 0.9], glass, label, yaw)
            bx = fx - cab_len / 2 - 0.3 - box_len / 2
            self.mesh.box([x + c * bx, y + s * bx, 0.9], [box_len, width + 0.05, rng.uniform(2.4, 3.0)], cargo,
                          label, yaw)
        else:  # other-vehicle: a bus, or a caravan / trailer
            bus = rng.random() < 0.6
            length = rng.uniform(10, 12.5) if bus else rng.uniform(4.5, 7)
            height = rng.uniform(2.8, 3.2) if bus else rng.uniform(2.2, 2.7)
            color = [(0.9, 0.75, 0.1), (0.85, 0.85, 0.85), (0.75, 0.12, 0.1), (0.2, 0.45, 0.3)][rng.integers(4)]
            paint = self.mats.add(M.FLAT, _jitter(rng, color, 0.05), reflectivity=self.reflect(0.4))
            self.mesh.box([x, y, 0.35], [length, width, height], paint, label, yaw)
            if bus:
                self.mesh.box([x, y, 0.35 + height * 0.45], [length * 0.96, width + 0.04, height * 0.35], glass,
                              label, yaw)
        for fx in (-0.35, 0.3):
            for fy in (-0.5, 0.5):
                lx, ly = fx * length, fy * (width - 0.15)
                self.mesh.prism([x + c * lx - s * ly, y + s * lx + c * ly, 0.5], 0.5, 0.3, rubber, label, sides=8,
                                axis="y", yaw=yaw)

    def two_wheeler(self, x: float, y: float, yaw: float, motor: bool, rider: bool) -> None:
        kind = "motorcycle" if motor else "bicycle"
        label = self.label(kind, thing=True)
        c, s = np.cos(yaw), np.sin(yaw)
        frame = self.mats.add(M.FLAT, self.pick(PAINTS), reflectivity=self.reflect(0.3))
        rubber = self.mats.add(M.FLAT, (0.05, 0.05, 0.05), reflectivity=self.reflect(0.1))
        radius, tyre = (0.32, 0.12) if motor else (0.34, 0.05)
        base = 0.55 if motor else 0.5
        for fx in (-base, base):
            self.mesh.prism([x + c * fx, y + s * fx, radius], radius, tyre, rubber, label, sides=10, axis="y", yaw=yaw)
        if motor:
            self.mesh.box([x, y, 0.35], [1.2, 0.35, 0.5], frame, label, yaw)
            self.mesh.box([x + c * 0.45, y + s * 0.45, 0.85], [0.1, 0.7, 0.06], frame, label, yaw)
        else:
            self.mesh.box([x, y, radius + 0.15], [1.0, 0.05, 0.06], frame, label, yaw)
            self.mesh.box([x - c * 0.2, y - s * 0.2, radius], [0.05, 0.05, 0.55], frame, label, yaw)
            self.mesh.box([x + c * 0.42, y + s * 0.42, radius], [0.05, 0.05, 0.65], frame, label, yaw)
            self.mesh.box([x + c * 0.42, y + s * 0.42, radius + 0.62], [0.05, 0.55, 0.04], frame, label, yaw)
        if rider:
            self.person(x - c * 0.1, y - s * 0.1, yaw, "motorcyclist" if motor else "bicyclist", z=0.45, seated=True)

    def person(self, x: float, y: float, yaw: float, kind: str = "person", z: float = 0.0,
               seated: bool = False) -> None:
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
                self.mesh.box([x - s * ly + c * 0.15, y + c * ly + s * 0.15, z - 0.15], [0.14, 0.14, hip - z + 0.2],
                              pants, label, yaw)
            else:
                self.mesh.box([x - s * ly, y + c * ly, z], [0.16, 0.15, leg], pants, label, yaw)
            ay = side * (width / 2 + 0.05)
            self.mesh.box([x - s * ay, y + c * ay, hip + torso * 0.3], [0.1, 0.09, torso * 0.75], shirt, label, yaw)
        self.mesh.box([x, y, hip], [0.24, width, torso], shirt, label, yaw)
        head = height * 0.13
        self.mesh.box([x, y, hip + torso + 0.03], [head * 1.1, head * 0.9, head * 1.15], skin, label, yaw)


def _lighting(rng: np.random.Generator) -> Lighting:
    name = LIGHTINGS[rng.choice(3, p=LIGHTING_WEIGHTS)]
    azimuth = rng.uniform(0, 2 * np.pi)
    if name == "day":
        elevation = rng.uniform(np.radians(25), np.radians(65))
        sun_color, ambient = np.full(3, rng.uniform(0.65, 0.85)), np.array([0.36, 0.38, 0.42]) * rng.uniform(0.9, 1.2)
        sky_top, sky_horizon = np.array([0.35, 0.55, 0.85]), np.array([0.75, 0.82, 0.9])
        noise, exposure = rng.uniform(1.0, 3.0), rng.uniform(1.0, 1.3)
    elif name == "dusk":
        elevation = rng.uniform(np.radians(2), np.radians(10))
        sun_color = np.array([1.0, 0.68, 0.42]) * rng.uniform(0.45, 0.7)
        ambient = np.array([0.16, 0.15, 0.2]) * rng.uniform(0.8, 1.2)
        sky_top, sky_horizon = np.array([0.2, 0.22, 0.4]), np.array([0.9, 0.55, 0.35])
        noise, exposure = rng.uniform(3.0, 6.0), rng.uniform(0.8, 1.1)
    else:
        elevation = np.radians(-20)
        sun_color, ambient = np.zeros(3), np.array([0.03, 0.03, 0.045]) * rng.uniform(0.7, 1.4)
        sky_top, sky_horizon = np.array([0.01, 0.01, 0.03]), np.array([0.06, 0.05, 0.06])
        noise, exposure = rng.uniform(6.0, 12.0), rng.uniform(1.0, 1.5)
    sun = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
    return Lighting(name, sun, sun_color, ambient, sky_top, sky_horizon, float(noise), float(exposure))


def generate_scene(rng: np.random.Generator, travel: float = 0.0, ego_speed: float = 0.0,
                   placement: Placement = Placement()) -> Scene:
    """A street for an ego vehicle driving from x = 0 to x = `travel` along +x at `ego_speed`; traffic in
    its lane keeps that speed, other lanes have their own; rare classes as often as `placement` says."""
    st = _Street(rng, length=travel + 100.0)
    mats = st.mats
    lanes = int(rng.choice([2, 2, 2, 3, 4]))
    lane_w = rng.uniform(3.0, 3.7)
    half = lanes * lane_w / 2
    ego_lane = 0 if lanes < 4 else int(rng.integers(0, 2))
    ego_y = -half + lane_w * (ego_lane + 0.5)

    road = mats.add(M.ASPHALT, _jitter(rng, (0.29, 0.29, 0.3), 0.15), (0.86, 0.86, 0.84),
                    reflectivity=st.reflect(0.1), noise=0.1)
    marks = []
    for k in range(1, lanes):
        yk = -half + k * lane_w
        centre = k == lanes // 2 and lanes % 2 == 0
        marks.append((yk, 0.07, 1.0, 1.0) if centre and rng.random() < 0.6 else (yk, 0.07, 9.0, 0.33))
    if rng.random() < 0.75:
        marks += [(-half + 0.3, 0.08, 1.0, 1.0), (half - 0.3, 0.08, 1.0, 1.0)]
    median = lanes == 4 and rng.random() < 0.6
    road_label = st.label("road")
    if median:
        mw = rng.uniform(1.2, 2.5)
        marks = [m for m in marks if abs(m[0]) > 0.5]
        st.strip(-half, -mw / 2, 0.0, road, road_label)
        st.strip(mw / 2, half, 0.0, road, road_label)
        island = mats.add(M.HATCH, _jitter(rng, (0.5, 0.47, 0.38)), _jitter(rng, (0.85, 0.78, 0.35), 0.05),
                          params=(rng.uniform(0.8, 1.4), 0.35), reflectivity=st.reflect(0.2))
        h = rng.uniform(0.0, 0.15)
        st.strip(-mw / 2, mw / 2, h, island, st.label("other-ground"))
        st.curb(-mw / 2, 0, h, island, st.label("other-ground"))
        st.curb(mw / 2, 0, h, island, st.label("other-ground"))
    else:
        st.strip(-half, half, 0.0, road, road_label)

    pole_mat = mats.add(M.METAL, _jitter(rng, [(0.55, 0.56, 0.58), (0.16, 0.2, 0.18)][rng.integers(2)]),
                        reflectivity=st.reflect(0.3))
    bark = mats.add(M.BARK, _jitter(rng, (0.32, 0.22, 0.14)), reflectivity=st.reflect(0.3))
    foliage = [mats.add(M.FOLIAGE, _jitter(rng, (0.19, 0.37, 0.13), 0.15), _jitter(rng, (0.36, 0.55, 0.2), 0.1),
                        reflectivity=st.reflect(0.35), noise=0.08) for _ in range(2)]
    terrain = mats.add(M.TERRAIN, _jitter(rng, (0.56, 0.53, 0.3), 0.1), _jitter(rng, (0.5, 0.4, 0.28), 0.1),
                       reflectivity=st.reflect(0.33), noise=0.06)
    for side in (-1, 1):
        _side(st, side, half, road, road_label, terrain, foliage, bark, pole_mat, placement)
    _traffic(st, lanes, lane_w, half, ego_lane, ego_speed, placement)

    vertices, faces, face_material, face_label, velocities = st.mesh.build()
    return Scene(vertices, faces, face_material, face_label, mats.arrays(), np.array(marks, dtype=np.float64),
                 np.array(st.lamps, dtype=np.float64).reshape(-1, 3), _lighting(rng), float(ego_y), st.x1,
                 velocities)


def _segments(rng: np.random.Generator, x0: float, x1: float, lo: float, hi: float):
    """Consecutive [a, b) pieces covering [x0, x1) with lengths in [lo, hi)."""
    a = x0
    while a < x1:
        b = min(x1, a + rng.uniform(lo, hi))
        yield a, b
        a = b


def _side(st: _Street, side: int, half: float, road: int, road_label: int, terrain: int, foliage: list[int],
          bark: int, pole_mat: int, place: Placement) -> None:
    rng, mats = st.rng, st.mats
    # Parked: car, motorcycle, truck, other-vehicle, then a gap; the motorcycles' share grows by `extra`.
    extra = 0.04 * (place.two_wheelers - 1.0)
    edge = half
    y = lambda d: side * d  # noqa: E731 -- distance from the street centre to this side's y
    parked: list[tuple[float, float]] = []
    rural = rng.random() < 0.2  # a grass shoulder instead of parking and sidewalk
    if not rural and rng.random() < 0.6:
        width = rng.uniform(2.0, 2.6)
        lot = mats.add(M.PARKING, _jitter(rng, (0.56, 0.36, 0.30), 0.08), (0.86, 0.86, 0.84),
                       params=(rng.uniform(0.15, 0.25), rng.uniform(5.5, 6.5), rng.uniform(0, 6), y(edge), 0.06),
                       reflectivity=st.reflect(0.12), noise=0.08)
        parking_label = st.label("parking")
        for a, b in _segments(rng, st.x0, st.x1, 12, 45):
            if rng.random() < 0.8:
                st.strip(y(edge), y(edge + width), 0.0, lot, parking_label, a, b)
                parked.append((a, b))
            else:
                st.strip(y(edge), y(edge + width), 0.0, road, road_label, a, b)
        for a, b in parked:
            x = a + rng.uniform(0.5, 3.0)
            while x < b - 3:
                r = rng.random()
                yc = y(edge + width / 2)
                yaw = (0.0 if side < 0 else np.pi) + rng.normal(0, 0.03)
                if r < 0.5:
                    st.car(x + 2.3, yc, yaw)
                elif r < 0.54 + extra:
                    st.two_wheeler(x + 1, yc, yaw + rng.normal(0, 0.3), motor=True, rider=False)
                elif r < 0.555 + extra:
                    st.big_vehicle(x + 3.5, yc, yaw, "truck")
                elif r < 0.57 + extra:
                    st.big_vehicle(x + 3.5, yc, yaw, "other-vehicle")
                x += rng.uniform(5.2, 9.0) if r < 0.9 else rng.uniform(8, 20)
        edge += width
    curb = 0.0 if rural or rng.random() < 0.3 else rng.uniform(0.08, 0.17)
    sw = rng.uniform(1.8, 4.5)
    walk = mats.add(M.PAVERS, _jitter(rng, [(0.66, 0.64, 0.6), (0.7, 0.63, 0.52), (0.6, 0.62, 0.64)][rng.integers(3)],
                                      0.08), None, params=(rng.uniform(0.3, 0.6), 0.06),
                    reflectivity=st.reflect(0.15), noise=0.06)
    mats.color_b[walk] = tuple(np.array(mats.color_a[walk]) * 0.65)
    walk_label = st.label("sidewalk")
    if rural:
        st.terrain(y(edge), y(edge + sw), 0.0, terrain, cell=2.5)
    else:
        st.strip(y(edge), y(edge + sw), curb, walk, walk_label)
    if curb > 0:
        st.curb(y(edge), 0.0, curb, walk, walk_label)
    # street furniture near the curb
    x = st.x0 + rng.uniform(0, 15)
    while x < st.x1:
        st.lamp(x, y(edge + 0.4), curb, side, pole_mat)
        x += rng.uniform(18 / place.poles, 35 / place.poles)
    for _ in range(rng.poisson(2.5 * place.signs)):
        st.sign(rng.uniform(st.x0, st.x1), y(edge + rng.uniform(0.3, 0.8)), curb)
    for _ in range(rng.poisson((0.3 if rural else 2.0) * place.pedestrians)):
        x = rng.uniform(-15, st.x1)
        for k in range(1 + (rng.random() < place.group_chance) * rng.integers(1, place.group_size_max)):
            st.person(x + k * 0.7, y(edge + rng.uniform(0.6, sw - 0.4)), rng.uniform(0, 2 * np.pi))
    for _ in range(rng.poisson(0.8 * place.two_wheelers)):
        st.two_wheeler(rng.uniform(-15, st.x1), y(edge + sw - 0.5), rng.uniform(-0.3, 0.3) + np.pi / 2 * (
            rng.random() < 0.5), motor=False, rider=False)
    inner = edge + sw
    urban = not rural and rng.random() < 0.25
    trees = rng.random() < (0.5 if urban else 0.85)
    if trees:
        x = st.x0 + rng.uniform(0, 8)
        spacing = rng.uniform(6, 12)
        while x < st.x1:
            st.tree(x, y(edge + sw - rng.uniform(0.5, 1.0)), curb, foliage[0], bark)
            x += spacing * rng.uniform(0.8, 1.2)
    if urban:
        facade = inner + rng.uniform(0, 0.8)
        st.strip(y(inner), y(facade), curb, walk, walk_label)
        green = 0.0
    else:
        green = rng.uniform(3, 18)
        facade = inner + green
        st.terrain(y(inner), y(facade), curb, terrain, cell=2.5)
        # other-ground: gravel paths and driveways crossing the green strip
        for _ in range(rng.poisson(0.8)):
            gravel = mats.add(M.HATCH, _jitter(rng, (0.62, 0.56, 0.45)), _jitter(rng, (0.52, 0.47, 0.38)),
                              params=(rng.uniform(0.6, 1.2), rng.uniform(0.0, 0.3)), reflectivity=st.reflect(0.2),
                              noise=0.15)
            a = rng.uniform(st.x0, st.x1)
            st.strip(y(inner), y(facade), curb + 0.13, gravel, st.label("other-ground"), a, a + rng.uniform(3, 8))
        for _ in range(rng.poisson(green * 2.5)):
            st.bush(rng.uniform(st.x0, st.x1), y(inner + rng.uniform(0.5, green)), curb, foliage[1],
                    low=rng.random() < 0.5)
        if rng.random() < 0.35:  # a hedge along the back of the sidewalk, with gaps
            for a, b in _segments(rng, st.x0, st.x1, 6, 25):
                if rng.random() < 0.7:
                    st.hedge(a, b, y(inner + 0.6), curb, foliage[1])
        if rng.random() < _chance(0.5, place.fences):
            fy = inner + rng.uniform(0.3, green * 0.5)
            for a, b in _segments(rng, st.x0, st.x1, 8, 30):
                if rng.random() < _chance(0.5, place.fences):
                    st.fence(a, b, y(fy), curb)
                elif rng.random() < 0.6:
                    st.hedge(a, b, y(fy), curb, foliage[1])
        for _ in range(rng.poisson(green * 0.8)):
            st.tree(rng.uniform(st.x0, st.x1), y(inner + rng.uniform(1, green)), curb, foliage[0], bark)
    # buildings, with gaps showing what is behind
    for a, b in _segments(rng, st.x0, st.x1, 8, 28):
        if rng.random() < (0.85 if urban else 0.6):
            st.building(a, b - (rng.uniform(0.5, 6) if rng.random() < 0.3 else 0.0), y(facade), side, curb)
        elif rng.random() < _chance(0.4, place.fences):
            st.fence(a, b, y(facade), curb)
        else:  # a yard with trees
            for _ in range(rng.integers(1, 4)):
                st.tree(rng.uniform(a, b), y(facade + rng.uniform(1, 8)), curb, foliage[0], bark)
    st.terrain(y(facade), y(facade + 50), curb, terrain, cell=8.0)


def _traffic(st: _Street, lanes: int, lane_w: float, half: float, ego_lane: int, ego_speed: float,
             place: Placement) -> None:
    """Vehicles in the lanes; one speed per lane (no one runs into anyone), oncoming lanes towards -x."""
    rng = st.rng
    extra = 0.08 * (place.riders - 1.0)  # the two-wheelers' share (8 %) grows at the cars' expense
    for lane in range(lanes):
        yc = -half + lane_w * (lane + 0.5)
        oncoming = lane >= lanes / 2
        speed = ego_speed if lane == ego_lane else (0.0 if rng.random() < 0.25 else rng.uniform(3, 14))
        st.mesh.velocity = (-speed if oncoming else speed, 0.0, 0.0)
        x = rng.uniform(-45, -10)
        while x < st.x1 - 5:
            gap = rng.uniform(15, 80)
            if lane == ego_lane and -10 < x < 10:
                x += gap
                continue
            yaw = (np.pi if oncoming else 0.0) + rng.normal(0, 0.02)
            r = rng.random()
            if r < 0.85 - extra:
                st.car(x, yc + rng.normal(0, 0.2), yaw)
            elif r < 0.89 - extra:
                st.big_vehicle(x, yc, yaw, "truck")
            elif r < 0.92 - extra:
                st.big_vehicle(x, yc, yaw, "other-vehicle")
            else:
                motor = rng.random() < place.motor_share
                st.two_wheeler(x, yc + (0 if motor else (-1 if not oncoming else 1) * lane_w * 0.35), yaw,
                               motor=motor, rider=True)
            x += gap + 5
    for side in (-1, 1):  # cyclists along the kerb, slower than the traffic
        for _ in range(rng.poisson(0.6 * place.riders)):
            speed = rng.uniform(3, 7)
            st.mesh.velocity = (speed * -side, 0.0, 0.0)
            motor = place.kerb_motor_share > 0 and rng.random() < place.kerb_motor_share  # no draw by default
            st.two_wheeler(rng.uniform(-30, st.x1 - 10), side * (half - 0.45), np.pi * (side > 0), motor=motor,
                           rider=True)
    st.mesh.velocity = (0.0, 0.0, 0.0)
