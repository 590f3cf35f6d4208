"""What `epmf bench node` sends beyond a random frame, and the node's stage figures it reports: a real frame
read from a folder (the shared nuScenes sample: LIDAR_TOP.bin and one jpeg per camera), images as
CompressedImage, and the per-stage p50/p99 and decode-pool counts of the node's /diagnostics (stages.py,
decode.py)."""

from __future__ import annotations

import array
from pathlib import Path
from typing import Any

import numpy as np

from epmf_ros.base.errors import InputError


def bench_frame_folder(rig: Any, folder: Path) -> tuple[np.ndarray, dict[str, bytes]]:
    """The points (N x 4, from LIDAR_TOP.bin: nuScenes' float32 x, y, z, intensity, ring) and each camera's
    jpeg bytes (<camera>.jpg) of a frame folder such as the shared nuScenes sample; InputError naming what
    is missing."""
    cloud = folder / "LIDAR_TOP.bin"
    missing = [p.name for p in (cloud, *(folder / f"{c.name}.jpg" for c in rig.cameras)) if not p.is_file()]
    if missing:
        raise InputError(f"{folder}: --frame needs LIDAR_TOP.bin and <camera>.jpg per camera; missing "
                         f"{', '.join(missing)}")
    points = np.fromfile(cloud, dtype=np.float32)
    if points.size % 5:
        raise InputError(f"{cloud}: not nuScenes' five float32 columns ({points.size} values)")
    return points.reshape(-1, 5)[:, :4], {c.name: (folder / f"{c.name}.jpg").read_bytes() for c in rig.cameras}


def compressed_msg(image: np.ndarray, jpeg: bytes | None, header: Any) -> Any:
    """A CompressedImage of `jpeg` as it is, else of `image` encoded as jpeg."""
    from epmf_ros.ros.msgs.image import make_compressed_image

    msg = make_compressed_image(image, header)
    if jpeg is not None:
        msg.data = array.array("B", jpeg)
    return msg


def stage_figures(diagnostics: dict[str, str]) -> dict[str, Any]:
    """The node's per-stage p50/p99 (ms; stages.py) and its decode pool's counts, where it reports them (a
    node before issue 39 does not)."""
    stages = {key.split("/")[1]: f"{diagnostics[key]}/{diagnostics.get(key[:-3] + 'p99', '?')}"
              for key in diagnostics if key.startswith("stage/") and key.endswith("/p50")}
    decode = {key.split("/")[1]: int(value) if value.isdigit() else value
              for key, value in diagnostics.items() if key.startswith("decode/")}
    return {"node_stage_p50_p99_ms": stages or None, "node_decode_pool": decode or None}

