"""The engine's own preparation: an ONNX graph that paints a view's two input tensors from its ViewCanvas,
the camera's uint8 image and the view's standardised points, so that on a GPU the resize, normalisation
and canvases run there and only the image and a few thousand points cross the bus.

The resize gives PIL's bytes exactly: PIL's antialiased bilinear filter (Pillow's Resample.c: its taps and
weights in 22-bit fixed point, a horizontal pass rounded to uint8, then a vertical one) with the taps
computed here, once per image size, and the two passes as integer gathers and sums in the graph. ONNX's own
Resize (antialias, opset 18) computes other weights: on the shared nuScenes images 2.5-14 % of the pixels
came out one level off PIL's, and that moved labels. On a CPU the graph costs more than PIL's C code does,
which is why `model.prepare: auto` leaves CPU sessions to core.view_canvas.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from epmf_ros.core.features import image_region
from epmf_ros.core.view_canvas import Normalization, ViewCanvas

OUTPUT_NAMES = ("lidar", "rgb")
PRECISION_BITS = 22  # Pillow's for 8-bit images: 32 - 8 - 2
# The graph's inputs as (name, ONNX element type, shape): every view's, in the order preparation_feeds
# gives them, then the taps of the graph that resizes (pil_taps of the columns, then of the rows).
VIEW_FEEDS = (
    ("image", "UINT8", ("H", "W", 3)),
    ("image_crop", "INT64", (4,)),  # rows start, cols start, rows stop, cols stop of the shown image
    ("image_pads", "INT64", (4,)),  # rows before, cols before, rows after, cols after
    ("lidar_values", "FLOAT", ("M", 5)),
    ("lidar_target", "INT64", ("M",)),  # each point's flat pixel in the window
    ("canvas", "INT64", (2,)),  # the window's height and width
)
TAP_FEEDS = (
    ("columns_index", "INT64", ("w", "K_columns")),
    ("columns_weight", "INT32", ("w", "K_columns")),
    ("rows_index", "INT64", ("h", "K_rows")),
    ("rows_weight", "INT32", ("h", "K_rows")),
)
FEED_NAMES = tuple(name for name, _, _ in VIEW_FEEDS)
TAP_NAMES = tuple(name for name, _, _ in TAP_FEEDS)


@lru_cache(maxsize=32)
def pil_taps(in_size: int, out_size: int) -> tuple[np.ndarray, np.ndarray]:
    """Pillow's bilinear resampling of one axis from `in_size` to `out_size` pixels (precompute_coeffs and
    normalize_coeffs_8bpc): per output pixel, the input pixels it reads (out_size x K int64) and their
    fixed-point weights (int32, summing to about 2**22); taps beyond a pixel's support read its first one at
    weight 0."""
    scale = in_size / out_size
    filter_scale = max(scale, 1.0)  # antialias: the triangle widens with the reduction
    support = filter_scale
    k = int(math.ceil(support)) * 2 + 1
    center = (np.arange(out_size) + 0.5) * scale
    first = np.maximum((center - support + 0.5).astype(np.int64), 0)  # C's (int) truncation
    count = np.minimum((center + support + 0.5).astype(np.int64), in_size) - first
    taps = np.arange(k)
    weight = np.maximum(1.0 - np.abs((taps + first[:, None] - center[:, None] + 0.5) / filter_scale), 0.0)
    weight[taps >= count[:, None]] = 0.0
    total = weight.sum(axis=1, keepdims=True)
    weight = weight / np.where(total != 0.0, total, 1.0)
    fixed = (0.5 + weight * (1 << PRECISION_BITS)).astype(np.int32)  # weights are >= 0: Pillow's rounding
    index = np.where(taps < count[:, None], first[:, None] + taps, first[:, None])
    return index.astype(np.int64), fixed


def _pil_pass(source: str, taps: str, axis: int, out: str) -> list:
    """One of Pillow's passes over the int32 1 x 3 x H x W image `source` along `axis` (3: columns, 2: rows)
    with the taps fed as `<taps>_index` and `<taps>_weight`: sum of pixel x weight, plus half, shifted
    down by PRECISION_BITS, clipped to 0-255 (Pillow's clip8)."""
    from onnx import helper

    summed = f"{out}_sum"
    weight = f"{taps}_weight"
    nodes = [helper.make_node("Gather", [source, f"{taps}_index"], [f"{out}_taps"], axis=axis)]
    if axis == 2:  # the taps of rows land before the columns: (1, 3, h, K, W) x weight (h, K, 1)
        nodes.append(helper.make_node("Unsqueeze", [weight, "last_axis"], [f"{weight}_rows"]))
        weight = f"{weight}_rows"
    nodes += [
        helper.make_node("Mul", [f"{out}_taps", weight], [f"{out}_terms"]),
        helper.make_node("ReduceSum", [f"{out}_terms", f"tap_axis_{axis}"], [summed], keepdims=0),
        helper.make_node("Add", [summed, "half_unit"], [f"{out}_rounded"]),
        helper.make_node("Div", [f"{out}_rounded", "unit"], [f"{out}_level"]),  # >= 0: division is a shift
        helper.make_node("Clip", [f"{out}_level", "level_min", "level_max"], [out]),
    ]
    return nodes


def _constant(name: str, value) -> object:
    """A Constant node named `name` holding `value` (its numpy dtype kept)."""
    from onnx import helper, numpy_helper

    return helper.make_node("Constant", [], [name], value=numpy_helper.from_array(np.asarray(value), name))


def _image_nchw() -> tuple[list, str]:
    """The uint8 H x W x 3 image as 1 x 3 x H x W, the layout of the model's rgb input."""
    from onnx import helper

    nodes = [
        helper.make_node("Transpose", ["image"], ["image_chw"], perm=[2, 0, 1]),
        _constant("axis0", np.array([0], np.int64)),
        helper.make_node("Unsqueeze", ["image_chw", "axis0"], ["image_nchw"]),
    ]
    return nodes, "image_nchw"


def _pil_resize(source: str) -> tuple[list, str]:
    """Pillow's two passes over the 1 x 3 x H x W image `source` (columns, then rows), in int32 as Pillow
    computes them, to the size the taps (TAP_FEEDS) give."""
    from onnx import TensorProto, helper

    nodes = [
        helper.make_node("Cast", [source], ["image_int"], to=TensorProto.INT32),
        _constant("last_axis", np.array([-1], np.int64)),
        _constant("tap_axis_3", np.array([4], np.int64)),
        _constant("tap_axis_2", np.array([3], np.int64)),
        _constant("half_unit", np.array(1 << (PRECISION_BITS - 1), np.int32)),
        _constant("unit", np.array(1 << PRECISION_BITS, np.int32)),
        _constant("level_min", np.array(0, np.int32)),
        _constant("level_max", np.array(255, np.int32)),
        *_pil_pass("image_int", "columns", 3, "horizontal"),
        *_pil_pass("horizontal", "rows", 2, "resized"),
    ]
    return nodes, "resized"


def _crop_standardise_pad(shown: str, normalization: Normalization) -> tuple[list, str]:
    """The rgb input: the image `shown` cut to `image_crop` (starts, ends), standardised, padded with zeros
    by `image_pads` (before, after) to the window."""
    from onnx import TensorProto, helper

    mean = np.asarray(normalization.image_mean, np.float64)
    std = np.asarray(normalization.image_std, np.float64)
    nodes = [
        helper.make_node("Cast", [shown], ["image_float"], to=TensorProto.FLOAT),
        helper.make_node("Split", ["image_crop"], ["crop_starts", "crop_ends"], axis=0, num_outputs=2),
        _constant("rows_cols", np.array([2, 3], np.int64)),
        helper.make_node("Slice", ["image_float", "crop_starts", "crop_ends", "rows_cols"], ["cropped"]),
        # features.camera_tensor's arithmetic: level * (1 / (255 std)) - mean / std, in float32.
        _constant("scale", (1.0 / (255.0 * std)).astype(np.float32).reshape(1, 3, 1, 1)),
        _constant("offset", (mean / std).astype(np.float32).reshape(1, 3, 1, 1)),
        helper.make_node("Mul", ["cropped", "scale"], ["scaled"]),
        helper.make_node("Sub", ["scaled", "offset"], ["standardised"]),
        helper.make_node("Split", ["image_pads"], ["pads_begin", "pads_end"], axis=0, num_outputs=2),
        _constant("no_pad", np.zeros(2, np.int64)),
        helper.make_node("Concat", ["no_pad", "pads_begin", "no_pad", "pads_end"], ["pads"], axis=0),
        helper.make_node("Pad", ["standardised", "pads"], ["rgb"], mode="constant"),
    ]
    return nodes, "rgb"


def _paint_lidar(normalization: Normalization) -> tuple[list, str]:
    """The lidar input: zeros of 1 x 5 x `canvas`, the points' standardised values scattered to their flat
    pixels (features.standardized's float32 subtraction and division)."""
    from onnx import helper, numpy_helper

    nodes = [
        _constant("lidar_mean", np.asarray(normalization.lidar_mean, np.float32).reshape(1, 5)),
        _constant("lidar_std", np.asarray(normalization.lidar_std, np.float32).reshape(1, 5)),
        helper.make_node("Sub", ["lidar_values", "lidar_mean"], ["centred"]),
        helper.make_node("Div", ["centred", "lidar_std"], ["standardised_points"]),
        helper.make_node("ReduceProd", ["canvas"], ["area"], keepdims=1),
        _constant("five", np.array([5], np.int64)),
        helper.make_node("Concat", ["five", "area"], ["flat_shape"], axis=0),
        helper.make_node("ConstantOfShape", ["flat_shape"], ["empty"],
                         value=numpy_helper.from_array(np.zeros(1, np.float32))),
        helper.make_node("Transpose", ["standardised_points"], ["channels"], perm=[1, 0]),
        _constant("target_axis", np.array([0], np.int64)),
        helper.make_node("Unsqueeze", ["lidar_target", "target_axis"], ["target_row"]),
        helper.make_node("Shape", ["channels"], ["channels_shape"]),
        helper.make_node("Expand", ["target_row", "channels_shape"], ["targets"]),
        helper.make_node("ScatterElements", ["empty", "targets", "channels"], ["painted"], axis=1),
        _constant("one_five", np.array([1, 5], np.int64)),
        helper.make_node("Concat", ["one_five", "canvas"], ["lidar_shape"], axis=0),
        helper.make_node("Reshape", ["painted", "lidar_shape"], ["lidar"]),
    ]
    return nodes, "lidar"


def _serialise(nodes: list, feeds: tuple, outputs: dict[str, int]) -> bytes:
    """The checked, serialised graph of `nodes` with the inputs `feeds` ((name, element type, shape)) and
    the 1 x channels x h x w float32 `outputs` (name: channels)."""
    from onnx import TensorProto, checker, helper

    inputs = [helper.make_tensor_value_info(name, getattr(TensorProto, kind), list(shape))
              for name, kind, shape in feeds]
    values = [helper.make_tensor_value_info(name, TensorProto.FLOAT, [1, channels, "h", "w"])
              for name, channels in outputs.items()]
    model = helper.make_model(helper.make_graph(nodes, "epmf_prepare", inputs, values),
                              opset_imports=[helper.make_opsetid("", 18)], producer_name="epmf_ros")
    model.ir_version = 9  # what ONNX Runtime 1.26 (the GPU pin) reads
    checker.check_model(model, full_check=True)
    return model.SerializeToString()


def preparation_model(resize: bool, normalization: Normalization) -> bytes:
    """The serialised graph for cameras whose image the contract resizes (`resize`) or shows as it is, and
    a model of these statistics."""
    nodes, shown = _image_nchw()
    feeds = VIEW_FEEDS
    if resize:
        resized, shown = _pil_resize(shown)
        nodes += resized
        feeds += TAP_FEEDS
    rgb, rgb_name = _crop_standardise_pad(shown, normalization)
    lidar, lidar_name = _paint_lidar(normalization)
    return _serialise([*nodes, *rgb, *lidar], feeds, {lidar_name: 5, rgb_name: 3})


BLANK_IMAGE = np.zeros((1, 1, 3), dtype=np.uint8)  # a silent camera: nothing of it is shown


def preparation_feeds(canvas: ViewCanvas) -> tuple[bool, dict[str, np.ndarray]]:
    """Which graph paints the view (True: the one that resizes) and its inputs: the image uncropped, where
    its crop lies and how it is padded, the taps of the resize."""
    h, w = canvas.window.height, canvas.window.width
    region = None if canvas.image is None else image_region(canvas.image_size, canvas.window, canvas.content)
    if region is None:  # nothing shown: an empty crop padded to the window, all 0 (the blank image)
        image, crop, pads = BLANK_IMAGE, (0, 0, 0, 0), (0, 0, h, w)
    else:
        (rows, cols), (dst_rows, dst_cols) = region
        image = canvas.image
        crop = (rows.start, cols.start, rows.stop, cols.stop)
        pads = (dst_rows.start, dst_cols.start, h - dst_rows.stop, w - dst_cols.stop)
    values = (
        np.ascontiguousarray(image),
        np.asarray(crop, dtype=np.int64),
        np.asarray(pads, dtype=np.int64),
        np.ascontiguousarray(canvas.lidar_values, dtype=np.float32),
        np.ascontiguousarray(canvas.lidar_target, dtype=np.int64),
        np.asarray((h, w), dtype=np.int64),
    )
    feeds = dict(zip(FEED_NAMES, values, strict=True))
    resize = region is not None and canvas.resized
    if resize:
        (height, width), (rows, cols) = canvas.image.shape[:2], canvas.image_size
        taps = (*pil_taps(width, cols), *pil_taps(height, rows))
        feeds.update(zip(TAP_NAMES, taps, strict=True))
    return resize, feeds
