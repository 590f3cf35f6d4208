"""Execution providers: the rig's choice and options reach the ONNX Runtime session, a missing provider is
one warning through the caller's logger (or a refusal with `model.require_providers`), TensorRT's engine
cache key follows everything an engine depends on, every camera's shape is run at start, and IO binding
gives what `session.run` gives."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest

from epmf_ros.base.errors import InputError
from epmf_ros.core.engine import Engine
from epmf_ros.core.fusion import view_rules
from epmf_ros.core.io_binding import BoundRunner
from epmf_ros.core.model_info import ModelInfo
from epmf_ros.core.profiles import profile, profile_info
from epmf_ros.core.providers import (
    ProviderChoice,
    check_session_providers,
    choose_providers,
    engine_cache_key,
    with_engine_cache,
)
from epmf_ros.core.rig import load_rig
from epmf_ros.core.warmup import camera_input_shapes, rig_input_shapes

from .conftest import CONFIG, REPO
from .ros_helpers import write_rig
from .tiny_model import tiny_model

CPU, CUDA, TRT, AZURE = ("CPUExecutionProvider", "CUDAExecutionProvider", "TensorrtExecutionProvider",
                         "AzureExecutionProvider")


class RecordingLogger:
    """The logger a node passes in: what it was told, by level."""

    def __init__(self):
        self.infos: list[str] = []
        self.warnings: list[str] = []

    def info(self, message: str) -> None:
        self.infos.append(message)

    def warning(self, message: str) -> None:
        self.warnings.append(message)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    return tiny_model(tmp_path_factory.mktemp("providers") / "tiny.onnx")


@pytest.fixture
def sessions(monkeypatch) -> list[dict]:
    """The arguments of every InferenceSession made: a real session, only its `providers` recorded."""
    made = []
    real = ort.InferenceSession

    class Recording(real):
        def __init__(self, path, options=None, providers=None, **kwargs):
            made.append({"path": path, "providers": providers})
            super().__init__(path, options, providers=providers, **kwargs)

    monkeypatch.setattr(ort, "InferenceSession", Recording)
    return made


def test_the_rig_order_and_options_reach_the_session_and_the_missing_one_is_one_logged_warning(tiny, sessions):
    if AZURE not in ort.get_available_providers():
        pytest.skip("this onnxruntime has no second provider to put before the CPU one")
    log = RecordingLogger()
    options = {AZURE: {"some_flag": True, "count": 3}, CPU: {"unused_option": ""}, TRT: {"trt_fp16_enable": True}}
    engine = Engine(tiny, providers=[TRT, AZURE, CPU], threads=1, provider_options=options, logger=log)
    # What the session runs, read back from it: the rig's order, less what is not installed.
    assert engine.session.get_providers() == [AZURE, CPU]
    assert set(engine.session.get_provider_options()) == {AZURE, CPU}
    assert sessions[-1]["providers"] == [(AZURE, {"some_flag": "1", "count": "3"}), (CPU, {})]
    assert len(log.warnings) == 1 and TRT in log.warnings[0] and "using AzureExecutionProvider" in log.warnings[0]
    assert any("AzureExecutionProvider (count=3, some_flag=1)" in line for line in log.infos)


def test_nothing_is_warned_when_every_provider_is_there(tiny):
    log = RecordingLogger()
    Engine(tiny, providers=[CPU], threads=1, logger=log)
    assert log.warnings == [] and log.infos and CPU in log.infos[0]


def test_require_providers_refuses_when_the_first_cannot_be_had(tiny):
    with pytest.raises(InputError, match=f"model.require_providers: {CUDA} cannot be had") as raised:
        Engine(tiny, providers=[CUDA, CPU], threads=1, require_providers=True, logger=RecordingLogger())
    assert "\n" not in str(raised.value) and "requirements/gpu.txt" in str(raised.value)
    # Only the first counts: a later one missing is the usual warning.
    log = RecordingLogger()
    choice = choose_providers([CPU, CUDA], [CPU], require=True, log=log)
    assert choice.providers == (CPU,) and len(log.warnings) == 1


def test_a_provider_the_session_dropped_is_refused_or_warned_about():
    """onnxruntime-gpu on a machine whose CUDA libraries do not load: the session runs on CPU alone."""
    choice = ProviderChoice((CUDA, CPU), ({"device_id": "0"}, {}))
    log = RecordingLogger()
    check_session_providers([CPU], choice, require=False, log=log)
    assert len(log.warnings) == 1 and CUDA in log.warnings[0]
    with pytest.raises(InputError, match="its libraries did not load"):
        check_session_providers([CPU], choice, require=True, log=log)
    assert choice.running([CPU]) == ProviderChoice((CPU,), ({},))
    check_session_providers([CUDA, CPU], choice, require=True, log=log)  # all there: nothing to say
    assert len(log.warnings) == 1


def test_the_rig_reads_provider_options_with_their_ranges(tmp_path):
    prefix = "model.provider_options."
    rig = load_rig(write_rig(tmp_path, **{
        "model.providers": [TRT, CUDA, CPU], "model.require_providers": True,
        f"{prefix}{TRT}.trt_fp16_enable": True, f"{prefix}{TRT}.trt_engine_cache_path": "engines",
        f"{prefix}{CUDA}.cudnn_conv_algo_search": "HEURISTIC"}))
    assert rig.providers == (TRT, CUDA, CPU) and rig.require_providers
    assert rig.provider_options[TRT]["trt_fp16_enable"] is True
    assert rig.provider_options[TRT]["trt_engine_cache_path"] == str((tmp_path / "engines").resolve())
    assert rig.provider_options[CUDA] == {"device_id": 0, "cudnn_conv_algo_search": "HEURISTIC",
                                          "arena_extend_strategy": "kNextPowerOfTwo"}
    for key, value, problem in ((f"{prefix}{CUDA}.cudnn_conv_algo_search", "FAST",
                                 "expected one of EXHAUSTIVE, HEURISTIC, DEFAULT, got 'FAST'"),
                                (f"{prefix}{TRT}.trt_builder_optimization_level", 6, "6 is above the maximum 5"),
                                (f"{prefix}{TRT}.trt_fp16_enabled", True, "did you mean")):
        with pytest.raises(InputError, match=problem):
            load_rig(write_rig(tmp_path, **{key: value}))


def test_the_engine_cache_key_changes_with_model_shape_options_and_tensorrt_version():
    options = {"trt_fp16_enable": "1", "trt_builder_optimization_level": "3"}
    key = engine_cache_key("a" * 64, [(384, 1248)], options, "10.16.1.11")
    assert key == engine_cache_key("a" * 64, [(384, 1248)], dict(reversed(options.items())), "10.16.1.11")
    assert key == engine_cache_key("a" * 64, [(384, 1248)], {**options, "trt_engine_cache_path": "/x"},
                                   "10.16.1.11")
    assert (engine_cache_key("a" * 64, [(384, 1248), (320, 960)], options, "10")
            == engine_cache_key("a" * 64, [(320, 960), (384, 1248), (320, 960)], options, "10"))
    others = {engine_cache_key("b" * 64, [(384, 1248)], options, "10.16.1.11"),
              engine_cache_key("a" * 64, [(384, 1280)], options, "10.16.1.11"),
              engine_cache_key("a" * 64, [(384, 1248)], {**options, "trt_fp16_enable": "0"}, "10.16.1.11"),
              engine_cache_key("a" * 64, [(384, 1248)], options, "10.15.1.29")}
    assert key not in others and len(others) == 4


def test_tensorrt_gets_a_profile_over_every_shape_and_a_cache_folder_per_key(tmp_path):
    choice = ProviderChoice((TRT, CUDA, CPU), ({"trt_engine_cache_enable": "1",
                                                "trt_engine_cache_path": str(tmp_path)}, {}, {}))
    done = with_engine_cache(choice, "c" * 64, [(448, 960), (384, 1248)], ("lidar", "rgb", "pixel"), "10.16")
    trt = done.options[0]
    folder = Path(trt["trt_engine_cache_path"])
    assert folder.parent == tmp_path and folder.is_dir() and trt["trt_timing_cache_path"] == str(folder)
    assert folder.name == engine_cache_key("c" * 64, [(448, 960), (384, 1248)], choice.options[0], "10.16")
    assert trt["trt_profile_min_shapes"] == "lidar:1x5x384x960,rgb:1x3x384x960,pixel:1"
    assert trt["trt_profile_max_shapes"].startswith("lidar:1x5x448x1248,rgb:1x3x448x1248,pixel:")
    assert done.options[1:] == choice.options[1:]
    assert with_engine_cache(ProviderChoice((CPU,), ({},)), "c", [(32, 32)], ("lidar",)) == ProviderChoice(
        (CPU,), ({},))


def test_warm_up_runs_every_camera_shape_once(tiny):
    engine = Engine(tiny, threads=1, warmup=False, logger=RecordingLogger(),
                    input_shapes=lambda info: [(64, 128), (32, 96), (64, 128)])
    seen = []
    run = engine.run
    engine.run = lambda lidar, rgb, pixel: seen.append(lidar.shape[2:]) or run(lidar, rgb, pixel)
    engine.warm_up()
    assert seen == [(64, 128), (32, 96)]


def test_fixed_canvases_give_their_shapes_before_the_first_frame(tmp_path):
    """KITTI's PMF contract pads the whole image (fixed); nuScenes' EPMF canvas follows the points."""
    kitti = load_rig(CONFIG / "semantickitti.yaml")
    shapes = camera_input_shapes(kitti, profile_info(profile("semantickitti-pmf")))
    intrinsics = kitti.cameras[0].intrinsics
    (shape,) = shapes.values()
    assert shape == (-(-intrinsics.height // 16) * 16, -(-intrinsics.width // 16) * 16)
    nuscenes = load_rig(CONFIG / "nuscenes.yaml")
    assert set(camera_input_shapes(nuscenes, profile_info(profile("nuscenes-epmf"))).values()) == {None}
    fixed = load_rig(write_rig(tmp_path, **{"crop.size": [96, 320]}))
    info = profile_info(profile("semantickitti-pmf"))
    assert camera_input_shapes(fixed, ModelInfo(**{**info.__dict__, "contract": type(info.contract)()})) == {
        "front": (96, 320), "left": (96, 320)}


def test_a_fixed_canvas_contract_gives_every_camera_one_shape_before_the_first_frame():
    """With the contract's fixed canvas (epmf import --fixed-canvas) the nuScenes cameras, variable above,
    each have the one size the pipeline will place their canvases into, so the engine can warm them up."""
    nuscenes = load_rig(CONFIG / "nuscenes.yaml")
    info = profile_info(profile("nuscenes-epmf"))
    fixed = replace(info, contract=replace(info.contract, fixed_canvas=True))
    shapes = camera_input_shapes(nuscenes, fixed)
    assert set(shapes) == set(nuscenes.camera_names) and None not in shapes.values()
    rules = view_rules(nuscenes, fixed)
    assert shapes == {name: tuple(rules[name].policy.fixed_canvas) for name in nuscenes.camera_names}


def test_io_binding_gives_what_session_run_gives(tiny):
    session = ort.InferenceSession(str(tiny), providers=[CPU])
    rng = np.random.default_rng(0)
    runner = BoundRunner(session, device="cpu")
    for h, w in ((64, 128), (32, 96), (64, 128)):
        feeds = {"lidar": rng.standard_normal((1, 5, h, w), dtype=np.float32),
                 "rgb": rng.standard_normal((1, 3, h, w), dtype=np.float32),
                 "pixel": rng.integers(0, h * w, 500)}
        expected = session.run(["label", "confidence"], feeds)
        for got, want in zip(runner.run(feeds), expected, strict=True):
            np.testing.assert_array_equal(got, want)
    assert len(runner.buffers) == 4  # one buffer per input and shape, reused when a shape comes again


def test_bench_engine_refuses_with_one_line_and_exit_2_when_a_required_gpu_is_missing(tiny, tmp_path):
    from .ros_helpers import intrinsics

    i = intrinsics()
    cameras = {f"camera.{n}.intrinsics.{k}": v for n in ("front", "left")
               for k, v in (("width", i.width), ("height", i.height), ("K", i.K.reshape(-1).tolist()))}
    rig = write_rig(tmp_path, tiny, **{"model.providers": [CUDA, CPU], "model.require_providers": True}, **cameras)
    done = subprocess.run([sys.executable, "-m", "epmf_ros.tools.cli", "bench", "engine", "--rig", str(rig),
                           "--model", str(tiny), "--frames", "1", "--no-eager"],
                          capture_output=True, text=True, cwd=REPO, timeout=120)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and f"model.require_providers: {CUDA} cannot be had" in lines[0]


def test_the_variable_canvas_note_is_told_only_where_tensorrt_is_asked_for(tmp_path):
    info = ModelInfo(**{**profile_info(profile("semantickitti-pmf")).__dict__,
                        "contract": type(profile_info(profile("semantickitti-pmf")).contract)()})
    for providers, notes in (([CPU], 0), ([TRT, CPU], 1)):
        log = RecordingLogger()
        rig = load_rig(write_rig(tmp_path, **{"model.providers": providers}))
        assert rig_input_shapes(rig, log)(info) == [(2 * info.stride, 8 * info.stride)]  # cac: the small default
        assert len(log.infos) == notes
    assert "TensorRT builds an engine for each new size" in log.infos[0] and "front, left" in log.infos[0]
