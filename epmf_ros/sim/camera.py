"""A pinhole camera rendered by casting one ray per pixel through the rig's own projection (Eq. 1).

The ray of pixel (u, v) is the set of points that P . R . T_cam_lidar maps to (u, v), so a LiDAR return
projected with `geometry.project_points` lands on the pixel that shows the surface it hit. Shading: textured
albedo, sky light, sun with cast shadows (day, dusk), headlights and street lamps (night), then the sensor:
exposure, vignetting, a little optical blur, shot and read noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.geometry import flat_pixel, lidar_to_pixel_matrix, unflat_pixel
from epmf_ros.core.rig import Camera
from epmf_ros.sim.materials import albedo
from epmf_ros.sim.raycast import Caster, rotate
from epmf_ros.sim.scene import Scene


@dataclass(frozen=True)
class CameraModel:
    name: str
    width: int
    height: int
    centre: np.ndarray  # projection centre, LiDAR frame
    directions: np.ndarray  # (H*W) x 3 unit rays, LiDAR frame, row-major over pixels
    depth_scale: np.ndarray  # H*W: camera depth per metre along each pixel's ray
    depth_offset: float  # camera depth of the projection centre (0 unless P has a baseline term)
    vignette: np.ndarray  # H x W x 1 float32 gain


@dataclass(frozen=True)
class CameraRender:
    image: np.ndarray  # H x W x 3 uint8 RGB
    labels: np.ndarray  # H x W uint32 raw label | instance << 16 (0: sky)
    depth: np.ndarray  # H x W float32 camera depth (inf: sky)


def camera_model(camera: Camera) -> CameraModel:
    """The rig camera as the renderer needs it: a rectified pinhole and its rays; InputError otherwise."""
    if camera.intrinsics is None:
        raise InputError(f"camera {camera.name}: the simulator needs intrinsics in the rig")
    if camera.intrinsics.distortion_model not in ("", "none") and np.any(camera.intrinsics.D) \
            and not camera.rectified:
        raise InputError(f"camera {camera.name}: the simulator renders rectified pinhole images only")
    M = lidar_to_pixel_matrix(camera.T_cam_lidar, camera.intrinsics)
    A, b = M[:, :3], M[:, 3]
    A_inv = np.linalg.inv(A)
    w, h = camera.intrinsics.width, camera.intrinsics.height
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    pix = np.stack([u.ravel(), v.ravel(), np.ones(w * h)], axis=1)
    dirs = pix @ A_inv.T
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    r2 = ((u - w / 2) / (w / 2)) ** 2 + ((v - h / 2) / (w / 2)) ** 2
    vignette = (1 - 0.22 * r2)[..., None].astype(np.float32)
    centre = -A_inv @ b
    # Camera depth as project_points measures it: the third row of P . R . T applied to the point.
    return CameraModel(camera.name, w, h, centre, dirs.astype(np.float32),
                       (dirs @ M[2, :3]).astype(np.float32), float(centre @ M[2, :3] + M[2, 3]), vignette)


def render(caster: Caster, scene: Scene, normals: np.ndarray, pose: np.ndarray, model: CameraModel,
           rng: np.random.Generator, world_dirs: np.ndarray | None = None) -> CameraRender:
    """One image from `pose` (LiDAR frame to world); `world_dirs` are the model's rays already rotated by the
    pose (a scene keeps its heading, so the simulator rotates them once per scene)."""
    R, t = pose[:3, :3], pose[:3, 3]
    origin = (R @ model.centre + t).astype(np.float32)
    dirs = rotate(model.directions, R) if world_dirs is None else world_dirs
    distance, face = caster.cast(np.broadcast_to(origin, dirs.shape), dirs)
    hit = np.flatnonzero(face >= 0)
    n_pix = model.width * model.height
    f = face[hit]
    ray = np.take(dirs, hit, axis=0)  # take: several times faster than fancy indexing of rows
    points = origin + ray * distance[hit, None].astype(np.float32)
    n = np.take(normals, f, axis=0)
    n *= -np.sign(np.einsum("ij,ij->i", n, ray) + np.float32(1e-12))[:, None]
    col, _, glow = albedo(points, n, scene.face_material[f], scene.materials, scene.marks)
    light = scene.lighting
    # Sky light: a surface facing up sees the whole sky, a wall half of it.
    irradiance = ((light.ambient * 0.55).astype(np.float32)
                  + (light.ambient * 0.225).astype(np.float32) * (1 + n[:, 2:]))
    if light.sun_color.any():
        sun = light.sun.astype(np.float32)
        lit = np.clip(n[:, 0] * sun[0] + n[:, 1] * sun[1] + n[:, 2] * sun[2], 0, None)
        lit[_in_shadow(caster, points, n, sun, lit > 0, hit, face, model)] = 0
        irradiance += lit[:, None] * light.sun_color.astype(np.float32)
    if light.name == "night":
        irradiance += _night_lights(scene, points, n, origin, ray, R[:, 0].astype(np.float32))
    radiance = np.empty((n_pix, 3), dtype=np.float32)
    shaded = col * irradiance
    if light.name != "day":  # windows of lit rooms
        strength = np.float32(0.9 if light.name == "night" else 0.35)
        shaded += (glow * strength)[:, None] * np.array([1.0, 0.82, 0.55], dtype=np.float32)
    radiance[hit] = shaded
    sky = np.flatnonzero(face < 0)
    up = np.clip(dirs[sky, 2:3] * 4, 0, 1)
    radiance[sky] = light.sky_horizon * (1 - up) + light.sky_top * up
    sun_visible = light.name == "dusk" and not caster.occluded(origin[None],
                                                                light.sun[None].astype(np.float32))[0]
    if sun_visible:
        _glare(radiance, dirs, light.sun.astype(np.float32), light.sun_color.astype(np.float32))
    image = radiance.reshape(model.height, model.width, 3)
    image *= np.float32(light.exposure * 255)
    image = cv2.GaussianBlur(image, (3, 3), 0.6)
    image *= model.vignette
    sigma = np.sqrt(np.float32(light.noise ** 2) + np.float32(0.35) * np.clip(image, 0, None))
    image += _noise_field(rng, image.shape) * sigma
    labels = np.zeros(n_pix, dtype=np.uint32)
    labels[hit] = scene.face_label[f]
    depth = np.full(n_pix, np.inf, dtype=np.float32)
    depth[hit] = model.depth_offset + model.depth_scale[hit] * distance[hit]
    image += np.float32(0.5)
    return CameraRender(np.clip(image, 0, 255).astype(np.uint8), labels.reshape(model.height, model.width),
                        depth.reshape(model.height, model.width))


def _glare(radiance: np.ndarray, dirs: np.ndarray, sun: np.ndarray, color: np.ndarray) -> None:
    """A low sun near the view washes the image out (veiling glare in the lens): the camera's bad moments."""
    cos = dirs[:, 0] * sun[0] + dirs[:, 1] * sun[1] + dirs[:, 2] * sun[2]
    if cos.max() < 0.75:
        return
    veil = 2.5 * np.exp((cos - 1) / 0.004) + 0.6 * np.exp((cos - 1) / 0.06)
    radiance += veil[:, None] * color


