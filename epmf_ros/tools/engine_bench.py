"""`epmf bench engine`: per-stage latency of the deployed path on this machine, and PyTorch eager against
ONNX Runtime on the same inputs in the same run (when torch is installed).

Frames are random: an HDL-64E-like sweep and noise images at the rig's camera sizes, run through the
same FusionPipeline the node uses (preprocess: projection, CAC, features; inference: the engine;
postprocess: the multi-camera merge). Eager and ONNX Runtime alternate frame by frame,
so a busy machine slows both alike.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.base.system import available_cores
from epmf_ros.core.bench_frames import random_frame
from epmf_ros.core.engine import Engine
from epmf_ros.core.fusion import FusionPipeline, merge_views
from epmf_ros.core.rig import Rig, load_rig
from epmf_ros.core.warmup import rig_input_shapes

STAGES = ("preprocess", "inference", "postprocess", "total")
WARMUP_FRAMES = 1  # beyond the engine's own warm-up: first-frame allocations at the real crop size


def _percentiles(seconds: list[float]) -> dict:
    ms = np.asarray(seconds) * 1000
    return {"p50_ms": round(float(np.median(ms)), 2), "p99_ms": round(float(np.percentile(ms, 99)), 2)}


def time_frames(
    rig: Rig, pipeline: FusionPipeline, engine: Engine, frames: int, eager_run: Callable | None,
    progress: bool = False,
) -> tuple[dict[str, list[float]], set[tuple[int, int]]]:
    """Seconds per stage (and eager inference) of each of `frames` synthetic scans after the warm-up ones,
    and the crop sizes the scans gave; `progress`: a bar on stderr."""
    from tqdm import tqdm

    times: dict[str, list[float]] = {stage: [] for stage in (*STAGES, "eager")}
    crops = set()
    for i in tqdm(range(frames + WARMUP_FRAMES), desc="bench engine", unit="frame", file=sys.stderr,
                  disable=not progress, leave=False):
        frame = random_frame(rig, seed=i)
        start = time.perf_counter()
        views = pipeline.prepare(frame)
        pipeline.paint(views)
        prepared = time.perf_counter()
        per_view = pipeline.infer_views(views)  # equal shapes batched where the model file allows
        inferred = time.perf_counter()
        merge_views(len(frame.points), per_view)
        done = time.perf_counter()
        if eager_run is not None:
            eager_start = time.perf_counter()
            for v in views:
                eager_run(v.lidar, v.rgb if engine.needs_rgb else None, v.pixel)
            eager_time = time.perf_counter() - eager_start
        if i < WARMUP_FRAMES:
            continue
        crops.update((v.window.height, v.window.width) for v in views)
        for stage, seconds in zip(STAGES, (prepared - start, inferred - prepared, done - inferred, done - start),
                                  strict=True):
            times[stage].append(seconds)
        if eager_run is not None:
            times["eager"].append(eager_time)

    return times, crops


def measure(model: Path, rig_path: Path, frames: int, threads: int | None, eager: bool,
            progress: bool = False) -> dict:
    """Time the node's three stages on `frames` synthetic scans through the rig's pipeline.

    Args:
        model: the ONNX model; rig_path: the rig YAML.
        threads: ONNX Runtime intra-op threads; None: the rig's.
        eager: also time the PyTorch network eagerly, when torch is installed.
        progress: say on stderr what is being built, and a bar over the frames.

    Returns:
        The figures `epmf bench engine` prints (milliseconds per stage, threads, crops).
    """
    if frames < 1:
        raise InputError(f"--frames must be at least 1, got {frames}")
    rig = load_rig(rig_path)
    threads = rig.threads if threads is None else threads
    started = time.perf_counter()
    engine = Engine(model, providers=rig.providers, threads=threads,
                    expected_classes=len(rig.classes) if rig.classes_given else None,
                    provider_options=rig.provider_options, require_providers=rig.require_providers,
                    input_shapes=rig_input_shapes(rig), prepare=rig.prepare)
    if progress:  # the model and its providers are good; every camera shape's first run can take minutes
        print(f"building the engine for {model} (every camera shape run once)", file=sys.stderr, flush=True)
    engine.warm_up()
    engine_start = time.perf_counter() - started
    pipeline = FusionPipeline(rig, engine)
    eager_run = None
    if eager and importlib.util.find_spec("torch") is not None:
        from epmf_ros.nn.eager import eager_runner

        eager_run = eager_runner(engine.info, threads or available_cores())

    times, crops = time_frames(rig, pipeline, engine, frames, eager_run, progress)
    result = {
        "model": str(model), "kind": engine.info.kind, "preset": engine.info.preset, "rig": str(rig_path),
        "frames": frames, "crops": sorted(crops), "threads": threads or available_cores(),
        "providers": engine.providers, "provider_options": engine.choice.describe(),
        # Session made, engines built or loaded from the cache, every fixed camera shape run once.
        "engine_start_s": round(engine_start, 3), "warmup_shapes": engine.shapes,
        **{stage: _percentiles(times[stage]) for stage in STAGES},
        "eager_inference": None, "eager_over_ort": None,
        # Timings on a shared machine mean little without it.
        "load_average_1min": round(os.getloadavg()[0], 2),
    }
    if eager_run is not None:
        result["eager_inference"] = _percentiles(times["eager"])
        result["eager_over_ort"] = round(float(np.median(times["eager"]) / np.median(times["inference"])), 3)
    return result


def main(args: argparse.Namespace) -> int:
    """`epmf bench engine`: measure and print the table (or JSON)."""
    result = measure(Path(args.model), Path(args.rig), args.frames, args.threads, not args.no_eager,
                     progress=not args.no_progress)
    if args.json:
        print(json.dumps(result))
        return 0
    crops = ", ".join(f"{h} x {w}" for h, w in result["crops"])
    print(f"{result['model']} ({result['kind']}, preset {result['preset']}), {result['frames']} frames, "
          f"crop {crops}, {result['threads']} threads, {', '.join(result['providers'])}, "
          f"load average {result['load_average_1min']}")
    print(f"  engine ready in {result['engine_start_s']:.2f} s (warm-up shapes "
          f"{', '.join(f'{h} x {w}' for h, w in result['warmup_shapes'])}) on {result['provider_options']}")
    for stage in STAGES:
        print(f"  {stage:>12}: p50 {result[stage]['p50_ms']:8.2f} ms   p99 {result[stage]['p99_ms']:8.2f} ms")
    if result["eager_inference"] is not None:
        eager = result["eager_inference"]
        print(f"  {'eager torch':>12}: p50 {eager['p50_ms']:8.2f} ms   p99 {eager['p99_ms']:8.2f} ms   "
              f"(eager / ONNX Runtime = {result['eager_over_ort']:.2f}x)")
    elif args.no_eager:
        print("  (--no-eager: PyTorch eager not timed)")
    else:
        print("  (torch not installed: no eager comparison)")
    return 0
