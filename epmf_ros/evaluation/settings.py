"""What one `epmf eval` run is: the settings every worker process rebuilds the run from."""

from __future__ import annotations

from dataclasses import dataclass

from epmf_ros.core.metrics import DEFAULT_EDGES

PROTOCOLS = ("all-cameras", "front-view")  # fuse and score every rig camera, or only its first (front) one
# A dataset folder's frames take their calibration from the dataset (calib.txt), or from the rig file.
CALIBRATIONS = ("dataset", "rig")


@dataclass(frozen=True)
class Settings:
    """Everything a worker needs to rebuild the run on its side (engines are not picklable)."""

    rig: str
    models: tuple[str, ...] = ()
    predictions_topic: str | None = None
    gt_topic: str | None = None  # None: the simulator's, <LiDAR topic>/ground_truth
    label_map: str | None = None  # None: SemanticKITTI's learning map; "identity": already training ids
    edges: tuple[float, ...] = DEFAULT_EDGES
    max_frames: int | None = None  # per bag (or per dataset folder)
    save_dir: str | None = None
    threads: int | None = None  # ONNX Runtime intra-op threads; None: the rig's
    protocol: str = "all-cameras"  # see PROTOCOLS
    per_frame: bool = False  # keep one FrameRow per frame and predictor
    version: str | None = None  # nuScenes table version; None: the only one under the dataroot
    scenes: tuple[str, ...] = ()  # nuScenes scenes to evaluate; empty: all
    calibration: str = "dataset"  # see CALIBRATIONS
    warmup: bool = False  # run each model's fixed camera shapes once before the first frame (--warmup)
