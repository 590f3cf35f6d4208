"""`epmf import`: the authors' released file format (a bare state_dict with their parameter names) into one
ONNX file with the profile's classes and input contract; ONNX Runtime against the eager network's softmax;
every wrong file a one-line error and exit 2.

The paper-size networks are built once per module (about 10 s for both profiles on the 2-core machine)."""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("onnx")

from epmf_ros.core.engine import Engine  # noqa: E402
from epmf_ros.core.labels import CLASS_NAMES, NUSCENES_CLASS_COLORS, NUSCENES_CLASS_NAMES  # noqa: E402
from epmf_ros.nn.authors import PROFILES, random_authors_state_dict, verify_size  # noqa: E402
from epmf_ros.tools.cli import main  # noqa: E402

from .conftest import REPO  # noqa: E402


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Per profile: the authors-format .pth (nuScenes' with DataParallel's `module.` prefix), its state_dict,
    the imported ONNX model and what `--verify --json` printed: ONNX Runtime's per-point labels and
    confidence against the eager network's softmax on the same random inputs."""
    root = tmp_path_factory.mktemp("authors")
    made = {}
    for i, (name, prefix) in enumerate((("semantickitti-pmf", ""), ("nuscenes-epmf", "module."))):
        state = random_authors_state_dict(name, seed=i)
        pth = root / f"{name}.pth"
        torch.save({prefix + k: v for k, v in state.items()}, pth)
        onnx_path = root / f"{name}.onnx"
        stdout = io.StringIO()
        with contextlib.redirect_stdout(stdout):
            rc = main(["import", "--authors-checkpoint", str(pth), "--profile", name, "--out", str(onnx_path),
                       "--verify", "--json"])
        made[name] = (pth, state, onnx_path, rc, json.loads(stdout.getvalue().strip().splitlines()[-1]))
    return made


@pytest.mark.parametrize("name", ["semantickitti-pmf", "nuscenes-epmf"])
def test_imported_graph_labels_equal_the_eager_argmax(files, name):
    *_, rc, result = files[name]
    assert rc == 0
    assert result["points"] == verify_size(PROFILES[name])[0] * verify_size(PROFILES[name])[1] // 4
    # Exact on any processor: these seeded inputs' top-two margins are >= 3.9e-3, far above the <= 1e-5
    # that ORT and eager torch differ by (checked below), so rounding cannot flip an argmax.
    assert result["argmax_agreement"] == 1.0
    assert result["max_abs_diff"] <= 1e-5
    low, high = result["confidence_range"]
    assert high - low > 0.05  # the probabilities spread: the comparison means something


def test_imported_metadata_carries_classes_and_contract(files):
    pmf = Engine(files["semantickitti-pmf"][2], warmup=False).info
    assert pmf.kind == "pmf" and pmf.classes == CLASS_NAMES and pmf.stride == 16
    assert pmf.contract.keep == "kitti" and pmf.contract.canvas == "image" and pmf.contract.pad_multiple == 16
    assert pmf.contract.image_scaling == "unit" and pmf.image_mean == (0.0, 0.0, 0.0)
    assert pmf.feature_frame == "lidar" and pmf.lidar_mean == (12.12, 10.88, 0.23, -1.04, 0.21)
    nus = Engine(files["nuscenes-epmf"][2], warmup=False).info
    assert nus.kind == "epmf" and nus.classes == NUSCENES_CLASS_NAMES and len(nus.classes) == 17
    assert nus.palette == NUSCENES_CLASS_COLORS
    assert nus.feature_frame == "camera" and nus.contract.depth_origin == "camera"
    assert nus.contract.keep == "sector" and nus.contract.canvas == "points" and nus.contract.pad_multiple == 64
    assert nus.contract.pixel_winner == "last"
    assert nus.contract.camera("CAM_BACK").resize == (1.0, 1.0)
    assert nus.contract.camera("CAM_FRONT").resize == (0.5, 0.6)
    assert {c.name: c.half_angle for c in nus.contract.cameras} == {
        "CAM_FRONT": 35.0, "CAM_FRONT_RIGHT": 40.0, "CAM_BACK_RIGHT": 45.0, "CAM_BACK": 50.0,
        "CAM_BACK_LEFT": 45.0, "CAM_FRONT_LEFT": 40.0}


