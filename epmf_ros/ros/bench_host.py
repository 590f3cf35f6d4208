"""The node's host share of a six-camera compressed frame, without DDS and with inference left out (prints;
not a timed test):

    python -m epmf_ros.ros.bench_host --rig config/nuscenes.yaml --frame ../shared/realdata/nuscenes_n015_1532402927

Frames per second of what the host does before the engine: decoding the jpegs, assembling the Frame,
checking, preparing and painting it (FrameTask.prepare, the node's own first stage; the engine's inference
is a stage of its own, timed by `epmf bench node`). Two routes, alternated round by round on the same
frames so that a shared machine's load falls on both alike: `sequential` (as before issue 39: one thread
decodes each image as the frame is assembled, then paints) and `pool` (the decode pool decodes frame k+1's
images while the worker paints frame k). The model is the smallest one under the authors' nuScenes contract
(core.bench_model); `--prepare engine` gives the engine route's host share, `cpu` the CPU route's (PIL's
resize included).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from epmf_ros.base.errors import InputError


def _task(rig: Any, prepare: str) -> Any:
    """The node's FrameTask for the rig, under the smallest model of the nuScenes contract."""
    from epmf_ros.core.bench_model import contract_model
    from epmf_ros.core.engine import Engine
    from epmf_ros.core.fusion import FusionPipeline
    from epmf_ros.core.profiles import PROFILES, profile_info
    from epmf_ros.ros.diagnostics import NodeStats
    from epmf_ros.ros.frame_checks import FrameChecks
    from epmf_ros.ros.frame_task import FrameTask
    from epmf_ros.ros.outputs import Palette
    from epmf_ros.ros.publishers import Publishers
    from epmf_ros.ros.throttle import Throttle

    model = contract_model(Path(tempfile.mkdtemp()) / "argmax.onnx", profile_info(PROFILES["nuscenes-epmf"]))
    engine = Engine(model, providers=["CPUExecutionProvider"], threads=1, prepare=prepare)
    stats, logger = NodeStats(), logging.getLogger("bench_host")
    throttle = Throttle(logger)
    publishers = Publishers(rig, Palette(engine.info.palette), lambda *a: SimpleNamespace(topic_name=""),
                            lambda p: None, None, logger.warning)
    checks = FrameChecks(rig, engine.info, stats.counts, throttle, logger)
    return FrameTask(rig, FusionPipeline(rig, engine), checks, stats, publishers, throttle, lambda: False,
                     lambda: 0)


def _matched(messages: Any, stamp: int, images: dict[str, Any]) -> Any:
    from epmf_ros.core.sync import Match, MatchedSet

    return MatchedSet(stamp, (messages.cloud, 0), {n: Match(stamp, images[n], messages.infos[n])
                                                   for n in images}, messages.infos)


def sequential(task: Any, messages: Any, frames: int) -> float:
    """Frames per second, one thread: each frame's images decoded as it is assembled, then painted."""
    start = time.perf_counter()
    for k in range(frames):
        task.prepare(_matched(messages, k + 1, messages.images))
    return frames / (time.perf_counter() - start)


def pooled(task: Any, messages: Any, frames: int, threads: int) -> float:
    """Frames per second with the pool: frame k+1's images handed to the pool (as the intake does on
    arrival) when the worker takes frame k, so its decoding overlaps frame k's painting."""
    from epmf_ros.ros.decode import DecodePool
    from epmf_ros.ros.msgs.image import from_compressed_image

    pool = DecodePool(threads, 2 * len(messages.images), from_compressed_image)
    try:
        start = time.perf_counter()
        ahead = _matched(messages, 1, {n: pool.submit(m) for n, m in messages.images.items()})
        for k in range(frames):
            taken, ahead = ahead, None
            if k + 1 < frames:
                ahead = _matched(messages, k + 2, {n: pool.submit(m) for n, m in messages.images.items()})
            task.prepare(taken)
        return frames / (time.perf_counter() - start)
    finally:
        pool.stop()


def run(rig_path: Path, frame: Path, prepare: str, frames: int, rounds: int, threads: int) -> dict:
    """The figures: frames/s of each route per round, and the load average around them."""
    from epmf_ros.core.rig import load_rig
    from epmf_ros.ros.bench_node import _messages

    if frames < 1 or rounds < 1:
        raise InputError(f"--frames and --rounds must be at least 1, got {frames} and {rounds}")
    rig = load_rig(rig_path)
    rig = replace(rig, cameras=tuple(replace(c, compressed=True) for c in rig.cameras))
    messages = _messages(rig, frame)
    task = _task(rig, prepare)
    sequential(task, messages, 1), pooled(task, messages, 1, threads)  # first-use allocations and imports
    load = [os.getloadavg()[0]]
    figures: dict[str, list[float]] = {"sequential": [], "pool": []}
    for _ in range(rounds):
        figures["sequential"].append(round(sequential(task, messages, frames), 2))
        figures["pool"].append(round(pooled(task, messages, frames, threads), 2))
    load.append(os.getloadavg()[0])
    from epmf_ros.base.image_files import pil_build
    from epmf_ros.base.system import available_cores

    return {"rig": str(rig_path), "frame": str(frame), "prepare": prepare, "frames_per_round": frames,
            "decode_threads": threads, "frames_per_s": figures, "cores": available_cores(),
            "load_average_1min": [round(v, 2) for v in load], "pil": pil_build()}


def main(argv: list[str] | None = None) -> int:
    """Run it and print one JSON object; 2 with one line for bad input."""
    parser = argparse.ArgumentParser(prog="bench_host", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rig", required=True, type=Path)
    parser.add_argument("--frame", required=True, type=Path, help="LIDAR_TOP.bin and <camera>.jpg per camera")
    parser.add_argument("--prepare", choices=("cpu", "engine"), default="engine")
    parser.add_argument("--frames", type=int, default=10, help="frames per round and route (default 10)")
    parser.add_argument("--rounds", type=int, default=3, help="rounds, each route once a round (default 3)")
    parser.add_argument("--threads", type=int, default=0, help="decode threads (default: the cores)")
    args = parser.parse_args(argv)
    from epmf_ros.base.system import available_cores

    try:
        result = run(args.rig, args.frame, args.prepare, args.frames, args.rounds,
                     args.threads or available_cores())
    except InputError as error:
        print(f"bench_host: error: {error}", file=sys.stderr)
        return 2
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
