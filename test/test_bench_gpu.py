"""`make bench-gpu`: without a GPU one line and exit 2, from the bare python with no ROS import; its CPU
rows run here (`--cpu-only`) and print the table's JSON; the torch route (`--backend torch`) runs where only
numpy and torch can be imported, as on a GPU machine without a package index."""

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


# What a GPU machine without a package index lacks (it has Python 3, numpy and torch): each is made
# unimportable, as if absent, before the command imports anything of ours.
ABSENT = ("cv2", "PIL", "onnx", "onnxruntime", "yaml", "matplotlib")
BARE = ("import importlib.abc, sys\n"
        f"ABSENT = {ABSENT!r}\n"
        "class Absent(importlib.abc.MetaPathFinder):\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.partition('.')[0] in ABSENT:\n"
        "            raise ModuleNotFoundError(f'No module named {name!r}', name=name)\n"
        "sys.meta_path.insert(0, Absent())\n") + NO_ROS


def _bench(*args: str, timeout: int = 300, bare: bool = False) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", BARE if bare else NO_ROS, *args], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout,
                          env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})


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


def test_the_torch_backend_without_cuda_exits_2_with_one_line(tmp_path, monkeypatch, capsys):
    """A machine with an NVIDIA GPU but a torch built without CUDA: refused before any CPU work."""
    torch = pytest.importorskip("torch")
    if torch.cuda.is_available():
        pytest.skip("torch has CUDA here")
    from epmf_ros.tools import bench_gpu

    monkeypatch.setattr(bench_gpu, "gpu_name", lambda: "NVIDIA stand-in")
    assert bench_gpu.main(["--backend", "torch", "--rigs", "kitti", "--work", str(tmp_path)]) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line.startswith("bench-gpu: error: no CUDA device for torch")


def test_the_torch_route_runs_with_only_numpy_and_torch(tmp_path, realdata):
    """cv2, PIL, onnx, onnxruntime, PyYAML and matplotlib absent: the KITTI row is timed on the shared frame's
    geometry at the contract's shape (the 1242 x 375 image padded to multiples of 16); the synthetic rig,
    whose rig file is YAML, is a row saying what it needs. `small` nets and the CPU: seconds, not minutes."""
    pytest.importorskip("torch")
    done = _bench("--backend", "torch", "--cpu-only", "--preset", "small", "--rigs", "kitti,synthetic",
                  "--realdata", str(realdata), "--work", str(tmp_path), "--json", bare=True)
    assert done.returncode == 0, done.stderr
    kitti, synthetic = json.loads(done.stdout)["rows"]
    assert kitti["provider"] == "torch fp32 eager" and kitti["real_frame"] and kitti["views"] == 1
    assert kitti["frames"] == 1 and kitti["agreement"] == 1.0 and kitti["inference"]["p50_ms"] > 0
    assert "bench-gpu: kitti: 1 views, shapes 384x1248" in done.stderr
    assert synthetic["rig"] == "synthetic" and "yaml" in synthetic["error"]
    assert "Traceback" not in done.stderr


@pytest.mark.parametrize(("rig_file", "profile_name"), [("semantickitti.yaml", "semantickitti-pmf"),
                                                        ("nuscenes.yaml", "nuscenes-epmf")])
def test_the_torch_routes_frames_give_the_rig_files_views(realdata, monkeypatch, rig_file, profile_name):
    """The torch route's rigs come from the frames' calib.json, not the rig files, and without OpenCV it
    projects in numpy: the views it times are the ones the rig files and the real frames give (windows,
    points, pixels, LiDAR tensors), images aside."""
    from types import SimpleNamespace

    import numpy as np

    from epmf_ros.core.fusion import FusionPipeline
    from epmf_ros.core.geometry import projection
    from epmf_ros.core.profiles import profile, profile_info
    from epmf_ros.core.rig import load_rig
    from epmf_ros.tools.bench_gpu_frames import geometry_rig_and_frame
    from epmf_ros.tools.real_frames import kitti_rig_and_frame, nuscenes_frame

    engine = SimpleNamespace(info=profile_info(profile(profile_name)))
    rig = load_rig(REPO / "config" / rig_file)
    rig, frame = kitti_rig_and_frame(rig, realdata) if rig.camera_names == ("image_2",) else (
        rig, nuscenes_frame(rig, realdata))
    expected = FusionPipeline(rig, engine).prepare(frame)
    monkeypatch.setattr(projection, "_has_cv2", lambda: False)
    bare_rig, bare_frame = geometry_rig_and_frame(profile_name, realdata)
    views = FusionPipeline(bare_rig, engine).prepare(bare_frame)
    assert [v.camera for v in views] == [v.camera for v in expected]
    for view, want in zip(views, expected, strict=True):
        assert view.window == want.window and view.extent == want.extent and view.resize == want.resize
        assert np.array_equal(view.index, want.index) and np.array_equal(view.pixel, want.pixel)
        # The rig file holds the nuScenes calibration to 10 digits, calib.json to float64's 17: camera-frame
        # x, y, z then differ in float32's last place (at most 2e-6 m on this frame), nothing else does.
        np.testing.assert_allclose(view.lidar, want.lidar, rtol=0, atol=1e-5)
        assert view.canvas.image is None and view.canvas.image_size == want.canvas.image_size


def test_the_torch_route_synthesises_images_at_the_size_the_net_sees(realdata):
    """No decoder and no PIL on the way: each view gets seeded noise at its camera's size after the contract's
    resize (nuScenes: 450 x 960 but CAM_BACK), so its tensor is painted without resizing."""
    from types import SimpleNamespace

    import numpy as np

    from epmf_ros.core.fusion import FusionPipeline
    from epmf_ros.core.profiles import profile, profile_info
    from epmf_ros.tools.bench_gpu_frames import geometry_rig_and_frame, synthesised_images

    rig, frame = geometry_rig_and_frame("nuscenes-epmf", realdata)
    pipeline = FusionPipeline(rig, SimpleNamespace(info=profile_info(profile("nuscenes-epmf"))))
    views = synthesised_images(pipeline.prepare(frame), seed=0)
    sizes = {v.camera: v.canvas.image.shape for v in views}
    assert sizes["CAM_BACK"] == (900, 1600, 3) and sizes["CAM_FRONT"] == (450, 960, 3)
    assert not any(v.canvas.resized or v.blank for v in views)
    again = synthesised_images(pipeline.prepare(frame), seed=0)
    assert all(np.array_equal(v.rgb, w.rgb) for v, w in zip(views, again, strict=True))
    assert all(v.rgb.shape[2:] == v.lidar.shape[2:] and v.rgb.std() > 0.1 for v in views)  # RGB / 255 noise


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
