"""The EPMF authors' released checkpoints (shared/reference/AUTHORS-CHECKPOINTS.md): `epmf import` reads
one, loads it strictly into our `pmf` or `paper` network (they carry the authors' parameter names) and
exports one self-describing ONNX file whose metadata holds the profile's classes, normalisation and input
contract, so the pipeline builds the inputs as the authors' evaluation code does (what it leaves to the
data: AUTHORS-CHECKPOINTS.md and the README).

The released files are bare state_dicts (`best_IOU_model.pth`). The authors' networks end in a softmax;
ours return logits: the same argmax, and the exported confidence is the same maximum probability.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from epmf_ros.base.errors import InputError
from epmf_ros.core.profiles import PROFILES, Profile, profile
from epmf_ros.nn.checkpoints import read_checkpoint
from epmf_ros.nn.export import engine_labels, export, model_info, random_inputs, random_pixels
from epmf_ros.nn.models import TwoStreamNet, build_model
from epmf_ros.nn.presets import preset


def build_network(p: Profile) -> TwoStreamNet:
    """The profile's network (paper size: ResNet-34, LiDAR width 32) with untrained weights."""
    return build_model(p.kind, preset("paper", len(p.classes)))


def random_authors_state_dict(profile_name: str, seed: int) -> dict[str, torch.Tensor]:
    """Seeded random weights of the profile's network under the authors' names (what `make bench-gpu` and
    the tests import), with BatchNorm statistics and a classifier scale that spread the probabilities
    (untrained defaults give nearly uniform ones, where label agreement would measure ties)."""
    torch.manual_seed(seed)
    model = build_network(PROFILES[profile_name])
    with torch.no_grad():
        for module in model.modules():
            if isinstance(module, torch.nn.BatchNorm2d):
                module.weight.uniform_(0.5, 1.5)
                module.bias.normal_(0.0, 0.1)
                module.running_mean.normal_(0.0, 0.1)
                module.running_var.uniform_(0.5, 2.0)
        model.lidar_stream.logits.weight.mul_(20.0)
        model.lidar_stream.logits.bias.normal_(0.0, 1.0)
    return model.state_dict()


def write_random_authors_checkpoint(profile_name: str, path: Path, seed: int = 0, prefix: str = "") -> Path:
    """random_authors_state_dict saved as the authors' bare .pth (`prefix` "module." as DataParallel's)."""
    state = random_authors_state_dict(profile_name, seed)
    torch.save({prefix + k: v for k, v in state.items()}, path)
    return path


def read_state_dict(path: Path) -> dict[str, torch.Tensor]:
    """A bare state_dict from a .pth file, without a `module.` prefix (DataParallel's)."""
    state = read_checkpoint(path, "cpu", "PyTorch checkpoint")  # weights-only: a pickled object is refused
    if not isinstance(state, Mapping) or not state:
        raise InputError(f"{path}: not a state_dict (a {type(state).__name__}, expected name -> tensor)")
    if not all(isinstance(v, torch.Tensor) for v in state.values()):
        hint = (" (a training checkpoint with entries " + ", ".join(map(str, list(state)[:4]))
                + ": the released file is the bare best_IOU_model.pth)")
        raise InputError(f"{path}: not a bare state_dict{hint}")
    prefix = "module."
    if all(str(k).startswith(prefix) for k in state):
        state = {k[len(prefix):]: v for k, v in state.items()}
    return dict(state)


def first_mismatch(state: Mapping[str, torch.Tensor], expected: Mapping[str, torch.Tensor]) -> str | None:
    """The first tensor, in the network's order, that is missing or has another shape; then the first
    the network does not have. None when the file fits."""
    for name, tensor in expected.items():
        if name not in state:
            return f"missing tensor {name}"
        if tuple(state[name].shape) != tuple(tensor.shape):
            return (f"tensor {name} has shape {list(state[name].shape)}, the network expects "
                    f"{list(tensor.shape)}")
    extra = next((name for name in state if name not in expected), None)
    return None if extra is None else f"unexpected tensor {extra}"


def load_authors_checkpoint(path: Path, p: Profile) -> TwoStreamNet:
    """The profile's network with the file's weights, loaded strictly; InputError (one line) naming the
    first tensor that does not fit, or the profile the file belongs to."""
    state = read_state_dict(path)
    model = build_network(p)
    problem = first_mismatch(state, model.state_dict())
    if problem is not None:
        for other in PROFILES.values():
            if other.name != p.name and first_mismatch(state, build_network(other).state_dict()) is None:
                raise InputError(f"{path}: a {other.name} checkpoint, not {p.name} "
                                 f"(use --profile {other.name})")
        raise InputError(f"{path}: does not fit the {p.name} network ({p.kind}, ResNet-34, "
                         f"{len(p.classes)} classes): {problem}")
    model.load_state_dict(state, strict=True)
    return model.eval()


TRACE_SIZE = (32, 64)  # small: a paper-size forward costs seconds on a CPU


