"""`epmf bench engine` runs end to end and reports every stage (a smoke test: benchmarks are not timed)."""

import json
from pathlib import Path

import pytest

pytest.importorskip("torch")

from epmf_ros.tools.cli import main  # noqa: E402

SYNTHETIC_RIG = Path(__file__).resolve().parents[1] / "config" / "synthetic.yaml"


def test_bench_engine_reports_stages_and_eager_ratio(tmp_path, capsys):
    model = tmp_path / "lidar_only.onnx"
    assert main(["export", "--init", "random", "--preset", "small", "--model", "lidar_only",
                 "--out", str(model)]) == 0
    capsys.readouterr()
    assert main(["bench", "engine", "--model", str(model), "--rig", str(SYNTHETIC_RIG), "--frames", "2",
                 "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    for stage in ("preprocess", "inference", "postprocess", "total"):
        assert 0 < result[stage]["p50_ms"] <= result[stage]["p99_ms"]
    assert result["eager_over_ort"] > 0 and result["kind"] == "lidar_only"
    assert all(h % 32 == 0 and w % 32 == 0 for h, w in result["crops"])


def test_bench_engine_bad_model_exits_2(tmp_path, capsys):
    assert main(["bench", "engine", "--model", str(tmp_path / "none.onnx"), "--rig", str(SYNTHETIC_RIG)]) == 2
    assert "model file not found" in capsys.readouterr().err


def test_the_eager_benchmark_leaves_subnormal_floats_to_the_caller():
    """The eager runner flushes denormals while it runs (the processor's flag), not for the rest of the process:
    a later float computation in the same process (hypothesis' float strategies refuse to run) keeps them."""
    import numpy as np

    from epmf_ros.core.engine import Engine
    from epmf_ros.nn.eager import eager_runner

    info = Engine(str(Path(__file__).resolve().parents[1] / "models" / "epmf_synthetic.onnx"), warmup=False).info
    run = eager_runner(info, threads=1)
    lidar = np.zeros((1, 5, 64, 128), np.float32)
    rgb = np.zeros((1, 3, 64, 128), np.float32)
    run(lidar, rgb, np.arange(10))
    tiny = np.array([np.finfo(np.float32).smallest_subnormal], np.float32)
    assert tiny[0] > 0 and (tiny * np.float32(1.0))[0] > 0


def test_no_eager_says_so_instead_of_claiming_torch_is_missing(capsys):
    """Issue 26, defect 4: `--no-eager` printed "(torch not installed: no eager comparison)" with torch there."""
    model = Path(__file__).resolve().parents[1] / "models" / "epmf_synthetic.onnx"
    assert main(["bench", "engine", "--model", str(model), "--rig", str(SYNTHETIC_RIG), "--frames", "1",
                 "--no-eager"]) == 0
    out = capsys.readouterr().out
    assert "torch not installed" not in out and "--no-eager" in out
