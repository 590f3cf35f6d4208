"""The labelled and the class-filtered cloud keep the input's layout byte for byte (issue 33 item 1): every
input field in its order, padding gaps as they came, the byte order, an organised cloud's shape, with label
(uint16), confidence (float32) and rgb (float32-packed) appended."""

from __future__ import annotations

import numpy as np
import pytest

from epmf_ros.base.errors import InputError
from epmf_ros.core.class_filter import ClassFilter, class_indices, make_class_filter
from epmf_ros.core.fusion import Segmentation
from epmf_ros.ros.msgs.pointcloud import FLOAT32, UINT16, from_pointcloud2, make_header, unpack_rgb

pytest.importorskip("sensor_msgs")
from sensor_msgs.msg import PointCloud2, PointField  # noqa: E402

from epmf_ros.ros.outputs import Palette, labelled_cloud  # noqa: E402

# x, y, z at 0-11, a 4-byte gap, intensity at 16, ring (uint16) at 20, a 2-byte gap, time at 24: 28 bytes.
FIELDS = [("x", 0, FLOAT32), ("y", 4, FLOAT32), ("z", 8, FLOAT32), ("intensity", 16, FLOAT32),
          ("ring", 20, UINT16), ("time", 24, FLOAT32)]
STEP = 28
CLASSES = ("unlabelled", "car", "road", "building")
PALETTE = Palette([[0, 0, 0], [245, 150, 100], [255, 0, 255], [0, 200, 255]])


def input_cloud(width: int, height: int, big: bool, row_padding: int = 0, extra=()) -> PointCloud2:
    """A cloud of random bytes (gaps included) whose x, y, z are finite."""
    rng = np.random.default_rng(7)
    n = width * height
    order = ">" if big else "<"
    raw = rng.integers(1, 255, (n, STEP), dtype=np.uint8)
    xyz = rng.uniform(-20, 20, (n, 3)).astype(f"{order}f4")
    raw[:, :12] = xyz.view(np.uint8).reshape(n, 12)
    rows = raw.reshape(height, width * STEP)
    rows = np.hstack([rows, np.full((height, row_padding), 0xAB, np.uint8)])
    fields = [PointField(name=name, offset=offset, datatype=kind, count=1)
              for name, offset, kind in (*FIELDS, *extra)]
    return PointCloud2(header=make_header(123, "lidar"), height=height, width=width, fields=fields,
                       is_bigendian=big, point_step=STEP, row_step=width * STEP + row_padding,
                       data=rows.tobytes(), is_dense=True)


def segmentation(n: int) -> Segmentation:
    labels = (np.arange(n) % len(CLASSES)).astype(np.uint16)
    source = np.where(np.arange(n) % 5 == 0, -1, 0).astype(np.int16)
    labels[source < 0] = 0
    confidence = np.linspace(0.3, 1.0, n, dtype=np.float32) * (source >= 0)
    return Segmentation(labels=labels, confidence=confidence, views=(), source=source)


def input_bytes(msg: PointCloud2) -> np.ndarray:
    rows = np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.row_step)
    return rows[:, :msg.width * STEP].reshape(-1, STEP)


@pytest.mark.parametrize("width, height, big, row_padding", [(50, 1, False, 0), (10, 3, True, 6)])
def test_the_labelled_cloud_is_the_input_bytes_with_the_label_fields_appended(width, height, big,
                                                                              row_padding):
    msg = input_cloud(width, height, big, row_padding)
    seg = segmentation(width * height)
    out = labelled_cloud(msg, seg, PALETTE)
    # 28 input bytes, label at 28 (uint16), 2 zero bytes, confidence at 32, rgb at 36: 40 bytes a point.
    assert [(f.name, f.offset, f.datatype) for f in out.fields] == [
        *FIELDS, ("label", 28, UINT16), ("confidence", 32, FLOAT32), ("rgb", 36, FLOAT32)]
    assert (out.point_step, out.row_step, out.width, out.height) == (40, 40 * width, width, height)
    assert out.is_bigendian == big and out.is_dense and out.header.stamp == msg.header.stamp
    points = np.frombuffer(bytes(out.data), np.uint8).reshape(-1, 40)
    np.testing.assert_array_equal(points[:, :STEP], input_bytes(msg))
    assert not points[:, 30:32].any()
    order = ">" if big else "<"
    np.testing.assert_array_equal(points[:, 28:30].copy().view(f"{order}u2").ravel(), seg.labels)
    np.testing.assert_array_equal(points[:, 32:36].copy().view(f"{order}f4").ravel(), seg.confidence)
    colours = unpack_rgb(points[:, 36:40].copy().view(f"{order}f4").ravel().astype(np.float32))
    np.testing.assert_array_equal(colours, PALETTE.rgb[seg.labels])
    decoded = from_pointcloud2(out, extras=("ring", "time", "label"))  # any reader takes it as a cloud
    np.testing.assert_array_equal(decoded.extras["ring"], from_pointcloud2(msg, ("ring",)).extras["ring"])


def test_an_input_field_named_label_leaves_its_bytes_unnamed_and_the_nodes_label_wins():
    msg = input_cloud(8, 1, False, extra=[("label", 12, UINT16)])  # in the 4-byte gap
    out = labelled_cloud(msg, segmentation(8), PALETTE)
    names = [f.name for f in out.fields]
    assert names.count("label") == 1 and dict((f.name, f.offset) for f in out.fields)["label"] == 28
    points = np.frombuffer(bytes(out.data), np.uint8).reshape(-1, 40)
    np.testing.assert_array_equal(points[:, :STEP], input_bytes(msg))


def test_the_filtered_cloud_holds_the_chosen_classes_in_the_input_layout():
    msg = input_cloud(40, 1, False)
    seg = segmentation(40)
    keep = make_class_filter(CLASSES, ["car", "road"], None)
    rows = keep.mask(seg.labels, seg.seen)
    out = labelled_cloud(msg, seg, PALETTE, rows)
    decoded = from_pointcloud2(out, extras=("label",))
    assert set(decoded.extras["label"]) == {1, 2} and out.width == rows.sum() and out.height == 1
    points = np.frombuffer(bytes(out.data), np.uint8).reshape(-1, 40)
    np.testing.assert_array_equal(points[:, :STEP], input_bytes(msg)[rows])
    empty = labelled_cloud(msg, seg, PALETTE, np.zeros(40, bool))
    assert (empty.width, len(empty.data)) == (0, 0)


def test_class_names_resolve_to_indices_and_unknown_ones_name_the_nearest():
    np.testing.assert_array_equal(class_indices(["road", "car"], CLASSES, "k"), [2, 1])
    words = r"output.filtered.keep_classes: unknown class 'cars' \(did you mean 'car'\?\)"
    with pytest.raises(InputError, match=words):
        make_class_filter(CLASSES, ["cars"], None, source="rig.yaml")
    with pytest.raises(InputError, match="give one of them, not both"):
        make_class_filter(CLASSES, ["car"], ["road"])
    assert make_class_filter(CLASSES, None, None) is None


def test_drop_classes_and_the_unseen_points_side():
    labels = np.array([0, 1, 2, 3, 0, 1], np.uint16)
    seen = np.array([True, True, True, True, False, False])
    drop = make_class_filter(CLASSES, None, ["road"])
    np.testing.assert_array_equal(drop.mask(labels, seen), [True, True, False, True, False, False])
    unseen = ClassFilter(drop.passes, keep_unseen=True)
    np.testing.assert_array_equal(unseen.mask(labels, seen), [True, True, False, True, True, True])
