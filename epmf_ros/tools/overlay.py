"""Points drawn on camera images: the check every user runs on a new calibration (`epmf overlay`), and the
node's optional label overlay."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.base.image_files import write_image
from epmf_ros.base.outputs import output_folder
from epmf_ros.core.drawing import draw_points
from epmf_ros.core.frame import CameraView
from epmf_ros.core.geometry import CropPolicy, CropWindow, ViewGeometry, cac, project_points
from epmf_ros.core.plausibility import empty_views_warning, extrinsic_warning, model_rig_warnings
from epmf_ros.evaluation.sources import read_camera_images, read_point_file

if TYPE_CHECKING:
    from epmf_ros.core.rig import Camera, Rig


DEPTH_SCALE_M = 60.0  # depth_colors' far end: everything beyond is drawn as far
SCALE_TICKS_M = (0, 10, 20, 30, 40, 50, 60)


def depth_colors(depth: np.ndarray, max_depth: float = DEPTH_SCALE_M) -> np.ndarray:
    """Near red through yellow and green to far blue, as RGB uint8 (N x 3)."""
    import cv2

    scaled = np.clip(depth / max_depth * 255, 0, 255).astype(np.uint8)
    bgr = cv2.applyColorMap(255 - scaled, cv2.COLORMAP_JET).reshape(-1, 3)
    return bgr[:, ::-1].copy()


def depth_scale(width: int, max_depth: float = DEPTH_SCALE_M, height: int = 34) -> np.ndarray:
    """A strip to put under an overlay: the depth colours from 0 to `max_depth` left to right, with metre
    ticks, so the colours read as distances (RGB uint8, height x width x 3)."""
    import cv2

    strip = np.full((height, width, 3), 30, np.uint8)
    band = depth_colors(np.linspace(0.0, max_depth, width), max_depth)
    strip[2:14] = band[None]
    for metres in SCALE_TICKS_M:
        x = min(round(metres / max_depth * (width - 1)), width - 1)
        label = f"{metres} m" + ("+" if metres == max_depth else "")
        (text_w, _), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)
        left = int(np.clip(x - text_w // 2, 2, width - text_w - 2))
        strip[14:18, x] = 230
        cv2.putText(strip, label, (left, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (230, 230, 230), 1, cv2.LINE_AA)
    return strip


def with_depth_scale(picture: np.ndarray) -> np.ndarray:
    """The overlay with its depth colour scale below it."""
    return np.vstack([picture, depth_scale(picture.shape[1])])


def draw_window(
    image: np.ndarray, window: CropWindow, color: tuple[int, int, int] = (255, 255, 255)
) -> np.ndarray:
    import cv2

    out = np.ascontiguousarray(image)
    top_left = (window.col, window.row)
    bottom_right = (window.col + window.width - 1, window.row + window.height - 1)
    cv2.rectangle(out, top_left, bottom_right, color, 2)
    return out


def view_overlay(
    points: np.ndarray, view: CameraView, geometry: ViewGeometry, colors: np.ndarray
) -> np.ndarray:
    """The camera image (black where there is none) with the view's points in `colors` (one per kept
    point) and the CAC window outlined."""
    intrinsics = view.intrinsics
    canvas = view.image
    if canvas is None:
        canvas = np.zeros((intrinsics.height, intrinsics.width, 3), np.uint8)
    rows = geometry.rows + geometry.window.row
    cols = geometry.cols + geometry.window.col
    order = np.argsort(-np.linalg.norm(points[geometry.index, :3], axis=1))
    out = draw_points(canvas, rows[order], cols[order], colors[order])
    return draw_window(out, geometry.window)


def canvas_overlay(
    points: np.ndarray, view: CameraView, geometry: ViewGeometry, colors: np.ndarray
) -> np.ndarray:
    """view_overlay on a picture large enough for both the image and the window (a model's canvas may reach
    beyond the image: black there), so every point the model keeps is drawn."""
    intrinsics = view.intrinsics
    window = geometry.window
    top, left = min(0, window.row), min(0, window.col)
    bottom = max(intrinsics.height, window.row + window.height)
    right = max(intrinsics.width, window.col + window.width)
    picture = np.zeros((bottom - top, right - left, 3), np.uint8)
    if view.image is not None:
        picture[-top:-top + intrinsics.height, -left:-left + intrinsics.width] = view.image
    rows = geometry.rows + window.row - top
    cols = geometry.cols + window.col - left
    order = np.argsort(-np.linalg.norm(points[geometry.index, :3], axis=1))
    out = draw_points(picture, rows[order], cols[order], colors[order])
    shifted = CropWindow(window.row - top, window.col - left, window.height, window.width)
    return draw_window(out, shifted)


def run(args: argparse.Namespace) -> int:
    """`epmf overlay`: one PNG per camera in --out, and the counts of points in view."""
    from epmf_ros.core.rig import load_rig

    out = output_folder(args.out, "--out", empty=True)
    rig = load_rig(args.rig)
    points = read_point_file(Path(args.points), args.point_columns)
    images = read_camera_images(rig, args.image)
    report: dict = {"points": int(len(points)), "cameras": {}}
    rules = None
    if args.model:
        rules, report["model"] = model_rules(rig, args.model)
    out.mkdir(parents=True, exist_ok=True)
    seen = np.zeros(len(points), dtype=np.int32)
    for camera in rig.cameras:
        view, geometry, picture = camera_overlay(rig, camera, images.get(camera.name), points, rules)
        seen[geometry.index] += 1
        write_image(out / f"{camera.name}.png", with_depth_scale(picture))
        report["cameras"][camera.name] = {"in_view": int(len(geometry.index)),
                                          "crop": geometry.window.as_dict()}
        if rules is not None:
            report["cameras"][camera.name]["image"] = {"height": view.intrinsics.height,
                                                       "width": view.intrinsics.width}
            report["cameras"][camera.name]["resize"] = list(rules[camera.name].resize)
        warning = extrinsic_warning(points, view, rig.min_depth)
        if warning:
            print(f"epmf overlay: warning: {warning}", file=sys.stderr)
    if rules is not None and (warning := empty_views_warning(
            {name: cam["in_view"] for name, cam in report["cameras"].items()}, len(points))):
        print(f"epmf overlay: warning: {warning}", file=sys.stderr)
    report["in_any_view"] = int((seen >= 1).sum())
    report["in_two_or_more"] = int((seen >= 2).sum())
    if args.json:
        print(json.dumps(report))
    else:
        print_report(report, out)
    return 0


def model_rules(rig: Rig, model: str) -> tuple[dict, dict]:
    """The model's rules per camera (fusion.view_rules: raises when the rig's cameras do not fit it) and
    what the report says of the model."""
    from epmf_ros.core.engine import Engine
    from epmf_ros.core.fusion import view_rules

    info = Engine(model, warmup=False).info
    rules = view_rules(rig, info)
    for line in model_rig_warnings(rig, info):
        print(f"epmf overlay: warning: {line}", file=sys.stderr)
    return rules, {"path": str(model), "classes": len(info.classes), "keep": info.contract.keep,
                   "canvas": info.contract.canvas, "pad_multiple": rules[rig.camera_names[0]].policy.stride}


def camera_overlay(rig: Rig, camera: Camera, image: np.ndarray | None, points: np.ndarray, rules: dict | None
                   ) -> tuple[CameraView, ViewGeometry, np.ndarray]:
    """One camera's (view, geometry, picture): the rig's CAC window, or with `rules` what the model will
    look at (its resize, keep rule and canvas, by the pipeline's own functions)."""
    if camera.intrinsics is None:
        raise InputError(f"{rig.source}: camera {camera.name} has no intrinsics for offline use")
    if image is not None and image.shape[:2] != (camera.intrinsics.height, camera.intrinsics.width):
        raise InputError(
            f"camera {camera.name}: image is {image.shape[1]} x {image.shape[0]}, the rig says "
            f"{camera.intrinsics.width} x {camera.intrinsics.height}"
        )
    view = camera.view(image)
    if rules is None:
        policy = CropPolicy(stride=rig.crop.stride, size=rig.crop.size, extend_above=rig.crop.extend_above)
        projection = project_points(points[:, :3], view.T_cam_lidar, view.intrinsics, view.rectified,
                                    rig.min_depth)
        geometry = cac(projection, view.intrinsics.width, view.intrinsics.height, policy)
        colors = depth_colors(projection.depth[geometry.index])
        return view, geometry, view_overlay(points, view, geometry, colors)
    from epmf_ros.core.fusion import resize_view, view_geometry

    view = resize_view(view, rules[camera.name].resize)
    _, geometry = view_geometry(points, view, rules[camera.name].policy, rig.min_depth)
    depth = points[geometry.index, :3] @ view.T_cam_lidar[2, :3] + view.T_cam_lidar[2, 3]
    return view, geometry, canvas_overlay(points, view, geometry, depth_colors(depth))


def print_report(report: dict, out: Path) -> None:
    """The counts of `run` as lines, one per camera."""
    if "model" in report:
        model = report["model"]
        print(f"{model['path']}: keeps points by rule '{model['keep']}', canvas '{model['canvas']}' "
              f"(multiples of {model['pad_multiple']})")
    print(f"{report['points']} points, {report['in_any_view']} in a camera view, "
          f"{report['in_two_or_more']} in two or more; overlays in {out}/")
    for name, cam in report["cameras"].items():
        crop = cam["crop"]
        seen_as = ""
        if "image" in cam:
            seen_as = f" of the {cam['image']['height']} x {cam['image']['width']} image"
        print(f"  {name}: {cam['in_view']} in view, {'canvas' if seen_as else 'crop'} {crop['height']} x "
              f"{crop['width']} at row {crop['row']}, col {crop['col']}{seen_as}")


def register(subparsers: argparse._SubParsersAction) -> None:
    """The `epmf overlay` subcommand."""
    parser = subparsers.add_parser(
        "overlay", help="draw a scan on the camera images to check a rig's calibration",
        description="Writes one PNG per camera: the points coloured by depth on the image "
                    "(near red to far blue, the scale below it), the CAC window outlined.",
    )
    parser.add_argument("--rig", required=True, help="rig YAML")
    parser.add_argument("--points", required=True, help="float32 point file (x, y, z, intensity, ...)")
    parser.add_argument("--point-columns", type=int, default=4, metavar="K",
                        help="float32 values per point of --points")
    parser.add_argument("--image", action="append", default=[], metavar="CAMERA=FILE",
                        help="the image of one camera (repeatable); cameras without one are drawn on black")
    parser.add_argument("--out", required=True, metavar="DIR", help="a new (or empty) folder for the PNGs")
    parser.add_argument("--model", metavar="MODEL.onnx",
                        help="show what this model looks at: the points its input contract keeps "
                             "and its canvas per camera "
                             "(after its resize; black where the canvas reaches beyond the image)")
    parser.add_argument("--json", action="store_true", help="print the counts as JSON")
    parser.set_defaults(run=run)
