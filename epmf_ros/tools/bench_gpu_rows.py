"""The rows of `bench-gpu` (epmf_ros.tools.bench_gpu): models, frames, and the per-provider timings."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.bench_frames import random_frame
from epmf_ros.core.engine import Engine
from epmf_ros.core.frame import Frame
from epmf_ros.core.fusion import FusionPipeline, ViewLabels, merge_views
from epmf_ros.core.rig import Rig, load_rig
from epmf_ros.tools.bench_gpu_setup import (
    CPU,
    CUDA,
    FP16_AGREEMENT,
    FP32_AGREEMENT,
    REPO,
    RIGS,
    TRT,
    progress,
)
from epmf_ros.tools.real_frames import REALDATA, kitti_rig_and_frame, nuscenes_frame

ORT_PROVIDERS = {"cpu": [CPU], "cuda": [CUDA, CPU], "trt32": [TRT, CUDA, CPU], "trt16": [TRT, CUDA, CPU]}


def _ms(seconds: list[float]) -> dict:
    ms = np.asarray(seconds) * 1000
    return {"p50_ms": round(float(np.median(ms)), 2), "p99_ms": round(float(np.percentile(ms, 99)), 2)}


def onnx_model(rig_name: str, work: Path) -> Path:
    """The rig's model: the shipped `small` one, or the authors' profile imported as `epmf import` does."""
    source = RIGS[rig_name][1]
    if source.endswith(".onnx"):
        return REPO / source
    out = work / f"{source}.onnx"
    if not out.is_file():
        progress(f"{rig_name}: importing the {source} checkpoint")
        # In a child process: torch's CUDA build loads its own CUDA 13 and cuDNN libraries on import, and
        # onnxruntime-gpu's CUDA 12 providers must not find a cuDNN of another CUDA already loaded here.
        script = ("import sys; from pathlib import Path; from epmf_ros.tools.bench_gpu_rows import import_authors; "
                  "import_authors(sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3]))")
        done = subprocess.run([sys.executable, "-c", script, source, str(work), str(out)], capture_output=True,
                              text=True, env={**os.environ, "PYTHONPATH": str(REPO)})
        if done.returncode != 0:
            tail = (done.stderr.strip().splitlines() or ["no output"])[-1]
            raise InputError(f"importing {source} failed: {tail}")
    return out


def import_authors(profile_name: str, work: Path, out: Path) -> None:
    """`epmf import` of the seeded random-weight checkpoint (in the child process onnx_model starts)."""
    from epmf_ros.nn.authors import import_checkpoint
    from epmf_ros.tools.bench_gpu_torch import authors_checkpoint

    import_checkpoint(authors_checkpoint(profile_name, work), profile_name, out)


def rig_and_frame(rig_name: str, realdata: Path) -> tuple[Rig, Frame, bool]:
    """The rig, the frame it is timed on, and whether that frame is real."""
    rig = load_rig(REPO / RIGS[rig_name][0])
    if rig_name == "kitti":
        return (*kitti_rig_and_frame(rig, realdata), True)
    if rig_name == "nuscenes":
        return rig, nuscenes_frame(rig, realdata), True
    return rig, random_frame(rig, seed=0), False


def time_frames(pipeline: FusionPipeline, frame: Frame, frames: int, untimed: int = 1) -> dict:
    """Inference (every view; on an engine that paints its own tensors, model.prepare, their painting too)
    and total (prepare, infer, merge) seconds per frame, after `untimed` frames, the last frame's labels,
    confidence and views."""
    inference, total = [], []
    for _ in range(frames + untimed):
        start = time.perf_counter()
        views = pipeline.prepare(frame)
        pipeline.paint(views)
        prepared = time.perf_counter()
        outputs = [pipeline.infer(v) for v in views]  # each view's extent under a fixed canvas
        inferred = time.perf_counter()
        labels, confidence = merge_views(len(frame.points), [ViewLabels(v.index, *o)
                                                             for v, o in zip(views, outputs, strict=True)])
        inference.append(inferred - prepared)
        total.append(time.perf_counter() - start)
    return {"inference": _ms(inference[untimed:]), "total": _ms(total[untimed:]), "labels": labels,
            "confidence": confidence, "views": views}


def provider_options(rig: Rig, provider: str, work: Path) -> dict:
    options = {name: dict(values) for name, values in rig.provider_options.items()}
    options[TRT].update(trt_fp16_enable=provider == "trt16", trt_engine_cache_enable=True,
                        trt_engine_cache_path=str(work / "engines"))
    return options


def ort_row(rig_name: str, rig: Rig, model: Path, provider: str, frame: Frame, frames: int, work: Path,
            reference: tuple[np.ndarray, np.ndarray], shapes: list[tuple[int, int]]) -> dict:
    """One provider on one rig; a provider that cannot be had is a row with its reason, not a CPU timing."""
    row = {"rig": rig_name, "model": model.name, "provider": provider}

    def engine() -> Engine:
        # The frame's own canvases are the warm-up shapes: a variable canvas then gets one TensorRT profile
        # over the shapes timed here, instead of an engine build per new shape during the timing.
        return Engine(model, ORT_PROVIDERS[provider], provider_options=provider_options(rig, provider, work),
                      require_providers=True, input_shapes=lambda info: shapes, warmup=True)

    try:
        first = engine()
    except InputError as error:
        return {**row, "error": str(error)}
    row["engine_start_s"] = round(first.start_seconds, 2)
    if provider.startswith("trt"):
        row["restart_s"] = round(engine().start_seconds, 2)  # engines now come from the disk cache
    timed = time_frames(FusionPipeline(rig, first), frame, frames)
    labels, labelled = reference
    agreement = float((timed["labels"][labelled] == labels[labelled]).mean()) if labelled.any() else 1.0
    bar = FP16_AGREEMENT if provider == "trt16" else FP32_AGREEMENT
    return {**row, "inference": timed["inference"], "total": timed["total"], "frames": frames,
            "agreement": round(agreement, 5), "agreement_ok": agreement >= bar}


def ort_rows(args: argparse.Namespace, work: Path) -> list[dict]:
    rows = []
    realdata = Path(args.realdata) if args.realdata else REALDATA
    for rig_name in args.rigs:
        rig, frame, real = rig_and_frame(rig_name, realdata)
        model = onnx_model(rig_name, work)
        progress(f"{rig_name}: cpu, the reference frame ({model.name})")
        cpu = Engine(model, [CPU], warmup=True)
        # The CPU row is the reference frame itself: one frame (a paper-size six-camera one takes a minute).
        timed = time_frames(FusionPipeline(rig, cpu), frame, frames=1, untimed=0)
        views = timed["views"]
        shapes = list(dict.fromkeys((v.window.height, v.window.width) for v in views))
        reference = (timed["labels"], timed["confidence"] > 0)
        for provider in args.providers:
            if provider == "cpu":
                row = {"rig": rig_name, "model": model.name, "provider": "cpu",
                       "engine_start_s": round(cpu.start_seconds, 2), "inference": timed["inference"],
                       "total": timed["total"], "frames": 1, "agreement": 1.0, "agreement_ok": True}
            else:
                progress(f"{rig_name}: {provider}")
                row = ort_row(rig_name, rig, model, provider, frame, args.frames, work, reference, shapes)
            rows.append({**row, "real_frame": real, "views": len(views)})
            progress(f"row {json.dumps(rows[-1])}")  # a run cut short still leaves its rows in the log
    return rows


def run_table(args: argparse.Namespace, device: str) -> dict:
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    if args.backend == "torch":
        from epmf_ros.tools.bench_gpu_torch import torch_rows

        rows = torch_rows(args, work)
    else:
        rows = ort_rows(args, work)
    return {"device": device, "backend": args.backend, "date": time.strftime("%Y-%m-%d"),
            "load_average_1min": round(os.getloadavg()[0], 2), "rows": rows}


def format_table(table: dict) -> str:
    lines = [f"{table['device']}, {table['backend']}, {table['date']}, load average {table['load_average_1min']}",
             f"{'rig':<10} {'provider':<20} {'start s':>8} {'restart s':>9} {'infer p50':>10} {'p99':>8} "
             f"{'total p50':>10} {'p99':>8} {'agree %':>8}"]
    for row in table["rows"]:
        if "error" in row:
            lines.append(f"{row['rig']:<10} {row['provider']:<20} {row['error']}")
            continue
        restart = f"{row['restart_s']:.2f}" if "restart_s" in row else "-"
        total = row.get("total", {"p50_ms": float("nan"), "p99_ms": float("nan")})  # torch rows: inference only
        start = row.get("engine_start_s", row.get("setup_s", 0.0))
        lines.append(f"{row['rig']:<10} {row['provider']:<20} {start:>8.2f} {restart:>9} "
                     f"{row['inference']['p50_ms']:>10.2f} {row['inference']['p99_ms']:>8.2f} "
                     f"{total['p50_ms']:>10.2f} {total['p99_ms']:>8.2f} "
                     f"{100 * row['agreement']:>7.2f}{'' if row['agreement_ok'] else '!'}")
    return "\n".join(lines)