def test_a_fixed_canvas_import_labels_a_view_inside_a_larger_canvas_as_the_eager_network(files, tmp_path, capsys):
    """--fixed-canvas writes format 5 (the graph takes each view's extent); --verify then gives it the view
    inside a larger canvas with its extent, against the eager network on the view alone."""
    out = tmp_path / "fixed.onnx"
    assert main(["import", "--authors-checkpoint", str(files["nuscenes-epmf"][0]), "--profile", "nuscenes-epmf",
                 "--out", str(out), "--fixed-canvas", "--verify", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["passed"] and result["argmax_agreement"] == 1.0 and result["max_abs_diff"] <= 1e-5
    info = Engine(out, warmup=False).info
    assert info.format == 5 and info.contract.fixed_canvas and info.input_names[-1] == "extent"


def _wrong_files(files, root):
    """(file, profile, words the one-line error must hold)."""
    pmf_pth, pmf_state, *_ = files["semantickitti-pmf"]
    nus_pth, *_ = files["nuscenes-epmf"]
    text = root / "notes.pth"
    text.write_text("not a checkpoint\n")
    wrapped = root / "checkpoint.pth"
    torch.save({"model": {"w": torch.zeros(1)}, "optimizer": {}, "epoch": 3}, wrapped)
    listed = root / "list.pth"
    torch.save([torch.zeros(1)], listed)
    first = next(iter(pmf_state))
    # Small files: the check stops at the first tensor that does not fit, in the network's order.
    reshaped = root / "reshaped.pth"
    torch.save({first: torch.zeros(2, 2)}, reshaped)
    missing_name = list(pmf_state)[10]
    missing = root / "missing.pth"
    torch.save(dict(list(pmf_state.items())[:10]), missing)
    extra = root / "extra.pth"
    torch.save({**pmf_state, "head.weight": torch.zeros(1)}, extra)
    return [
        (root / "absent.pth", "semantickitti-pmf", ["not found"]),
        (text, "semantickitti-pmf", ["not a PyTorch checkpoint"]),
        (wrapped, "semantickitti-pmf", ["not a bare state_dict", "best_IOU_model.pth"]),
        (listed, "semantickitti-pmf", ["not a state_dict"]),
        (reshaped, "semantickitti-pmf", [first, "[2, 2]"]),
        (missing, "semantickitti-pmf", ["missing tensor", missing_name]),
        (extra, "semantickitti-pmf", ["unexpected tensor head.weight"]),
        (pmf_pth, "nuscenes-epmf", ["a semantickitti-pmf checkpoint", "--profile semantickitti-pmf"]),
        (nus_pth, "semantickitti-pmf", ["a nuscenes-epmf checkpoint", "--profile nuscenes-epmf"]),
    ]


def test_each_wrong_file_exits_2_with_one_line_naming_the_problem(files, tmp_path, capsys):
    for path, name, words in _wrong_files(files, tmp_path):
        rc = main(["import", "--authors-checkpoint", str(path), "--profile", name, "--out", str(tmp_path / "x.onnx")])
        err = capsys.readouterr().err
        assert rc == 2, (path, err)
        assert len(err.strip().splitlines()) == 1, err
        for word in words:
            assert word in err, (word, err)
    assert not (tmp_path / "x.onnx").exists()


def test_the_command_line_exits_2_on_a_wrong_file(tmp_path):
    bad = tmp_path / "bad.pth"
    bad.write_bytes(b"\x00" * 16)
    result = subprocess.run([sys.executable, "-m", "epmf_ros.tools.cli", "import", "--authors-checkpoint", str(bad),
                             "--profile", "nuscenes-epmf", "--out", str(tmp_path / "m.onnx")],
                            cwd=REPO, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and "not a PyTorch checkpoint" in result.stderr


# --- issue 26, defect 3: the verify tolerance of paper-size nets, and no file left by a failed verify -------

@pytest.mark.parametrize("agreement, diff, passed", [
    (1.0, 6.4e-4, True),  # the authors' KITTI file, measured: refused against the old 1e-5 limit
    (1.0, 7.0e-4, True),  # the authors' nuScenes file
    (0.9995, 1e-4, True),
    (0.998, 1e-4, False),  # labels differ on more than one point in a thousand
    (1.0, 2e-3, False),
])
def test_verify_accepts_the_float32_differences_of_a_faithful_paper_size_export(agreement, diff, passed):
    from epmf_ros.nn.authors import verify_passed

    assert verify_passed({"argmax_agreement": agreement, "max_abs_diff": diff}) is passed


def test_a_failed_verify_leaves_no_onnx_file(files, tmp_path, monkeypatch, capsys):
    from epmf_ros.nn import authors

    pth = files["semantickitti-pmf"][0]
    real = authors.compare_with_eager

    def disagreeing(*args, **kwargs):  # the real comparison, then its figures as a wrong graph would give them
        return {**real(*args, **kwargs), "argmax_agreement": 0.5}

    monkeypatch.setattr(authors, "compare_with_eager", disagreeing)
    out = tmp_path / "pmf.onnx"
    assert main(["import", "--authors-checkpoint", str(pth), "--profile", "semantickitti-pmf", "--out", str(out),
                 "--verify"]) == 1
    assert not out.exists() and list(tmp_path.iterdir()) == []
    assert "FAILED" in capsys.readouterr().out
