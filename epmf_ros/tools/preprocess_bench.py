"""`epmf bench preprocess`: the contract-driven preparation of a frame, without inference, on this CPU.

Everything the host does for every camera of the rig before the engine runs, on random frames at the rig's
camera sizes: a 34,688-point nuScenes-like sweep for a six-camera rig, a 120,000-point HDL-64E-like one
otherwise (core.bench_frames). `--prepare cpu` (what a CPU session does): FusionPipeline.prepare (projection
(Eq. 1), the contract's keep rule, crop, LiDAR features) and the painting of both tensors, resize included.
`--prepare engine` (a GPU session, model.prepare): prepare and the preparation graph's feeds; the graph itself
runs on the accelerator, and its cost on this CPU is timed apart (`graph_p50_ms`). Apart as well, the
per-point time (`deskew_p50_ms`, core.deskew): each point of the same sweep carried from its firing time (its
azimuth over a 100 ms clockwise turn) to the stamp, between 100 Hz poses of a car at 20 m/s turning at
30 deg/s; one cloud for every camera, so its cost does not grow with the cameras.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections import Counter
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.base.image_files import pil_build
from epmf_ros.core.bench_frames import random_frame
from epmf_ros.core.deskew import PoseSamples, SweepClock, deskewed_points
from epmf_ros.core.features import IMAGE_MEAN, IMAGE_STD
from epmf_ros.core.frame import Frame
from epmf_ros.core.fusion import FusionPipeline
from epmf_ros.core.model_info import InputContract, ModelInfo
from epmf_ros.core.prepare_graph import OUTPUT_NAMES, preparation_feeds, preparation_model
from epmf_ros.core.profiles import profile, profile_info
from epmf_ros.core.rig import Rig, load_rig

WARMUP_FRAMES = 2  # first-use allocations and imports (PIL) stay out of the figures


@dataclass(frozen=True)
class ContractOnly:
    """An engine that is only its model's metadata: the pipeline reads the contract, nothing runs."""

    info: ModelInfo


def contract_info(rig: Rig, model: Path | None, profile_name: str | None) -> tuple[ModelInfo, str]:
    """The metadata whose contract the frames are prepared under, and where it came from: the authors'
    profile, the model file (--model, else the rig's model.path), or with neither the default contract."""
    if profile_name is not None:
        return profile_info(profile(profile_name)), f"profile {profile_name}"
    path = model if model is not None else rig.model_path
    if path is not None:
        from epmf_ros.core.engine import Engine

        return Engine(path, providers=rig.providers, threads=1, warmup=False).info, str(path)
    palette = tuple((0, 0, 0) for _ in rig.classes)  # preparation never draws
    return ModelInfo(kind="epmf", classes=rig.classes, palette=palette, lidar_mean=tuple(rig.lidar_mean),
                     lidar_std=tuple(rig.lidar_std), image_mean=IMAGE_MEAN, image_std=IMAGE_STD, fixed_size=None,
                     contract=InputContract()), "default contract"


class GraphOnThisCpu:
    """The preparation graph on ONNX Runtime's CPU provider, one thread: what `model.prepare: engine` costs
    on a machine without an accelerator."""

    def __init__(self) -> None:
        self.sessions: dict[tuple, object] = {}

    def paint(self, canvas, resize: bool, feeds: dict) -> None:
        import onnxruntime as ort

        key = (resize, canvas.normalization.key)
        if key not in self.sessions:
            options = ort.SessionOptions()
            options.intra_op_num_threads = 1
            self.sessions[key] = ort.InferenceSession(preparation_model(resize, canvas.normalization), options,
                                                      providers=["CPUExecutionProvider"])
        self.sessions[key].run(OUTPUT_NAMES, feeds)


def graph_on_this_cpu(pipeline: FusionPipeline, rig: Rig, frames: int) -> list[float]:
    """Seconds per frame of the preparation graphs painting every view of the same random frames."""
    graph, seconds = GraphOnThisCpu(), []
    for i in range(frames + WARMUP_FRAMES):
        views = pipeline.prepare(random_frame(rig, seed=i))
        feeds = [preparation_feeds(view.canvas) for view in views]
        start = time.perf_counter()
        for view, (resize, inputs) in zip(views, feeds, strict=True):
            graph.paint(view.canvas, resize, inputs)
        if i >= WARMUP_FRAMES:
            seconds.append(time.perf_counter() - start)
    return seconds


def turning_poses(speed: float = 20.0, yaw_rate: float = np.radians(30.0)) -> PoseSamples:
    """100 Hz vehicle poses over one 100 ms sweep on an arc."""
    stamps = np.arange(0, 110_000_000, 10_000_000, dtype=np.int64)
    yaw = yaw_rate * stamps / 1e9
    poses = np.repeat(np.eye(4)[None], len(stamps), axis=0)
    c, s = np.cos(yaw), np.sin(yaw)
    poses[:, 0, 0], poses[:, 0, 1], poses[:, 1, 0], poses[:, 1, 1] = c, -s, s, c
    poses[:, 0, 3], poses[:, 1, 3] = speed / yaw_rate * np.sin(yaw), speed / yaw_rate * (1 - np.cos(yaw))
    return PoseSamples(stamps, poses)


