"""`epmf convert`: public datasets to rosbag2, recorded as a car's bag looks, with a rig YAML to replay them.

    epmf convert semantickitti sequences/08 --out bags/kitti08 [--images image_2 image_3] [--frames 0:100]
        [--storage sqlite3|mcap] [--compressed]
    epmf convert nuscenes --dataroot data/nuscenes --version v1.0-mini --scene scene-0061 --out bags/n0061
        [--sweeps] [--storage mcap]

Both stream: one frame's files are read, written and dropped before the next, whatever the length. The bag
goes to a hidden sibling folder and is renamed into place at the end, so a failure leaves no partial bag.
The bag folder holds `rig.yaml`, the rig that replays it (`epmf eval --rig BAG/rig.yaml --bag BAG ...`).
Topics and messages are listed in the README ("Real datasets as bags"). The TF tree goes on `/tf_static` first
(LiDAR and camera frames, each camera's frame its CameraInfo's frame_id; nuScenes' under base_link), and
nuScenes' ego poses also on `/tf` (odom -> base_link), so `epmf rig from-bag` reads the rig back.
"""

from __future__ import annotations

import argparse
import shutil
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.base.outputs import output_folder
from epmf_ros.core.model_info import FeatureFrame
from epmf_ros.core.topics import EGO_POSE_TOPIC, ground_truth_topic

KITTI_LIDAR_TOPIC = "/kitti/velo/pointcloud"
KITTI_LIDAR_FRAME = "velo_link"
# nuScenes' global frame and its ego, named as ROS's REP 105 names the odometry frame and the vehicle's
NUSCENES_WORLD_FRAME = "odom"
NUSCENES_EGO_FRAME = "base_link"
RIG_FILE = "rig.yaml"


@contextmanager
def new_bag(out: Path, storage: str) -> Iterator[Any]:
    """A BagWriter on a hidden sibling of `out`, renamed to `out` only when the block ends without error."""
    from epmf_ros.ros.bags import BagWriter

    if out.exists():
        raise InputError(f"{out}: exists already; a bag is written to a new folder")
    # as sim bag and eval do; output_folder checked it is writable
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = out.parent / f".{out.name}.converting"
    shutil.rmtree(staging, ignore_errors=True)  # a previous run's leftovers
    staging.mkdir()
    try:
        with BagWriter(staging / out.name, storage) as bag:
            yield bag
        (staging / out.name).rename(out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def frame_range(spec: str | None, n: int) -> range:
    """`A:B` (either side may be empty) as a range of frame indices within [0, n)."""
    if not spec:
        return range(n)
    start, sep, stop = spec.partition(":")
    try:
        a = int(start) if start else 0
        b = int(stop) if stop else n
    except ValueError:
        raise InputError(f"--frames {spec!r}: expected A:B (frame indices)") from None
    if not sep or a < 0 or b > n or a >= b:
        raise InputError(f"--frames {spec!r}: expected A:B with 0 <= A < B <= {n}")
    return range(a, b)


def compressed_image(data: bytes, fmt: str, header: Any, typestore: Any) -> Any:
    """A CompressedImage carrying the file's bytes as they are (no re-encoding)."""
    return typestore.types["sensor_msgs/msg/CompressedImage"](header=header, format=fmt,
                                                               data=np.frombuffer(data, np.uint8))


def cloud_message(points: np.ndarray, header: Any, typestore: Any, ring: np.ndarray | None = None) -> Any:
    from epmf_ros.ros.msgs.pointcloud import build_cloud, make_pointcloud2

    columns = {"x": points[:, 0], "y": points[:, 1], "z": points[:, 2], "intensity": points[:, 3]}
    if ring is not None:
        columns["ring"] = ring.astype(np.uint16)
    return make_pointcloud2(build_cloud(columns), header, typestore=typestore)


def truth_message(points: np.ndarray, labels: np.ndarray, header: Any, typestore: Any) -> Any:
    from epmf_ros.ros.msgs.pointcloud import build_cloud, make_pointcloud2

    columns = {"x": points[:, 0], "y": points[:, 1], "z": points[:, 2], "label": labels.astype(np.uint32)}
    return make_pointcloud2(build_cloud(columns), header, typestore=typestore)


def progress(total: int, desc: str, enabled: bool) -> Any:
    import sys

    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="frame", disable=not enabled, file=sys.stderr)


