"""What a simulated set holds: class frequencies of the LiDAR returns (all, and in the cameras' view, also per
distance bin), the frames holding each class in each light, the lighting mix, and the (d, x, y, z, r)
feature statistics of the returns in view, the rig's lidar.normalization values. Only the LiDAR is
simulated, so this is quick."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable

import numpy as np

from epmf_ros.core.geometry import fov_mask, project_points
from epmf_ros.core.labels import CLASS_NAMES, to_training_ids
from epmf_ros.sim.lighting import LIGHTINGS
from epmf_ros.sim.simulate import Simulator

DISTANCE_EDGES = (20.0, 40.0)  # metres: the bins 0-20, 20-40 and 40+ m of the per-distance shares


def set_statistics(sim: Simulator, frames: Iterable[int], progress: bool = True) -> dict:
    """Per-class point counts of the frames, in all and in view, per distance bin and per lighting."""
    from tqdm import tqdm

    classes = len(CLASS_NAMES)
    counts_all = np.zeros(classes, dtype=np.int64)
    counts_view = np.zeros(classes, dtype=np.int64)
    frames_with = np.zeros(classes, dtype=np.int64)
    frames_with_light = np.zeros((len(LIGHTINGS), classes), dtype=np.int64)
    counts_bins = np.zeros((len(DISTANCE_EDGES) + 1, classes), dtype=np.int64)
    lighting: Counter[str] = Counter()
    total = np.zeros(5)
    total_sq = np.zeros(5)
    n_view = 0
    frames = list(frames)
    for index in tqdm(frames, desc="epmf sim stats", unit="frame", disable=not progress):
        scan, _ = sim.scan(index)
        light = sim.scene(index // sim.frames_per_scene)[0].lighting.name
        lighting[light] += 1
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
        frames_with_light[LIGHTINGS.index(light)] += np.bincount(np.unique(view), minlength=classes)
        p = scan.points[in_view].astype(np.float64)
        features = np.column_stack([np.linalg.norm(p[:, :3], axis=1), p])
        bins = np.searchsorted(DISTANCE_EDGES, features[:, 0], side="right")
        np.add.at(counts_bins, (bins, view), 1)
        total += features.sum(0)
        total_sq += (features ** 2).sum(0)
        n_view += len(p)
    mean = total / max(n_view, 1)
    std = np.sqrt(np.maximum(total_sq / max(n_view, 1) - mean ** 2, 0))
    return {"frames": len(frames), "counts_all": counts_all, "counts_view": counts_view,
            "frames_with": frames_with, "frames_with_light": frames_with_light, "counts_bins": counts_bins,
            "lighting": dict(lighting), "mean": mean, "std": std}


def format_statistics(stats: dict) -> str:
    """`set_statistics`' counts as the table `epmf sim stats` prints."""
    all_, view = stats["counts_all"], stats["counts_view"]
    mix = ", ".join(f"{k} {v}" for k, v in sorted(stats["lighting"].items()))
    bins = stats["counts_bins"]
    edges = (0, *(int(e) for e in DISTANCE_EDGES))
    bin_names = [f"{a}-{b} m" for a, b in zip(edges[:-1], edges[1:], strict=True)] + [f"{edges[-1]}+ m"]
    lights = "/".join(LIGHTINGS)
    lines = [f"{stats['frames']} frames; lighting {mix}",
             f"{'class':<14} {'all %':>7} {'in view %':>9} {'frames':>6} "
             + " ".join(f"{name:>8}" for name in bin_names) + f"  frames {lights}"]
    for k in range(1, len(CLASS_NAMES)):
        shares = " ".join(f"{100 * bins[b, k] / max(bins[b].sum(), 1):8.3f}" for b in range(len(bins)))
        per_light = "/".join(str(v) for v in stats["frames_with_light"][:, k])
        lines.append(f"{CLASS_NAMES[k]:<14} {100 * all_[k] / all_.sum():7.3f} "
                     f"{100 * view[k] / view.sum():9.3f} "
                     f"{stats['frames_with'][k]:6d} {shares}  {per_light}")
    present = int(np.count_nonzero(view[1:]))
    lines.append(f"training classes present in view: {present} of {len(CLASS_NAMES) - 1}; "
                 "per distance bin: the class's share of the bin's points in view (%)")
    fmt = lambda v: "[" + ", ".join(f"{x:.2f}" for x in v) + "]"  # noqa: E731
    lines.append(f"lidar.normalization (d, x, y, z, r) in view: mean: {fmt(stats['mean'])}  "
                 f"std: {fmt(stats['std'])}")
    return "\n".join(lines)