def verify_size(p: Profile) -> tuple[int, int]:
    """A small input allowed by the network and other than the traced one (the graph's size is dynamic):
    for PMF a multiple of 16 that 32 does not divide."""
    return (48, 80) if p.stride == 16 else (32, 96)


def compare_with_eager(model: TwoStreamNet, path: Path, size: tuple[int, int], seed: int = 1) -> dict:
    """ONNX Runtime's per-point labels and confidence against the eager network's softmax (what the
    authors' forward returns): argmax agreement and the largest probability difference. A fixed-canvas
    file labels the view inside a larger canvas (export.engine_labels)."""
    from epmf_ros.core.engine import Engine

    engine = Engine(path, warmup=False)
    lidar, rgb = random_inputs(model.config, *size, seed=seed)
    pixel = random_pixels(*size, seed=seed)
    with torch.no_grad():
        probabilities = model(lidar, rgb).lidar.softmax(dim=1)[0].flatten(1)[:, pixel]
    top, label = probabilities.max(dim=0)
    ort_label, ort_confidence = engine_labels(engine, lidar.numpy(), rgb.numpy(), pixel.numpy())
    return {
        "points": int(len(pixel)),
        "argmax_agreement": float((ort_label.astype(np.int64) == label.numpy()).mean()),
        "max_abs_diff": float(np.abs(ort_confidence - top.numpy()).max()),
        "confidence_range": [float(ort_confidence.min()), float(ort_confidence.max())],
    }


def import_checkpoint(path: Path, profile_name: str, out: Path, fixed_canvas: bool = False
                      ) -> tuple[TwoStreamNet, Profile]:
    """Read, load strictly, export with the profile's metadata; the loaded network for verification.
    `fixed_canvas`: one input shape per camera (InputContract.fixed_canvas) instead of the authors'
    canvases."""
    p = profile(profile_name)
    if fixed_canvas:
        p = replace(p, contract=replace(p.contract, fixed_canvas=True))
    model = load_authors_checkpoint(path, p)
    extra = {
        "classes": p.classes, "palette": p.palette, "lidar_mean": p.lidar_mean, "lidar_std": p.lidar_std,
        "image_mean": (0.0, 0.0, 0.0), "image_std": (1.0, 1.0, 1.0), "feature_frame": p.feature_frame,
        "stride": p.stride, "contract": p.contract, "preset": f"authors:{p.name}",
        "trained_on": f"{p.trained_on}; imported from {path.name}",
    }
    info = model_info(model, None, 17, extra, "paper")
    export(model, out, info, TRACE_SIZE)
    return model.eval(), p


# A faithful export of a paper-size net (ResNet-34 streams, ~70 convolutions) does not reproduce torch's
# float32 probabilities bit for bit: ONNX Runtime's kernels sum in another order, and with trained-looking
# weights the difference reaches 6.4e-4 and 7.0e-4 on the authors' two files (every argmax equal). 1e-3 is a
# tenth of a percentage point of confidence; 99.9 % argmax agreement lets the rare sampled point whose two
# best classes lie within that difference flip, while a wrong graph (a layer missing, a wrong input
# order) disagrees on most points.
MIN_ARGMAX_AGREEMENT = 0.999
MAX_PROBABILITY_DIFF = 1e-3


def verify_passed(result: dict) -> bool:
    """Whether compare_with_eager's figures show a faithful export (the limits above)."""
    return (result["argmax_agreement"] >= MIN_ARGMAX_AGREEMENT
            and result["max_abs_diff"] <= MAX_PROBABILITY_DIFF)


def run(args) -> int:
    """`epmf import`; with --verify, a file that fails verification is removed (never left to be used)."""
    from epmf_ros.base.outputs import output_file

    out = output_file(args.out, "--out")  # before the checkpoint is read and the graph traced
    model, p = import_checkpoint(Path(args.authors_checkpoint), args.profile, out, args.fixed_canvas)
    if not args.verify:
        print(f"wrote {out} ({p.name}: {p.kind}, {len(p.classes)} classes)")
        return 0
    try:
        result = compare_with_eager(model, out, verify_size(p))
    except BaseException:  # an error or Ctrl-C before the verdict: an unverified file is not left behind
        out.unlink(missing_ok=True)
        raise
    passed = verify_passed(result)
    if not passed:
        out.unlink(missing_ok=True)
    print(json.dumps({**result, "passed": passed}) if args.json else
          f"{'wrote' if passed else 'removed'} {out} ({p.name}); "
          f"ONNX Runtime vs eager softmax on {result['points']} "
          f"points: argmax agreement {result['argmax_agreement']:.5f} (limit {MIN_ARGMAX_AGREEMENT}), max "
          f"probability diff {result['max_abs_diff']:.3g} (limit {MAX_PROBABILITY_DIFF}): "
          f"{'ok' if passed else 'FAILED'}")
    return 0 if passed else 1
