"""ONNX export of the inference graph (Sec. 3.6: LiDAR stream and camera encoder, no camera decoder) into
one self-describing file, and its verification against PyTorch.

The graph takes `lidar` (1, 5, h, w), except for the LiDAR-only baseline `rgb` (1, 3, h, w), both
normalised, and `pixel` (N int64: the flat pixels row * w + col to label, one per point), and returns
`label` (N int32: argmax of the LiDAR stream) and `confidence` (N float32: the LiDAR stream's maximum
softmax probability); each with a leading batch dimension (format 4). Under a fixed-canvas contract it
also takes `extent` (B, 2 int64: each view's own canvas inside the fixed one, format 5; epmf_ros.nn.extent).
Its metadata (epmf_ros.core.model_info.ModelInfo, JSON under metadata_props["epmf_ros"]) carries everything
the node needs besides the rig YAML.

Checkpoints are dicts saved by torch.save with "model" (state_dict), "kind" and "net_config" (NetConfig
fields) and optionally "preset", "classes", "palette", "lidar_mean", "lidar_std", "image_mean",
"image_std", "feature_frame" and "trained_on" (a description of the training data).
"""

from __future__ import annotations

import json
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from torch import nn

import epmf_ros
from epmf_ros.base.errors import InputError
from epmf_ros.core.features import IMAGE_MEAN, IMAGE_STD
from epmf_ros.core.labels import CLASS_COLORS, CLASS_NAMES
from epmf_ros.core.model_info import (
    METADATA_KEY,
    OUTPUT_NAMES,
    FeatureFrame,
    InputContract,
    ModelInfo,
    ModelKind,
    input_names,
    written_format,
)
from epmf_ros.core.rig import KITTI_LIDAR_MEAN, KITTI_LIDAR_STD
from epmf_ros.nn.checkpoints import read_training_checkpoint
from epmf_ros.nn.models import STRIDE, InferenceNet, LidarOnlyNet, TwoStreamNet, build_model
from epmf_ros.nn.presets import NetConfig, parse_settings, preset, with_settings

DEFAULT_OPSET = 17
# Fraction of pixels holding a point in the random inputs of --verify: as sparse as a real projection, so
# the sparse-invariant convolutions' masks are exercised.
VERIFY_DENSITY = 0.15
MAX_ABS_DIFF = 1e-4
MIN_ARGMAX_AGREEMENT = 0.999


def calibrated_random_model(kind: str, config: NetConfig, seed: int = 0) -> TwoStreamNet | LidarOnlyNet:
    """An untrained network whose every BatchNorm has random affine terms and statistics measured on random
    inputs, so that an exported graph exercises BN folding and its activations keep a sane scale."""
    torch.manual_seed(seed)
    model = build_model(kind, config)
    for module in model.modules():
        if isinstance(module, nn.BatchNorm2d):
            nn.init.uniform_(module.weight, 0.5, 1.5)
            nn.init.normal_(module.bias, 0.0, 0.1)
            module.momentum = None  # cumulative average over the calibration batches
            module.reset_running_stats()
    model.train()
    # Maps of a few pixels give BatchNorm statistics that blow activations up on larger inputs: scale the
    # calibration size with the input stride, so the deepest maps are 2 x 8 for either.
    scale = config.input_stride
    with torch.no_grad():
        for _ in range(2):
            lidar, rgb = random_inputs(config, 2 * STRIDE * scale, 8 * STRIDE * scale, batch=2)
            model(lidar, rgb)
    for module in model.modules():
        if isinstance(module, nn.BatchNorm2d):
            module.momentum = 0.1
    return model.eval()


