"""Which ONNX Runtime execution providers run the model, with which options, and where TensorRT keeps its
engines.

The rig lists providers in order of preference (`model.providers`) and their options
(`model.provider_options.<provider>.<option>`, ONNX Runtime's own names). A provider this onnxruntime
build lacks, or one whose libraries fail to load when the session is made (onnxruntime-gpu on a machine
without CUDA), is either refused (`model.require_providers`, when it is the first) or named in one warning
through the caller's logger, and the next one runs the model.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import logging
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from epmf_ros.base.errors import InputError
from epmf_ros.core.rig_params import CPU_PROVIDER, CUDA_PROVIDER, TENSORRT_PROVIDER

DEVICE_PROVIDERS = (TENSORRT_PROVIDER, CUDA_PROVIDER)  # they run on a GPU: inputs are copied there
# Options that say where the cache lies: the key names that folder, so they are not part of it.
CACHE_LOCATION_OPTIONS = ("trt_engine_cache_path", "trt_timing_cache_path")
# TensorRT wheels that may carry the library, newest naming first; the version goes into the cache key.
TENSORRT_DISTRIBUTIONS = (
    "tensorrt-cu12-libs", "tensorrt-cu12", "tensorrt-libs", "tensorrt", "tensorrt-cu13-libs",
)
MAX_POINTS_PER_VIEW = 2**20  # the TensorRT profile's longest `pixel` input: more points than any sweep has


class Logger(Protocol):
    """What the engine logs through: a ROS node's logger and Python's logging.Logger both fit."""

    def info(self, message: str) -> Any: ...

    def warning(self, message: str) -> Any: ...


def default_logger() -> Logger:
    """Python's logging for the tools (warnings reach stderr as one line without any set-up)."""
    return logging.getLogger("epmf_ros")


@dataclass(frozen=True)
class ProviderChoice:
    """The providers the session is asked for, in order, each with its ONNX Runtime options (strings)."""

    providers: tuple[str, ...]
    options: tuple[dict[str, str], ...]

    def session_providers(self) -> list[tuple[str, dict[str, str]]]:
        """As InferenceSession's `providers` argument takes them: (name, options) pairs."""
        return list(zip(self.providers, self.options, strict=True))

    def describe(self) -> str:
        """One line for the start-up log: each provider with its options."""
        parts = []
        for name, options in zip(self.providers, self.options, strict=True):
            shown = ", ".join(f"{k}={v}" for k, v in sorted(options.items()))
            parts.append(f"{name} ({shown})" if shown else name)
        return "; ".join(parts)

    def running(self, providers: Sequence[str]) -> ProviderChoice:
        """The part of this choice a session actually runs (it drops providers whose libraries fail)."""
        kept = [i for i, name in enumerate(self.providers) if name in providers]
        if not kept:
            return ProviderChoice((CPU_PROVIDER,), ({},))
        return ProviderChoice(tuple(self.providers[i] for i in kept), tuple(self.options[i] for i in kept))

    @property
    def on_device(self) -> bool:
        return self.providers[0] in DEVICE_PROVIDERS


def ort_option(value: Any) -> str:
    """ONNX Runtime takes every provider option as a string; booleans as 1 and 0."""
    if isinstance(value, bool):
        return "1" if value else "0"
    return str(value)


def choose_providers(requested: Sequence[str], available: Sequence[str],
                     options: Mapping[str, Mapping[str, Any]] | None = None, require: bool = False,
                     log: Logger | None = None) -> ProviderChoice:
    """The requested providers this build has, in order (CPU when none is), with their options.

    Raises InputError (one line) when `require` and the first requested provider is not available; else one
    warning through `log` names what is missing and what runs instead.
    """
    requested = list(requested) or [CPU_PROVIDER]
    chosen = [p for p in requested if p in available]
    missing = [p for p in requested if p not in available]
    if require and requested[0] in missing:
        raise InputError(refusal(requested[0], f"this onnxruntime has only {', '.join(available)}"))
    if not chosen:
        chosen = [CPU_PROVIDER]
    if missing:
        (log or default_logger()).warning(
            f"ONNX Runtime providers not available: {', '.join(missing)}; using {', '.join(chosen)}")
    options = options or {}
    # An empty string is an unset option (the engine cache folder's default is settled later).
    return ProviderChoice(tuple(chosen), tuple(
        {k: ort_option(v) for k, v in options.get(p, {}).items() if v != ""} for p in chosen))


def refusal(provider: str, why: str) -> str:
    return (f"model.require_providers: {provider} cannot be had ({why}); install requirements/gpu.txt "
            "(`make gpu`) or set model.require_providers: false")


