"""Per-camera tensors reused across frames: the same inputs as fresh ones, and never while a caller holds them."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from epmf_ros.core.bench_frames import random_frame
from epmf_ros.core.fusion import FusionPipeline
from epmf_ros.core.profiles import PROFILES, profile_info
from epmf_ros.core.rig import load_rig

from .conftest import CONFIG


def _pipeline() -> FusionPipeline:
    info = profile_info(PROFILES["semantickitti-pmf"])
    return FusionPipeline(load_rig(CONFIG / "kitti.yaml"), SimpleNamespace(info=info))


def test_reused_canvases_give_the_inputs_fresh_ones_give():
    reusing, fresh = _pipeline(), _pipeline()
    canvases, reused_lidar = reusing.canvases["image_2"], None
    for seed in range(3):
        frame = random_frame(reusing.rig, seed)
        (got,) = reusing.prepare(frame)
        fresh.canvases = {name: type(c)() for name, c in fresh.canvases.items()}  # new canvases every frame
        (want,) = fresh.prepare(frame)
        assert np.array_equal(got.lidar, want.lidar) and np.array_equal(got.rgb, want.rgb)
        if seed:
            assert id(got.lidar.base) == reused_lidar  # the canvas was reused, not allocated again
        reused_lidar = id(canvases._arrays["lidar"])  # an id: a reference would keep it from reuse
        del got, want  # only then may the next frame reuse the tensors


def test_inputs_a_caller_keeps_are_not_overwritten_by_the_next_frame():
    pipeline = _pipeline()
    (first,) = pipeline.prepare(random_frame(pipeline.rig, 0))
    kept = first.lidar.copy(), first.rgb.copy()
    (second,) = pipeline.prepare(random_frame(pipeline.rig, 1))
    assert second.lidar.base is not first.lidar.base
    assert np.array_equal(first.lidar, kept[0]) and np.array_equal(first.rgb, kept[1])
