"""The engine's own preparation (core.prepare_graph): the tensors it paints from a view's ViewCanvas against
the CPU's (core.view_canvas), bit for bit: the same integer resize as PIL's and the same float32 operations
on the same values, so the labels of both routes are equal too. The resize's taps against PIL directly."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import onnxruntime as ort
import pytest
from PIL import Image

from epmf_ros.base.image_files import pil_build
from epmf_ros.core.bench_frames import random_frame
from epmf_ros.core.engine import Engine
from epmf_ros.core.features import IMAGE_MEAN, IMAGE_STD
from epmf_ros.core.frame import Frame
from epmf_ros.core.fusion import FusionPipeline
from epmf_ros.core.io_binding import BoundRunner
from epmf_ros.core.model_info import ModelInfo
from epmf_ros.core.prepare_graph import OUTPUT_NAMES, PRECISION_BITS, pil_taps, preparation_feeds, preparation_model
from epmf_ros.core.profiles import PROFILES, profile_info
from epmf_ros.core.rig import load_rig

from .conftest import CONFIG
from .tiny_model import tiny_model

NUSCENES = "nuscenes_n015_1532402927"


def _paint(canvas) -> tuple[np.ndarray, np.ndarray]:
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    resize, feeds = preparation_feeds(canvas)
    graph = preparation_model(resize, canvas.normalization)
    session = ort.InferenceSession(graph, options, providers=["CPUExecutionProvider"])
    return session.run(OUTPUT_NAMES, feeds)


def _nuscenes_frame(realdata: Path, rig) -> Frame:
    folder = realdata / NUSCENES
    points = np.fromfile(folder / "LIDAR_TOP.bin", dtype=np.float32).reshape(-1, 5)[:, :4]
    views = {c.name: c.view(cv2.imread(str(folder / f"{c.name}.jpg"))[:, :, ::-1].copy()) for c in rig.cameras}
    return Frame(points, views)


def test_the_graph_paints_the_authors_nuscenes_inputs_exactly(realdata):
    rig = load_rig(CONFIG / "nuscenes.yaml")
    pipeline = FusionPipeline(rig, SimpleNamespace(info=profile_info(PROFILES["nuscenes-epmf"])))
    views = pipeline.prepare(_nuscenes_frame(realdata, rig))
    assert sum(v.canvas.resized for v in views) == 5  # CAM_BACK keeps its size
    for view in views:
        lidar, rgb = _paint(view.canvas)
        assert np.array_equal(lidar, view.lidar) and np.array_equal(rgb, view.rgb), view.camera


@pytest.mark.parametrize("size", [(450, 960), (540, 960), (900, 960), (451, 1600), (1200, 2000), (7, 3)])
def test_the_resize_taps_give_pils_bytes(realdata, size):
    # Down and up, one axis or both, on a real image; the two passes as the graph runs them, in numpy.
    image = np.asarray(Image.open(realdata / NUSCENES / "CAM_FRONT.jpg").convert("RGB"))
    expected = np.asarray(Image.fromarray(image).resize(size[::-1], Image.Resampling.BILINEAR))
    out = image.astype(np.int64)
    for axis, (n_in, n_out) in ((1, (image.shape[1], size[1])), (0, (image.shape[0], size[0]))):
        index, weight = pil_taps(n_in, n_out)
        gathered = np.take(out, index, axis=axis)  # the taps' axis follows `axis`
        weights = weight[:, :, None] if axis == 1 else weight[:, :, None, None]
        summed = (gathered * weights).sum(axis=axis + 1) + (1 << (PRECISION_BITS - 1))
        out = np.clip(summed >> PRECISION_BITS, 0, 255)
    assert np.array_equal(out, expected), f"against {pil_build()}"  # whichever PIL is installed (make simd)


@pytest.mark.parametrize("seed", [0, 1])
def test_unresized_standardised_windows_beyond_the_image_are_painted_bit_for_bit(seed):
    # The synthetic rig's CAC windows reach above the image (crop.extend_above) and are standardised with
    # ImageNet statistics: padding, crop and arithmetic all match the CPU's exactly.
    rig = load_rig(CONFIG / "synthetic.yaml")
    info = ModelInfo(kind="epmf", classes=rig.classes, palette=((0, 0, 0),) * len(rig.classes),
                     lidar_mean=tuple(rig.lidar_mean), lidar_std=tuple(rig.lidar_std), image_mean=IMAGE_MEAN,
                     image_std=IMAGE_STD, fixed_size=None)
    pipeline = FusionPipeline(rig, SimpleNamespace(info=info))
    (view,) = pipeline.prepare(random_frame(rig, seed))
    lidar, rgb = _paint(view.canvas)
    assert np.array_equal(lidar, view.lidar) and np.array_equal(rgb, view.rgb)
    assert np.count_nonzero(view.lidar) > 1000 and np.abs(view.rgb).max() > 1


def test_a_silent_camera_is_painted_blank():
    rig = load_rig(CONFIG / "nuscenes.yaml")
    pipeline = FusionPipeline(rig, SimpleNamespace(info=profile_info(PROFILES["nuscenes-epmf"])))
    frame = random_frame(rig, 0)
    frame = replace(frame, views={name: replace(v, image=None) for name, v in frame.views.items()})
    for view in pipeline.prepare(frame):
        lidar, rgb = _paint(view.canvas)
        assert view.blank and not np.any(rgb) and rgb.shape == view.rgb.shape
        assert np.array_equal(lidar, view.lidar)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    return tiny_model(tmp_path_factory.mktemp("prepare") / "tiny.onnx")


@pytest.mark.parametrize("bound", [False, True])
def test_an_engine_that_prepares_labels_as_the_cpu_path(tiny, bound):
    # Unresized inputs are bit-identical on both routes, so the labels are too; bound: through IO binding
    # (on the CPU device here), the preparation's outputs handed to the model without leaving ONNX Runtime.
    rig = load_rig(CONFIG / "synthetic.yaml")
    cpu = Engine(tiny, warmup=False, prepare="cpu")
    engine = Engine(tiny, warmup=False, prepare="engine")
    assert not cpu.prepares and engine.prepares
    if bound:
        engine.bound = BoundRunner(engine.session, "cpu")
    for seed in range(2):
        frame = random_frame(rig, seed)
        expected, got = FusionPipeline(rig, cpu)(frame), FusionPipeline(rig, engine)(frame)
        assert np.array_equal(expected.labels, got.labels) and np.array_equal(expected.confidence, got.confidence)
        assert got.seen.sum() > 1000


def test_auto_paints_on_the_cpu_when_the_session_runs_there(tiny):
    assert not Engine(tiny, warmup=False).prepares


def test_the_engine_route_labels_the_shared_nuscenes_frame_as_the_cpu_path(realdata, small_nuscenes_models):
    rig = load_rig(CONFIG / "nuscenes.yaml")
    frame = _nuscenes_frame(realdata, rig)
    model = small_nuscenes_models["variable"]
    exact = FusionPipeline(rig, Engine(model, threads=1, warmup=False, prepare="cpu"))(frame)
    graph = FusionPipeline(rig, Engine(model, threads=1, warmup=False, prepare="engine"))(frame)
    assert exact.seen.sum() > 10_000 and len(np.unique(exact.labels[exact.seen])) >= 4  # the net tells classes apart
    # The inputs are bit-identical; ONNX Runtime's kernels on differently allocated inputs still differ by
    # about 3e-7 in confidence here, so a near-tie may flip on another processor: the 99.99 % bound.
    assert np.abs(exact.confidence - graph.confidence).max() <= 1e-5
    assert (exact.labels == graph.labels).mean() >= 0.9999
