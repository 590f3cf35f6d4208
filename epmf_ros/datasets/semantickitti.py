"""SemanticKITTI-layout dataset folders as Frames and raw labels (no torch: the evaluator reads them too).

Layout, the real SemanticKITTI's, which the simulator writes as well:

    <root>/sequences/<seq>/velodyne/<id>.bin  float32 x, y, z, intensity per point
    <root>/sequences/<seq>/labels/<id>.label  uint32 per point: raw label id, instance id in the upper 16 bits
    <root>/sequences/<seq>/<camera>/<id>.png  RGB image of each rig camera (image_2 for KITTI), or .jpg
    <root>/sequences/<seq>/calib.txt          optional KITTI calibration, "KEY: v1 v2 ..." per line

`root` may also be one sequence folder itself (it holds velodyne/). calib.txt, where present, wins over the
rig's calibration: camera `image_K` takes P<K> as P (3x4), R0_rect (3x3; identity when absent, as in the
odometry calib.txt) as R, and Tr or Tr_velo_to_cam (3x4, LiDAR to reference camera) as T_cam_lidar, so that
pixel ~ P . R0_rect . Tr . [x y z 1]^T (paper Eq. 1). Any other camera name `<name>` reads P_<name>,
R_rect_<name> and Tr_<name> (Tr when absent). Without calib.txt, or without a camera's keys, the rig's
intrinsics and extrinsic are used.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.base.image_files import read_image
from epmf_ros.base.system import NS_PER_S
from epmf_ros.core.frame import CameraView, Frame
from epmf_ros.core.geometry import Intrinsics, homogeneous
from epmf_ros.core.plausibility import check_point_file
from epmf_ros.core.rig import Rig

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


@dataclass(frozen=True)
class Sequence:
    """One sequence folder: its frame ids (file stems of velodyne/, sorted) and its calibration."""

    path: Path
    frame_ids: tuple[str, ...]
    calib: dict[str, np.ndarray]

    @property
    def name(self) -> str:
        return self.path.name


def sequence_dirs(root: str | Path, sequences: list[str] | tuple[str, ...] | None = None) -> list[Path]:
    """The sequence folders under `root` (all, sorted, or the named ones); `root` itself if it is one."""
    root = Path(root)
    if (root / "velodyne").is_dir():
        if sequences:
            raise InputError(f"{root}: is a single sequence folder; "
                             f"sequences {list(sequences)} cannot be chosen")
        return [root]
    base = root / "sequences"
    if not base.is_dir():
        raise InputError(f"{root}: not a SemanticKITTI-layout folder (no sequences/ and no velodyne/)")
    if sequences:
        dirs = [base / str(name) for name in sequences]
        missing = [d.name for d in dirs if not (d / "velodyne").is_dir()]
        if missing:
            raise InputError(f"{root}: sequences not found (or without velodyne/): {', '.join(missing)}")
        return dirs
    dirs = sorted(d for d in base.iterdir() if (d / "velodyne").is_dir())
    if not dirs:
        raise InputError(f"{root}: no sequence folder with velodyne/ under sequences/")
    return dirs


def open_sequence(path: str | Path) -> Sequence:
    path = Path(path)
    ids = tuple(sorted(p.stem for p in (path / "velodyne").glob("*.bin")))
    calib_file = path / "calib.txt"
    calib = read_calib(calib_file) if calib_file.is_file() else {}
    return Sequence(path=path, frame_ids=ids, calib=calib)


def read_calib(path: str | Path) -> dict[str, np.ndarray]:
    """A KITTI calib.txt: each line `KEY: numbers`; 12 numbers are a 3x4 matrix, 9 a 3x3."""
    calib: dict[str, np.ndarray] = {}
    for number, line in enumerate(Path(path).read_text().splitlines(), 1):
        if not line.strip():
            continue
        key, sep, values = line.partition(":")
        try:
            data = np.array([float(v) for v in values.split()], dtype=np.float64)
        except ValueError:
            raise InputError(f"{path}:{number}: {key.strip()}: not a list of numbers") from None
        if not sep or data.size not in (9, 12):
            raise InputError(f"{path}:{number}: expected `KEY: 9 or 12 numbers`, got {line[:60]!r}")
        calib[key.strip()] = data.reshape(3, -1)
    return calib


def calib_camera(
    calib: dict[str, np.ndarray], camera: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(P 3x4, R 3x3, T_cam_lidar 4x4) of a camera from calib.txt entries, or None if P is not there."""
    if camera.startswith("image_") and camera[6:].isdigit():
        p_key, r_keys, t_keys = f"P{camera[6:]}", ("R0_rect",), ("Tr", "Tr_velo_to_cam")
    else:
        p_key, r_keys, t_keys = f"P_{camera}", (f"R_rect_{camera}", "R0_rect"), (f"Tr_{camera}", "Tr")
    P = calib.get(p_key)
    if P is None or P.shape != (3, 4):
        return None
    R = next((calib[k] for k in r_keys if k in calib), np.eye(3))
    T = next((calib[k] for k in t_keys if k in calib), None)
    if T is None or T.shape != (3, 4) or R.shape != (3, 3):
        raise InputError(f"calib.txt: camera {camera} has {p_key} but no 3x4 {' or '.join(t_keys)} "
                         "(or R is not 3x3)")
    return P, R, homogeneous(T)


