"""The `epmf` command: every subcommand answers --help, and bad input is one line and exit code 2."""

import subprocess
import sys

import pytest

from .conftest import REPO

SUBCOMMANDS = [
    ["sim"], ["sim", "dataset"], ["sim", "bag"], ["sim", "preview"], ["train"], ["export"], ["import"], ["eval"],
    ["overlay"], ["bench"], ["bench", "preprocess"], ["bench", "engine"], ["bench", "flops"], ["play"], ["record"],
]


def epmf(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "epmf_ros.tools.cli", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=120)


@pytest.mark.parametrize("command", SUBCOMMANDS, ids=" ".join)
def test_every_subcommand_has_help(command):
    result = epmf(*command, "--help")
    assert result.returncode == 0, result.stderr
    assert "usage: epmf" in result.stdout


def test_help_imports_neither_torch_nor_rclpy_nor_onnxruntime():
    code = ("import sys; from epmf_ros.tools.cli import build_parser; build_parser(); "
            "print(sorted(m for m in ('torch', 'rclpy', 'onnxruntime', 'rosbags', 'trimesh') if m in sys.modules))")
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert result.stdout.strip() == "[]", result.stderr


def test_unknown_arguments_exit_2():
    result = epmf("overlay", "--no-such-option")
    assert result.returncode == 2


def test_bench_preprocess_prints_json():
    import json

    result = epmf("bench", "preprocess", "--rig", str(REPO / "config" / "kitti.yaml"), "--profile",
                  "semantickitti-pmf", "--json", "--frames", "3")
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout)
    assert figures["points"] == 120_000 and figures["frames"] == 3 and figures["cameras"] == 1
    assert figures["p50_ms"] > 0 and figures["p99_ms"] >= figures["p50_ms"]
    assert figures["shapes"] == {"image_2": {"384 x 1248": 3}}  # the PMF contract's padded whole image
    assert len(figures["load_average_1min"]) == 2
    assert figures["deskew_p50_ms"] > 0 and figures["deskew_cpu_p50_ms"] > 0  # per-point time, apart


def test_bench_preprocess_on_a_six_camera_rig_uses_a_nuscenes_like_sweep():
    import json

    result = epmf("bench", "preprocess", "--rig", str(REPO / "config" / "nuscenes.yaml"), "--profile",
                  "nuscenes-epmf", "--json", "--frames", "1")
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout)
    assert figures["points"] == 34_688 and len(figures["shapes"]) == 6
    assert figures["pil"].split()[0] in ("Pillow", "Pillow-SIMD")  # which PIL resized (make simd)


def test_bench_preprocess_with_the_engine_painting_times_the_graph_apart():
    import json

    result = epmf("bench", "preprocess", "--rig", str(REPO / "config" / "kitti.yaml"), "--profile",
                  "semantickitti-pmf", "--prepare", "engine", "--json", "--frames", "1")
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout)
    assert figures["prepare"] == "engine" and figures["graph_p50_ms"] > 0 and figures["p50_ms"] > 0
