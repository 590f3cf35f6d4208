"""ROS messages <-> numpy: every PointCloud2 layout, image encodings, CameraInfo; rclpy and rosbags alike."""

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from epmf_ros.base.errors import InputError
from epmf_ros.core.geometry import Intrinsics
from epmf_ros.ros.msgs.camera_info import from_camera_info, make_camera_info
from epmf_ros.ros.msgs.image import from_compressed_image, from_image, make_compressed_image, make_image
from epmf_ros.ros.msgs.pointcloud import (
    FLOAT32,
    FLOAT64,
    UINT16,
    Field,
    build_cloud,
    from_pointcloud2,
    make_header,
    make_pointcloud2,
    pack_rgb,
    stamp_ns,
    unpack_rgb,
)


@pytest.fixture(scope="module")
def typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def cloud_msg(table: np.ndarray, fields, width=None, height=1, big=False, row_pad=0, dense=True):
    """A duck-typed PointCloud2 over a structured array."""
    width = len(table) // height if width is None else width
    step = table.dtype.itemsize
    rows = table.tobytes()
    if row_pad:
        rows = b"".join(rows[r * width * step:(r + 1) * width * step] + b"\0" * row_pad for r in range(height))
    return SimpleNamespace(height=height, width=width, fields=fields, is_bigendian=big, point_step=step,
                           row_step=width * step + row_pad, data=rows, is_dense=dense)


def random_points(n, seed=0):
    return np.random.default_rng(seed).normal(0, 10, (n, 4)).astype(np.float32)


def test_packed_xyzi_is_zero_copy():
    points = random_points(50)
    buffer = build_cloud({"x": points[:, 0], "y": points[:, 1], "z": points[:, 2], "intensity": points[:, 3]})
    msg = SimpleNamespace(height=1, width=50, fields=buffer.fields, is_bigendian=False, point_step=16,
                          row_step=800, data=np.frombuffer(buffer.data, np.uint8), is_dense=True)
    cloud = from_pointcloud2(msg)
    np.testing.assert_array_equal(cloud.points, points)
    assert np.shares_memory(cloud.points, msg.data)


@pytest.mark.parametrize("intensity", [np.float32, np.float64, np.uint16, np.uint8])
@pytest.mark.parametrize("big", [False, True])
def test_layouts_with_padding_and_byte_order(intensity, big):
    order = ">" if big else "<"
    dtype = np.dtype({"names": ["ring", "x", "y", "z", "intensity"],
                      "formats": [order + "u2", order + "f4", order + "f4", order + "f4",
                                  np.dtype(intensity).newbyteorder(order)],
                      "offsets": [0, 4, 8, 12, 20], "itemsize": 32})
    table = np.zeros(7, dtype)
    points = random_points(7)
    for k, name in enumerate("xyz"):
        table[name] = points[:, k]
    table["intensity"] = np.arange(7) * 3
    table["ring"] = np.arange(7)[::-1]
    code = {np.float32: FLOAT32, np.float64: FLOAT64, np.uint16: UINT16, np.uint8: 2}[intensity]
    fields = [Field("ring", 0, UINT16), Field("x", 4, FLOAT32), Field("y", 8, FLOAT32), Field("z", 12, FLOAT32),
              Field("intensity", 20, code)]
    cloud = from_pointcloud2(cloud_msg(table, fields, big=big), extras=["ring"])
    np.testing.assert_array_equal(cloud.points[:, :3], points[:, :3])
    np.testing.assert_array_equal(cloud.points[:, 3], np.arange(7) * 3)
    np.testing.assert_array_equal(cloud.extras["ring"], np.arange(7)[::-1])
    assert cloud.points.dtype == np.float32 and cloud.points.shape == (7, 4)


def test_organised_cloud_with_row_padding_and_nans():
    points = random_points(12)
    points[3, 0] = np.nan
    buffer = build_cloud({"x": points[:, 0], "y": points[:, 1], "z": points[:, 2]}, width=4, height=3)
    table = np.frombuffer(buffer.data, np.dtype({"names": ["x", "y", "z"], "formats": ["<f4"] * 3,
                                                 "offsets": [0, 4, 8], "itemsize": buffer.point_step}))
    cloud = from_pointcloud2(cloud_msg(table, buffer.fields, width=4, height=3, row_pad=5, dense=False))
    np.testing.assert_array_equal(cloud.points[:, :3], points[:, :3])  # NaN == NaN here
    assert (cloud.points[:, 3] == 0).all()  # no intensity field: zeros
    assert (cloud.width, cloud.height, cloud.is_dense) == (4, 3, False)


