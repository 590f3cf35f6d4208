"""The `epmf` command. Each subcommand lives beside the code it drives and registers itself here; heavy
imports (torch, rclpy, onnxruntime) happen inside the subcommand, so `epmf --help` stays instant."""

from __future__ import annotations

import argparse
import importlib
import sys

from epmf_ros.errors import InputError

# Each module has `register(subparsers)`, which adds its parsers and sets `run(args) -> exit code`.
SUBCOMMAND_MODULES = (
    "epmf_ros.sim.cli",  # sim dataset | bag | preview
    "epmf_ros.nn.cli",  # train, export, import
    "epmf_ros.evaluate_cli",  # eval
    "epmf_ros.overlay",  # overlay
    "epmf_ros.bench",  # bench preprocess | engine | flops
    "epmf_ros.ros.play",  # play
    "epmf_ros.ros.record",  # record
    "epmf_ros.ros.convert",  # convert semantickitti | nuscenes
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="epmf", description="EPMF camera-LiDAR fusion: simulate, train, export, evaluate, benchmark."
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except InputError as error:
        print(f"epmf {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
