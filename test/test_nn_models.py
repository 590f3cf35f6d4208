"""The networks against the authors' model: parameter counts, state-dict names and shapes, FLOPs, and the
shapes of what the forwards return."""

from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from epmf_ros.nn.flops import count  # noqa: E402
from epmf_ros.nn.models import InferenceNet, build_model, parameter_count  # noqa: E402
from epmf_ros.nn.presets import NetConfig, preset  # noqa: E402

STATE_DICT_TSV = Path(__file__).resolve().parents[1] / ".." / "shared" / "reference" / "epmf_r34_state_dict.tsv"


def _close(value: float, target: float, tolerance: float) -> bool:
    return abs(value - target) <= tolerance * target


@pytest.mark.parametrize(
    ("kind", "inference_m", "training_m"),
    [("epmf", 34.20, 43.86), ("pmf", 36.28, 36.42)],
)
def test_paper_parameter_counts_match_the_authors(kind, inference_m, training_m):
    model = build_model(kind, preset("paper"))
    assert _close(parameter_count(InferenceNet(model)) / 1e6, inference_m, 0.005)
    assert _close(parameter_count(model) / 1e6, training_m, 0.005)


def test_paper_state_dict_names_and_shapes_match_the_authors():
    if not STATE_DICT_TSV.is_file():
        pytest.skip(f"reference listing not found: {STATE_DICT_TSV}")
    reference = {}
    for line in STATE_DICT_TSV.read_text().splitlines():
        if line.startswith("#") or not line.strip():
            continue
        name, shape = line.split("\t")
        reference[name] = () if shape == "scalar" else tuple(int(s) for s in shape.split("x"))
    ours = {name: tuple(t.shape) for name, t in build_model("epmf", preset("paper")).state_dict().items()}
    assert ours == reference


def test_paper_flops_match_the_authors_count():
    """Our graph is 416.8 GFLOP at 320 x 1280 (the paper's 418.0). The authors' 461.4 also counts, in each
    sparse-invariant conv, a normaliser convolution of the same size that their model computes and then
    discards; we skip it, and adding its cost back must give their figure."""
    report = count("epmf", preset("paper"), 320, 1280)
    assert _close(report.inference_gflop, 416.8, 0.01)
    sparse = sum(gflop for name, gflop in report.per_module_gflop.items()
                 if "downCntx" in name and name.endswith(".conv"))
    assert _close(report.inference_gflop + sparse, 461.4, 0.02)
    assert _close(count("epmf", preset("paper"), 256, 1024).inference_gflop + sparse * 0.64, 295.3, 0.02)


def test_pmf_flops_match_the_authors_count():
    assert _close(count("pmf", preset("paper"), 320, 1280).inference_gflop, 735.5, 0.02)


def test_small_preset_fits_the_real_time_budget():
    report = count("epmf", preset("small"), 256, 1248)
    assert report.inference_gflop <= 12.0


@pytest.mark.parametrize("kind", ["epmf", "pmf", "lidar_only"])
def test_forward_shapes(kind):
    config = NetConfig(camera_depth=18, camera_width=8, lidar_width=8, classes=7)
    model = build_model(kind, config).eval()
    lidar, rgb = torch.randn(2, 5, 64, 96), torch.randn(2, 3, 64, 96)
    with torch.no_grad():
        out = model(lidar, rgb)
        label, confidence = InferenceNet(model).dense(lidar, rgb)
    assert out.lidar.shape == (2, 7, 64, 96)
    assert (out.camera is None) == (kind == "lidar_only")
    if out.camera is not None:
        assert out.camera.shape == (2, 7, 64, 96)
    assert label.shape == confidence.shape == (2, 64, 96)
    assert torch.equal(label.long(), out.lidar.argmax(1))
    assert torch.allclose(confidence, torch.softmax(out.lidar, 1).amax(1))


def test_resnet50_camera_stream_builds():
    model = build_model("epmf", NetConfig(camera_depth=50, camera_width=8, lidar_width=8))
    assert model.camera_stream_encoder.feature_channels == [32, 64, 128, 256]
    with torch.no_grad():
        out = model.eval()(torch.randn(1, 5, 32, 64), torch.randn(1, 3, 32, 64))
    assert out.camera.shape == (1, 20, 32, 64)


POINT_HEAD_CONFIGS = {
    "epmf": NetConfig(camera_depth=18, camera_width=8, lidar_width=8, classes=7),
    "epmf stride 2": NetConfig(camera_depth=18, camera_width=8, lidar_width=8, classes=7, input_stride=2),
    "small-like": NetConfig(camera_depth=18, camera_width=8, lidar_width=8, classes=7, input_stride=2,
                            camera_stem_kernel=3, lidar_stem="conv"),
}


