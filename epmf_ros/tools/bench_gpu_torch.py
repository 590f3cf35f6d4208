"""The rows of `bench-gpu --backend torch` (epmf_ros.tools.bench_gpu): our paper nets with the authors'-format
weights made from a seed, timed on the views the pipeline builds under each profile's input contract from the
shared real frames' geometry, with synthesised images (tools/bench_gpu_frames).

The KITTI and nuScenes rows need numpy and torch alone (a GPU machine without a package index); no model
file is made, the contract comes from the profile as `epmf import` writes it. The synthetic rig reads its
rig file (PyYAML) and the shipped model's metadata (onnxruntime): where either is absent it is a row naming
what is missing.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

from epmf_ros.core.fusion import FusionPipeline, ModelInputs
from epmf_ros.core.model_info import ModelInfo
from epmf_ros.core.profiles import profile, profile_info
from epmf_ros.tools.bench_gpu_frames import geometry_rig_and_frame, synthesised_images
from epmf_ros.tools.bench_gpu_setup import CPU, FP16_AGREEMENT, FP32_AGREEMENT, REPO, RIGS, progress
from epmf_ros.tools.real_frames import REALDATA

PRESETS = ("paper", "small")  # the authors' nets, or the shipped model's size (a check in seconds on a CPU)


class Contract(NamedTuple):
    """What FusionPipeline needs of an engine to build a model's views: the model's metadata."""

    info: ModelInfo


def authors_checkpoint(profile_name: str, work: Path) -> Path:
    """A seeded random-weight checkpoint in the authors' format (nuScenes' with DataParallel's prefix)."""
    from epmf_ros.nn.authors import write_random_authors_checkpoint

    path = work / f"{profile_name}.pth"
    if not path.is_file():
        write_random_authors_checkpoint(profile_name, path, seed=0,
                                        prefix="module." if profile_name.startswith("nuscenes") else "")
    return path


def authors_views_and_net(profile_name: str, preset_name: str, realdata: Path, work: Path
                          ) -> tuple[list[ModelInputs], object]:
    """A profile's views of its shared frame and its net: the authors' one with the seeded checkpoint's
    weights, or (`small`) a calibrated random net of the shipped model's size."""
    from epmf_ros.nn.authors import load_authors_checkpoint
    from epmf_ros.nn.export import calibrated_random_model
    from epmf_ros.nn.presets import preset

    p = profile(profile_name)
    rig, frame = geometry_rig_and_frame(profile_name, realdata)
    views = synthesised_images(FusionPipeline(rig, Contract(profile_info(p))).prepare(frame), seed=0)
    if preset_name == "small":
        return views, calibrated_random_model(p.kind, preset("small", len(p.classes)))
    return views, load_authors_checkpoint(authors_checkpoint(profile_name, work), p)


def synthetic_views_and_net() -> tuple[list[ModelInputs], object]:
    """The synthetic rig's random frame (bench_frames) under the shipped model's contract, and a calibrated
    random net of that model's settings. ImportError where PyYAML or onnxruntime is absent."""
    from epmf_ros.core.bench_frames import random_frame
    from epmf_ros.core.engine import Engine
    from epmf_ros.core.rig import load_rig
    from epmf_ros.nn.export import calibrated_random_model
    from epmf_ros.nn.presets import NetConfig

    rig_file, model = RIGS["synthetic"]
    rig = load_rig(REPO / rig_file)
    info = Engine(REPO / model, [CPU], warmup=False).info  # the contract and net settings from the metadata
    views = FusionPipeline(rig, Contract(info)).prepare(random_frame(rig, seed=0))
    return views, calibrated_random_model(info.kind, NetConfig.from_dict(info.net_config))


def shapes(views: Sequence[ModelInputs]) -> str:
    return ", ".join(f"{v.window.height}x{v.window.width}" for v in views)


def torch_rows(args: argparse.Namespace, work: Path) -> list[dict]:
    """One row per rig and mode (nn.gpu_bench.time_modes); on the CPU (`--cpu-only`) fp32 eager, one frame."""
    from epmf_ros.nn.gpu_bench import bench_device, time_modes

    device = bench_device(args.cpu_only)  # before minutes of CPU work: a torch without CUDA is refused now
    frames = 1 if args.cpu_only else args.frames
    realdata = Path(args.realdata) if args.realdata else REALDATA
    rows = []
    for rig_name in args.rigs:
        source = RIGS[rig_name][1]
        real = not source.endswith(".onnx")  # the authors' profiles, on the shared real frames
        head = {"rig": rig_name, "model": Path(source).name}
        if real:
            head["model"] = source if args.preset == "paper" else f"{source} (small)"
            views, net = authors_views_and_net(source, args.preset, realdata, work)
        else:
            try:
                views, net = synthetic_views_and_net()
            except ImportError as error:
                rows.append({**head, "provider": "torch", "error": f"needs {error.name}, not importable here "
                             "(for the rig's YAML file and the model's metadata)"})
                progress(f"row {json.dumps(rows[-1])}")
                continue
        progress(f"{rig_name}: {len(views)} views, shapes {shapes(views)}")
        for row in time_modes(net, views, frames, not args.no_compile, progress, device):
            bar = FP16_AGREEMENT if row["mode"].startswith("fp16") else FP32_AGREEMENT
            rows.append({**head, "provider": f"torch {row.pop('mode')}", "real_frame": real,
                         "images": "synthesised", "views": len(views), **row,
                         **({"agreement_ok": row["agreement"] >= bar} if "agreement" in row else {})})
            progress(f"row {json.dumps(rows[-1])}")  # a run cut short still leaves its rows in the log
    return rows
