"""The authors' two input contracts on real frames (../shared/realdata), against figures measured
independently with the authors' rules re-implemented (shared/reference/AUTHORS-CHECKPOINTS.md, sections 4-5).
The counts and windows are exact: geometry of stored inputs, the same on every processor (test_realdata.py)."""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from epmf_ros.core.frame import Frame
from epmf_ros.core.fusion import FusionPipeline
from epmf_ros.core.profiles import PROFILES, profile_info
from epmf_ros.core.rig import load_rig

from .conftest import CONFIG

NUSCENES = "nuscenes_n015_1532402927"


def _pipeline(rig_file: str, profile: str) -> FusionPipeline:
    return FusionPipeline(load_rig(CONFIG / rig_file), SimpleNamespace(info=profile_info(PROFILES[profile])))


@pytest.fixture(scope="module")
def nuscenes_inputs():
    from .conftest import REALDATA

    if not REALDATA.is_dir():
        pytest.skip(f"real frames not found at {REALDATA}")
    pipeline = _pipeline("nuscenes.yaml", "nuscenes-epmf")
    folder = REALDATA / NUSCENES
    points = np.fromfile(folder / "LIDAR_TOP.bin", dtype=np.float32).reshape(-1, 5)[:, :4]
    views = {c.name: c.view(cv2.imread(str(folder / f"{c.name}.jpg"))[:, :, ::-1].copy())
             for c in pipeline.rig.cameras}
    frame = Frame(points, views)
    return pipeline, frame, {inputs.camera: inputs for inputs in pipeline.prepare(frame)}


def test_nuscenes_sectors_predict_26288_points_9060_in_two_or_more(nuscenes_inputs):
    pipeline, frame, inputs = nuscenes_inputs
    seen = np.zeros(len(frame.points), dtype=int)
    for view in inputs.values():
        seen[view.index] += 1
    assert len(frame.points) == 34_688
    assert (seen >= 1).sum() == 26_288 and (seen >= 2).sum() == 9_060
    assert {name: len(v.index) for name, v in inputs.items()} == {
        "CAM_FRONT": 4263, "CAM_FRONT_RIGHT": 5098, "CAM_BACK_RIGHT": 6517, "CAM_BACK": 5670,
        "CAM_BACK_LEFT": 7722, "CAM_FRONT_LEFT": 6078}
    assert np.array_equal(pipeline.coverage(frame), seen >= 1)  # what `epmf eval` scores


def test_nuscenes_canvases_are_the_points_boxes_padded_to_64(nuscenes_inputs):
    _, _, inputs = nuscenes_inputs
    front = inputs["CAM_FRONT"]
    # The box of rows 95..605 and columns -41..1021 of the 450 x 960 resized image, padded to 512 x 1088.
    assert (front.window.row, front.window.height, front.window.width) == (95, 512, 1088)
    assert front.window.col == -41 - (1088 - 1063) // 2
    assert (inputs["CAM_BACK"].window.height, inputs["CAM_BACK"].window.width) == (960, 1984)  # not resized
    for view in inputs.values():
        assert view.window.height % 64 == 0 and view.window.width % 64 == 0
        assert view.rgb.min() >= 0 and view.rgb.max() <= 1  # RGB / 255, black outside the image
    # Canvas columns left of the image are black; the image itself shows inside the box.
    assert np.all(front.rgb[0, :, :, : 53 - 1] == 0) and front.rgb[0, :, 10:400, 100:900].mean() > 0.1


def test_kitti_pmf_profile_keeps_every_point_and_pads_375_x_1242_to_384_x_1248(realdata):
    pipeline = _pipeline("kitti.yaml", "semantickitti-pmf")
    folder = realdata / "kitti_000008"
    points = np.fromfile(folder / "velodyne.bin", dtype=np.float32).reshape(-1, 4)
    image = cv2.imread(str(folder / "image_2.png"))[:, :, ::-1].copy()
    (view,) = pipeline.prepare(Frame(points, {"image_2": pipeline.rig.cameras[0].view(image)}))
    assert len(view.index) == len(points) == 17_238
    assert (view.window.row, view.window.col, view.window.height, view.window.width) == (-4, -3, 384, 1248)
    assert np.allclose(view.rgb[0, :, 4:379, 3:1245], image.transpose(2, 0, 1) / 255.0, atol=1e-6)
    assert np.all(view.rgb[0, :, :4] == 0) and np.all(view.rgb[0, :, 379:] == 0)
