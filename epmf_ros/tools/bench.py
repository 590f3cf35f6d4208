"""`epmf bench`: benchmarks that print (they are not timed tests).

  flops       parameters and FLOPs of a network (torch)
  engine      per-stage latency of the ONNX Runtime engine, and PyTorch eager against it
  preprocess  a frame's preparation under a model's contract, without inference
  node        end-to-end latency and sustained rate of the running `segmenter` node over DDS
"""

from __future__ import annotations

import argparse

from epmf_ros.core.model_info import MODEL_KINDS, ModelKind


def _flops(args: argparse.Namespace) -> int:
    import json

    from epmf_ros.nn.flops import count
    from epmf_ros.nn.presets import preset

    report = count(args.model, preset(args.preset), args.height, args.width, preset=args.preset)
    summary = report.summary()
    if args.json:
        print(json.dumps(summary))
    else:
        for key, value in summary.items():
            print(f"{key:>17}: {value}")
    return 0


def _engine(args: argparse.Namespace) -> int:
    from epmf_ros.tools import engine_bench

    return engine_bench.main(args)


def _preprocess(args: argparse.Namespace) -> int:
    from epmf_ros.tools import preprocess_bench

    return int(preprocess_bench.main(args) or 0)


def _node(args: argparse.Namespace) -> int:
    from epmf_ros.ros import bench_node

    return bench_node.main(args)


# The flags several benchmarks share, by name: (flags, keywords) of add_argument.
_COMMON = {
    "rig": (("--rig",), {"required": True, "metavar": "RIG.yaml"}),
    "frames": (("--frames",), {"type": int, "default": 50, "help": "frames to time (default 50)"}),
    "json": (("--json",), {"action": "store_true", "help": "print one JSON object"}),
}


def _common(parser: argparse.ArgumentParser, *names: str) -> None:
    """The shared flags `names` (of --rig, --frames, --json), in that order, where the help lists them."""
    for name in names:
        flags, keywords = _COMMON[name]
        parser.add_argument(*flags, **keywords)


def _add_flops(kinds) -> None:
    description = ("Counts a network's parameters (inference and training) and the GFLOPs of one inference "
                   "at --height x --width, on torch's meta device (no weights, nothing run).")
    flops = kinds.add_parser("flops", help="parameters and FLOPs of a network", description=description)
    flops.add_argument("--preset", default="paper", help="network preset (paper, small)")
    flops.add_argument("--model", default=ModelKind.EPMF.value, choices=MODEL_KINDS)
    flops.add_argument("--height", type=int, default=320, help="input height (multiple of 32)")
    flops.add_argument("--width", type=int, default=1280, help="input width (multiple of 32)")
    _common(flops, "json")
    flops.set_defaults(run=_flops)


def _add_engine(kinds) -> None:
    description = ("Per-stage latency of the deployed path on this machine (preprocess: projection, CAC, "
                   "features; inference; the multi-camera merge) on random frames at the rig's camera sizes, "
                   "and PyTorch eager against ONNX Runtime on the same inputs when torch is installed.")
    engine = kinds.add_parser("engine", help="per-stage latency of the ONNX Runtime engine",
                              description=description)
    engine.add_argument("--model", required=True, metavar="MODEL.onnx")
    _common(engine, "rig", "frames")
    engine.add_argument("--threads", type=int, default=None, help="intra-op threads (default: the rig's)")
    engine.add_argument("--no-eager", action="store_true", help="skip the PyTorch eager comparison")
    engine.add_argument("--no-progress", action="store_true", help="no progress on stderr")
    _common(engine, "json")
    engine.set_defaults(run=_engine)


def _add_preprocess(kinds) -> None:
    description = ("Times the host's work before inference (projection, keep rule, canvases, features; with "
                   "--prepare cpu the resize and tensors too; every camera) on random frames at the rig's "
                   "camera sizes.")
    help_line = "latency of a frame's preparation under a model's contract"
    preprocess = kinds.add_parser("preprocess", help=help_line, description=description)
    _common(preprocess, "rig")
    contract = preprocess.add_mutually_exclusive_group()
    contract.add_argument("--model", default=None, metavar="MODEL.onnx",
                          help="the model whose contract applies (default: the rig's model.path)")
    contract.add_argument("--profile", default=None,
                          help="an authors' profile's contract, no model file needed (semantickitti-pmf, "
                               "nuscenes-epmf)")
    preprocess.add_argument("--fixed-canvas", action="store_true",
                            help="the contract with one input shape per camera (InputContract.fixed_canvas)")
    preprocess.add_argument("--prepare", choices=("cpu", "engine"), default="cpu",
                            help="where the tensors are painted (model.prepare): cpu, the default, times the "
                                 "painting too; engine times the graph's feeds, and the graph apart")
    _common(preprocess, "frames", "json")
    preprocess.set_defaults(run=_preprocess)


def _add_node(kinds) -> None:
    # The benchmark's module holds no ROS import at its top: rclpy loads when the benchmark runs, so
    # `epmf --help` and the other benchmarks stay free of ROS.
    from epmf_ros.ros import bench_node

    node = kinds.add_parser("node", help="end-to-end latency of the running segmenter node over DDS",
                            description="Starts the installed `segmenter` on $ROS_DOMAIN_ID (else a random "
                                        "local domain within 1-101), "
                                        "publishes random frames at --rate and reports end-to-end latency "
                                        "p50/p99, the node's own latency, the sustained rate and the drops.")
    bench_node.add_arguments(node)
    node.set_defaults(run=_node)


def register(subparsers) -> None:
    """The `epmf bench` subcommands (flops, engine, preprocess, node)."""
    bench = subparsers.add_parser("bench", help="benchmarks", description=__doc__,
                                  formatter_class=argparse.RawDescriptionHelpFormatter)
    kinds = bench.add_subparsers(dest="bench", metavar="BENCH", required=True)
    _add_flops(kinds)
    _add_engine(kinds)
    _add_preprocess(kinds)
    _add_node(kinds)
