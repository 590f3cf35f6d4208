"""Shared test fixtures: paths to the repository, its configs and the real frames beside it, and a small
network under the authors' nuScenes contract."""

from __future__ import annotations

import os
import signal
from dataclasses import asdict, replace
from pathlib import Path

import pytest

from epmf_ros.core.profiles import PROFILES


def _pin_xdist_worker() -> None:
    """Under pytest-xdist, each worker (and the nodes and tools it starts) on a core of its own, before torch
    or ONNX Runtime size their thread pools from the affinity mask (base.system.available_cores): N workers
    each with a pool the size of the machine oversubscribe it N times, and torch's spinning threads then run
    the training tests tens of times slower."""
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if not worker or not hasattr(os, "sched_setaffinity"):
        return
    cores = sorted(os.sched_getaffinity(0))
    if len(cores) > 1:
        os.sched_setaffinity(0, {cores[int(worker.removeprefix("gw") or 0) % len(cores)]})


def _let_children_take_ctrl_c() -> None:
    """A shell starts a background job (`make test &`, a CI step run with `&`) with SIGINT ignored, and every
    process it starts inherits that: the tools under test would then never see the Ctrl-C the interrupt tests
    send. A Python handler is reset to the default on exec, so the tools start as from a terminal."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


_pin_xdist_worker()
_let_children_take_ctrl_c()

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config"
# EPMF_REALDATA: the frames from elsewhere (a git worktree has no ../shared beside it)
REALDATA = Path(os.environ.get("EPMF_REALDATA", REPO.parent / "shared" / "realdata"))


@pytest.fixture
def realdata() -> Path:
    if not REALDATA.is_dir():
        pytest.skip(f"real frames not found at {REALDATA} (they live beside the project, never in it)")
    return REALDATA


@pytest.fixture
def artifacts_dir() -> Path:
    """A folder the tests write pictures into, so a person can look at them after a run."""
    path = REPO / "out" / "test-artifacts"
    path.mkdir(parents=True, exist_ok=True)
    return path


@pytest.fixture(scope="session")
def small_nuscenes_models(tmp_path_factory):
    """One seeded small network under the authors' nuScenes contract, exported twice: for the profile's
    variable canvases (format 4) and for a fixed canvas (format 5: the graph also takes each view's extent)."""
    pytest.importorskip("torch")
    from epmf_ros.nn.export import calibrated_random_model, export, model_info
    from epmf_ros.nn.presets import preset

    p = PROFILES["nuscenes-epmf"]
    model = calibrated_random_model("epmf", preset("small", len(p.classes)), seed=0).eval()
    extra = {**{k: v for k, v in asdict(p).items() if k in ("classes", "palette", "lidar_mean", "lidar_std",
                                                             "feature_frame", "stride")},
             "contract": p.contract, "image_mean": (0.0, 0.0, 0.0), "image_std": (1.0, 1.0, 1.0)}
    folder = tmp_path_factory.mktemp("fixed")
    paths = {}
    for name, contract in (("variable", p.contract), ("fixed", replace(p.contract, fixed_canvas=True))):
        paths[name] = folder / f"small_nuscenes_{name}.onnx"
        export(model, paths[name], model_info(model, None, 17, {**extra, "contract": contract}, "small"), (64, 128))
    return paths


# The modules that take longest (pytest --durations, issue 31), first: with `-n N --dist loadfile` each
# module goes whole to the next free worker in collection order, so the long ones start at once instead of
# one of them being left for the end while the other workers idle.
SLOW_FIRST = ("test_nn_train", "test_node", "test_node_parameters", "test_node_lifecycle",
              "test_node_sim_time", "test_node_ego_motion", "test_node_providers", "test_package",
              "test_authors_import", "test_authors_score", "test_evaluate", "test_plausibility", "test_sim",
              "test_segment")


def pytest_collection_modifyitems(config, items) -> None:
    """Under pytest-xdist only, the SLOW_FIRST modules before the others (a stable sort: within a module and
    among the rest, the order stays the file's)."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return
    rank = {name: index for index, name in enumerate(SLOW_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.stem, len(rank)))
