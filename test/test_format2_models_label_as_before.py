"""The input contract's defaults are the behaviour before it existed: models exported before it (metadata
format 2, no contract) label a simulator frame exactly as the code before the contract did.

The two models in test/data are the synthetic models shipped until issue 16's retraining (format 2);
test/data/format2_labels_before_contract.npz was computed with the code of commit a135180 (before issue 13)
on the frame made here: config/synthetic.yaml, simulator seed 11, frame 0, HDL-64E with 1024 azimuth steps.
"""

from __future__ import annotations

import hashlib
from dataclasses import replace

import numpy as np
import pytest

from epmf_ros.core.engine import Engine
from epmf_ros.core.fusion import FusionPipeline
from epmf_ros.core.rig import load_rig
from epmf_ros.sim.lidar import HDL64E
from epmf_ros.sim.simulate import Simulator

from .conftest import REPO
from .sim_helpers import write_scaled_rig

DATA = REPO / "test" / "data"
BEFORE = np.load(DATA / "format2_labels_before_contract.npz")


@pytest.fixture(scope="module")
def sim_frame(tmp_path_factory):
    rig = load_rig(write_scaled_rig(tmp_path_factory.mktemp("rig") / "rig.yaml", 1.0))
    frame = Simulator(rig, seed=11, lidar=replace(HDL64E, azimuth_steps=1024)).frame(0).to_frame(rig)
    digest = np.frombuffer(hashlib.sha256(frame.points.tobytes()).digest(), np.uint8)
    assert np.array_equal(digest, BEFORE["points_sha"]), "the simulator no longer makes the reference frame"
    return rig, frame


@pytest.mark.parametrize("name", ["epmf_synthetic", "lidar_only_synthetic"])
def test_format2_model_labels_are_bit_identical_to_before_the_contract(sim_frame, name):
    rig, frame = sim_frame
    engine = Engine(DATA / f"format2_{name}.onnx", threads=1)
    assert engine.info.format == 2  # exported before the contract: every contract field takes its default
    seg = FusionPipeline(rig, engine)(frame)
    assert (seg.labels > 0).sum() > 5000
    assert np.array_equal(seg.labels, BEFORE[f"{name}_labels"])
    assert np.array_equal(seg.confidence, BEFORE[f"{name}_confidence"])
