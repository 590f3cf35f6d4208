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

    result = epmf("bench", "preprocess", "--json", "--runs", "5")
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout)
    assert figures["points"] == 120_000 and figures["runs"] == 5
    assert figures["median_ms"] > 0 and figures["p99_ms"] >= figures["median_ms"]
