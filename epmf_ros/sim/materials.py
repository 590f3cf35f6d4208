"""Materials: procedural textures evaluated at hit points, and LiDAR reflectivity.

Textures are functions of the world-frame hit point, so a surface looks the same from every pose and costs no
triangles. Each class has its own consistent look (parking: red-brown cobbles with white bay lines; sidewalk:
light pavers; terrain: yellow-brown grass; vegetation: dark mottled green), because on a car these pairs are
told apart mainly by appearance, while their LiDAR reflectivities overlap on purpose.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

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


_TEXELS = 1024  # noise textures are 1024 x 1024 and tile
_PER_CELL = 16  # texels per lattice cell of the smooth noise


def _textures() -> tuple[np.ndarray, np.ndarray]:
    """A white-noise and a smooth (smoothstep-interpolated lattice) noise texture, both in [0, 1), made once:
    one gather per sample is several times cheaper than hashing every hit point."""
    global _WHITE, _SMOOTH
    if _WHITE is None:
        rng = np.random.default_rng(0x7E47)
        _WHITE = rng.random((_TEXELS, _TEXELS), dtype=np.float32)
        cells = _TEXELS // _PER_CELL
        lattice = rng.random((cells, cells), dtype=np.float32)
        t = (np.arange(_TEXELS, dtype=np.float32) % _PER_CELL) / _PER_CELL
        t = t * t * (3 - 2 * t)
        i0 = np.arange(_TEXELS) // _PER_CELL
        i1 = (i0 + 1) % cells
        rows = lattice[i0] * (1 - t)[:, None] + lattice[i1] * t[:, None]
        _SMOOTH = (rows[:, i0] * (1 - t) + rows[:, i1] * t).astype(np.float32)
    return _WHITE, _SMOOTH


_WHITE: np.ndarray | None = None
_SMOOTH: np.ndarray | None = None


def _texel(x: np.ndarray, scale: int, seed: int) -> np.ndarray:
    return (np.floor(x * scale).astype(np.int64) + seed * 7919) & (_TEXELS - 1)


def cell_hash(x: np.ndarray, y: np.ndarray, seed: int = 0) -> np.ndarray:
    """A random value in [0, 1) per unit cell of the (x, y) plane (tiles repeat every 1024 cells)."""
    white, _ = _textures()
    return white[_texel(y, 1, seed + 1), _texel(x, 1, seed)]


def value_noise(x: np.ndarray, y: np.ndarray, seed: int = 0) -> np.ndarray:
    """Smooth noise in [0, 1) with features one unit apart (repeats every 64 units)."""
    _, smooth = _textures()
    return smooth[_texel(y, _PER_CELL, seed + 1), _texel(x, _PER_CELL, seed)]


def _frac(x: np.ndarray) -> np.ndarray:
    return x - np.floor(x)


def _road_marks(x: np.ndarray, y: np.ndarray, marks: np.ndarray) -> np.ndarray:
    """Whether each road point is painted: only the line nearest in y is tested (marks are rows of y, half
    width, dash period and duty)."""
    if not len(marks):
        return np.zeros(len(x), dtype=bool)
    marks = marks[np.argsort(marks[:, 0])].astype(np.float32)
    centres = marks[:, 0]
    right = np.clip(np.searchsorted(centres, y), 0, len(marks) - 1)
    left = np.clip(right - 1, 0, len(marks) - 1)
    nearest = np.where(np.abs(y - centres[left]) < np.abs(y - centres[right]), left, right)
    yc, hw, period, duty = marks[nearest].T
    return (np.abs(y - yc) < hw) & (_frac(x / period) < duty)


class _Hits(NamedTuple):
    """The hit points of one material kind, with their materials' colours, parameters and noise."""

    x: np.ndarray  # n, world frame, metres
    y: np.ndarray
    z: np.ndarray
    normals: np.ndarray  # n x 3
    a: np.ndarray  # n x 3: the material's first colour
    b: np.ndarray  # n x 3: its second colour
    p: np.ndarray  # n x k: its parameters (per kind: MaterialTable.add's callers)
    amp: np.ndarray  # n x 1: its noise amplitude
    grain: np.ndarray  # n x 1: fine noise in [-0.5, 0.5)
    marks: np.ndarray  # the road's painted lines (y, half width, dash period, duty)