def random_inputs(config: NetConfig, height: int, width: int, batch: int = 1, seed: int | None = None
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """Normalised-looking inputs: a sparse LiDAR image (zero where no point) and a dense RGB tensor."""
    generator = torch.Generator().manual_seed(seed) if seed is not None else None
    lidar = torch.randn(batch, config.lidar_channels, height, width, generator=generator)
    occupied = torch.rand(batch, 1, height, width, generator=generator) < VERIFY_DENSITY
    rgb = torch.randn(batch, 3, height, width, generator=generator)
    return lidar * occupied, rgb


def load_checkpoint(path: Path) -> tuple[TwoStreamNet | LidarOnlyNet, dict]:
    """The network of a training checkpoint and the checkpoint's other entries, read weights-only
    (nn/checkpoints.py: a pickled object is refused, not run); every problem is one InputError."""
    checkpoint = read_training_checkpoint(path)
    if checkpoint and all(torch.is_tensor(v) for v in checkpoint.values()):
        from epmf_ros.core.profiles import PROFILES

        raise InputError(f"{path}: a bare state_dict, as the EPMF authors release theirs, not an epmf_ros "
                         "training checkpoint: import it with "
                         f"`epmf import --authors-checkpoint {path} --profile "
                         f"{'|'.join(PROFILES)} --out MODEL.onnx`")
    if not isinstance(checkpoint.get("model"), dict):
        raise InputError(f"{path}: not an epmf_ros checkpoint (no 'model' entry of weights)")
    kind = checkpoint.get("kind", ModelKind.EPMF.value)
    net_config = checkpoint.get("net_config", {})
    if not isinstance(net_config, dict):
        raise InputError(f"{path}: not an epmf_ros checkpoint ('net_config' is a "
                         f"{type(net_config).__name__})")
    try:
        config = NetConfig.from_dict(net_config)
    except InputError as error:
        raise InputError(f"{path}: {error}") from None
    except TypeError as error:
        raise InputError(f"{path}: 'net_config' does not build a network: {error}") from None
    try:
        model = build_model(kind, config)
        model.load_state_dict(checkpoint["model"])
    except (ValueError, RuntimeError, TypeError) as error:
        # load_state_dict's first line only says that it failed; the next one says which tensors
        lines = [line.strip() for line in str(error).splitlines() if line.strip()]
        reason = lines[1] if len(lines) > 1 and lines[0].startswith("Error(s)") else lines[0] if lines else ""
        raise InputError(f"{path}: weights do not fit a {kind} network: {reason[:200]}") from None
    return model.eval(), checkpoint


def model_info(model: TwoStreamNet | LidarOnlyNet, fixed_size: tuple[int, int] | None, opset: int,
               extra: dict, preset_name: str) -> ModelInfo:
    """The metadata: checkpoint entries where present (the input contract under "contract"), else the
    SemanticKITTI conventions and the default contract."""
    classes = tuple(extra.get("classes") or CLASS_NAMES[: model.config.classes])
    if len(classes) != model.config.classes:
        raise InputError(f"{len(classes)} class names for a network with {model.config.classes} outputs")
    palette = extra.get("palette") or CLASS_COLORS[: len(classes)]
    contract = extra.get("contract", InputContract())
    if len(palette) != len(classes):
        raise InputError(f"{len(palette)} palette colours for {len(classes)} classes")
    return ModelInfo(
        kind=model.kind,
        classes=classes,
        palette=tuple(tuple(int(c) for c in rgb) for rgb in palette),
        lidar_mean=tuple(float(v) for v in extra.get("lidar_mean", KITTI_LIDAR_MEAN)),
        lidar_std=tuple(float(v) for v in extra.get("lidar_std", KITTI_LIDAR_STD)),
        image_mean=tuple(float(v) for v in extra.get("image_mean", IMAGE_MEAN)),
        image_std=tuple(float(v) for v in extra.get("image_std", IMAGE_STD)),
        fixed_size=fixed_size,
        stride=int(extra.get("stride", STRIDE)),
        preset=extra.get("preset", preset_name),
        feature_frame=FeatureFrame(extra.get("feature_frame", FeatureFrame.LIDAR)),
        trained_on=extra.get("trained_on", "untrained (random initialisation)"),
        input_names=input_names(model.kind, contract.fixed_canvas),
        net_config=model.config.to_dict(),
        exporter_version=epmf_ros.__version__,
        opset=opset,
        format=written_format(contract),
        contract=contract,
    )


class _ExportGraph(nn.Module):
    """InferenceNet as the engine runs it: a batch of views of one shape, lidar (B, 5, h, w), rgb (B, 3, h, w)
    and pixel (B, N), so that equal-shaped cameras share one engine call (format 4); under a fixed canvas
    also extent (B, 2) (format 5)."""

    def __init__(self, net: InferenceNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, lidar: torch.Tensor, rgb: torch.Tensor | None, pixel: torch.Tensor,
                extent: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        return self.net(lidar, rgb, pixel, extent)


class _LidarOnlyExportGraph(_ExportGraph):
    def forward(self, lidar: torch.Tensor, pixel: torch.Tensor, extent: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor]:
        return super().forward(lidar, None, pixel, extent)


def random_pixels(height: int, width: int, seed: int) -> torch.Tensor:
    """Flat pixels as a projection gives them: in any order, some pixels twice (occluded points)."""
    generator = torch.Generator().manual_seed(seed)
    return torch.randint(0, height * width, (height * width // 4,), generator=generator)


def export(model: TwoStreamNet | LidarOnlyNet, out: Path, info: ModelInfo,
           trace_size: tuple[int, int]) -> None:
    """Write the inference graph with its metadata; dynamic height and width unless info.fixed_size."""
    import onnx

    lidar_only = model.kind == ModelKind.LIDAR_ONLY
    # The wrapper in eval mode too: torch.onnx.export restores the wrapper's mode afterwards, and a wrapper
    # left in training mode would switch the caller's network (shared submodules) to training.
    net = InferenceNet(model, fixed_canvas=info.takes_extent).eval()
    graph = (_LidarOnlyExportGraph if lidar_only else _ExportGraph)(net).eval()
    # Traced with two views, so that nothing specialises the graph to one.
    lidar, rgb = random_inputs(model.config, *trace_size, batch=2, seed=0)
    pixel = torch.stack([random_pixels(*trace_size, seed=0), random_pixels(*trace_size, seed=1)])
    args = (lidar, pixel) if lidar_only else (lidar, rgb, pixel)
    if info.takes_extent:  # two views, two extents: neither is taken for a constant
        h, w = trace_size
        args = (*args, torch.tensor([[h, w], [h // 2, w // 2]], dtype=torch.int64))
    dynamic_axes = {name: {0: "batch", 1: "points"} for name in (*OUTPUT_NAMES, "pixel")}
    dynamic_axes.update({name: {0: "batch"} for name in info.input_names if name != "pixel"})
    if info.fixed_size is None:
        dynamic_axes.update({name: {0: "batch", 2: "height", 3: "width"} for name in info.input_names
                             if name not in ("pixel", "extent")})
    out.parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        # The TorchScript exporter is deprecated in favour of dynamo, which needs onnxscript (not installed).
        warnings.simplefilter("ignore", category=DeprecationWarning)
        warnings.simplefilter("ignore", category=FutureWarning)
        torch.onnx.export(graph, args, str(out), dynamo=False, input_names=list(info.input_names),
                          output_names=list(OUTPUT_NAMES), dynamic_axes=dynamic_axes,
                          opset_version=info.opset, do_constant_folding=True)
    proto = onnx.load(str(out))
    proto.producer_name = "epmf_ros"
    proto.producer_version = epmf_ros.__version__
    proto.doc_string = (f"EPMF inference graph ({info.kind}, preset {info.preset}); labels the pixels "
                        f"`pixel` with label and confidence ({info.confidence}); "
                        f"metadata_props['{METADATA_KEY}'] holds the input contract.")
    entry = proto.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, info.to_json()
    onnx.checker.check_model(proto)
    onnx.save(proto, str(out))


def on_a_larger_canvas(lidar: np.ndarray, rgb: np.ndarray | None, pixel: np.ndarray, margin: int
                       ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, tuple[int, int]]:
    """One view (batch 1) at the top left of a canvas `margin` larger each way, zeros beyond, its flat pixels
    renumbered, and its extent: what a fixed canvas gives the engine, to be labelled as the view alone."""
    height, width = lidar.shape[2:]

    def placed(x: np.ndarray) -> np.ndarray:
        canvas = np.zeros((*x.shape[:2], height + margin, width + margin), dtype=x.dtype)
        canvas[..., :height, :width] = x
        return canvas

    pixel = pixel // width * (width + margin) + pixel % width
    return placed(lidar), None if rgb is None else placed(rgb), pixel, (height, width)


def engine_labels(engine, lidar: np.ndarray, rgb: np.ndarray | None, pixel: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The engine's labels and confidence of one view; a graph that takes `extent` (format 5) is given the
    view inside a larger canvas (on_a_larger_canvas), so that a verification checks that it labels as
    the view alone."""
    if not engine.takes_extent:
        return engine.run(lidar, rgb, pixel)
    *inputs, extent = on_a_larger_canvas(lidar, rgb, pixel, 2 * engine.info.stride)
    return engine.run(*inputs, extent=extent)


def verify(model: TwoStreamNet | LidarOnlyNet, path: Path, size: tuple[int, int], seed: int = 1) -> dict:
    """ONNX Runtime against PyTorch eval mode on fresh random inputs of `size` (engine_labels)."""
    from epmf_ros.core.engine import Engine

    engine = Engine(path, expected_classes=model.config.classes)
    lidar, rgb = random_inputs(model.config, *size, seed=seed)
    pixel = random_pixels(*size, seed=seed)
    with torch.no_grad():
        label, confidence = InferenceNet(model).eval()(lidar, rgb, pixel[None])
    ort_label, ort_confidence = engine_labels(
        engine, lidar.numpy(), None if model.kind == ModelKind.LIDAR_ONLY else rgb.numpy(), pixel.numpy())
    return {
        "max_abs_diff": float(np.abs(ort_confidence - confidence[0].numpy()).max()),
        "argmax_agreement": float((ort_label.astype(np.int64) == label[0].numpy()).mean()),
    }


def _size(args) -> tuple[int, int] | None:
    if args.dynamic and (args.height or args.width):
        raise InputError("give either --height and --width or --dynamic, not both")
    if args.dynamic or not (args.height or args.width):
        return None
    if not (args.height and args.width):
        raise InputError("give both --height and --width")
    if args.height % STRIDE or args.width % STRIDE:
        raise InputError(f"--height and --width must be multiples of {STRIDE}, "
                         f"got {args.height} x {args.width}")
    return args.height, args.width


def run(args) -> int:
    """`epmf export`."""
    fixed_size = _size(args)
    if args.opset < 17:
        raise InputError(f"--opset must be 17 or newer, got {args.opset}")
    if args.init == "random":
        if args.checkpoint:
            raise InputError("give either --checkpoint or --init random, not both")
        config = with_settings(preset(args.preset, args.classes), parse_settings(getattr(args, "set", [])))
        model = calibrated_random_model(args.model, config, seed=args.seed)
        extra: dict = {"preset": args.preset}
    elif args.checkpoint:
        model, extra = load_checkpoint(Path(args.checkpoint))
    else:
        raise InputError("give --checkpoint CKPT or --init random")
    if args.trained_on:
        extra = {**extra, "trained_on": args.trained_on}
    if args.fixed_canvas:
        extra = {**extra, "contract": replace(extra.get("contract", InputContract()), fixed_canvas=True)}
    info = model_info(model, fixed_size, args.opset, extra, args.preset)
    out = Path(args.out)
    # Trace at the fixed size, else at a small size that is not the verify size (dynamic shapes really work).
    export(model, out, info, fixed_size or (2 * STRIDE, 4 * STRIDE))
    wrote = (f"wrote {out} ({info.kind}, preset {info.preset}, "
             f"{'dynamic size' if fixed_size is None else f'{fixed_size[0]} x {fixed_size[1]}'})")
    if not args.verify:
        if not args.json:
            print(wrote)
        return 0
    try:
        result = verify(model, out, fixed_size or (3 * STRIDE, 10 * STRIDE))
    except BaseException:  # an error or Ctrl-C before the verdict: an unverified file is not left behind
        out.unlink(missing_ok=True)
        raise
    passed = result["max_abs_diff"] <= MAX_ABS_DIFF and result["argmax_agreement"] >= MIN_ARGMAX_AGREEMENT
    if not passed:  # as `epmf import --verify`: a file that failed is not left to be deployed
        out.unlink(missing_ok=True)
    print(json.dumps(result) if args.json else
          f"max_abs_diff {result['max_abs_diff']:.3g} (limit {MAX_ABS_DIFF}), argmax_agreement "
          f"{result['argmax_agreement']:.5f} (limit {MIN_ARGMAX_AGREEMENT}): "
          f"{'ok' if passed else f'FAILED; {out} removed'}")
    if passed and not args.json:
        print(wrote)  # after the check: a file that failed it is no result
    return 0 if passed else 1
