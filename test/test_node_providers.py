"""The node's provider choice: a missing provider is one warning in the ROS log (not a raw Python warning on
stderr) and the node serves on the next one; `model.require_providers` refuses to start with one line."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from . import node_clients as nc
from . import ros_helpers as rh
from .tiny_model import tiny_model

SEGMENTER = Path(sys.executable).parent / "segmenter"
CUDA, CPU = "CUDAExecutionProvider", "CPUExecutionProvider"


@pytest.fixture
def env() -> dict:
    if not SEGMENTER.exists():
        pytest.skip(f"{SEGMENTER} not installed")
    return dict(os.environ, ROS_DOMAIN_ID=str(nc.random_domain(1, 100)),
                ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")


def test_a_missing_provider_is_one_ros_log_warning_and_the_node_starts_on_the_next(tmp_path, env):
    tiny_model(tmp_path / "tiny.onnx")
    rig = rh.write_rig(tmp_path, "tiny.onnx", **{"model.providers": [CUDA, CPU]})
    log = tmp_path / "segmenter.log"
    with open(log, "w") as out:
        process = subprocess.Popen([str(SEGMENTER), "--ros-args", "--params-file", str(rig)], stdout=out,
                                   stderr=subprocess.STDOUT, env=env)
    try:
        deadline = time.monotonic() + 60
        while "segmenting" not in log.read_text() and process.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        text = log.read_text()
        assert "segmenting" in text, text
    finally:
        process.terminate()
        process.wait(10)
    warnings = [line for line in text.splitlines() if "not available" in line]
    assert len(warnings) == 1, text
    assert "[WARN]" in warnings[0] and "[segmenter]" in warnings[0] and CUDA in warnings[0]
    assert "Warning:" not in text and "warnings.warn" not in text  # no raw Python warning and source line
    assert any("[INFO]" in line and "tiny.onnx: epmf on CPUExecutionProvider" in line for line in text.splitlines())


def test_require_providers_refuses_to_start_with_one_line(tmp_path, env):
    tiny_model(tmp_path / "tiny.onnx")
    rig = rh.write_rig(tmp_path, "tiny.onnx", **{"model.providers": [CUDA, CPU], "model.require_providers": True})
    done = subprocess.run([str(SEGMENTER), "--ros-args", "--params-file", str(rig)], capture_output=True,
                          text=True, env=env, timeout=60)
    assert done.returncode == 2
    (line,) = done.stderr.strip().splitlines()
    assert line.startswith(f"segmenter: error: model.require_providers: {CUDA} cannot be had")
