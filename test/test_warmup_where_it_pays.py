"""Warm-up only where it pays (issue 31): the node and `epmf bench engine` run every fixed camera shape once
at start; `epmf segment`, `epmf eval` and the library's `Engine(path)` do not, unless asked (`--warmup`,
`warmup=True`). The runs are counted at the session, so a batched and an unbatched model count alike."""

from __future__ import annotations

import numpy as np
import pytest

from epmf_ros.core.engine import Engine
from epmf_ros.tools.cli import main

from . import nn_helpers
from .conftest import CONFIG, REPO
from .test_evaluate import tiny_model

SHIPPED = REPO / "models" / "epmf_synthetic.onnx"


@pytest.fixture
def session_runs(monkeypatch) -> list[bool]:
    """Every call of an Engine's network while the test runs: whether its LiDAR input was all zeros."""
    runs: list[bool] = []
    original = Engine._session_run

    def counted(self, feeds):
        runs.append(not np.any(feeds["lidar"]))
        return original(self, feeds)

    monkeypatch.setattr(Engine, "_session_run", counted)
    return runs


def _kitti_scan(realdata, tmp_path) -> tuple[str, ...]:
    frame = realdata / "kitti_000008"
    np.fromfile(frame / "velodyne.bin", dtype=np.float32).tofile(tmp_path / "scan.bin")
    return ("segment", "--rig", str(CONFIG / "kitti.yaml"), "--model", str(SHIPPED),
            "--points", str(tmp_path / "scan.bin"), "--image", f"image_2={frame / 'image_2.png'}",
            "--no-progress")


def test_segment_of_one_kitti_frame_runs_the_network_once(realdata, tmp_path, session_runs):
    assert main([*_kitti_scan(realdata, tmp_path), "--out", str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "scan.npz").is_file()
    assert len(session_runs) == 1


def test_segment_warmup_runs_each_fixed_shape_once_before_the_frame(realdata, tmp_path, session_runs):
    assert main([*_kitti_scan(realdata, tmp_path), "--out", str(tmp_path / "out"), "--warmup"]) == 0
    assert len(session_runs) == 2  # kitti.yaml: one camera, one fixed shape, then the frame


def test_the_library_engine_does_not_warm_up_unless_asked(session_runs):
    engine = Engine(SHIPPED)
    assert session_runs == []
    Engine(SHIPPED, warmup=True)
    assert len(session_runs) == len(dict.fromkeys(engine.shapes)) >= 1


def test_eval_warms_up_only_with_the_flag(tmp_path, session_runs):
    from epmf_ros.core.rig import load_rig
    from epmf_ros.evaluation.evaluate import StageTimes, build_predictors
    from epmf_ros.evaluation.settings import Settings

    root = nn_helpers.write_folder(tmp_path / "data", frames=1)
    rig = nn_helpers.write_rig(tmp_path / "rig.yaml")
    model = str(tiny_model(tmp_path / "tiny.onnx"))
    # eval's default settings: the engines are built, and nothing runs before the first frame
    build_predictors(Settings(rig=str(rig), models=(model,)), load_rig(rig), StageTimes())
    assert session_runs == []
    assert main(["eval", "--dataset", str(root), "--rig", str(rig), "--model", model, "--no-progress",
                 "--report", str(tmp_path / "warm"), "--warmup"]) == 0
    warm_up = [zero for zero in session_runs if zero]  # the warm-up's inputs are zeros, a frame's are not
    assert 1 <= len(warm_up) < len(session_runs)