# -- SemanticKITTI -------------------------------------------------------------------------------------

def kitti_rig(sequence: Any, cameras: list[str], compressed: bool) -> Any:
    """The rig of a SemanticKITTI sequence: P<k> as P and K, R = R0_rect (identity in SemanticKITTI's
    calib.txt), T_cam_lidar = Tr, as the authors project (P2 . Tr); the image size from the first image's
    header (input.max_image_pixels' default bounds it)."""
    from epmf_ros.base.image_files import image_size
    from epmf_ros.core.geometry import Intrinsics
    from epmf_ros.core.rig import Camera, Rig
    from epmf_ros.datasets.semantickitti import calib_camera, image_path

    rig_cameras = []
    for name in cameras:
        calib = calib_camera(sequence.calib, name)
        if calib is None:
            key = f"P{name[6:]}" if name.startswith("image_") else f"P_{name}"
            raise InputError(f"{sequence.path}/calib.txt: no {key} for camera {name}")
        first = image_path(sequence, name, sequence.frame_ids[0])
        if first is None:
            raise InputError(f"{sequence.path}/{name}: no readable image for frame {sequence.frame_ids[0]}")
        width, height = image_size(first)
        P, R, T = calib
        intrinsics = Intrinsics(width=width, height=height, K=P[:, :3].copy(), P=P, R=R, D=np.zeros(5))
        image_topic = f"/kitti/{name}/image_raw" + ("/compressed" if compressed else "")
        rig_cameras.append(Camera(name, image_topic, f"/kitti/{name}/camera_info", T, rectified=True,
                                  compressed=compressed, intrinsics=intrinsics))
    return Rig(cameras=tuple(rig_cameras), lidar_topic=KITTI_LIDAR_TOPIC, lidar_frame=KITTI_LIDAR_FRAME,
               source="epmf convert semantickitti")


def kitti_messages(sequence: Any, frame_id: str, stamp: int, rig: Any,
                   typestore: Any) -> list[tuple[str, Any, int]]:
    """(topic, message, record time) of one SemanticKITTI frame; each image measured from its header
    before it is read or copied (input.max_image_pixels)."""
    from epmf_ros.base.image_files import image_size, read_image
    from epmf_ros.datasets.semantickitti import image_path, load_labels, read_points
    from epmf_ros.ros.msgs.camera_info import make_camera_info
    from epmf_ros.ros.msgs.image import make_image
    from epmf_ros.ros.msgs.pointcloud import make_header

    points = read_points(sequence.path / "velodyne" / f"{frame_id}.bin")
    labels = load_labels(sequence, frame_id, len(points))
    header = make_header(stamp, rig.lidar_frame, typestore)
    out = [(rig.lidar_topic, cloud_message(points, header, typestore), stamp)]
    if labels is not None:
        out.append((ground_truth_topic(rig.lidar_topic), truth_message(points, labels, header, typestore),
                    stamp))
    for camera in rig.cameras:
        path = image_path(sequence, camera.name, frame_id)
        if path is None:
            raise InputError(f"{sequence.path}/{camera.name}: no image for frame {frame_id}")
        cam_header = make_header(stamp, camera.name, typestore)
        if camera.compressed:
            image_size(path, rig.max_image_pixels)  # the bag's readers would decode what it claims
            fmt = "png" if path.suffix.lower() == ".png" else "jpeg"
            image = compressed_image(path.read_bytes(), fmt, cam_header, typestore)
        else:
            image = make_image(read_image(path, rig.max_image_pixels), cam_header, typestore=typestore)
        out.append((camera.image_topic, image, stamp))
        out.append((camera.info_topic, make_camera_info(camera.intrinsics, cam_header, typestore=typestore),
                    stamp))
    return out