def deskew_seconds(frame: Frame) -> tuple[float, float]:
    """Wall and CPU seconds core.deskew takes to carry the frame's points to its stamp (module docstring)."""
    points = frame.points
    azimuth = np.arctan2(points[:, 1], points[:, 0])
    times = (0.1 * np.mod(np.pi - azimuth, 2 * np.pi) / (2 * np.pi)).astype(np.float32)  # a Velodyne's field
    poses, clock = turning_poses(), SweepClock("time")
    start, cpu_start = time.perf_counter(), time.process_time()
    deskewed_points(points, times, clock, 0, poses, np.eye(4))
    return time.perf_counter() - start, time.process_time() - cpu_start


def measure(rig_path: Path, frames: int, model: Path | None = None, profile_name: str | None = None,
            fixed_canvas: bool = False, prepare: str = "cpu") -> dict:
    """Seconds of the host's work per frame over `frames` random frames after WARMUP_FRAMES, `prepare` as the
    module says.

    Returns the figures `epmf bench preprocess` prints: p50/p99 wall and p50 CPU time in ms, the input shapes
    seen per camera ("h x w": frames), the sweep size and the 1-minute load average before and after; with
    `prepare` "engine" also the preparation graph's p50 on this CPU.
    """
    if frames < 1:
        raise InputError(f"--frames must be at least 1, got {frames}")
    if prepare not in ("cpu", "engine"):
        raise InputError(f"--prepare must be cpu or engine, got {prepare!r}")
    rig = load_rig(rig_path)
    info, source = contract_info(rig, model, profile_name)
    if fixed_canvas:
        info, source = replace(info, contract=replace(info.contract, fixed_canvas=True)), f"{source}, fixed canvas"
    pipeline = FusionPipeline(rig, ContractOnly(info))
    load_before = os.getloadavg()[0]
    seconds, cpu_seconds, shapes, points = [], [], {name: Counter() for name in rig.camera_names}, 0
    deskew = []
    for i in range(frames + WARMUP_FRAMES):
        frame = random_frame(rig, seed=i)
        start, cpu_start = time.perf_counter(), time.process_time()
        views = pipeline.prepare(frame)
        if prepare == "cpu":
            pipeline.paint(views)
        else:
            for view in views:
                preparation_feeds(view.canvas)
        elapsed, cpu = time.perf_counter() - start, time.process_time() - cpu_start
        deskew.append(deskew_seconds(frame))
        if i < WARMUP_FRAMES:
            continue
        seconds.append(elapsed)
        cpu_seconds.append(cpu)
        points = len(frame.points)
        for view in views:
            shapes[view.camera][f"{view.window.height} x {view.window.width}"] += 1
    # The graph apart, on the same frames: on a vehicle it runs on the accelerator, not between the host's
    # frames, where its megabytes of temporaries would evict what the host's next frame works on.
    graph_seconds = graph_on_this_cpu(pipeline, rig, frames) if prepare == "engine" else []
    ms = np.asarray(seconds) * 1000
    extra = {"graph_p50_ms": round(float(np.median(graph_seconds)) * 1000, 2)} if graph_seconds else {}
    return {
        "rig": str(rig_path), "contract": source, "prepare": prepare, **extra, "frames": frames, "points": points,
        "cameras": len(rig.camera_names), "p50_ms": round(float(np.median(ms)), 2),
        "p99_ms": round(float(np.percentile(ms, 99)), 2),
        # CPU time of this process: on a shared machine less disturbed by the others' load than wall time.
        "cpu_p50_ms": round(float(np.median(cpu_seconds)) * 1000, 2),
        "deskew_p50_ms": round(float(np.median([w for w, _ in deskew[WARMUP_FRAMES:]])) * 1000, 2),
        "deskew_cpu_p50_ms": round(float(np.median([c for _, c in deskew[WARMUP_FRAMES:]])) * 1000, 2),
        "shapes": {name: dict(counts) for name, counts in shapes.items()},
        "load_average_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)],
        "pil": pil_build(),  # Pillow or Pillow-SIMD (make simd): the CPU route's resize
    }


def main(args: argparse.Namespace) -> int:
    result = measure(Path(args.rig), args.frames, None if args.model is None else Path(args.model), args.profile,
                     args.fixed_canvas, args.prepare)
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"preprocess, {result['cameras']} cameras, {result['points']} points, {result['contract']}, painted "
          f"on the {'CPU' if args.prepare == 'cpu' else 'engine'}: p50 {result['p50_ms']} ms, p99 {result['p99_ms']} "
          f"ms (CPU time p50 {result['cpu_p50_ms']} ms) over {result['frames']} frames "
          f"(load average {result['load_average_1min'][0]} -> {result['load_average_1min'][1]}; {result['pil']})")
    print(f"  per-point time (core.deskew, once a frame for every camera): p50 {result['deskew_p50_ms']} ms "
          f"(CPU time p50 {result['deskew_cpu_p50_ms']} ms)")
    if "graph_p50_ms" in result:
        print(f"  the preparation graph on this CPU (one thread), were it the engine's device: p50 "
              f"{result['graph_p50_ms']} ms a frame")
    for name, counts in result["shapes"].items():
        print(f"  {name}: " + ", ".join(f"{shape} ({n})" for shape, n in counts.items()))
    return 0
