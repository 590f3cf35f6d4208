"""Does a rig fit the data it is asked to evaluate? A rig whose cameras match none of a dataset's image
folders, or whose topics a bag does not have, would score nothing and look like a result; it stops here
with one line naming what was expected and what was found."""

from __future__ import annotations

import sys
from collections.abc import Iterable
from pathlib import Path

from epmf_ros.base.errors import InputError
from epmf_ros.core.rig import Rig


def rig_model(rig: Rig) -> str:
    """The model the rig names (`model.path`), for a command given no --model; an InputError if none is
    there."""
    if rig.model_path is None:
        raise InputError(f"give --model (the rig {rig.source} names no model.path)")
    if not rig.model_path.is_file():
        raise InputError(f"{rig.source}: model.path {rig.model_path}: no such file (give --model)")
    return str(rig.model_path)


def check_sources(bags: Iterable[str] | None, dataset: str | None, rig: Rig) -> None:
    """Raise InputError when the rig cannot fit a source; a line on stderr when only some cameras miss."""
    for bag in bags or ():
        check_topics(bag, rig, bag_topics(bag))
        check_image_sizes(bag, rig, bag_image_sizes(bag, rig))
    if dataset:
        for sequence in sequence_folders(Path(dataset)):
            check_folders(sequence, rig)


def bag_topics(bag: str) -> set[str]:
    from epmf_ros.ros.bags import open_bag  # rosbags: only when a bag is checked

    reader = open_bag(Path(bag))
    try:
        return set(reader.topics)
    finally:
        reader.close()


def check_topics(source: str, rig: Rig, topics: set[str]) -> None:
    if rig.lidar_topic not in topics:
        raise InputError(f"{source}: no {rig.lidar_topic} (the rig's lidar.topic) in the bag; "
                         f"its topics: {', '.join(sorted(topics)) or 'none'}")
    missing = [camera for camera in rig.cameras if camera.image_topic not in topics]
    if missing:  # the bag reader needs every camera's image topic
        expected = "; ".join(f"{c.name}: {c.image_topic}" for c in rig.cameras)
        raise InputError(f"{source}: the bag has no image topic for camera "
                         f"{', '.join(c.name for c in missing)} "
                         f"(the rig's cameras: {expected}); its topics: {', '.join(sorted(topics))}")


def bag_image_sizes(bag: str, rig: Rig) -> dict[str, tuple[int, int]]:
    """camera -> (width, height) of its first CameraInfo in the bag, else of its first raw Image; cameras
    with neither (compressed images only) are absent. Reads one message per camera, not the bag."""
    from epmf_ros.ros.bags import open_bag

    reader = open_bag(Path(bag))
    topics = {c.topic for c in reader.connections}
    source = {}  # topic -> camera: the one message that tells each camera's size
    for camera in rig.cameras:
        if camera.info_topic in topics:
            source[camera.info_topic] = camera.name
        elif not camera.compressed and camera.image_topic in topics:
            source[camera.image_topic] = camera.name
    sizes: dict[str, tuple[int, int]] = {}
    try:
        connections = [c for c in reader.connections if c.topic in source]
        for connection, _, raw in reader.messages(connections=connections):
            name = source[connection.topic]
            if name not in sizes:
                msg = reader.deserialize(raw, connection.msgtype)
                sizes[name] = (int(msg.width), int(msg.height))
            if len(sizes) == len(set(source.values())):
                break
    except Exception:  # noqa: BLE001 - truncated storage: the bag reader names it, with the frame, later
        pass
    finally:
        reader.close()
    return sizes


def check_image_sizes(source: str, rig: Rig, sizes: dict[str, tuple[int, int]]) -> None:
    """The rig's intrinsics must be those of the bag's camera: otherwise every image fails as too large or too
    small, and the cause is the rig, not the bag."""
    for camera in rig.cameras:
        expected, found = camera.intrinsics, sizes.get(camera.name)
        if expected is None or found is None or found == (expected.width, expected.height):
            continue
        hint = f"; the rig it was converted with is {Path(source) / 'rig.yaml'}" \
            if (Path(source) / "rig.yaml").is_file() else ""
        raise InputError(f"{source}: camera {camera.name}'s images are {found[0]} x {found[1]}, but the rig "
                         f"{rig.source} gives intrinsics for {expected.width} x {expected.height} "
                         f"(camera.{camera.name}.intrinsics): the rig does not fit this bag{hint}")


def sequence_folders(root: Path) -> list[Path]:
    """The SemanticKITTI layout's sequence folders (those with velodyne/), or `root` when it is one."""
    if (root / "velodyne").is_dir():
        return [root]
    return sorted(path.parent for path in (root / "sequences").glob("*/velodyne") if path.is_dir())


def check_folders(sequence: Path, rig: Rig) -> None:
    folders = sorted(path.name for path in sequence.iterdir() if path.is_dir())
    missing = [name for name in rig.camera_names if name not in folders]
    if len(missing) == len(rig.camera_names):
        raise InputError(f"{sequence}: no image folder for any of the rig's cameras "
                         f"({', '.join(rig.camera_names)}); "
                         f"folders found: {', '.join(folders)} "
                         "(rename the cameras in the rig, or the folders)")
    for name in missing:
        _warn(f"{sequence}: camera {name} has no image folder: its points stay unscored")


def _warn(line: str) -> None:
    print(f"epmf eval: warning: {line}", file=sys.stderr)
