"""A picture to judge a simulated frame at a glance: per camera, the image above the LiDAR returns projected
into it and coloured by their ground-truth class, with a legend of the classes present."""

from __future__ import annotations

import cv2
import numpy as np

from epmf_ros.core.geometry import fov_mask, project_points
from epmf_ros.core.labels import CLASS_COLORS, CLASS_NAMES, to_training_ids
from epmf_ros.core.rig import Rig
from epmf_ros.sim.simulate import SimFrame


def preview_image(frame: SimFrame, rig: Rig) -> np.ndarray:
    """H x W x 3 uint8 RGB."""
    train = to_training_ids(frame.scan.labels)
    palette = np.array(CLASS_COLORS, dtype=np.uint8)
    panels = []
    for camera in rig.cameras:
        image = frame.cameras[camera.name].image
        h, w = image.shape[:2]
        proj = project_points(frame.scan.points[:, :3], camera.T_cam_lidar, camera.intrinsics, camera.rectified,
                              rig.min_depth)
        idx = np.flatnonzero(fov_mask(proj, w, h))
        idx = idx[np.argsort(-proj.depth[idx])]  # far first, so near points are drawn on top
        canvas = (image * 0.25).astype(np.uint8)
        rows, cols = np.floor(proj.v[idx]).astype(int), np.floor(proj.u[idx]).astype(int)
        colors = palette[train[idx]]
        for dr in (0, 1):
            for dc in (0, 1):
                r, c = np.clip(rows + dr, 0, h - 1), np.clip(cols + dc, 0, w - 1)
                canvas[r, c] = colors
        title = f"{camera.name}  frame {frame.index}  {frame.lighting}  {len(frame.scan.points)} returns"
        panels += [caption(image, title), caption(canvas, f"LiDAR ground truth, {len(idx)} returns in view")]
    width = max(p.shape[1] for p in panels)
    panels.append(_legend(np.unique(train), width))
    return np.vstack([np.pad(p, ((0, 0), (0, width - p.shape[1]), (0, 0))) for p in panels])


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