@pytest.mark.parametrize("mutate, message", [
    (lambda m: setattr(m, "fields", [f for f in m.fields if f.name != "y"]), "no 'y' field"),
    (lambda m: setattr(m, "data", m.data[:-1]), "data is"),
    (lambda m: setattr(m, "width", m.width + 1), "row_step 80 is less"),
    (lambda m: setattr(m, "height", 2), "data is"),
    (lambda m: setattr(m, "fields", m.fields[:1] + [Field("y", 14, FLOAT32)] + m.fields[2:]), "overruns"),
    (lambda m: setattr(m, "fields", m.fields[:3] + [Field("intensity", 12, 42)]), "unknown datatype"),
    (lambda m: setattr(m, "point_step", 0), "point_step"),
    (lambda m: setattr(m, "fields", m.fields[:1] + [Field("y", 2, FLOAT32)] + m.fields[2:]),
     "field 'y' .*bytes 2-5.* overlaps field 'x' .*bytes 0-3"),
    (lambda m: setattr(m, "fields", m.fields[:3] + [Field("", 12, FLOAT32)]), "field at offset 12 has an empty name"),
])
def test_bad_clouds_raise_one_line(mutate, message):
    points = random_points(5)
    buffer = build_cloud({"x": points[:, 0], "y": points[:, 1], "z": points[:, 2], "intensity": points[:, 3]})
    msg = SimpleNamespace(height=1, width=5, fields=list(buffer.fields), is_bigendian=False, point_step=16,
                          row_step=80, data=buffer.data, is_dense=True)
    mutate(msg)
    with pytest.raises(InputError, match=message) as error:
        from_pointcloud2(msg)
    assert "\n" not in str(error.value)


def test_missing_extra_field_raises():
    buffer = build_cloud({"x": np.zeros(2, np.float32), "y": np.zeros(2, np.float32), "z": np.zeros(2, np.float32)})
    msg = SimpleNamespace(height=1, width=2, fields=buffer.fields, is_bigendian=False, point_step=12,
                          row_step=24, data=buffer.data, is_dense=True)
    with pytest.raises(InputError, match="no 'label' field"):
        from_pointcloud2(msg, extras=["label"])


columns = st.dictionaries(
    st.sampled_from(["a", "b", "c", "d"]),
    st.sampled_from([np.int8, np.uint8, np.int16, np.uint16, np.int32, np.uint32, np.float32, np.float64]),
    min_size=1,
)