@pytest.mark.parametrize(("kind", "name"), [("epmf", "epmf"), ("epmf", "epmf stride 2"), ("epmf", "small-like"),
                                            ("pmf", "epmf"), ("pmf", "small-like"), ("lidar_only", "small-like")])
def test_point_labels_are_the_training_forward_at_their_pixels(kind, name):
    """The deployed graph reads each point's feature from before the last PixelShuffle and the 2 x 2 repeat:
    its labels and confidences must be the training forward's (full-resolution logits) at those pixels."""
    torch.manual_seed(0)
    model = build_model(kind, POINT_HEAD_CONFIGS[name]).eval()
    for module in model.modules():  # non-trivial BN, so that a wrong channel would show
        if isinstance(module, torch.nn.BatchNorm2d):
            torch.nn.init.uniform_(module.weight, 0.5, 1.5)
            torch.nn.init.normal_(module.bias, 0.0, 0.3)
    lidar = torch.randn(2, 5, 64, 128) * (torch.rand(2, 1, 64, 128) < 0.3)
    rgb = torch.randn(2, 3, 64, 128)
    pixel = torch.randint(0, 64 * 128, (2, 500))
    with torch.no_grad():
        logits = model(lidar, rgb).lidar.flatten(2)
        label, confidence = InferenceNet(model)(lidar, rgb, pixel)
    expected = torch.stack([logits[b][:, pixel[b]] for b in range(2)])  # (B, S, N)
    assert torch.equal(label.long(), expected.argmax(1))
    assert torch.allclose(confidence, torch.softmax(expected, 1).amax(1), atol=1e-6)


def test_network_settings_are_checked():
    with pytest.raises(ValueError, match="camera_stem_kernel"):
        NetConfig(camera_stem_kernel=4)
    with pytest.raises(ValueError, match="lidar_stem"):
        NetConfig(lidar_stem="dense")
    with pytest.raises(ValueError, match="input_stride 2 only"):
        build_model("lidar_only", NetConfig(lidar_width=8, lidar_stem="conv"))


@pytest.mark.parametrize("config", [NetConfig(lidar_width=8),
                                    NetConfig(lidar_width=8, input_stride=2, lidar_stem="conv")],
                         ids=["context", "conv stem"])
def test_sparse_contextual_blocks_keep_empty_pixels_empty(config):
    """Far from any point, the sparse-invariant contextual blocks output exactly zero (no bias leaks)."""
    stream = build_model("lidar_only", config).lidar_stream.eval()
    x = torch.zeros(1, 5, 128, 128)
    x[0, :, 5, 5] = 1.0
    with torch.no_grad():
        out = stream.downCntx3(stream.downCntx2(stream.downCntx(x)))
    assert out[..., 16:, 16:].abs().max() == 0
    assert out[..., :6, :6].abs().max() > 0


@pytest.mark.parametrize(("kind", "name"), [("epmf", "epmf"), ("epmf", "small-like"), ("pmf", "epmf"),
                                            ("lidar_only", "small-like")])
def test_a_view_inside_a_larger_canvas_labels_as_the_view_alone(kind, name):
    """A fixed canvas (InputContract.fixed_canvas) holds the view at its top left, zeros beyond: with the
    view's extent the network must label it as it labels the view alone (96 x 160 in 192 x 288; 96 is no
    multiple of 64, so the deepest maps hold a cell that is partly the view's)."""
    from epmf_ros.nn.export import calibrated_random_model, random_inputs

    config = POINT_HEAD_CONFIGS[name]
    model = calibrated_random_model(kind, config, seed=0)
    net = InferenceNet(model, fixed_canvas=True).eval()
    lidar, rgb = random_inputs(config, 96, 160, seed=1)
    big_lidar, big_rgb = torch.zeros(1, 5, 192, 288), torch.zeros(1, 3, 192, 288)
    big_lidar[..., :96, :160], big_rgb[..., :96, :160] = lidar, rgb
    pixel = torch.arange(96 * 160)[None]
    with torch.no_grad():
        alone = net(lidar, rgb, pixel)
        inside = net(big_lidar, big_rgb, pixel // 160 * 288 + pixel % 160, torch.tensor([[96, 160]]))
        unmasked = net(big_lidar, big_rgb, pixel // 160 * 288 + pixel % 160)
    # Other sizes may take other kernels: a near-tie may flip on another processor, hence not all.
    assert (alone[0] == inside[0]).float().mean() >= 0.999 and torch.allclose(alone[1], inside[1], atol=1e-4)
    assert (alone[0] != unmasked[0]).float().mean() > 0.05  # without the extent the padding shows
    with pytest.raises(ValueError, match="fixed_canvas=True"):
        InferenceNet(model)(lidar, rgb, pixel, torch.tensor([[96, 160]]))
