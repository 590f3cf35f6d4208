"""Issue 26, defect 15: the pictures say what they show. confusion.png tells classes absent from the ground
truth from classes never predicted right, the simulator preview's captions read once, and the overlay carries
its depth colour scale."""

from __future__ import annotations

import numpy as np

from epmf_ros.base.image_files import read_image
from epmf_ros.tools.cli import main

from .conftest import CONFIG
from .ros_helpers import points


def test_a_caption_on_a_bright_image_has_its_outline_under_its_letters():
    """The outline used to be drawn thicker, and OpenCV advances thicker text further: on a bright sky its
    letters ran ahead of the white ones and read twice ("returnss")."""
    from epmf_ros.sim.preview import caption

    bright = np.full((40, 700, 3), 200, np.uint8)
    out = caption(bright, "LiDAR ground truth, 18651 returns in view")
    dark = np.flatnonzero((out < 60).all(axis=2).any(axis=0))
    white = np.flatnonzero((out > 240).all(axis=2).any(axis=0))
    assert len(white) and white.max() - white.min() > 200
    assert dark.max() <= white.max() + 2 and dark.min() >= white.min() - 2


def test_confusion_rows_of_classes_absent_from_the_ground_truth_are_masked_and_named():
    from epmf_ros.evaluation.report import confusion_panel

    names = ("unlabeled", "car", "road", "tree")
    confusion = np.zeros((4, 4), np.int64)
    confusion[1, 2] = 10  # every car predicted road: recall 0, a real row
    confusion[2, 2] = 30  # road right
    values, rows = confusion_panel(confusion, names)  # tree never in the ground truth
    assert rows == ["car", "road", "tree (absent)"]
    assert values.mask[2].all() and not values.mask[:2].any()
    # columns are the predicted classes, unlabelled first
    assert values[0, 2] == 1.0 and values[0, 1] == 0.0 and values[1, 2] == 1.0


def test_confusion_png_draws_absent_rows_in_grey_not_the_colour_of_zero(tmp_path):
    from epmf_ros.evaluation.report import plot_confusion

    class Acc:  # the one field plot_confusion reads
        overall = np.array([[0, 0, 0], [0, 0, 10], [0, 0, 0]])

    plot_confusion({"m": Acc()}, ("unlabeled", "car", "road"), tmp_path / "c.png")
    image = read_image(tmp_path / "c.png")
    greyish = (np.abs(image.astype(int) - 211).max(axis=2) <= 3).sum()  # matplotlib's lightgrey, 211
    assert greyish > 500


def test_the_overlay_carries_a_depth_colour_scale_from_near_red_to_far_blue(tmp_path, capsys):
    cloud = points(0, 3000).astype(np.float32)
    (tmp_path / "p.bin").write_bytes(cloud.tobytes())
    rig = CONFIG / "synthetic.yaml"
    assert main(["overlay", "--rig", str(rig), "--points", str(tmp_path / "p.bin"), "--out", str(tmp_path / "o")]) == 0
    from epmf_ros.core.rig import load_rig

    camera = load_rig(rig).cameras[0]
    picture = read_image(tmp_path / "o" / f"{camera.name}.png")
    assert picture.shape[1] == camera.intrinsics.width and picture.shape[0] > camera.intrinsics.height
    bar = picture[camera.intrinsics.height:]
    row = bar[bar.shape[0] // 3]  # the colour band, above the tick labels
    near, far = row[2].astype(int), row[-3].astype(int)
    assert near[0] > 100 and near[1] < 50 and near[2] < 50  # red (JET's dark end)
    assert far[2] > 100 and far[0] < 50  # blue
