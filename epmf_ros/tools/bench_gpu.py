"""`make bench-gpu` (or `PYTHONPATH=. python3 -m epmf_ros.tools.bench_gpu`): the GPU table of the README.

For a machine with an NVIDIA GPU. It imports seeded random-weight checkpoints of both authors' profiles in
the authors' file format (PMF for SemanticKITTI, EPMF for nuScenes) and takes the shipped `small` model for
the synthetic rig, and prints one table: per rig and provider (CPU for one frame, CUDA, TensorRT fp32 and
fp16) engine start (session, engine build or cache load, warm-up), inference and total per frame p50/p99,
and label agreement with the CPU on the shared real frames (the synthetic rig: a random frame). With
`--backend torch` (a GPU machine without onnxruntime-gpu or a package index: it needs only numpy and torch,
tools/bench_gpu_torch) the same weights run in our paper nets in PyTorch on CUDA, on the shared frames'
geometry with synthesised images: fp32 and fp16, eager and CUDA graphs, torch.compile where it works.
Progress goes to stderr.

Without an NVIDIA GPU it exits 2 with one line (`--cpu-only` runs the CPU rows, to check the command; with
`--backend torch`, fp32 eager on the CPU, `--preset small` in seconds).
Nothing here imports ROS; torch, onnxruntime and numpy load only after the GPU check.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

from epmf_ros.tools.bench_gpu_setup import PROVIDERS, RIGS, progress


def gpu_name() -> str | None:
    """The first NVIDIA GPU's name from nvidia-smi, else from the driver's /proc entry; None without one."""
    smi = shutil.which("nvidia-smi")
    if smi is not None:
        try:
            done = subprocess.run([smi, "--query-gpu=name", "--format=csv,noheader"], capture_output=True,
                                  text=True, timeout=30)
            if done.returncode == 0 and done.stdout.strip():
                return done.stdout.strip().splitlines()[0]
        except (OSError, subprocess.TimeoutExpired):
            pass
    for info in sorted(Path("/proc/driver/nvidia/gpus").glob("*/information")):
        for line in info.read_text(errors="replace").splitlines():
            if line.startswith("Model:"):
                return line.split(":", 1)[1].strip()
    return None


def parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="bench-gpu", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--backend", choices=("onnxruntime", "torch"), default="onnxruntime")
    parser.add_argument("--rigs", default=",".join(RIGS), help=f"comma-separated, of {', '.join(RIGS)}")
    parser.add_argument("--providers", default=",".join(PROVIDERS),
                        help=f"onnxruntime rows, comma-separated, of {', '.join(PROVIDERS)}")
    parser.add_argument("--frames", type=int, default=20, help="frames timed per row (default 20; CPU: 1)")
    parser.add_argument("--work", default="runs/bench_gpu", help="models and the engine cache (kept)")
    parser.add_argument("--realdata", default=None, help="the shared real frames (default ../shared/realdata)")
    parser.add_argument("--no-compile", action="store_true", help="torch backend: skip torch.compile")
    parser.add_argument("--preset", choices=("paper", "small"), default="paper",
                        help="torch backend: the authors' rigs' nets, `paper` (theirs, default) or `small` "
                             "(the shipped model's size: a check of the route in seconds on a CPU)")
    parser.add_argument("--cpu-only", action="store_true", help="only the CPU rows; runs without a GPU")
    parser.add_argument("--json", action="store_true", help="print the table as one JSON object")
    parser.add_argument("--check-gpu", action="store_true", help="only check for a GPU (`make bench-gpu` first)")
    args = parser.parse_args(argv)
    args.rigs = [r for r in args.rigs.split(",") if r]
    args.providers = ["cpu"] if args.cpu_only else [p for p in args.providers.split(",") if p]
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    from epmf_ros.base.errors import InputError

    try:
        unknown = [r for r in args.rigs if r not in RIGS] + [p for p in args.providers if p not in PROVIDERS]
        if unknown or args.frames < 1:
            raise InputError(f"unknown rigs or providers: {', '.join(unknown)}" if unknown
                             else f"--frames must be at least 1, got {args.frames}")
        name = "CPU only" if args.cpu_only else gpu_name()
        if name is None:
            raise InputError("no NVIDIA GPU: nvidia-smi finds none and /proc/driver/nvidia lists none "
                             "(`epmf bench engine` measures this machine's CPU)")
        progress(f"{name}; rigs {', '.join(args.rigs)}; backend {args.backend}")
        if args.check_gpu:
            return 0
        from epmf_ros.tools import bench_gpu_rows

        table = bench_gpu_rows.run_table(args, name)
    except InputError as error:
        print(f"bench-gpu: error: {error}", file=sys.stderr)
        return 2
    print(json.dumps(table) if args.json else bench_gpu_rows.format_table(table))
    return 0


if __name__ == "__main__":
    started = time.monotonic()
    code = main()
    if code == 0:
        progress(f"done in {time.monotonic() - started:.0f} s")
    sys.exit(code)
