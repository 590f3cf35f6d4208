"""`epmf train`, `epmf export` and `epmf import`. torch is imported only inside the run functions, so
`epmf --help` and the other subcommands start without it."""

from __future__ import annotations

import argparse

from epmf_ros.base.input_files import existing_file
from epmf_ros.core.profiles import PROFILES
from epmf_ros.nn.presets import MODEL_KINDS, PRESETS


def _train(args: argparse.Namespace) -> int:
    from epmf_ros.base.outputs import output_folder
    from epmf_ros.nn import train

    output_folder(train.load_config(args.config).out, f"{args.config}: out")  # before the data is read

    return int(train.main(args) or 0)


def _export(args: argparse.Namespace) -> int:
    from epmf_ros.base.outputs import output_file

    output_file(args.out, "--out")  # before torch loads and the graph is traced
    if args.checkpoint:
        existing_file(args.checkpoint, "checkpoint file")
    from epmf_ros.nn import export

    return export.run(args)


def _import(args: argparse.Namespace) -> int:
    from epmf_ros.nn import authors

    return authors.run(args)


def register(subparsers) -> None:
    train = subparsers.add_parser("train", help="train a network from a config file",
                                  description="Train EPMF, PMF or the LiDAR-only baseline.")
    train.add_argument("--config", required=True, metavar="FILE", help="training configuration (YAML)")
    train.add_argument("--resume", action="store_true", help="continue from the run's last checkpoint")
    train.add_argument("--no-progress", action="store_true", help="no progress bars")
    train.set_defaults(run=_train)

    export = subparsers.add_parser(
        "export", help="export the inference graph to ONNX",
        description="Write the inference graph (LiDAR stream and camera encoder; Sec. 3.6) as one ONNX file "
                    "with its metadata: classes, palette, normalisation, input contract. Outputs: per-pixel "
                    "label and confidence (the LiDAR stream's maximum softmax probability).")
    source = export.add_mutually_exclusive_group()
    source.add_argument("--checkpoint", metavar="CKPT", help="training checkpoint to export")
    source.add_argument("--init", choices=["random"], help="export an untrained network (tests, benchmarks)")
    export.add_argument("--out", required=True, metavar="MODEL.onnx")
    export.add_argument("--preset", default="small", choices=sorted(PRESETS),
                        help="network size for --init random (default: small)")
    export.add_argument("--model", default="epmf", choices=MODEL_KINDS, help="network for --init random")
    export.add_argument("--classes", type=int, default=None,
                        help="class count for --init random (default 20)")
    export.add_argument("--seed", type=int, default=0, help="seed of --init random")
    export.add_argument("--set", action="append", default=[], metavar="NAME=INT",
                        help="a network setting of --init random over the preset's, e.g. lidar_width=16 "
                             "(repeatable; to time a candidate size before training it)")
    export.add_argument("--height", type=int, help="fixed input height (multiple of 32)")
    export.add_argument("--width", type=int, help="fixed input width (multiple of 32)")
    export.add_argument("--dynamic", action="store_true", help="dynamic height and width (the default)")
    export.add_argument("--opset", type=int, default=17, help="ONNX opset, 17 or newer (default 17)")
    export.add_argument("--trained-on", metavar="TEXT", help="describe the training data in the metadata")
    export.add_argument("--fixed-canvas", action="store_true", help="one input shape per camera "
                        "(as epmf import --fixed-canvas): the graph also takes each view's own canvas, "
                        "`extent`, and pools over it alone (model format 5)")
    export.add_argument("--verify", action="store_true",
                        help="compare ONNX Runtime with PyTorch on random inputs; exit 1 if they disagree")
    export.add_argument("--json", action="store_true", help="print the verification result as JSON")
    export.set_defaults(run=_export)

    importer = subparsers.add_parser(
        "import", help="import the EPMF authors' released checkpoints into an ONNX model",
        description="Read one of the authors' released files (a bare PyTorch state_dict, "
                    "best_IOU_model.pth), "
                    "load it strictly into the paper-size network and export one ONNX file whose metadata "
                    "carries the profile's classes, palette, normalisation and input contract.")
    importer.add_argument("--authors-checkpoint", required=True, metavar="FILE",
                          help="the authors' .pth file")
    importer.add_argument("--profile", required=True, choices=list(PROFILES),
                          help="which released model the file is: SemanticKITTI PMF-ResNet34 or nuScenes "
                               "EPMF-ResNet34")
    importer.add_argument("--out", required=True, metavar="MODEL.onnx")
    importer.add_argument("--fixed-canvas", action="store_true",
                          help="one input shape per camera: each canvas placed into the largest one the "
                               "camera's intrinsics and keep rule can give, computed at start "
                               "(default: the authors' variable canvases)")
    importer.add_argument("--verify", action="store_true",
                          help="compare ONNX Runtime with the eager network on random inputs; exit 1 if they "
                               "disagree")
    importer.add_argument("--json", action="store_true", help="print the verification result as JSON")
    importer.set_defaults(run=_import)
