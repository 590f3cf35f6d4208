"""A picture to judge a simulated frame at a glance: per camera, the image above the LiDAR returns projected
into it and coloured by their ground-truth class, with a legend of the classes present."""

from __future__ import annotations

import math

import cv2
import numpy as np

from epmf_ros.core.geometry import fov_mask, project_points
from epmf_ros.core.labels import CLASS_COLORS, CLASS_NAMES, to_training_ids
from epmf_ros.core.rig import Rig
from epmf_ros.sim.simulate import SimFrame

SCREEN = (1920, 1200)  # the preview is scaled to fit this (width, height), whatever the rig's cameras


def preview_image(frame: SimFrame, rig: Rig) -> np.ndarray:
    """H x W x 3 uint8 RGB: per camera its image above the labelled LiDAR projection, the cameras in a grid
    of about as many columns as rows, scaled to fit SCREEN, and the legend below."""
    train = to_training_ids(frame.scan.labels)
    columns = math.ceil(math.sqrt(len(rig.cameras)))
    rows = math.ceil(len(rig.cameras) / columns)
    cell_w = max(c.intrinsics.width for c in rig.cameras)
    cell_h = 2 * max(c.intrinsics.height for c in rig.cameras)
    scale = min(1.0, SCREEN[0] / (columns * cell_w), (SCREEN[1] - 60) / (rows * cell_h))
    cells = [_camera_cell(frame, rig, camera, train, scale) for camera in rig.cameras]
    width, height = max(c.shape[1] for c in cells), max(c.shape[0] for c in cells)
    cells += [np.zeros((height, width, 3), np.uint8)] * (rows * columns - len(cells))
    padded = [np.pad(c, ((0, height - c.shape[0]), (0, width - c.shape[1]), (0, 0))) for c in cells]
    grid = np.vstack([np.hstack(padded[r * columns:(r + 1) * columns]) for r in range(rows)])
    return np.vstack([grid, _legend(np.unique(train), grid.shape[1])])


def _camera_cell(frame: SimFrame, rig: Rig, camera, train: np.ndarray, scale: float) -> np.ndarray:
    """One camera's image above its labelled LiDAR projection, scaled, then captioned (legible at any
    scale)."""
    image = frame.cameras[camera.name].image
    h, w = image.shape[:2]
    proj = project_points(frame.scan.points[:, :3], camera.T_cam_lidar, camera.intrinsics, camera.rectified,
                          rig.min_depth)
    idx = np.flatnonzero(fov_mask(proj, w, h))
    idx = idx[np.argsort(-proj.depth[idx])]  # far first, so near points are drawn on top
    canvas = (image * 0.25).astype(np.uint8)
    rows, cols = np.floor(proj.v[idx]).astype(int), np.floor(proj.u[idx]).astype(int)
    colors = np.array(CLASS_COLORS, dtype=np.uint8)[train[idx]]
    dot = max(2, round(2 / scale))  # a point stays visible after the scaling
    for dr in range(dot):
        for dc in range(dot):
            r, c = np.clip(rows + dr, 0, h - 1), np.clip(cols + dc, 0, w - 1)
            canvas[r, c] = colors
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    image, canvas = (cv2.resize(p, size, interpolation=cv2.INTER_AREA) if scale < 1 else p
                     for p in (image, canvas))
    title = f"{camera.name}  frame {frame.index}  {frame.lighting}  {len(frame.scan.points)} returns"
    return np.vstack([caption(image, title),
                      caption(canvas, f"LiDAR ground truth, {len(idx)} returns in view")])


# The dark outline is the thin text shifted by a pixel each way: OpenCV advances thicker text further per
# letter, so a thick outline runs ahead of the white letters and, on a bright sky, reads twice ("returnss").
OUTLINE_SHIFTS = [(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if dx or dy]


def caption(image: np.ndarray, text: str) -> np.ndarray:
    """A copy of the image with `text` in white, outlined in black, at its top left."""
    out = image.copy()
    for dx, dy in OUTLINE_SHIFTS:
        cv2.putText(out, text, (8 + dx, 22 + dy), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(out, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def _legend(classes: np.ndarray, width: int) -> np.ndarray:
    per_row = max(1, width // 160)
    rows = -(-len(classes) // per_row)
    out = np.full((max(1, rows) * 26 + 6, width, 3), 30, dtype=np.uint8)
    for k, c in enumerate(classes):
        x, y = 8 + (k % per_row) * 160, 6 + (k // per_row) * 26
        cv2.rectangle(out, (x, y), (x + 18, y + 18), tuple(int(v) for v in CLASS_COLORS[c]), -1)
        cv2.putText(out, CLASS_NAMES[c], (x + 24, y + 15), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (230, 230, 230), 1,
                    cv2.LINE_AA)
    return out
