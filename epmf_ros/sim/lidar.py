"""A spinning LiDAR: per-beam elevations, an azimuth step, range limits, range noise, dropout, and an intensity
from the material's reflectivity and the angle of incidence. Every return carries the label of the face it hit.

A sweep rolls: the head turns once per `sweep_period`, clockwise seen from above (as a Velodyne's), from
`start_azimuth_deg` (180: behind the car, where a Velodyne's packets begin), so each column fires at its own
time and, on a moving car, from its own pose (`scan` with `column_poses`); each return's time, seconds after
the sweep's start (the cloud's stamp, the Velodyne convention), comes with it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.sim.materials import ASPHALT, HATCH, PARKING, albedo
from epmf_ros.sim.raycast import Caster, rotate
from epmf_ros.sim.scene import Scene


@dataclass(frozen=True)
class BeamModel:
    name: str
    elevations_deg: tuple[float, ...]  # top beam first; ring index = position here
    azimuth_steps: int = 2048
    max_range: float = 80.0
    min_range: float = 2.0  # the ego car's own roof is never returned
    range_noise: float = 0.02  # metres, 1 sigma
    dropout: float = 0.01  # base probability that a return is lost
    sweep_period: float = 0.1  # seconds a turn takes (10 Hz)
    start_azimuth_deg: float = 180.0  # where a sweep begins, degrees from the x axis (forward), left positive
    clockwise: bool = True  # the head's spin seen from above

    @property
    def beams(self) -> int:
        return len(self.elevations_deg)


# HDL-64E: an upper block of 32 lasers at ~1/3 degree spacing and a lower block of 32 at ~1/2 degree.
HDL64E = BeamModel("hdl64e", tuple(np.linspace(2.0, -8.33, 32)) + tuple(np.linspace(-8.87, -24.9, 32)))
# HDL-32E: 32 lasers 1.33 degrees apart; 1084 steps a turn is the density of nuScenes' LIDAR_TOP.
HDL32E = BeamModel("hdl32e", tuple(np.linspace(10.67, -30.67, 32)), azimuth_steps=1084, max_range=70.0)
BEAM_MODELS = {m.name: m for m in (HDL64E, HDL32E)}
# Materials whose painted lines return more light. Sign faces are left out on purpose: a plate then differs
# from its pole in the camera (colour) and in shape, not in a one-point intensity cue.
PAINTED = (ASPHALT, PARKING, HATCH)


def beam_model(name: str, azimuth_steps: int | None = None, max_range: float | None = None,
               range_noise: float | None = None, dropout: float | None = None) -> BeamModel:
    """A named beam model with optional overrides; bad values raise InputError."""
    if name not in BEAM_MODELS:
        raise InputError(f"unknown LiDAR model {name!r} (known: {', '.join(BEAM_MODELS)})")
    model = BEAM_MODELS[name]
    changes = {k: v for k, v in dict(azimuth_steps=azimuth_steps, max_range=max_range, range_noise=range_noise,
                                      dropout=dropout).items() if v is not None}
    model = replace(model, **changes)
    if model.azimuth_steps < 16:
        raise InputError(f"LiDAR azimuth steps must be at least 16, got {model.azimuth_steps}")
    if model.max_range <= model.min_range:
        raise InputError(f"LiDAR max range must exceed {model.min_range} m, got {model.max_range}")
    if model.range_noise < 0 or not 0 <= model.dropout < 1:
        raise InputError("LiDAR range noise must be >= 0 and dropout in [0, 1)")
    return model


@dataclass(frozen=True)
class LidarScan:
    points: np.ndarray  # N x 4 float32: x, y, z, intensity in [0, 1], LiDAR frame
    ring: np.ndarray  # N uint16, 0 = top beam
    labels: np.ndarray  # N uint32: raw label | instance << 16
    time: np.ndarray | None = None  # N float32, s after the sweep's start; None: an instantaneous sweep


def beam_directions(model: BeamModel) -> tuple[np.ndarray, np.ndarray]:
    """Unit directions (beams x azimuth_steps rows, ring-major, azimuth sweeping clockwise from behind) and
    the ring of each."""
    el = np.radians(np.asarray(model.elevations_deg))[:, None]
    az = np.pi - 2 * np.pi * (np.arange(model.azimuth_steps) + 0.5) / model.azimuth_steps
    az = az[None, :]
    dirs = np.stack(np.broadcast_arrays(np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)), axis=-1)
    ring = np.repeat(np.arange(model.beams, dtype=np.uint16), model.azimuth_steps)
    return dirs.reshape(-1, 3).astype(np.float32), ring


def column_times(model: BeamModel) -> np.ndarray:
    """Seconds after the sweep's start at which each azimuth column of beam_directions fires (float64)."""
    az = np.pi - 2 * np.pi * (np.arange(model.azimuth_steps) + 0.5) / model.azimuth_steps
    turned = np.radians(model.start_azimuth_deg) - az
    if not model.clockwise:
        turned = -turned
    return model.sweep_period * np.mod(turned, 2 * np.pi) / (2 * np.pi)


