"""The message decoders under arbitrary input: every PointCloud2, Image, CompressedImage and CameraInfo either
decodes or raises InputError, nothing else escapes, and nothing allocates more than a bound derived from the
message's own byte length (a message cannot make the node allocate in proportion to a size it merely claims)."""

from __future__ import annotations

import tracemalloc
from types import SimpleNamespace

import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from epmf_ros.base.errors import InputError
from epmf_ros.ros.msgs.camera_info import from_camera_info
from epmf_ros.ros.msgs.image import ENCODINGS, from_compressed_image, from_image
from epmf_ros.ros.msgs.pointcloud import from_pointcloud2

SLACK = 1 << 20  # bytes any decode may take regardless of size (dtype objects, small temporaries)
FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# Sizes a hostile message may claim: small, off by one, and absurd.
claims = st.one_of(st.integers(-2, 40), st.sampled_from([2**16, 2**31 - 1, 2**31, 2**32 - 1, 2**32, 2**63 - 1]))


def decoded_within(decode, msg, nbytes: int, per_byte: int):
    """Run `decode(msg)`: its result, or the InputError it raised; fails on any other exception and when the
    peak traced allocation exceeds per_byte x the message's byte length + SLACK."""
    tracemalloc.start()
    try:
        result = decode(msg)
    except InputError as error:
        result = error
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert peak <= per_byte * nbytes + SLACK, f"{decode.__name__} allocated {peak} bytes for {nbytes}"
    return result


fields = st.lists(st.builds(
    SimpleNamespace,
    name=st.sampled_from(["x", "y", "z", "intensity", "i", "ring", "label", ""]),
    offset=st.one_of(st.integers(-4, 40), claims),
    datatype=st.one_of(st.integers(0, 9), claims),
    count=st.one_of(st.integers(0, 4), claims),
), max_size=7)


# Often a well-formed x, y, z prefix, so that the hostile field after it is the one the decoder meets.
XYZ = [SimpleNamespace(name=name, offset=4 * k, datatype=7, count=1) for k, name in enumerate("xyz")]
layouts = st.one_of(fields, fields.map(lambda extra: XYZ + extra))


@st.composite
def clouds(draw):
    width, height = draw(claims), draw(st.one_of(st.just(1), claims))
    point_step = draw(st.one_of(st.integers(-1, 48), claims))
    row_step = draw(st.one_of(st.just(0), st.integers(-1, 200), claims))
    # Mostly data of the claimed length (to reach the decoding itself), sometimes any length.
    consistent = 0 <= width * height * max(point_step, 0) <= 1 << 16 and draw(st.booleans())
    size = (row_step or width * max(point_step, 0)) * height if consistent else draw(st.integers(0, 4096))
    size = size if 0 <= size <= 1 << 16 else draw(st.integers(0, 4096))
    return SimpleNamespace(width=width, height=height, point_step=point_step, row_step=row_step,
                           fields=draw(layouts), is_bigendian=draw(st.booleans()), is_dense=draw(st.booleans()),
                           data=draw(st.binary(min_size=size, max_size=size)))


HUGE_COUNT = SimpleNamespace(  # found by hand on main: numpy's "does not fit into a C int", naming no field
    width=1, height=1, point_step=16, row_step=16, is_bigendian=False, is_dense=True, data=bytes(16),
    fields=XYZ + [SimpleNamespace(name="intensity", offset=12, datatype=7, count=2**32 - 1)])


@FUZZ
@given(clouds(), st.sampled_from([(), ("label",), ("ring", "label")]))
@example(HUGE_COUNT, ())
def test_pointcloud2_decodes_or_raises_input_error_within_bounds(msg, extras):
    # Output: 16 bytes of points per point, extras, and a copy of the data where rows are padded; a point is at
    # least one byte (fields may overlap), so per byte of data at most ~48 bytes.
    decoded_within(lambda m: from_pointcloud2(m, extras), msg, len(msg.data), per_byte=48)


@st.composite
def images(draw):
    width, height, step = draw(claims), draw(claims), draw(st.one_of(st.integers(-1, 200), claims))
    consistent = 0 <= step * height <= 1 << 16 and draw(st.booleans())
    size = step * height if consistent else draw(st.integers(0, 4096))
    encoding = draw(st.one_of(st.sampled_from(sorted(ENCODINGS)), st.text(max_size=8)))
    return SimpleNamespace(width=width, height=height, step=step, encoding=encoding,
                           is_bigendian=draw(st.booleans()), data=draw(st.binary(min_size=size, max_size=size)))


@FUZZ
@given(images())
def test_image_decodes_or_raises_input_error_within_bounds(msg):
    result = decoded_within(from_image, msg, len(msg.data), per_byte=4)
    if not isinstance(result, InputError):
        assert result.shape == (msg.height, msg.width, 3) and result.dtype == np.uint8


def png_header(width: int, height: int) -> bytes:
    """A PNG that claims width x height and holds a tiny deflate stream: a decompression bomb's front."""
    import struct
    import zlib

    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 4096, 9)) + \
        chunk(b"IEND", b"")


@st.composite
def compressed(draw):
    import cv2

    kind = draw(st.sampled_from(["random", "valid", "mutated", "bomb"]))
    if kind == "random":
        data = draw(st.binary(max_size=2048))
    elif kind == "bomb":
        data = png_header(draw(st.integers(1, 2**31 - 1)), draw(st.integers(1, 2**31 - 1)))
    else:
        h, w = draw(st.integers(1, 24)), draw(st.integers(1, 24))
        image = np.full((h, w, 3), draw(st.integers(0, 255)), np.uint8)
        ext = draw(st.sampled_from([".png", ".jpg"]))
        data = bytearray(cv2.imencode(ext, image)[1].tobytes())
        if kind == "mutated":
            for _ in range(draw(st.integers(1, 8))):
                data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
        data = bytes(data)
    return SimpleNamespace(format=draw(st.sampled_from(["jpeg", "png", "", "rgb8; jpeg compressed bgr8"])), data=data)


@FUZZ
@given(compressed())
def test_compressed_image_decodes_or_raises_input_error_within_bounds(msg):
    # Decoded pixels per compressed byte are bounded by deflate's ratio (~1032:1) and JPEG's (a few bits per
    # 8 x 8 block); the decoder refuses headers that claim more before it allocates.
    result = decoded_within(from_compressed_image, msg, len(msg.data), per_byte=4096)
    if not isinstance(result, InputError):
        assert result.ndim == 3 and result.shape[2] == 3


numbers = st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10, 10)), max_size=14)


@FUZZ
@given(st.builds(SimpleNamespace, width=claims, height=claims, k=numbers, p=numbers, r=numbers, d=numbers,
                 distortion_model=st.sampled_from(["plumb_bob", "rational_polynomial", "equidistant", "", "bogus"])))
def test_camera_info_decodes_or_raises_input_error_within_bounds(msg):
    result = decoded_within(from_camera_info, msg, 8 * (len(msg.k) + len(msg.p) + len(msg.r) + len(msg.d)) + 64,
                            per_byte=64)
    if not isinstance(result, InputError):
        assert result.width * result.height <= 1 << 30  # a CameraInfo claiming more is no camera


def test_a_huge_field_count_names_the_field():
    import pytest

    with pytest.raises(InputError, match="field 'intensity' .*count 4294967295"):
        from_pointcloud2(HUGE_COUNT)
