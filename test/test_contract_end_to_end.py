"""A model carrying the nuScenes EPMF contract, run end to end on the real nuScenes frame: through the
engine and the pipeline (the node's and eval's path), and shown by `epmf overlay --model`.

The network is the `small` preset (untrained, 17 classes) so the test stays fast; the paper-size import is
test_authors_import.py's."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import asdict

import cv2
import numpy as np
import pytest

pytest.importorskip("torch")

from epmf_ros.core.engine import Engine  # noqa: E402
from epmf_ros.core.frame import Frame  # noqa: E402
from epmf_ros.core.fusion import FusionPipeline  # noqa: E402
from epmf_ros.core.profiles import PROFILES  # noqa: E402
from epmf_ros.core.rig import load_rig  # noqa: E402

from .conftest import CONFIG, REPO  # noqa: E402

NUSCENES = "nuscenes_n015_1532402927"
CAMERAS = ("CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_RIGHT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_FRONT_LEFT")


@pytest.fixture(scope="module")
def contract_model(tmp_path_factory):
    import torch

    from epmf_ros.nn.export import export, model_info
    from epmf_ros.nn.models import build_model
    from epmf_ros.nn.presets import preset

    p = PROFILES["nuscenes-epmf"]
    torch.manual_seed(0)
    model = build_model("epmf", preset("small", len(p.classes))).eval()
    extra = {**{k: v for k, v in asdict(p).items() if k in ("classes", "palette", "lidar_mean", "lidar_std",
                                                             "feature_frame", "stride")},
             "contract": p.contract, "image_mean": (0.0, 0.0, 0.0), "image_std": (1.0, 1.0, 1.0)}
    path = tmp_path_factory.mktemp("contract") / "small_nuscenes_contract.onnx"
    export(model, path, model_info(model, None, 17, extra, "small"), (64, 128))
    return path


def _frame(realdata, rig):
    folder = realdata / NUSCENES
    points = np.fromfile(folder / "LIDAR_TOP.bin", dtype=np.float32).reshape(-1, 5)[:, :4]
    views = {c.name: c.view(cv2.imread(str(folder / f"{c.name}.jpg"))[:, :, ::-1].copy()) for c in rig.cameras}
    return Frame(points, views)


def test_the_pipeline_labels_every_point_the_contract_keeps_with_the_models_classes(realdata, contract_model):
    rig = load_rig(CONFIG / "nuscenes.yaml")
    assert not rig.classes_given  # the 17 classes come from the model
    engine = Engine(contract_model, threads=1)
    assert len(engine.info.classes) == 17
    seg = FusionPipeline(rig, engine)(_frame(realdata, rig))
    assert (seg.confidence > 0).sum() == 26_288
    assert seg.labels.max() < 17
    assert [v.camera for v in seg.views] == list(CAMERAS)


def test_overlay_shows_what_the_model_keeps_and_its_canvas(realdata, contract_model, tmp_path):
    folder = realdata / NUSCENES
    images = [f"--image={name}={folder / (name + '.jpg')}" for name in CAMERAS]
    result = subprocess.run(
        [sys.executable, "-m", "epmf_ros.tools.cli", "overlay", "--rig", str(CONFIG / "nuscenes.yaml"), "--points",
         str(folder / "LIDAR_TOP.bin"), "--point-columns", "5", *images, "--model", str(contract_model),
         "--out", str(tmp_path), "--json"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["in_any_view"] == 26_288 and report["in_two_or_more"] == 9_060
    assert report["model"]["keep"] == "sector" and report["model"]["canvas"] == "points"
    front = report["cameras"]["CAM_FRONT"]
    assert front["crop"] == {"row": 95, "col": -53, "height": 512, "width": 1088}
    assert front["image"] == {"height": 450, "width": 960} and front["resize"] == [0.5, 0.6]
    assert report["cameras"]["CAM_BACK"]["image"] == {"height": 900, "width": 1600}
    picture = cv2.imread(str(tmp_path / "CAM_FRONT.png"))
    from epmf_ros.tools.overlay import depth_scale

    scale = len(depth_scale(1088))  # the depth colour scale under the picture
    assert picture.shape[:2] == (95 + 512 + scale, 1088)  # the image and the canvas beyond it, black there
    assert not picture[:92, :50].any()  # left of the image, above the canvas (and its outline): black


def test_overlay_refuses_a_rig_whose_cameras_the_model_does_not_know(realdata, contract_model, tmp_path):
    frame = realdata / "kitti_000008"
    result = subprocess.run(
        [sys.executable, "-m", "epmf_ros.tools.cli", "overlay", "--rig", str(CONFIG / "kitti.yaml"), "--points",
         str(frame / "velodyne.bin"), "--model", str(contract_model), "--out", str(tmp_path)],
        cwd=REPO, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and "image_2" in result.stderr
