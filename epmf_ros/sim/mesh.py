"""Triangle-mesh primitives and the accumulating builder the scene generator fills.

Every face carries a material index (what the camera and the LiDAR's reflectivity see) and a SemanticKITTI
raw label with the instance id in the upper 16 bits (what the ground truth says).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

_BOX_FACES = np.array([
    [0, 2, 1], [0, 3, 2],  # bottom
    [4, 5, 6], [4, 6, 7],  # top
    [0, 1, 5], [0, 5, 4],
    [1, 2, 6], [1, 6, 5],
    [2, 3, 7], [2, 7, 6],
    [3, 0, 4], [3, 4, 7],
], dtype=np.int32)


def _icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    t = (1.0 + 5 ** 0.5) / 2
    v = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
         [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]
    f = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
         [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11],
         [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    verts = [np.array(p, dtype=np.float64) / np.linalg.norm(p) for p in v]
    faces = f
    def mid(a: int, b: int, cache: dict[tuple[int, int], int]) -> int:
        key = (min(a, b), max(a, b))
        if key not in cache:
            p = verts[a] + verts[b]
            verts.append(p / np.linalg.norm(p))
            cache[key] = len(verts) - 1
        return cache[key]

    for _ in range(subdivisions):
        cache: dict[tuple[int, int], int] = {}
        new = []
        for a, b, c in faces:
            ab, bc, ca = mid(a, b, cache), mid(b, c, cache), mid(c, a, cache)
            new += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        faces = new
    return np.array(verts), np.array(faces, dtype=np.int32)


_SPHERES = {n: _icosphere(n) for n in (0, 1)}


@dataclass
class MeshBuilder:
    """Collects primitives; `build` returns flat arrays. Primitives added while `velocity` is set move with
    it."""

    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        self._vel: list[np.ndarray] = []
        self._verts: list[np.ndarray] = []
        self._faces: list[np.ndarray] = []
        self._mats: list[np.ndarray] = []
        self._labels: list[np.ndarray] = []
        self._count = 0

    def add(self, verts: np.ndarray, faces: np.ndarray, material: int, label: int) -> None:
        self._verts.append(np.asarray(verts, dtype=np.float64))
        self._vel.append(np.broadcast_to(np.asarray(self.velocity, dtype=np.float64), (len(verts), 3)))
        self._faces.append(np.asarray(faces, dtype=np.int32) + self._count)
        self._mats.append(np.full(len(faces), material, dtype=np.int32))
        self._labels.append(np.full(len(faces), label, dtype=np.uint32))
        self._count += len(verts)

    def box(self, center, size, material: int, label: int, yaw: float = 0.0) -> None:
        """An axis-aligned (then yawed about z) box; `center` is its bottom centre."""
        sx, sy, sz = size[0] / 2, size[1] / 2, size[2]
        corners = np.array([[-sx, -sy, 0], [sx, -sy, 0], [sx, sy, 0], [-sx, sy, 0],
                            [-sx, -sy, sz], [sx, -sy, sz], [sx, sy, sz], [-sx, sy, sz]])
        self.add(_place(corners, center, yaw), _BOX_FACES, material, label)

    def prism(self, center, radius: float, height: float, material: int, label: int, sides: int = 8,
              axis: str = "z", yaw: float = 0.0) -> None:
        """A closed n-gon cylinder; `center` is its bottom centre (axis z) or its middle (axis y, a wheel)."""
        verts, faces = _unit_prism(sides, axis)
        scale = (radius, radius, height) if axis == "z" else (radius, height, radius)
        self.add(_place(verts * scale, center, yaw), faces, material, label)

    def blob(self, center, radii, material: int, label: int, rng: np.random.Generator,
             roughness: float = 0.15, subdivisions: int = 1) -> None:
        """A lumpy ellipsoid: tree canopies, bushes, low ground cover (sunk into the ground)."""
        v, f = _SPHERES[subdivisions]
        scale = 1.0 + roughness * (rng.random(len(v)) - 0.5) * 2
        self.add(v * scale[:, None] * np.asarray(radii) + np.asarray(center), f, material, label)

    def quad(self, corners, material: int, label: int) -> None:
        """Four corners in order (either winding: the ray casters are two-sided)."""
        self.add(np.asarray(corners), np.array([[0, 1, 2], [0, 2, 3]]), material, label)

    def heightfield(self, x0: float, x1: float, y0: float, y1: float, nx: int, ny: int, heights: np.ndarray,
                    material: int, label: int) -> None:
        """A regular grid over [x0, x1] x [y0, y1]; `heights` is (ny + 1) x (nx + 1)."""
        xs, ys = np.linspace(x0, x1, nx + 1), np.linspace(y0, y1, ny + 1)
        gx, gy = np.meshgrid(xs, ys)
        verts = np.column_stack([gx.ravel(), gy.ravel(), np.asarray(heights).ravel()])
        r, c = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
        a = (r * (nx + 1) + c).ravel()
        faces = np.concatenate([np.stack([a, a + 1, a + nx + 2], 1),
                                np.stack([a, a + nx + 2, a + nx + 1], 1)])
        self.add(verts, faces, material, label)

    def build(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Vertices, faces, face materials, face labels and vertex velocities."""
        return (np.concatenate(self._verts), np.concatenate(self._faces), np.concatenate(self._mats),
                np.concatenate(self._labels), np.concatenate(self._vel))


@cache
def _unit_prism(sides: int, axis: str) -> tuple[np.ndarray, np.ndarray]:
    """Unit radius and height; along z from 0 to 1, or along y from -1/2 to 1/2."""
    a = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    c, s = np.cos(a), np.sin(a)
    if axis == "z":
        verts = np.vstack([np.column_stack([c, s, np.zeros(sides)]), np.column_stack([c, s, np.ones(sides)])])
    else:
        verts = np.vstack([np.column_stack([c, np.full(sides, -0.5), s]),
                           np.column_stack([c, np.full(sides, 0.5), s])])
    i = np.arange(sides)
    j = (i + 1) % sides
    side = np.concatenate([np.stack([i, j, j + sides], 1), np.stack([i, j + sides, i + sides], 1)])
    caps = np.concatenate([np.stack([np.zeros(sides - 2, int), i[2:], i[1:-1]], 1),
                           np.stack([np.full(sides - 2, sides), i[1:-1] + sides, i[2:] + sides], 1)])
    verts.setflags(write=False)
    return verts, np.concatenate([side, caps]).astype(np.int32)


def _place(verts: np.ndarray, center, yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    return verts @ R.T + np.asarray(center, dtype=np.float64)