@settings(max_examples=60, deadline=None)
@given(columns, st.integers(0, 20))
def test_builder_round_trips_any_columns(kinds, n):
    rng = np.random.default_rng(n)
    data = {name: (rng.normal(0, 50, n)).astype(kind) for name, kind in kinds.items()}
    data.update(x=rng.normal(size=n).astype(np.float32), y=np.ones(n, np.float32), z=np.zeros(n, np.float32))
    buffer = build_cloud(data)
    for f in buffer.fields:  # natural alignment
        assert f.offset % np.dtype({1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
                                   [f.datatype]).itemsize == 0
    msg = SimpleNamespace(height=1, width=n, fields=buffer.fields, is_bigendian=False, point_step=buffer.point_step,
                          row_step=buffer.row_step, data=buffer.data, is_dense=True)
    cloud = from_pointcloud2(msg, extras=list(kinds))
    for name in kinds:
        np.testing.assert_array_equal(cloud.extras[name], data[name])
        assert cloud.extras[name].dtype == data[name].dtype


def test_rgb_packing_round_trips():
    colors = np.array([[255, 0, 0], [1, 2, 3], [0, 0, 255]], np.uint8)
    packed = pack_rgb(colors)
    assert packed.dtype == np.float32
    np.testing.assert_array_equal(unpack_rgb(packed), colors)
    assert packed.view(np.uint32)[0] == 0xFF0000


def test_rclpy_and_rosbags_messages_decode_the_same(typestore):
    points = random_points(30)
    labels = np.arange(30, dtype=np.uint16)
    buffer = build_cloud({"x": points[:, 0], "y": points[:, 1], "z": points[:, 2], "intensity": points[:, 3],
                          "label": labels, "confidence": np.full(30, 0.5, np.float32)})
    assert [f.name for f in buffer.fields][-2:] == ["label", "confidence"] and buffer.point_step == 24
    rclpy_msg = make_pointcloud2(buffer, make_header(1_500_000_123, "lidar"))
    bag_msg = make_pointcloud2(buffer, make_header(1_500_000_123, "lidar", typestore), typestore=typestore)
    raw = typestore.serialize_cdr(bag_msg, "sensor_msgs/msg/PointCloud2")
    bag_msg = typestore.deserialize_cdr(raw, "sensor_msgs/msg/PointCloud2")
    for msg in (rclpy_msg, bag_msg):
        cloud = from_pointcloud2(msg, extras=["label"])
        np.testing.assert_array_equal(cloud.points, points)
        np.testing.assert_array_equal(cloud.extras["label"], labels)
        assert stamp_ns(msg.header) == 1_500_000_123


def image_msg(pixels: np.ndarray, encoding: str, big=False, pad=0):
    h, w = pixels.shape[:2]
    row = pixels.reshape(h, -1).view(np.uint8).reshape(h, -1)
    data = np.hstack([row, np.zeros((h, pad), np.uint8)]).tobytes()
    return SimpleNamespace(height=h, width=w, encoding=encoding, is_bigendian=big, step=row.shape[1] + pad, data=data)


def test_image_encodings():
    rgb = np.random.default_rng(1).integers(0, 256, (4, 5, 3), dtype=np.uint8)
    np.testing.assert_array_equal(from_image(image_msg(rgb, "rgb8", pad=3)), rgb)
    np.testing.assert_array_equal(from_image(image_msg(rgb[:, :, ::-1].copy(), "bgr8")), rgb)
    rgba = np.concatenate([rgb, np.full((4, 5, 1), 7, np.uint8)], axis=2)
    np.testing.assert_array_equal(from_image(image_msg(rgba, "rgba8")), rgb)
    np.testing.assert_array_equal(from_image(image_msg(rgba[:, :, [2, 1, 0, 3]].copy(), "bgra8")), rgb)
    mono = rgb[:, :, 0].copy()
    np.testing.assert_array_equal(from_image(image_msg(mono, "mono8")), np.repeat(mono[:, :, None], 3, 2))
    wide = mono.astype(np.uint16) * 256 + 17
    for big in (False, True):
        pixels = wide.astype(">u2" if big else "<u2")
        np.testing.assert_array_equal(from_image(image_msg(pixels, "mono16", big=big))[:, :, 1], mono)


def test_bad_images_raise():
    rgb = np.zeros((4, 5, 3), np.uint8)
    with pytest.raises(InputError, match="encoding 'yuv422'"):
        from_image(image_msg(rgb, "yuv422"))
    msg = image_msg(rgb, "rgb8")
    msg.data = msg.data[:-2]
    with pytest.raises(InputError, match="data is"):
        from_image(msg)
    with pytest.raises(InputError, match="could not be decoded"):
        from_compressed_image(SimpleNamespace(format="jpeg", data=b"not a jpeg"))


def test_compressed_and_built_images(typestore):
    rgb = np.zeros((16, 24, 3), np.uint8)
    rgb[:, :12] = (200, 30, 10)
    header = make_header(5, "cam", typestore)
    png = make_compressed_image(rgb, header, "png", typestore=typestore)
    np.testing.assert_array_equal(from_compressed_image(png), rgb)
    jpeg = make_compressed_image(rgb, make_header(5, "cam"), "jpeg")
    assert np.abs(from_compressed_image(jpeg).astype(int) - rgb).max() < 40
    for ts in (None, typestore):
        msg = make_image(rgb, make_header(5, "cam", ts), "bgr8", typestore=ts)
        np.testing.assert_array_equal(from_image(msg), rgb)


@pytest.mark.parametrize("d, model, message", [
    ([0.1, 0.01, 0.0], "plumb_bob", "D has 3 values; plumb_bob takes 4, 5, 8, 12 or 14"),
    ([0.0] * 100, "rational_polynomial", "D has 100 values; rational_polynomial takes 4, 5, 8, 12 or 14"),
    ([0.1, float("nan"), 0.0, 0.0, 0.0], "plumb_bob", "D holds NaN or inf"),
    ([0.1, 0.0, 0.0, 0.0, 0.0], "equidistant", "D has 5 values; equidistant takes 4"),
])
def test_a_camera_info_with_a_d_opencv_cannot_use_is_refused(d, model, message):
    intrinsics = Intrinsics.from_k(np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]), 640, 480)
    msg = make_camera_info(intrinsics, make_header(0, "cam"))
    msg.d, msg.distortion_model = d, model
    with pytest.raises(InputError, match=message):
        from_camera_info(msg, "camera front: CameraInfo")
    msg.d = []  # no distortion given: fine with any model
    assert from_camera_info(msg).D.size == 0


def test_camera_info(typestore):
    intrinsics = Intrinsics.from_k(np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]), 640, 480)
    for ts in (None, typestore):
        back = from_camera_info(make_camera_info(intrinsics, make_header(0, "cam", ts), ts))
        np.testing.assert_array_equal(back.P, intrinsics.P)
        assert (back.width, back.height) == (640, 480)
    zero = SimpleNamespace(k=[0.0] * 9, p=[0.0] * 12, r=[0.0] * 9, d=[], width=640, height=480,
                           distortion_model="plumb_bob")
    with pytest.raises(InputError, match="all zero"):
        from_camera_info(zero)
    only_k = SimpleNamespace(**{**vars(zero), "k": intrinsics.K.reshape(-1).tolist()})
    np.testing.assert_array_equal(from_camera_info(only_k).P, intrinsics.P)
