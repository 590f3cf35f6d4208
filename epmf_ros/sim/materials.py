"""Materials: procedural textures evaluated at hit points, and LiDAR reflectivity.

Textures are functions of the world-frame hit point, so a surface looks the same from every pose and costs no
triangles. Each class has its own consistent look (parking: red-brown cobbles with white bay lines; sidewalk:
light pavers; terrain: yellow-brown grass; vegetation: dark mottled green), because on a car these pairs are
told apart mainly by appearance, while their LiDAR reflectivities overlap on purpose.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

FLAT, ASPHALT, PARKING, PAVERS, TERRAIN, FOLIAGE, FACADE, BARK, METAL, SIGN, GLASS, HATCH, SLATS = range(13)


@dataclass
class MaterialTable:
    kind: list[int] = field(default_factory=list)
    color_a: list[tuple[float, float, float]] = field(default_factory=list)
    color_b: list[tuple[float, float, float]] = field(default_factory=list)
    params: list[tuple[float, ...]] = field(default_factory=list)
    reflectivity: list[float] = field(default_factory=list)
    noise: list[float] = field(default_factory=list)

    def add(self, kind: int, a, b=None, params=(), reflectivity: float = 0.2, noise: float = 0.06) -> int:
        self.kind.append(kind)
        self.color_a.append(tuple(float(x) for x in np.clip(a, 0, 1)))
        self.color_b.append(tuple(float(x) for x in np.clip(a if b is None else b, 0, 1)))
        self.params.append(tuple(float(p) for p in params) + (0.0,) * (6 - len(params)))
        self.reflectivity.append(float(reflectivity))
        self.noise.append(float(noise))
        return len(self.kind) - 1

    def arrays(self) -> Materials:
        return Materials(
            kind=np.array(self.kind, dtype=np.int32),
            color_a=np.array(self.color_a, dtype=np.float32),
            color_b=np.array(self.color_b, dtype=np.float32),
            params=np.array(self.params, dtype=np.float32),
            reflectivity=np.array(self.reflectivity, dtype=np.float32),
            noise=np.array(self.noise, dtype=np.float32),
        )


@dataclass(frozen=True)
class Materials:
    kind: np.ndarray
    color_a: np.ndarray
    color_b: np.ndarray
    params: np.ndarray
    reflectivity: np.ndarray
    noise: np.ndarray


def _lattice(x: np.ndarray) -> np.ndarray:
    """floor(x) as wrapping uint32 lattice coordinates (through int32, so negative cells stay deterministic)."""
    return np.floor(x).astype(np.int32).view(np.uint32)


def hash01(ix: np.ndarray, iy: np.ndarray, seed: int = 0) -> np.ndarray:
    """A deterministic hash of uint32 lattice coordinates, in [0, 1)."""
    with np.errstate(over="ignore"):
        h = (ix * np.uint32(73856093)) ^ (iy * np.uint32(19349663)) ^ np.uint32((seed * 83492791) & 0xFFFFFFFF)
        h ^= h >> np.uint32(13)
        h *= np.uint32(1274126177)
        h ^= h >> np.uint32(16)
    return (h >> np.uint32(8)).astype(np.float32) * np.float32(1 / (1 << 24))


def cell_hash(x: np.ndarray, y: np.ndarray, seed: int = 0) -> np.ndarray:
    """A random value in [0, 1) per unit cell of the (x, y) plane."""
    return hash01(_lattice(x), _lattice(y), seed)


def value_noise(x: np.ndarray, y: np.ndarray, seed: int = 0) -> np.ndarray:
    """Smooth lattice noise in [0, 1)."""
    fx, fy = np.floor(x), np.floor(y)
    tx, ty = (x - fx).astype(np.float32), (y - fy).astype(np.float32)
    tx, ty = tx * tx * (3 - 2 * tx), ty * ty * (3 - 2 * ty)
    ix, iy = fx.astype(np.int32).view(np.uint32), fy.astype(np.int32).view(np.uint32)
    one = np.uint32(1)
    with np.errstate(over="ignore"):
        a, b = hash01(ix, iy, seed), hash01(ix + one, iy, seed)
        c, d = hash01(ix, iy + one, seed), hash01(ix + one, iy + one, seed)
    return (a + (b - a) * tx) * (1 - ty) + (c + (d - c) * tx) * ty


def _frac(x: np.ndarray) -> np.ndarray:
    return x - np.floor(x)


def albedo(points: np.ndarray, normals: np.ndarray, material: np.ndarray, mats: Materials,
           marks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Colour (n x 3, float32 in [0, 1]) and retro-reflective paint mask (lane and bay lines, sign faces) at
    world-frame hit points. `marks` holds the road's painted lines as rows (y, half width, dash period, duty)."""
    n = len(points)
    out = np.empty((n, 3), dtype=np.float32)
    paint = np.zeros(n, dtype=bool)
    kinds = mats.kind[material]
    for kind in np.flatnonzero(np.bincount(kinds, minlength=1)):
        sel = np.flatnonzero(kinds == kind)
        m = material[sel]
        x, y, z = points[sel, 0], points[sel, 1], points[sel, 2]
        a, b, p, amp = mats.color_a[m], mats.color_b[m], mats.params[m], mats.noise[m][:, None]
        grain = (cell_hash(x * 23, y * 23 + z * 17, 3) - 0.5)[:, None]
        if kind == ASPHALT:
            shade = (value_noise(x * 0.7, y * 0.7, 1) - 0.5)[:, None] * 0.5 + grain * 0.8
            col = a * (1 + amp * shade * 2)
            mark = np.zeros(len(sel), dtype=bool)
            for yc, hw, period, duty in marks:
                mark |= (np.abs(y - yc) < hw) & (_frac(x / period) < duty)
            col[mark] = b[mark]
            paint[sel] = mark
        elif kind == PARKING:
            size = p[:, 0]
            u, v = x / size, y / size + 0.5 * (np.floor(x / size) % 2)
            stone = cell_hash(u, v, 5)[:, None]
            joint = ((_frac(u) < 0.12) | (_frac(v) < 0.12))[:, None]
            col = a * (0.85 + 0.3 * stone) * np.where(joint, 0.7, 1.0)
            line = (_frac((x - p[:, 2]) / p[:, 1]) * p[:, 1] < 2 * p[:, 4]) | (np.abs(y - p[:, 3]) < p[:, 4])
            col[line] = b[line]
            paint[sel] = line
        elif kind == PAVERS:
            size = p[:, 0]
            u, v = x / size, (y + z) / size
            tile = cell_hash(u, v, 7)[:, None]
            joint = ((_frac(u) < p[:, 1]) | (_frac(v) < p[:, 1]))[:, None]
            col = np.where(joint, b, a * (0.92 + 0.16 * tile)) * (1 + grain * amp)
        elif kind == TERRAIN:
            mix = np.clip(value_noise(x * 0.35, y * 0.35, 11) * 1.6 - 0.3, 0, 1)[:, None]
            mid = (value_noise(x * 3, y * 3, 12) - 0.5)[:, None]
            col = (a * (1 - mix) + b * mix) * (1 + 0.5 * mid + amp * grain * 3)
        elif kind == FOLIAGE:
            leaf = value_noise(x * 9 + z * 5, y * 9 - z * 7, 13)[:, None]
            blot = value_noise(x * 1.5 + z, y * 1.5 - z, 14)[:, None]
            col = (a * (1 - leaf * 0.6) + b * leaf * 0.6) * (0.7 + 0.6 * blot) * (1 + amp * grain * 4)
        elif kind == FACADE:
            along = np.where(np.abs(normals[sel, 1]) > np.abs(normals[sel, 0]), x, y)
            fu = _frac(along / p[:, 2])
            fz = _frac((z - p[:, 4]) / p[:, 3])
            window = ((fu < p[:, 0] / p[:, 2]) & (fz > 0.3) & (fz < 0.3 + p[:, 1] / p[:, 3]) & (z > p[:, 4])
                      & (np.abs(normals[sel, 2]) < 0.5))
            pane = cell_hash(along / p[:, 2], (z - p[:, 4]) / p[:, 3], 17)[:, None]
            col = a * (1 + amp * grain * 2 + 0.04 * (value_noise(along * 0.5, z * 0.5, 18) - 0.5)[:, None])
            col = np.where(window[:, None], b * (0.7 + 0.6 * pane), col)
            roof = np.abs(normals[sel, 2]) > 0.5
            col[roof] = a[roof] * 0.55
        elif kind == BARK:
            streak = value_noise((x + y) * 12, z * 1.2, 19)[:, None]
            col = a * (0.7 + 0.5 * streak)
        elif kind == SIGN:
            centre = p[:, :3]
            nx_, ny_ = normals[sel, 0], normals[sel, 1]
            lateral = (x - centre[:, 0]) * -ny_ + (y - centre[:, 1]) * nx_
            dz = z - centre[:, 2]
            radius = p[:, 3]
            r = np.where(p[:, 4] < 0.5, np.hypot(lateral, dz), np.maximum(np.abs(lateral), np.abs(dz)))
            border = (r > 0.75 * radius) | ((np.abs(dz) < 0.12 * radius) & (np.abs(lateral) < 0.55 * radius))
            col = np.where(border[:, None], b, a)
            paint[sel] = True
        elif kind == GLASS:
            col = a * (0.6 + 0.8 * np.clip(normals[sel, 2:3], 0, 1)) + grain * 0.05
        elif kind == HATCH:
            stripe = _frac((x + y) / p[:, 0]) < p[:, 1]
            col = np.where(stripe[:, None], b, a * (1 + grain * amp * 3))
            paint[sel] = stripe
        elif kind == SLATS:
            along = np.where(np.abs(normals[sel, 1]) > np.abs(normals[sel, 0]), x, y)
            slat = (_frac(along / p[:, 0]) < p[:, 1]) | (_frac(z / p[:, 2]) < 0.08)
            col = np.where(slat[:, None], a, b) * (1 + grain * amp * 2)
        else:  # FLAT, METAL
            col = a * (1 + grain * amp * 2)
        out[sel] = col
    np.clip(out, 0, 1, out=out)
    return out, paint