def check_session_providers(running: Sequence[str], choice: ProviderChoice, require: bool,
                            log: Logger | None = None) -> None:
    """After the session is made: a provider it was given but dropped (its CUDA or TensorRT libraries did not
    load) is refused or warned about as a missing one is."""
    dropped = [p for p in choice.providers if p not in running]
    if not dropped:
        return
    if require and choice.providers[0] in dropped:
        raise InputError(refusal(
            choice.providers[0], "its libraries did not load; is there a GPU and a driver?"))
    (log or default_logger()).warning(f"ONNX Runtime could not start {', '.join(dropped)}; "
                                      f"using {', '.join(running)}")


def preload_gpu_libraries(choice: ProviderChoice) -> None:
    """Load the CUDA, cuDNN and TensorRT libraries of requirements/gpu.txt's wheels (site-packages/nvidia,
    tensorrt_libs) before the session needs them, so no LD_LIBRARY_PATH is set by hand. A library that does
    not load leaves its provider to fail at session creation, where check_session_providers reports it."""
    if not choice.on_device and TENSORRT_PROVIDER not in choice.providers:
        return
    import onnxruntime as ort

    try:
        if hasattr(ort, "preload_dlls"):
            ort.preload_dlls()
        if TENSORRT_PROVIDER in choice.providers:
            importlib.import_module("tensorrt_libs")  # its import loads libnvinfer and the ONNX parser
    except (ImportError, OSError):
        pass


def model_digest(path: str | Path) -> str:
    """SHA-256 of the model file, read in 1 MiB blocks (paper-size models are ~100 MB)."""
    digest = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(2**20), b""):
            digest.update(block)
    return digest.hexdigest()


def tensorrt_version() -> str:
    """The installed TensorRT wheel's version; "none" without one (the key then changes once it comes)."""
    for name in TENSORRT_DISTRIBUTIONS:
        try:
            return importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue
    return "none"


def engine_cache_key(model_sha256: str, shapes: Sequence[tuple[int, int]], options: Mapping[str, Any],
                     tensorrt: str) -> str:
    """The engine cache's subfolder name: a hash of everything a built engine depends on, so an engine is
    never loaded for another model, input shape, option set or TensorRT version. Shapes are (height,
    width) in any order; the cache folders themselves are no part of it."""
    relevant = {k: ort_option(v) for k, v in options.items() if k not in CACHE_LOCATION_OPTIONS}
    text = json.dumps({"model": model_sha256, "shapes": sorted({(int(h), int(w)) for h, w in shapes}),
                       "options": dict(sorted(relevant.items())), "tensorrt": tensorrt}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def default_cache_root() -> Path:
    """~/.cache/epmf_ros/tensorrt, or under $XDG_CACHE_HOME."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "epmf_ros" / "tensorrt"


def profile_shapes(input_names: Sequence[str], shapes: Sequence[tuple[int, int]]) -> dict[str, str]:
    """TensorRT's explicit optimisation profile covering every camera's shape: min and max over them, opt
    the largest. Without one, TensorRT builds a new engine whenever an input's shape leaves the range it
    has seen, and `pixel` (one entry per point) changes length every frame."""
    heights, widths = [h for h, _ in shapes], [w for _, w in shapes]
    channels = {"lidar": 5, "rgb": 3}

    def profile(h: int, w: int, points: int) -> str:
        return ",".join(f"{name}:{points}" if name == "pixel" else "extent:1x2" if name == "extent"
                        else f"{name}:1x{channels[name]}x{h}x{w}" for name in input_names)

    big = (max(heights), max(widths))
    return {"trt_profile_min_shapes": profile(min(heights), min(widths), 1),
            "trt_profile_opt_shapes": profile(*big, big[0] * big[1] // 4),
            "trt_profile_max_shapes": profile(*big, MAX_POINTS_PER_VIEW)}


def with_engine_cache(choice: ProviderChoice, model_sha256: str, shapes: Sequence[tuple[int, int]],
                      input_names: Sequence[str], tensorrt: str | None = None) -> ProviderChoice:
    """TensorRT's options completed for this model and these shapes: the profile, and (when the cache is
    enabled) engine and timing caches in the key's own subfolder of the configured folder."""
    if TENSORRT_PROVIDER not in choice.providers:
        return choice
    updated = []
    for name, options in zip(choice.providers, choice.options, strict=True):
        if name == TENSORRT_PROVIDER:
            # The key takes the rig's options; the profile follows from the shapes, already in it.
            key = engine_cache_key(model_sha256, shapes, options, tensorrt or tensorrt_version())
            options = dict(options)
            if shapes:
                options.update(profile_shapes(input_names, shapes))
            if options.get("trt_engine_cache_enable") == "1":
                root = Path(options.get("trt_engine_cache_path") or default_cache_root())
                folder = root / key
                folder.mkdir(parents=True, exist_ok=True)
                options.update(trt_engine_cache_path=str(folder), trt_timing_cache_enable="1",
                               trt_timing_cache_path=str(folder))
        updated.append(options)
    return ProviderChoice(choice.providers, tuple(updated))