def read_points(path: Path) -> np.ndarray:
    # x, y, z, intensity
    return check_point_file(path, np.fromfile(path, dtype=np.float32), 4, "SemanticKITTI")




def image_path(sequence: Sequence, camera: str, frame_id: str) -> Path | None:
    for suffix in IMAGE_SUFFIXES:
        path = sequence.path / camera / f"{frame_id}{suffix}"
        if path.is_file():
            return path
    return None


def camera_view(sequence: Sequence, rig: Rig, camera: str, frame_id: str) -> CameraView | None:
    """One camera's view of a frame, or None when the sequence has no image of it."""
    path = image_path(sequence, camera, frame_id)
    if path is None:
        return None
    image = read_image(path, rig.max_image_pixels)
    from_calib = calib_camera(sequence.calib, camera)
    if from_calib is None:
        view = rig.camera(camera).view(image)
        if view.image.shape[:2] != (view.intrinsics.height, view.intrinsics.width):
            raise InputError(f"{path}: image is {image.shape[1]} x {image.shape[0]} "
                             "but the rig's intrinsics say "
                             f"{view.intrinsics.width} x {view.intrinsics.height} "
                             f"(and calib.txt has no {camera})")
        return view
    P, R, T = from_calib
    intrinsics = Intrinsics(width=image.shape[1], height=image.shape[0], K=P[:, :3].copy(), P=P, R=R,
                            D=np.zeros(5), distortion_model="plumb_bob")
    return CameraView(camera, image, intrinsics, T, rectified=True)


def load_frame(sequence: Sequence, frame_id: str, rig: Rig, cameras: tuple[str, ...] | None = None) -> Frame:
    """The frame's points and the views of the rig's cameras (or of `cameras`) that have an image."""
    points = read_points(sequence.path / "velodyne" / f"{frame_id}.bin")
    views = {}
    for camera in cameras or rig.camera_names:
        view = camera_view(sequence, rig, camera, frame_id)
        if view is not None:
            views[camera] = view
    return Frame(points=points, views=views)


def load_labels(sequence: Sequence, frame_id: str, n_points: int | None = None) -> np.ndarray | None:
    """Raw uint32 labels of a frame (None when the sequence has no labels/ file for it)."""
    path = sequence.path / "labels" / f"{frame_id}.label"
    if not path.is_file():
        return None
    labels = np.fromfile(path, dtype=np.uint32)
    if n_points is not None and len(labels) != n_points:
        raise InputError(f"{path}: {len(labels)} labels for a cloud of {n_points} points")
    return labels


def read_times(sequence: Sequence) -> np.ndarray | None:
    """times.txt: one time in seconds per frame of the sequence (None when the file is absent)."""
    path = sequence.path / "times.txt"
    if not path.is_file():
        return None
    try:
        times = np.array([float(line) for line in path.read_text().split()], dtype=np.float64)
    except ValueError:
        raise InputError(f"{path}: expected one number (seconds) per line") from None
    if len(times) < len(sequence.frame_ids):
        raise InputError(f"{path}: {len(times)} times for {len(sequence.frame_ids)} scans in velodyne/")
    return times


def frame_stamp_ns(times: np.ndarray | None, position: int) -> int:
    """The stamp of the sequence's scan at `position` (times.txt line), or 10 Hz from 0 without times.txt."""
    seconds = times[position] if times is not None else position / 10
    return round(float(seconds) * NS_PER_S)