class _Texture(NamedTuple):
    color: np.ndarray  # n x 3
    paint: np.ndarray | bool | None = None  # retro-reflective paint (None: none)
    glow: np.ndarray | None = None  # emitted light (None: none)


def albedo(points: np.ndarray, normals: np.ndarray, material: np.ndarray, mats: Materials,
           marks: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The surface seen at world-frame hit points, each material kind by its own texture.

    Args:
        points, normals: n x 3, world frame.
        material: n material indices into `mats`.
        marks: the road's painted lines as rows (y, half width, dash period, duty).

    Returns:
        Colour (n x 3, float32 in [0, 1]), the retro-reflective paint mask (lane and bay lines, sign faces)
        and emitted light (lit windows, in [0, 1]).
    """
    n = len(points)
    out = np.empty((n, 3), dtype=np.float32)
    paint = np.zeros(n, dtype=bool)
    glow = np.zeros(n, dtype=np.float32)
    kinds = mats.kind[material]
    for kind in np.flatnonzero(np.bincount(kinds, minlength=1)):
        sel = np.flatnonzero(kinds == kind)
        texture = _TEXTURES.get(kind, _plain)(_hits(points[sel], normals[sel], material[sel], mats, marks))
        out[sel] = texture.color
        if texture.paint is not None:
            paint[sel] = texture.paint
        if texture.glow is not None:
            glow[sel] = texture.glow
    np.clip(out, 0, 1, out=out)
    return out, paint, glow


def _hits(
    points: np.ndarray, normals: np.ndarray, m: np.ndarray, mats: Materials, marks: np.ndarray
) -> _Hits:
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    a, b = np.take(mats.color_a, m, axis=0), np.take(mats.color_b, m, axis=0)
    p, amp = np.take(mats.params, m, axis=0), np.take(mats.noise, m)[:, None]
    grain = (cell_hash(x * 23, y * 23 + z * 17, 3) - 0.5)[:, None]
    return _Hits(x, y, z, normals, a, b, p, amp, grain, marks)


def _asphalt(h: _Hits) -> _Texture:
    shade = (value_noise(h.x * 0.7, h.y * 0.7, 1) - 0.5)[:, None] * 0.5 + h.grain * 0.8
    col = h.a * (1 + h.amp * shade * 2)
    mark = _road_marks(h.x, h.y, h.marks)
    col[mark] = h.b[mark]
    return _Texture(col, paint=mark)


def _parking(h: _Hits) -> _Texture:
    """Cobbles with white bay lines (p: stone size, bay length, bay offset, line y, line half width)."""
    x, y, p = h.x, h.y, h.p
    size = p[:, 0]
    u, v = x / size, y / size + 0.5 * (np.floor(x / size) % 2)
    stone = cell_hash(u, v, 5)[:, None]
    joint = ((_frac(u) < 0.12) | (_frac(v) < 0.12))[:, None]
    col = h.a * (0.85 + 0.3 * stone) * np.where(joint, 0.7, 1.0)
    line = (_frac((x - p[:, 2]) / p[:, 1]) * p[:, 1] < 2 * p[:, 4]) | (np.abs(y - p[:, 3]) < p[:, 4])
    col[line] = h.b[line]
    return _Texture(col, paint=line)


def _pavers(h: _Hits) -> _Texture:
    size = h.p[:, 0]
    u, v = h.x / size, (h.y + h.z) / size
    tile = cell_hash(u, v, 7)[:, None]
    joint = ((_frac(u) < h.p[:, 1]) | (_frac(v) < h.p[:, 1]))[:, None]
    return _Texture(np.where(joint, h.b, h.a * (0.92 + 0.16 * tile)) * (1 + h.grain * h.amp))


def _terrain(h: _Hits) -> _Texture:
    mix = np.clip(value_noise(h.x * 0.35, h.y * 0.35, 11) * 1.6 - 0.3, 0, 1)[:, None]
    mid = (value_noise(h.x * 3, h.y * 3, 12) - 0.5)[:, None]
    return _Texture((h.a * (1 - mix) + h.b * mix) * (1 + 0.5 * mid + h.amp * h.grain * 3))


def _foliage(h: _Hits) -> _Texture:
    x, y, z = h.x, h.y, h.z
    leaf = value_noise(x * 9 + z * 5, y * 9 - z * 7, 13)[:, None]
    blot = value_noise(x * 1.5 + z, y * 1.5 - z, 14)[:, None]
    return _Texture((h.a * (1 - leaf * 0.6) + h.b * leaf * 0.6) * (0.7 + 0.6 * blot)
                    * (1 + h.amp * h.grain * 4))


def _facade(h: _Hits) -> _Texture:
    """Walls with windows, some lit after dark, and dark roofs (p: window width, window height, bay width,
    storey height, z where the storeys start)."""
    z, p, normals = h.z, h.p, h.normals
    along = np.where(np.abs(normals[:, 1]) > np.abs(normals[:, 0]), h.x, h.y)
    fu = _frac(along / p[:, 2])
    fz = _frac((z - p[:, 4]) / p[:, 3])
    window = ((fu < p[:, 0] / p[:, 2]) & (fz > 0.3) & (fz < 0.3 + p[:, 1] / p[:, 3]) & (z > p[:, 4])
              & (np.abs(normals[:, 2]) < 0.5))
    pane = cell_hash(along / p[:, 2], (z - p[:, 4]) / p[:, 3], 17)[:, None]
    col = h.a * (1 + h.amp * h.grain * 2 + 0.04 * (value_noise(along * 0.5, z * 0.5, 18) - 0.5)[:, None])
    col = np.where(window[:, None], h.b * (0.7 + 0.6 * pane), col)
    glow = np.zeros(len(z), dtype=np.float32)
    glow[window] = np.clip(pane[window, 0] - 0.55, 0, None) * 2.2  # lit rooms, after dark
    roof = np.abs(normals[:, 2]) > 0.5
    col[roof] = h.a[roof] * 0.55
    return _Texture(col, glow=glow)


def _bark(h: _Hits) -> _Texture:
    streak = value_noise((h.x + h.y) * 12, h.z * 1.2, 19)[:, None]
    return _Texture(h.a * (0.7 + 0.5 * streak))


def _sign(h: _Hits) -> _Texture:
    """A round (p[4] < 0.5) or square plate with a border and a bar (p: centre x, y, z, radius, shape)."""
    p = h.p
    centre = p[:, :3]
    nx_, ny_ = h.normals[:, 0], h.normals[:, 1]
    lateral = (h.x - centre[:, 0]) * -ny_ + (h.y - centre[:, 1]) * nx_
    dz = h.z - centre[:, 2]
    radius = p[:, 3]
    r = np.where(p[:, 4] < 0.5, np.hypot(lateral, dz), np.maximum(np.abs(lateral), np.abs(dz)))
    border = (r > 0.75 * radius) | ((np.abs(dz) < 0.12 * radius) & (np.abs(lateral) < 0.55 * radius))
    return _Texture(np.where(border[:, None], h.b, h.a), paint=True)


def _glass(h: _Hits) -> _Texture:
    return _Texture(h.a * (0.6 + 0.8 * np.clip(h.normals[:, 2:3], 0, 1)) + h.grain * 0.05)


def _hatch(h: _Hits) -> _Texture:
    stripe = _frac((h.x + h.y) / h.p[:, 0]) < h.p[:, 1]
    return _Texture(np.where(stripe[:, None], h.b, h.a * (1 + h.grain * h.amp * 3)), paint=stripe)


def _slats(h: _Hits) -> _Texture:
    along = np.where(np.abs(h.normals[:, 1]) > np.abs(h.normals[:, 0]), h.x, h.y)
    slat = (_frac(along / h.p[:, 0]) < h.p[:, 1]) | (_frac(h.z / h.p[:, 2]) < 0.08)
    return _Texture(np.where(slat[:, None], h.a, h.b) * (1 + h.grain * h.amp * 2))


def _plain(h: _Hits) -> _Texture:  # FLAT, METAL
    return _Texture(h.a * (1 + h.grain * h.amp * 2))


_TEXTURES = {ASPHALT: _asphalt, PARKING: _parking, PAVERS: _pavers, TERRAIN: _terrain, FOLIAGE: _foliage,
             FACADE: _facade, BARK: _bark, SIGN: _sign, GLASS: _glass, HATCH: _hatch, SLATS: _slats}
