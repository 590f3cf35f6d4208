"""The one ray caster both sensors use: Embree (through embreex, as trimesh uses it) over a scene's world mesh."""

from __future__ import annotations

import numpy as np


class Caster:
    """First hits of rays against a triangle mesh; the BVH is built once per scene."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        self._scene = rtcore_scene.EmbreeScene()
        TriangleMesh(scene=self._scene, vertices=np.ascontiguousarray(vertices, dtype=np.float32),
                     indices=np.ascontiguousarray(faces, dtype=np.int32))

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance along each unit direction (inf on a miss) and the face hit (-1 on a miss)."""
        result = self._scene.run(np.ascontiguousarray(origins, dtype=np.float32),
                                 np.ascontiguousarray(directions, dtype=np.float32), output=1)
        face = result["primID"].astype(np.int64)
        distance = result["tfar"]
        distance[face < 0] = np.inf
        return distance, face

    def occluded(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Whether anything lies along each ray (shadow rays)."""
        # Embree's any-hit query answers 0 where something blocks the ray, -1 where nothing does.
        hit = self._scene.run(np.ascontiguousarray(origins, dtype=np.float32),
                              np.ascontiguousarray(directions, dtype=np.float32), query="OCCLUDED")
        return hit >= 0


def rotate(v: np.ndarray, R: np.ndarray) -> np.ndarray:
    """v @ R.T for N x 3 rows, in v's dtype (numpy's matmul with a 3 x 3 is several times slower)."""
    R = np.asarray(R, dtype=v.dtype)
    return v[:, :1] * R[:, 0] + v[:, 1:2] * R[:, 1] + v[:, 2:3] * R[:, 2]


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit normals (F x 3) of the faces; their sign is arbitrary, shading makes them face the viewer."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return (n / np.maximum(length, 1e-12)).astype(np.float32)
