"""What a simulated set holds: class frequencies of the LiDAR returns (all, and in the cameras' view), the
lighting mix, and the (d, x, y, z, r) feature statistics of the returns in view, the rig's
lidar.normalization values. Only the LiDAR is simulated, so this is quick."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable

import numpy as np

from epmf_ros.geometry import fov_mask, project_points
from epmf_ros.labels import CLASS_NAMES, to_training_ids
from epmf_ros.sim.simulate import Simulator


def set_statistics(sim: Simulator, frames: Iterable[int], progress: bool = True) -> dict:
    from tqdm import tqdm

    classes = len(CLASS_NAMES)
    counts_all = np.zeros(classes, dtype=np.int64)
    counts_view = np.zeros(classes, dtype=np.int64)
    frames_with = np.zeros(classes, dtype=np.int64)
    lighting: Counter[str] = Counter()
    total = np.zeros(5)
    total_sq = np.zeros(5)
    n_view = 0
    frames = list(frames)
    for index in tqdm(frames, desc="epmf sim stats", unit="frame", disable=not progress):
        scan, _ = sim.scan(index)
        lighting[sim.scene(index // sim.frames_per_scene)[0].lighting.name] += 1
        train = to_training_ids(scan.labels)
        counts_all += np.bincount(train, minlength=classes)
        in_view = np.zeros(len(train), dtype=bool)
        for camera in sim.rig.cameras:
            proj = project_points(scan.points[:, :3], camera.T_cam_lidar, camera.intrinsics, camera.rectified,
                                  sim.rig.min_depth)
            in_view |= fov_mask(proj, camera.intrinsics.width, camera.intrinsics.height)
        view = train[in_view]
        counts_view += np.bincount(view, minlength=classes)
        frames_with += np.bincount(np.unique(view), minlength=classes)
        p = scan.points[in_view].astype(np.float64)
        features = np.column_stack([np.linalg.norm(p[:, :3], axis=1), p])
        total += features.sum(0)
        total_sq += (features ** 2).sum(0)
        n_view += len(p)
    mean = total / max(n_view, 1)
    std = np.sqrt(np.maximum(total_sq / max(n_view, 1) - mean ** 2, 0))
    return {"frames": len(frames), "counts_all": counts_all, "counts_view": counts_view, "frames_with": frames_with,
            "lighting": dict(lighting), "mean": mean, "std": std}


def format_statistics(stats: dict) -> str:
    all_, view = stats["counts_all"], stats["counts_view"]
    mix = ", ".join(f"{k} {v}" for k, v in sorted(stats["lighting"].items()))
    lines = [f"{stats['frames']} frames; lighting {mix}",
             f"{'class':<14} {'all %':>7} {'in view %':>9} {'frames':>6}"]
    for k in range(1, len(CLASS_NAMES)):
        lines.append(f"{CLASS_NAMES[k]:<14} {100 * all_[k] / all_.sum():7.3f} {100 * view[k] / view.sum():9.3f} "
                     f"{stats['frames_with'][k]:6d}")
    present = int(np.count_nonzero(view[1:]))
    lines.append(f"training classes present in view: {present} of {len(CLASS_NAMES) - 1}")
    fmt = lambda v: "[" + ", ".join(f"{x:.2f}" for x in v) + "]"  # noqa: E731
    lines.append(f"lidar.normalization (d, x, y, z, r) in view: mean: {fmt(stats['mean'])}  std: {fmt(stats['std'])}")
    return "\n".join(lines)