def _in_shadow(caster: Caster, points: np.ndarray, n: np.ndarray, sun: np.ndarray, facing: np.ndarray,
               hit: np.ndarray, face: np.ndarray, model: CameraModel) -> np.ndarray:
    """Which hits facing the sun are shadowed. Shadow rays are cast from one pixel of each 2 x 2 block; the
    other pixels of the block take its answer where they show the same face, else cast their own."""
    w, h = model.width, model.height
    rows, cols = unflat_pixel(hit, w)
    anchor = flat_pixel(rows - rows % 2, cols - cols % 2, w)
    position = np.full(w * h, -1, dtype=np.int64)
    position[hit] = np.arange(len(hit))
    anchor_pos = position[anchor]  # -1: the anchor pixel shows sky
    is_anchor = anchor == hit
    shares = ~is_anchor & (anchor_pos >= 0) & (face[np.maximum(anchor, 0)] == face[hit])
    own = np.flatnonzero(facing & ~shares)
    shadow = np.zeros(len(hit), dtype=bool)
    shadow[own] = caster.occluded(points[own] + n[own] * np.float32(0.03),
                                  np.broadcast_to(sun, (len(own), 3)))
    borrow = np.flatnonzero(facing & shares)
    shadow[borrow] = shadow[anchor_pos[borrow]]
    return shadow


_NOISE_BANK: dict[tuple[int, ...], np.ndarray] = {}


def _noise_field(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Unit Gaussian sensor noise: a random window of a fixed, larger field (drawing 1.4 M normals per frame
    would cost more than the shading)."""
    h, w, c = shape
    if shape not in _NOISE_BANK:
        _NOISE_BANK[shape] = np.random.default_rng(0x5E45).standard_normal((h + 64, w + 64, c),
                                                                           dtype=np.float32)
    dy, dx = rng.integers(0, 64, 2)
    field = _NOISE_BANK[shape][dy:dy + h, dx:dx + w]
    return field if rng.random() < 0.5 else -field


def _night_lights(scene: Scene, points: np.ndarray, n: np.ndarray, origin: np.ndarray, dirs: np.ndarray,
                  forward: np.ndarray) -> np.ndarray:
    """Headlights (a cone along the ego's heading, lighting what the camera looks at) and the nearest
    lamps."""
    d2 = np.einsum("ij,ij->i", points - origin, points - origin)
    cone = np.clip(dirs[:, 0] * forward[0] + dirs[:, 1] * forward[1] + dirs[:, 2] * forward[2], 0, 1) ** 12
    head = 60.0 * cone * np.abs(np.einsum("ij,ij->i", n, dirs)) / (d2 + 4.0)
    out = np.repeat(head[:, None], 3, axis=1) * np.array([1.0, 0.97, 0.9], dtype=np.float32)
    if len(scene.lamps):
        near = np.argsort(np.linalg.norm(scene.lamps[:, :2] - origin[:2], axis=1))[:8]
        for lamp in scene.lamps[near].astype(np.float32):
            to = lamp - points
            dist2 = np.einsum("ij,ij->i", to, to)
            cos = np.clip(np.einsum("ij,ij->i", n, to) / np.sqrt(dist2), 0, None)
            out += (10.0 * cos / (dist2 + 1.0))[:, None] * np.array([1.0, 0.8, 0.5], dtype=np.float32)
    return out.astype(np.float32)