def _rays(local: np.ndarray, model: BeamModel, pose: np.ndarray, column_poses: np.ndarray | None
          ) -> tuple[np.ndarray, np.ndarray]:
    """Each ray's origin and direction in the world: from one pose, or from its column's own pose."""
    if column_poses is None:
        world_dirs = rotate(local, pose[:3, :3])
        return np.broadcast_to(pose[:3, 3].astype(np.float32), world_dirs.shape), world_dirs
    beams, steps = model.beams, model.azimuth_steps
    grid = local.reshape(beams, steps, 3)  # ring-major: column = ray % steps
    R = column_poses[:, :3, :3].astype(np.float32)
    world_dirs = np.einsum("bsj,sij->bsi", grid, R).reshape(-1, 3)
    origins = np.broadcast_to(column_poses[None, :, :3, 3].astype(np.float32), (beams, steps, 3))
    origins = origins.reshape(-1, 3)
    return origins, world_dirs


def scan(caster: Caster, scene: Scene, normals: np.ndarray, pose: np.ndarray, model: BeamModel,
         rng: np.random.Generator, directions: tuple[np.ndarray, np.ndarray] | None = None,
         column_poses: np.ndarray | None = None) -> LidarScan:
    """One sweep from `pose` (4 x 4, LiDAR frame to world), or rolling: each azimuth column fired from its
    own pose (`column_poses`, azimuth_steps x 4 x 4 at column_times), each return's time kept."""
    local, ring = directions if directions is not None else beam_directions(model)
    origins, world_dirs = _rays(local, model, pose, column_poses)
    distance, face = caster.cast(origins, world_dirs)
    hit = (distance >= model.min_range) & (distance <= model.max_range)
    idx = np.flatnonzero(hit)
    d, f = distance[idx], face[idx]
    material = scene.face_material[f]
    hit_dirs = np.take(world_dirs, idx, axis=0)
    cos = np.abs(np.einsum("ij,ij->i", np.take(normals, f, axis=0), hit_dirs))
    reflect = scene.materials.reflectivity[material]
    painted = np.flatnonzero(np.isin(scene.materials.kind[material], PAINTED))
    _, paint, _ = albedo(origins[idx[painted]] + hit_dirs[painted] * d[painted, None], normals[f[painted]],
                      material[painted], scene.materials, scene.marks)
    reflect[painted[paint]] += 0.45
    # Lambertian return with a floor (no surface is a perfect diffuser), speckle, and a weak range falloff.
    intensity = 1.5 * reflect * (0.3 + 0.7 * cos) * (1 - 0.25 * d / model.max_range)
    intensity = np.clip(intensity * rng.normal(1.0, 0.12, len(idx)) + rng.normal(0, 0.01, len(idx)), 0, 1)
    # Weak, far returns are lost more often: the reason clouds thin out with distance beyond beam spread.
    p_drop = model.dropout + 0.5 * (d / model.max_range) ** 3 * (1 - np.clip(intensity * 2, 0, 1))
    keep = rng.random(len(idx)) >= p_drop
    d = d + rng.normal(0, model.range_noise, len(idx)) if model.range_noise > 0 else d
    idx, d, f, intensity = idx[keep], d[keep], f[keep], intensity[keep]
    points = np.empty((len(idx), 4), dtype=np.float32)
    points[:, :3] = np.take(local, idx, axis=0).astype(np.float64) * d[:, None]
    points[:, 3] = intensity
    time = None
    if column_poses is not None:
        time = column_times(model).astype(np.float32)[idx % model.azimuth_steps]
    return LidarScan(points=points, ring=ring[idx], labels=scene.face_label[f], time=time)
