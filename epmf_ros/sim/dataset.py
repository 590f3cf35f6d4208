"""Simulator output as a SemanticKITTI-layout dataset folder, readable by epmf_ros.datasets.semantickitti:

    <out>/sequences/<NN>/velodyne/<id>.bin   float32 x, y, z, intensity
    <out>/sequences/<NN>/labels/<id>.label   uint32 raw label | instance << 16
    <out>/sequences/<NN>/<camera>/<id>.png   RGB (camera image_2 on the default rig)
    <out>/sequences/<NN>/calib.txt           P2, R0_rect, Tr (KITTI's keys; P_<name>... for other names)
    <out>/sequences/<NN>/time/<id>.bin       a rolling sweep's float32 seconds per point after the stamp
    <out>/sequences/<NN>/sweep_poses/<id>.txt  and the LiDAR's poses over it (epmf_ros.datasets.semantickitti)
    <out>/sequences/<NN>/times.txt, poses.txt, sim.json (seed, LiDAR model, lighting per frame, placement)
    <out>/rig.yaml                           the rig that was simulated
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Iterable
from pathlib import Path

import cv2
import numpy as np
import yaml

from epmf_ros.base.errors import InputError
from epmf_ros.base.image_files import write_image
from epmf_ros.base.system import NS_PER_S
from epmf_ros.core.geometry import Intrinsics
from epmf_ros.core.rig import Rig
from epmf_ros.sim.scene import Placement
from epmf_ros.sim.simulate import SimFrame, Simulator


def calib_lines(rig: Rig) -> list[str]:
    """calib.txt in KITTI's format (`KEY: v v v ...`), with the keys datasets.semantickitti.calib_camera reads."""
    lines: list[str] = []
    shared: tuple[np.ndarray, np.ndarray] | None = None
    for camera in rig.cameras:
        intr: Intrinsics = camera.intrinsics
        if camera.name.startswith("image_") and camera.name[6:].isdigit():
            lines.append(_line(f"P{camera.name[6:]}", intr.P))
            if shared is None:
                shared = (intr.R, camera.T_cam_lidar)
                lines += [_line("R0_rect", intr.R), _line("Tr", camera.T_cam_lidar[:3])]
            elif not (np.allclose(shared[0], intr.R) and np.allclose(shared[1], camera.T_cam_lidar)):
                raise InputError(f"camera {camera.name}: KITTI-named cameras must share R0_rect and Tr")
        else:
            lines += [_line(f"P_{camera.name}", intr.P), _line(f"R_rect_{camera.name}", intr.R),
                      _line(f"Tr_{camera.name}", camera.T_cam_lidar[:3])]
    return lines


def _line(key: str, matrix: np.ndarray) -> str:
    return f"{key}: " + " ".join(f"{v:.12e}" for v in np.asarray(matrix, dtype=np.float64).ravel())


def write_frame(sequence: Path, frame: SimFrame) -> None:
    name = f"{frame.index:06d}"
    frame.scan.points.astype("<f4").tofile(sequence / "velodyne" / f"{name}.bin")
    frame.scan.labels.astype("<u4").tofile(sequence / "labels" / f"{name}.label")
    for camera, render in frame.cameras.items():
        write_image(sequence / camera / f"{name}.png", render.image, [cv2.IMWRITE_PNG_COMPRESSION, 3])
    if frame.scan.time is not None:
        (sequence / "time").mkdir(exist_ok=True)
        (sequence / "sweep_poses").mkdir(exist_ok=True)
        frame.scan.time.astype("<f4").tofile(sequence / "time" / f"{name}.bin")
        lines = [f"{at - frame.stamp_ns} " + " ".join(f"{v:.12e}" for v in pose[:3].ravel())
                 for at, pose in frame.poses]
        (sequence / "sweep_poses" / f"{name}.txt").write_text("\n".join(lines) + "\n")


def write_dataset(out: str | Path, sim: Simulator, frames: Iterable[int], rig_path: str | Path | None = None,
                  sequence: str = "00", progress: bool = True, workers: int = 1,
                  stop: Callable[[], bool] | None = None, on_written: Callable[[int], None] | None = None) -> Path:
    """Simulate `frames` into a new sequence folder under `out`; returns the sequence folder.

    `stop()` is asked between frames (a Ctrl-C flag): when it says so, the frames written so far are kept and
    times.txt, poses.txt and sim.json describe exactly those. `on_written(n)` hears each frame written."""
    from tqdm import tqdm

    frames = list(frames)
    seq = Path(out) / "sequences" / sequence
    if (seq / "velodyne").exists() and any((seq / "velodyne").iterdir()):
        raise InputError(f"{seq}: holds a sequence already; choose a new --out or --sequence")
    for sub in ("velodyne", "labels", *sim.rig.camera_names):
        (seq / sub).mkdir(parents=True, exist_ok=True)
    (seq / "calib.txt").write_text("\n".join(calib_lines(sim.rig)) + "\n")
    if rig_path is not None:
        _copy_rig(Path(rig_path), Path(out) / "rig.yaml")
    times, poses, lighting = [], [], []
    T = sim.rig.cameras[0].T_cam_lidar
    made = sim.frames(frames, workers)
    for frame in tqdm(made, total=len(frames), desc="epmf sim dataset", unit="frame", disable=not progress):
        if stop is not None and stop():
            break
        write_frame(seq, frame)
        times.append(f"{(frame.stamp_ns - sim.start_ns) / NS_PER_S:.6e}")
        # KITTI poses: the first camera's pose in the world, as a 3x4 row-major matrix.
        poses.append(" ".join(f"{v:.9e}" for v in (frame.pose @ np.linalg.inv(T))[:3].ravel()))
        lighting.append(frame.lighting)
        if on_written is not None:
            on_written(len(times))
    made.close()  # stops a worker pool at once when the loop ended early
    frames = frames[:len(times)]
    (seq / "times.txt").write_text("\n".join(times) + "\n")
    (seq / "poses.txt").write_text("\n".join(poses) + "\n")
    meta = {"seed": sim.seed, "lidar": sim.lidar.name, "beams": sim.lidar.beams,
            "azimuth_steps": sim.lidar.azimuth_steps, "max_range": sim.lidar.max_range,
            "frames_per_scene": sim.frames_per_scene, "frames": frames, "lighting": lighting,
            "sweep": "instant" if sim.instant_sweep else "rolling"}
    if sim.placement != Placement():  # rare-class knobs: recorded when set, so default output is unchanged
        meta["placement"] = dataclasses.asdict(sim.placement)
    (seq / "sim.json").write_text(json.dumps(meta, indent=1) + "\n")
    return seq


def _copy_rig(source: Path, target: Path) -> None:
    """The rig beside the data, with its model path made absolute so it still resolves from there."""
    document = yaml.safe_load(source.read_text())
    (section,) = document.values()
    model = section["ros__parameters"].get("model", {})
    if model.get("path") and not Path(model["path"]).is_absolute():
        model["path"] = str((source.parent / model["path"]).resolve())
    target.write_text(yaml.safe_dump(document, sort_keys=False))