def convert_semantickitti(args: argparse.Namespace) -> int:
    from epmf_ros.core.rig import rig_document
    from epmf_ros.datasets.semantickitti import frame_stamp_ns, open_sequence, read_times
    from epmf_ros.ros.tf_messages import rig_static_transforms

    out = output_folder(args.out, "--out", new=True)  # before any frame is read
    folder = Path(args.sequence)
    if not (folder / "velodyne").is_dir():
        raise InputError(f"{folder}: not a SemanticKITTI sequence folder (no velodyne/)")
    if not (folder / "calib.txt").is_file():
        raise InputError(f"{folder}: calib.txt missing")
    sequence = open_sequence(folder)
    if not sequence.frame_ids:
        raise InputError(f"{folder}/velodyne: no .bin scans")
    times = read_times(sequence)
    positions = frame_range(args.frames, len(sequence.frame_ids))
    rig = kitti_rig(sequence, args.images, args.compressed)
    start = time.perf_counter()
    with new_bag(out, args.storage) as bag, progress(len(positions), "convert", not args.no_progress) as bar:
        first_stamp = frame_stamp_ns(times, positions[0])
        bag.write_all([static_tf(rig_static_transforms(rig, first_stamp), bag)])
        for i in positions:
            stamp = frame_stamp_ns(times, i)
            bag.write_all(kitti_messages(sequence, sequence.frame_ids[i], stamp, rig, bag.typestore))
            bar.update(1)
        note = (f"Rig of SemanticKITTI sequence {folder.resolve()} as converted to this bag by epmf convert "
                "semantickitti.\n"
                "P = P<k> of calib.txt, R = R0_rect (identity when absent), T_cam_lidar = Tr.")
        (bag.path / RIG_FILE).write_text(rig_document(rig, note))
    return report(out, len(positions), time.perf_counter() - start)


def static_tf(transforms: list[Any], bag: Any) -> tuple[str, Any, int]:
    """The /tf_static message of these transforms, recorded at their stamp (before the first sensor
    message)."""
    from epmf_ros.ros.tf_messages import TF_STATIC_TOPIC, make_tf_message

    return TF_STATIC_TOPIC, make_tf_message(transforms, bag.typestore), min(t.stamp_ns for t in transforms)


def report(out: Path, frames: int, seconds: float) -> int:
    print(f"{frames} frames in {seconds:.1f} s ({frames / max(seconds, 1e-9):.1f} frames/s): {out} "
          f"(rig: {out / RIG_FILE})")
    return 0


# -- nuScenes ------------------------------------------------------------------------------------------

def nuscenes_rig(ds: Any, scenes: list[str], slop: float) -> Any:
    """The rig of the scenes' sensors (their first keyframe's calibration; nuScenes calibrates per log, so
    scenes of one bag must share it): static T_cam_lidar through the ego frame, the LiDAR's mounting as
    T_ego_lidar for the ego poses on EGO_POSE_TOPIC, compressed JPEG cameras, nuScenes' 17 classes."""
    from epmf_ros.core.labels import NUSCENES_CLASS_NAMES
    from epmf_ros.core.rig import Camera, Rig, SyncSettings
    from epmf_ros.datasets import nuscenes as nus

    rigs = []
    for scene in scenes:
        first = next(ds.keyframes(scene))
        cameras = tuple(
            Camera(name, f"/{name}/image_rect_compressed", f"/{name}/camera_info",
                   nus.static_extrinsic(first.lidar, record), rectified=True, compressed=True,
                   intrinsics=record.intrinsics())
            for name, record in first.cameras.items())
        if not cameras:
            raise InputError(f"{ds.root}: scene {scene} has no camera keyframes")
        rigs.append((cameras, first.lidar.T_ego_sensor))
    cameras, T_ego_lidar = rigs[0]
    for scene, (other, other_T) in zip(scenes[1:], rigs[1:], strict=True):
        same = ([c.name for c in other] == [c.name for c in cameras] and np.allclose(other_T, T_ego_lidar)
                and all(np.allclose(a.T_cam_lidar, b.T_cam_lidar)
                        and np.allclose(a.intrinsics.K, b.intrinsics.K)
                        for a, b in zip(cameras, other, strict=True)))
        if not same:
            raise InputError(f"scene {scene} has another calibration than {scenes[0]}: "
                             "convert it to its own bag")
    return Rig(cameras=cameras, lidar_topic=f"/{nus.LIDAR}", lidar_frame=nus.LIDAR,
               feature_frame=FeatureFrame.CAMERA,
               lidar_mean=np.array([12.87, 0.01, 0.44, 11.97, 19.07]),
               lidar_std=np.array([13.21, 6.05, 1.96, 12.50, 21.23]), classes=NUSCENES_CLASS_NAMES,
               sync=SyncSettings(queue_size=12, slop=slop, camera_timeout=0.5),
               ego_topic=EGO_POSE_TOPIC, T_ego_lidar=T_ego_lidar, source="epmf convert nuscenes")


