"""`make bench-gpu`: without a GPU one line and exit 2, from the bare python with no ROS import; its CPU
rows run here (`--cpu-only`) and print the table's JSON."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from epmf_ros.tools.bench_gpu import gpu_name

from .conftest import REPO

NO_ROS = ("import sys\n"
          "for name in ('rclpy', 'rosbags', 'sensor_msgs', 'std_msgs'): sys.modules[name] = None\n"
          "from epmf_ros.tools.bench_gpu import main\n"
          "code = main(sys.argv[1:])\n"
          "assert not [m for m in sys.modules if m.startswith(('rclpy', 'rosbags')) and sys.modules[m]]\n"
          "sys.exit(code)\n")


def _bench(*args: str, timeout: int = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", NO_ROS, *args], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout, env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})


@pytest.fixture
def no_gpu():
    if gpu_name() is not None:
        pytest.skip("this machine has an NVIDIA GPU")


def test_without_a_gpu_the_command_exits_2_with_one_line(no_gpu):
    done = _bench()
    assert done.returncode == 2 and done.stdout == ""
    (line,) = done.stderr.strip().splitlines()
    assert line.startswith("bench-gpu: error: no NVIDIA GPU: ")


def test_without_a_gpu_make_bench_gpu_installs_nothing_and_exits_2(no_gpu):
    done = subprocess.run(["make", "--no-print-directory", "bench-gpu", f"PYTHON={sys.executable}"], cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    # Ours, then make's own "*** [Makefile:N: bench-gpu] Error 2"; nothing was installed before it.
    assert lines[0].startswith("bench-gpu: error: no NVIDIA GPU: ") and len(lines) == 2 and "Error 2" in lines[1]
    assert "pip" not in done.stdout


def test_the_cpu_rows_run_here_and_print_the_table_as_json(tmp_path):
    done = _bench("--cpu-only", "--rigs", "synthetic", "--frames", "1", "--work", str(tmp_path), "--json")
    assert done.returncode == 0, done.stderr
    table = json.loads(done.stdout)
    (row,) = table["rows"]
    assert row["rig"] == "synthetic" and row["provider"] == "cpu" and row["frames"] == 1
    assert row["agreement"] == 1.0 and row["agreement_ok"]  # the CPU row is the reference frame
    assert row["inference"]["p50_ms"] > 0 and row["total"]["p50_ms"] >= row["inference"]["p50_ms"]
    # Progress on stderr, the table alone on stdout.
    assert "bench-gpu: synthetic: cpu, the reference frame" in done.stderr


def test_the_torch_backend_without_cuda_exits_2_with_one_line(tmp_path):
    torch = pytest.importorskip("torch")
    if torch.cuda.is_available():
        pytest.skip("torch has CUDA here")
    done = _bench("--backend", "torch", "--cpu-only", "--rigs", "kitti", "--work", str(tmp_path))
    assert done.returncode == 2
    (line,) = done.stderr.strip().splitlines()[-1:]
    assert "no CUDA device for torch" in line and "Traceback" not in done.stderr


def test_bad_arguments_exit_2_with_one_line():
    done = _bench("--cpu-only", "--rigs", "mars")
    assert done.returncode == 2 and done.stderr.strip().splitlines() == ["bench-gpu: error: unknown rigs or "
                                                                         "providers: mars"]


def test_the_torch_rows_label_as_the_cpu_reference_where_they_can_run_here():
    """The torch backend's fp32 eager row on the CPU (the GPU modes need CUDA): agreement with its own
    reference is total, and the row has the table's fields."""
    torch = pytest.importorskip("torch")
    from types import SimpleNamespace

    import numpy as np

    from epmf_ros.nn.export import calibrated_random_model
    from epmf_ros.nn.gpu_bench import time_modes
    from epmf_ros.nn.presets import preset

    rng = np.random.default_rng(0)
    views = [SimpleNamespace(lidar=rng.standard_normal((1, 5, h, w), dtype=np.float32),
                             rgb=rng.standard_normal((1, 3, h, w), dtype=np.float32),
                             pixel=rng.integers(0, h * w, 300)) for h, w in ((64, 128), (32, 96))]
    net = calibrated_random_model("epmf", preset("small", 20))
    (row,) = time_modes(net, views, frames=2, log=lambda message: None, device=torch.device("cpu"))
    assert row["mode"] == "fp32 eager" and row["frames"] == 2 and row["agreement"] == 1.0
    assert 0 < row["inference"]["p50_ms"] <= row["inference"]["p99_ms"]
