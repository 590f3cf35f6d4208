"""Points drawn on camera images: the check every user runs on a new calibration (`epmf overlay`), and the
node's optional label overlay."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from epmf_ros.errors import InputError
from epmf_ros.frame import CameraView
from epmf_ros.geometry import CropPolicy, CropWindow, ViewGeometry, cac, project_points
from epmf_ros.outputs import output_folder, write_image
from epmf_ros.plausibility import check_point_file, extrinsic_warning


def depth_colors(depth: np.ndarray, max_depth: float = 60.0) -> np.ndarray:
    """Near red through yellow and green to far blue, as RGB uint8 (N x 3)."""
    import cv2

    scaled = np.clip(depth / max_depth * 255, 0, 255).astype(np.uint8)
    bgr = cv2.applyColorMap(255 - scaled, cv2.COLORMAP_JET).reshape(-1, 3)
    return bgr[:, ::-1].copy()


def draw_points(
    image: np.ndarray, rows: np.ndarray, cols: np.ndarray, colors: np.ndarray, radius: int = 1
) -> np.ndarray:
    """A copy of the image with a (2 radius + 1)-pixel square per point, far points drawn first."""
    out = image.copy()
    H, W = out.shape[:2]
    for dr in range(-radius, radius + 1):
        for dc in range(-radius, radius + 1):
            r, c = rows + dr, cols + dc
            ok = (r >= 0) & (r < H) & (c >= 0) & (c < W)
            out[r[ok], c[ok]] = colors[ok]
    return out


def draw_window(image: np.ndarray, window: CropWindow, color: tuple[int, int, int] = (255, 255, 255)) -> np.ndarray:
    import cv2

    out = np.ascontiguousarray(image)
    top_left = (window.col, window.row)
    bottom_right = (window.col + window.width - 1, window.row + window.height - 1)
    cv2.rectangle(out, top_left, bottom_right, color, 2)
    return out


def view_overlay(points: np.ndarray, view: CameraView, geometry: ViewGeometry, colors: np.ndarray) -> np.ndarray:
    """The camera image (black where there is none) with the view's points in `colors` (one per kept
    point) and the CAC window outlined."""
    intrinsics = view.intrinsics
    canvas = view.image if view.image is not None else np.zeros((intrinsics.height, intrinsics.width, 3), np.uint8)
    rows = geometry.rows + geometry.window.row
    cols = geometry.cols + geometry.window.col
    order = np.argsort(-np.linalg.norm(points[geometry.index, :3], axis=1))
    out = draw_points(canvas, rows[order], cols[order], colors[order])
    return draw_window(out, geometry.window)


def read_points(path: Path, columns: int) -> np.ndarray:
    if not path.is_file():
        raise InputError(f"{path}: points file not found")
    raw = np.fromfile(path, dtype=np.float32)
    if columns < 4:
        raise InputError(f"--point-columns must be at least 4 (x, y, z, intensity), got {columns}")
    return check_point_file(path, raw, columns)[:, :4]


def read_image(path: Path) -> np.ndarray:
    import cv2

    if not path.is_file():
        raise InputError(f"{path}: image file not found")
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputError(f"{path}: not an image OpenCV can read")
    return bgr[:, :, ::-1].copy()


def run(args: argparse.Namespace) -> int:
    from epmf_ros.rig import load_rig

    out = output_folder(args.out, "--out")
    rig = load_rig(args.rig)
    points = read_points(Path(args.points), args.point_columns)
    images: dict[str, np.ndarray] = {}
    for item in args.image:
        name, sep, file = item.partition("=")
        if not sep:
            raise InputError(f"--image {item!r}: expected CAMERA=FILE")
        rig.camera(name)
        images[name] = read_image(Path(file))
    out.mkdir(parents=True, exist_ok=True)
    policy = CropPolicy(stride=rig.crop.stride, size=rig.crop.size, extend_above=rig.crop.extend_above)
    seen = np.zeros(len(points), dtype=np.int32)
    report: dict = {"points": int(len(points)), "cameras": {}}
    for camera in rig.cameras:
        image = images.get(camera.name)
        if camera.intrinsics is None:
            raise InputError(f"{rig.source}: camera {camera.name} has no intrinsics for offline use")
        if image is not None and image.shape[:2] != (camera.intrinsics.height, camera.intrinsics.width):
            raise InputError(
                f"camera {camera.name}: image is {image.shape[1]} x {image.shape[0]}, the rig says "
                f"{camera.intrinsics.width} x {camera.intrinsics.height}"
            )
        view = camera.view(image)
        projection = project_points(points[:, :3], view.T_cam_lidar, view.intrinsics, view.rectified, rig.min_depth)
        geometry = cac(projection, view.intrinsics.width, view.intrinsics.height, policy)
        seen[geometry.index] += 1
        picture = view_overlay(points, view, geometry, depth_colors(projection.depth[geometry.index]))
        write_image(out / f"{camera.name}.png", picture)
        report["cameras"][camera.name] = {"in_view": int(len(geometry.index)), "crop": geometry.window.as_dict()}
        warning = extrinsic_warning(points, view, rig.min_depth)
        if warning:
            print(f"epmf overlay: warning: {warning}", file=sys.stderr)
    report["in_any_view"] = int((seen >= 1).sum())
    report["in_two_or_more"] = int((seen >= 2).sum())
    if args.json:
        print(json.dumps(report))
    else:
        print(f"{report['points']} points, {report['in_any_view']} in a camera view, "
              f"{report['in_two_or_more']} in two or more; overlays in {out}/")
        for name, cam in report["cameras"].items():
            crop = cam["crop"]
            print(f"  {name}: {cam['in_view']} in view, crop {crop['height']} x {crop['width']} "
                  f"at row {crop['row']}, col {crop['col']}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "overlay", help="draw a scan on the camera images to check a rig's calibration",
        description="Writes one PNG per camera: the points coloured by depth on the image, the CAC window outlined.",
    )
    parser.add_argument("--rig", required=True, help="rig YAML")
    parser.add_argument("--points", required=True, help="float32 point file (x, y, z, intensity, ...)")
    parser.add_argument("--point-columns", type=int, default=4, help="float32 values per point (default 4)")
    parser.add_argument("--image", action="append", default=[], metavar="CAMERA=FILE",
                        help="the image of one camera (repeatable); cameras without one are drawn on black")
    parser.add_argument("--out", required=True, help="folder for the PNGs")
    parser.add_argument("--json", action="store_true", help="print the counts as JSON")
    parser.set_defaults(run=run)