def nuscenes_static_transforms(ds: Any, scene: str, rig: Any, stamp: int) -> list[Any]:
    """/tf_static of the scene's calibration: base_link -> LIDAR_TOP and base_link -> each camera, the
    calibrated_sensor records' own poses (so camera <- LiDAR through base_link is nus.static_extrinsic)."""
    from epmf_ros.ros.tf_messages import rig_static_transforms

    first = next(ds.keyframes(scene))
    cameras = {name: record.T_ego_sensor for name, record in first.cameras.items()}
    return rig_static_transforms(rig, stamp, NUSCENES_EGO_FRAME, first.lidar.T_ego_sensor, cameras)


def nuscenes_events(ds: Any, scene: str, sweeps: bool) -> list[tuple[int, str, str]]:
    """(timestamp us, channel, sample_data token) of the scene's LiDAR and camera records, in time order."""
    from epmf_ros.datasets import nuscenes as nus

    events = []
    for channel in (nus.LIDAR, *nus.CAMERAS):
        tokens = ds.channel_records(scene, channel, sweeps)
        events += [(int(ds.sample_data[t]["timestamp"]), channel, t) for t in tokens]
    return sorted(events)


def nuscenes_slop(ds: Any, scenes: list[str]) -> float:
    """The largest keyframe camera-to-LiDAR stamp gap, plus 10 ms: the sync slop the bag needs."""
    gaps = [abs(cam.timestamp_us - key.lidar.timestamp_us) for scene in scenes for key in ds.keyframes(scene)
            for cam in key.cameras.values()]
    return round(max(gaps, default=50_000) / 1e6 + 0.01, 3)


def nuscenes_messages(ds: Any, channel: str, token: str, rig: Any, typestore: Any,
                      posed: set[int]) -> list[tuple[str, Any, int]]:
    """(topic, message, record time) of one sample_data record, and the ego pose at its stamp (once)."""
    from epmf_ros.base.image_files import image_size
    from epmf_ros.datasets import nuscenes as nus
    from epmf_ros.ros.msgs.camera_info import make_camera_info
    from epmf_ros.ros.msgs.odometry import make_odometry_tq
    from epmf_ros.ros.msgs.pointcloud import make_header
    from epmf_ros.ros.tf_messages import TF_TOPIC, make_transform_stamped, tf_message

    record = ds.record(token)
    stamp = record.stamp_ns
    out = []
    if stamp not in posed:
        posed.add(stamp)
        header = make_header(stamp, NUSCENES_WORLD_FRAME, typestore)
        out.append((rig.ego_topic, make_odometry_tq(record.translation, record.rotation_xyzw, header,
                                                    NUSCENES_EGO_FRAME, typestore), stamp))
        # the pose's own numbers, as on the Odometry topic: both routes give the same matrix
        pose = make_transform_stamped(NUSCENES_WORLD_FRAME, NUSCENES_EGO_FRAME, stamp, record.translation,
                                      record.rotation_xyzw, typestore)
        out.append((TF_TOPIC, tf_message([pose], typestore), stamp))
    if channel == nus.LIDAR:
        points = nus.read_points(record.path)
        header = make_header(stamp, rig.lidar_frame, typestore)
        out.append((rig.lidar_topic, cloud_message(points, header, typestore, ring=points[:, 4]), stamp))
        labels_path = ds.labels_path(token) if record.is_key_frame else None
        if labels_path is not None:
            labels = nus.read_labels(labels_path, len(points))
            out.append((ground_truth_topic(rig.lidar_topic), truth_message(points, labels, header, typestore),
                        stamp))
        return out
    camera = rig.camera(channel)
    if not record.path.is_file():
        raise InputError(f"{record.path}: image file missing")
    image_size(record.path, rig.max_image_pixels)  # copied as it is, but measured: bag readers decode it
    header = make_header(stamp, channel, typestore)
    fmt = "png" if record.path.suffix.lower() == ".png" else "jpeg"
    out.append((camera.image_topic, compressed_image(record.path.read_bytes(), fmt, header, typestore),
                stamp))
    intrinsics = record.intrinsics() if record.K is not None else camera.intrinsics
    out.append((camera.info_topic, make_camera_info(intrinsics, header, typestore=typestore), stamp))
    return out


