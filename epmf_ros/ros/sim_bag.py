"""Simulator output as a rosbag2 (sqlite3 or mcap, Jazzy message types), recorded the way a car's bag looks.

Per frame: the LiDAR PointCloud2 (x, y, z, intensity float32, ring uint16) stamped at 10 Hz; per camera an
Image (rgb8) and its CameraInfo, triggered a fixed 12 ms after the sweep starts plus a few ms of jitter, and
about one image in fifty lost; and the ground truth, a PointCloud2 with x, y, z and `label` (uint32 raw
SemanticKITTI ids, instance in the upper 16 bits) on `epmf_ros.core.topics.ground_truth_topic(lidar topic)`,
index-aligned with the LiDAR cloud and carrying its stamp. Record (bag) times add transport latency.
With a simulator camera delay (`epmf sim bag --camera-delay-ms`), the images carry their exposure stamp
(sweep + delay, no jitter) and the LiDAR's pose in the world at both stamps goes on epmf_ros.core.topics.EGO_POSE_TOPIC
(nav_msgs/Odometry, child frame the LiDAR's: a rig with `ego_motion.topic` and T_ego_lidar = I compensates).
The rig's TF tree (LiDAR -> each camera, the camera's frame its CameraInfo's frame_id) goes on /tf_static once,
before the first sweep.
A rolling sweep (the default; `--instant-sweep` is the old one) adds a per-point `time` field (float32,
seconds after the stamp, which is the sweep's start: the Velodyne convention; rig keys
`lidar.time_field: time`, `lidar.time_reference: start`), and the poses then go out at 100 Hz over each
sweep as well, with the images at their exact exposure stamps (sweep + delay).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from epmf_ros.core.topics import EGO_POSE_TOPIC, ground_truth_topic
from epmf_ros.ros.bags import BagWriter
from epmf_ros.ros.msgs.camera_info import make_camera_info
from epmf_ros.ros.msgs.image import make_image
from epmf_ros.ros.msgs.odometry import make_odometry
from epmf_ros.ros.msgs.pointcloud import build_cloud, make_header, make_pointcloud2
from epmf_ros.ros.tf_messages import TF_STATIC_TOPIC, make_tf_message, rig_static_transforms
from epmf_ros.sim.simulate import SimFrame, Simulator

CAMERA_DELAY_NS = 12_000_000  # cameras fire when the spinning LiDAR sweeps past the front
CAMERA_JITTER_NS = 3_000_000
IMAGE_LOSS = 0.02


def frame_messages(frame: SimFrame, sim: Simulator, typestore, seed: int) -> list[tuple[str, object, int]]:
    """(topic, message, record time) of one simulated frame, in record-time order."""
    rig = sim.rig
    rng = np.random.default_rng([seed, frame.index, 2])
    stamp = frame.stamp_ns
    pts = frame.scan.points
    header = make_header(stamp, rig.lidar_frame, typestore)
    columns = {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2], "intensity": pts[:, 3],
               "ring": frame.scan.ring.astype(np.uint16)}
    rolling = frame.scan.time is not None
    if rolling:
        columns["time"] = frame.scan.time.astype(np.float32)
    cloud = build_cloud(columns)
    truth = build_cloud({"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2], "label": frame.scan.labels.astype(np.uint32)})
    lidar_received = stamp + 100_000_000 + int(rng.integers(2_000_000, 8_000_000))  # after the full sweep
    out = [(rig.lidar_topic, make_pointcloud2(cloud, header, typestore=typestore), lidar_received),
           (ground_truth_topic(rig.lidar_topic), make_pointcloud2(truth, header, typestore=typestore),
            lidar_received + 1)]
    for pose, at in _poses(frame, sim, rolling):
        odometry = make_odometry(pose, make_header(at, "world", typestore), rig.lidar_frame, typestore)
        out.append((EGO_POSE_TOPIC, odometry, at + 1_000_000))
    for camera in rig.cameras:
        jitter = int(rng.integers(-CAMERA_JITTER_NS, CAMERA_JITTER_NS + 1))
        if sim.camera_delay_ns or rolling:  # the image shows the ego at exactly this stamp
            jitter = sim.camera_delay_ns - CAMERA_DELAY_NS
        lost = rng.random() < IMAGE_LOSS
        received = stamp + CAMERA_DELAY_NS + jitter + int(rng.integers(20_000_000, 35_000_000))
        if lost:
            continue
        cam_header = make_header(stamp + CAMERA_DELAY_NS + jitter, camera.name, typestore)
        out.append((camera.image_topic, make_image(frame.cameras[camera.name].image, cam_header,
                                                   typestore=typestore), received))
        out.append((camera.info_topic, make_camera_info(camera.intrinsics, cam_header, typestore=typestore),
                    received + 1))
    return sorted(out, key=lambda item: item[2])


def _poses(frame: SimFrame, sim: Simulator, rolling: bool) -> list[tuple[np.ndarray, int]]:
    """(pose, stamp) of the ego poses one frame publishes: none for the classic bag, the sweep's and the
    cameras' stamps with a camera delay, and every 10 ms over the sweep when it rolls (SimFrame.poses)."""
    if rolling:
        return [(pose, at) for at, pose in frame.poses]
    if not sim.camera_delay_ns:
        return []
    return [(frame.pose, frame.stamp_ns), (frame.camera_pose, frame.camera_stamp_ns)]


def write_sim_bag(path: str | Path, sim: Simulator, frames: Iterable[int], storage: str = "sqlite3",
                  progress: bool = True, workers: int = 1, stop: Callable[[], bool] | None = None,
                  on_written: Callable[[int], None] | None = None) -> Path:
    """Simulate `frames` (with `workers` processes) into a new bag folder at `path`.

    `stop()` is asked between frames (a Ctrl-C flag): when it says so, the bag is closed with the frames written
    so far, a whole bag with its metadata. `on_written(n)` hears each frame written."""
    from tqdm import tqdm

    frames = list(frames)
    with BagWriter(path, storage) as bag:
        made = sim.frames(frames, workers)
        for n, frame in enumerate(tqdm(made, total=len(frames), desc="epmf sim bag", unit="frame",
                                       disable=not progress), start=1):
            if stop is not None and stop():
                break
            if n == 1:  # the rig's TF tree, latched, before the first sweep's messages
                static = rig_static_transforms(sim.rig, frame.stamp_ns)
                bag.write(TF_STATIC_TOPIC, make_tf_message(static, bag.typestore), frame.stamp_ns)
            bag.write_all(frame_messages(frame, sim, bag.typestore, sim.seed))
            if on_written is not None:
                on_written(n)
        made.close()  # stops a worker pool at once when the loop ended early
    return Path(path)
