"""`epmf bench preprocess`: the time of everything around the network for one camera, on this CPU.

Projection (Eq. 1) + CAC + LiDAR features + camera tensor + the multi-camera merge, for a 120,000-point
360-degree scan (an HDL-64E sweep) and a 1242 x 375 image with the KITTI calibration.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from epmf_ros.core.bench_frames import hdl64_like_scan
from epmf_ros.core.fusion import Normalization, ViewLabels, merge_views, prepare_view
from epmf_ros.core.rig import load_rig

KITTI_RIG = Path(__file__).resolve().parents[2] / "config" / "kitti.yaml"


def measure(runs: int, rig_path: Path = KITTI_RIG) -> dict:
    rig = load_rig(rig_path)
    camera = rig.cameras[0]
    points = hdl64_like_scan()
    image = np.random.default_rng(1).integers(0, 255, (camera.intrinsics.height, camera.intrinsics.width, 3),
                                              dtype=np.uint8)
    view = camera.view(image)
    normalization = Normalization(rig.lidar_mean, rig.lidar_std)
    times = []
    for _ in range(runs + 3):
        start = time.perf_counter()
        inputs = prepare_view(points, view, rig.crop, normalization, rig.min_depth)
        h, w = inputs.window.height, inputs.window.width
        labels = np.zeros(len(inputs.pixel), dtype=np.uint16)  # stands for the network's output
        confidence = np.ones(len(inputs.pixel), dtype=np.float32)
        merge_views(len(points), [ViewLabels(inputs.index, labels, confidence)])
        times.append(time.perf_counter() - start)
    ms = np.array(times[3:]) * 1000
    return {
        "points": len(points), "in_view": int(len(inputs.index)), "image": [camera.intrinsics.width,
                                                                             camera.intrinsics.height],
        "crop": [h, w], "runs": runs, "median_ms": round(float(np.median(ms)), 2),
        "p99_ms": round(float(np.percentile(ms, 99)), 2),
    }


def main(args: argparse.Namespace) -> int:
    result = measure(args.runs)
    if args.json:
        print(json.dumps(result))
    else:
        print(f"preprocess + merge, {result['points']} points ({result['in_view']} in view), "
              f"{result['image'][0]} x {result['image'][1]} image, crop {result['crop'][0]} x {result['crop'][1]}: "
              f"median {result['median_ms']} ms, p99 {result['p99_ms']} ms over {result['runs']} runs")
    return 0