def convert_nuscenes(args: argparse.Namespace) -> int:
    from epmf_ros.core.rig import rig_document
    from epmf_ros.datasets.nuscenes import NuScenes

    out = output_folder(args.out, "--out", new=True)  # before the tables are read
    ds = NuScenes(args.dataroot, args.version)
    scenes = list(dict.fromkeys(args.scene))
    for scene in scenes:
        ds.scene(scene)  # a name that does not exist fails before anything is written
    rig = nuscenes_rig(ds, scenes, nuscenes_slop(ds, scenes))
    events = [event for scene in scenes for event in nuscenes_events(ds, scene, args.sweeps)]
    events = [e for e in events if e[1] == rig.lidar_topic.strip("/") or e[1] in rig.camera_names]
    clouds = sum(1 for e in events if e[1] == rig.lidar_topic.strip("/"))
    start = time.perf_counter()
    posed: set[int] = set()
    with new_bag(out, args.storage) as bag, progress(clouds, "convert", not args.no_progress) as bar:
        first_ns = events[0][0] * 1000 if events else 0
        bag.write_all([static_tf(nuscenes_static_transforms(ds, scenes[0], rig, first_ns), bag)])
        for _, channel, token in events:
            bag.write_all(nuscenes_messages(ds, channel, token, rig, bag.typestore, posed))
            if channel == rig.lidar_topic.strip("/"):
                bar.update(1)
        note = (f"Rig of nuScenes {ds.version} scene(s) {', '.join(scenes)} as converted to this bag by epmf "
                "convert nuscenes.\nT_cam_lidar = cam_to_ego^-1 . lidar_to_ego (calibrated_sensor); "
                f"the ego poses on {EGO_POSE_TOPIC} make it\n"
                "the devkit's chain at each camera's stamp (ego_motion).")
        (bag.path / RIG_FILE).write_text(rig_document(rig, note))
    return report(out, clouds, time.perf_counter() - start)


# -- command line ----------------------------------------------------------------------------------------

def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "convert", help="convert SemanticKITTI or nuScenes to a rosbag2 with ground truth and a rig YAML",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    formats = parser.add_subparsers(dest="format", metavar="FORMAT", required=True)

    kitti = formats.add_parser(
        "semantickitti", help="one SemanticKITTI sequence folder",
        description="Writes one SemanticKITTI sequence (scans, labels, the chosen camera folders) "
                    "as a rosbag2 with ground truth, its calib.txt as the bag's rig YAML.")
    kitti.add_argument("sequence", metavar="SEQUENCE_DIR",
                       help="velodyne/*.bin, labels/*.label (optional), image_2/*.png, calib.txt, times.txt")
    kitti.add_argument("--images", nargs="+", default=["image_2"], metavar="CAM",
                       help="image folders to convert, each a camera with P<k> in calib.txt "
                            "(default image_2)")
    kitti.add_argument("--frames", metavar="A:B", help="only frames A to B-1 (indices into velodyne/)")
    kitti.add_argument("--compressed", action="store_true",
                       help="sensor_msgs/CompressedImage with the PNG bytes as they are, not raw rgb8 Images")
    _common(kitti)
    kitti.set_defaults(run=convert_semantickitti)

    nus = formats.add_parser(
        "nuscenes", help="nuScenes scenes (v1.0-mini or v1.0-trainval)",
        description="Writes nuScenes scenes (LIDAR_TOP, the six cameras, lidarseg ground truth, ego poses) "
                    "as a rosbag2, with the scenes' calibration as the bag's rig YAML.")
    nus.add_argument("--dataroot", required=True, metavar="DIR",
                     help="holds samples/, sweeps/, lidarseg/, v1.0-*/")
    nus.add_argument("--version", metavar="V", help="nuScenes table version (default: the only one there)")
    nus.add_argument("--scene", action="append", required=True, metavar="NAME",
                     help="scene name (e.g. scene-0061); repeatable, scenes of one calibration")
    nus.add_argument("--sweeps", action="store_true",
                     help="every LiDAR and camera sweep between the keyframes, not only keyframes "
                          "(labels stay on keyframes)")
    _common(nus)
    nus.set_defaults(run=convert_nuscenes)


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="BAG", help="the new bag folder")
    parser.add_argument("--storage", choices=("sqlite3", "mcap"), default="sqlite3",
                        help="bag storage plugin")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
