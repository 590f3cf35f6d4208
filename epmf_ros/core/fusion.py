"""FusionPipeline: a Frame in, per-point labels and confidence out. The one implementation of every step
from sensor data to labels, shared by the node, the evaluator, training and export validation."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import NamedTuple, Protocol

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.core.canvases import CameraCanvases
from epmf_ros.core.features import camera_frame_xyz, lidar_image
from epmf_ros.core.frame import CameraView, Frame
from epmf_ros.core.geometry import (
    CropPolicy,
    CropWindow,
    Intrinsics,
    Scratch,
    ViewGeometry,
    crop,
    keep_points,
    largest_canvas,
    project_front,
    unflat_pixel,
    xyz_float64,
)
from epmf_ros.core.model_info import DepthOrigin, FeatureFrame, InputContract, ModelInfo, PixelWinner
from epmf_ros.core.rig import Rig
from epmf_ros.core.view_canvas import Normalization, ViewCanvas, lidar_tensor, resized_image, rgb_tensor


@dataclass(frozen=True)
class ModelInputs:
    """What the network sees of one camera view, and where its points lie in it. The two dense tensors are
    painted from `canvas` on first use: an engine that prepares its own inputs never asks for them."""

    camera: str
    window: CropWindow
    index: np.ndarray  # indices of the view's points in the cloud
    pixel: np.ndarray  # flat pixel (row * width + col) of each of those points in the window: each point
    # takes its pixel's label, occluded points included (Sec. 3.5)
    winner: np.ndarray  # the point shown at its pixel (the nearest)
    canvas: ViewCanvas  # what the tensors are painted from
    blank: bool  # the camera was silent: a blank image stands in
    image_size: tuple[int, int] = (0, 0)  # (height, width) of the camera's own image, before any resize
    resize: tuple[float, float] = (1.0, 1.0)  # (rows, cols) scale from that image to the one the window is in
    outside: int = 0  # kept points beyond a fixed canvas, left unlabelled (InputContract.fixed_canvas)
    # (height, width) of the view's own canvas at the top left of a fixed one, which a format-5 graph labels
    # as if alone; the window's size without a fixed canvas (None: the whole window).
    extent: tuple[int, int] | None = None
    canvases: CameraCanvases | None = field(default=None, repr=False, compare=False)  # the camera's reused tensors

    @cached_property
    def lidar(self) -> np.ndarray:
        """1 x 5 x h x w, normalised."""
        return lidar_tensor(self.canvas, self.canvases)

    @cached_property
    def rgb(self) -> np.ndarray:
        """1 x 3 x h x w, normalised (the image resized by PIL first where the contract resizes it)."""
        return rgb_tensor(self.canvas, self.canvases)


@dataclass(frozen=True)
class Segmentation:
    """Index-aligned with the input cloud: label 0 and confidence 0 where no camera sees the point."""

    labels: np.ndarray  # N, uint16
    confidence: np.ndarray  # N, float32
    views: tuple[ModelInputs, ...]
    # Which view labelled each point, as the merge decided it: N int16 positions in `views`, -1 where no view
    # labels the point; and the rig's camera names, which `camera` indexes.
    source: np.ndarray | None = None
    rig_cameras: tuple[str, ...] = ()

    @property
    def seen(self) -> np.ndarray:
        """The points some camera labelled (label 0 alone cannot say: 0 is also a class id)."""
        return self.source >= 0

    @cached_property
    def camera(self) -> np.ndarray:
        """N int16: index into the rig's cameras of the view that labelled the point; -1 where none did."""
        return self._pixels[0]

    @cached_property
    def row(self) -> np.ndarray:
        """N int32: the point's row in that camera's own image (not the model's canvas); -1 where none
        labelled it or the pixel lies outside the image (a canvas may reach beyond it)."""
        return self._pixels[1]

    @cached_property
    def col(self) -> np.ndarray:
        """N int32: the column, as `row`."""
        return self._pixels[2]

    @cached_property
    def _pixels(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        # Computed on first use: the node publishes labels only and does not pay for this.
        return winning_pixels(self.views, self.source, self.rig_cameras)

    @property
    def degraded(self) -> bool:
        return any(view.blank for view in self.views)


@dataclass(frozen=True)
class ViewRules:
    """How one camera's inputs are built: the model's input contract (epmf_ros.core.model_info.InputContract)
    applied to that camera of the rig."""

    policy: CropPolicy
    resize: tuple[float, float] = (1.0, 1.0)  # (rows, cols) scale of the image and of K and P
    camera_frame_features: bool = False
    depth_origin: DepthOrigin = "lidar"
    winner: PixelWinner = "nearest"


class Engine(Protocol):
    """What the pipeline needs of an inference engine (epmf_ros.core.engine.Engine is the real one; one with
    `prepares` true also has `run_canvas(canvas, pixel)` and paints the tensors itself)."""

    info: ModelInfo  # normalisation, stride and input contract, from the model file's metadata

    def run(self, lidar: np.ndarray, rgb: np.ndarray | None, pixel: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]: ...


def validate_points(points: np.ndarray) -> np.ndarray:
    """N x 4 float32 points with the non-finite rows kept but zeroed out of every view (index alignment)."""
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] < 4:
        raise InputError(f"points must be N x 4 (x, y, z, intensity), got shape {points.shape}")
    return np.ascontiguousarray(points[:, :4], dtype=np.float32)


# A coordinate beyond this is no LiDAR return but a corrupt value (1e37 m squared overflows float32).
MAX_COORDINATE_M = 1e5


def usable_points(points: np.ndarray) -> np.ndarray | None:
    """Per point, whether it is a measurement: finite, coordinates within MAX_COORDINATE_M. None when every
    point is (the usual case, decided in one pass). Other points stay index-aligned, labelled 0."""
    xyz = points[:, :3]
    # A whole-array minimum and maximum (a per-column reduction over axis 0 was 4x slower): NaN fails every
    # comparison and infinities exceed the limits, so the slow path then finds the rows. First over all four
    # columns, contiguous (20x faster than over the x, y, z view): intensities within the limits too, the
    # usual case, settle it.
    with np.errstate(invalid="ignore"):
        if len(points) == 0 or (points.min() >= -MAX_COORDINATE_M and points.max() <= MAX_COORDINATE_M):
            return None
        if xyz.min() >= -MAX_COORDINATE_M and xyz.max() <= MAX_COORDINATE_M and np.isfinite(points[:, 3]).all():
            return None
        return np.isfinite(points).all(axis=1) & (np.abs(points[:, :3]) <= MAX_COORDINATE_M).all(axis=1)


def view_geometry(
    points: np.ndarray, view: CameraView, policy: CropPolicy, min_depth: float = 0.1,
    xyz64: np.ndarray | None = None, scratch: Scratch | None = None,
) -> tuple[np.ndarray, ViewGeometry]:
    """Project (Eq. 1), keep (the policy's rule) and crop (CAC, or the policy's canvas) one camera's view;
    unusable points (non-finite or absurdly far, zeroed in the returned copy) stay index-aligned and out of
    every view. `xyz64`: the points' x, y, z as float64 (N x 3), given only when every point is usable
    (usable_points None): converted and checked once per frame for all cameras instead of once per camera;
    `scratch`: memory for the whole-cloud projection, reused across calls (geometry.Scratch)."""
    finite = None if xyz64 is not None else usable_points(points)  # xyz64: the caller found all usable
    if finite is not None:
        points = np.where(finite[:, None], points, np.float32(0.0))
    intrinsics = view.intrinsics
    source = points[:, :3] if xyz64 is None else xyz64
    # Arrays over the points in front of the camera only, then over those kept: no N-long temporaries.
    front = project_front(source, view.T_cam_lidar, intrinsics, view.rectified, min_depth, scratch)
    if finite is not None:
        front = front.where(finite[front.index])
    kept = keep_points(points, front, view.T_cam_lidar, intrinsics.width, intrinsics.height, policy)
    return points, crop(kept, intrinsics.width, intrinsics.height, policy)


def resize_view(view: CameraView, scale: tuple[float, float]) -> CameraView:
    """The view as a model that resizes this camera sees it: the image resized to (int(rows * H),
    int(cols * W)) with antialiased bilinear filtering (PIL's, as torchvision's Resize on the authors'
    PIL images), and K and P scaled by the same factors, so points project into the resized image."""
    if tuple(scale) == (1.0, 1.0):
        return view
    resized = resized_intrinsics(view.intrinsics, scale, view.name)
    image = None if view.image is None else resized_image(view.image, (resized.height, resized.width))
    return replace(view, image=image, intrinsics=resized)


def resized_intrinsics(intrinsics: Intrinsics, scale: tuple[float, float], camera: str) -> Intrinsics:
    """The camera as resize_view's image shows it: (int(rows * H), int(cols * W)), K and P scaled alike."""
    rows, cols = scale
    height, width = int(rows * intrinsics.height), int(cols * intrinsics.width)
    if height < 1 or width < 1:
        raise InputError(f"camera {camera}: resizing {intrinsics.width} x {intrinsics.height} by {scale} "
                         "leaves no pixel")
    to_resized = np.diag([cols, rows, 1.0])
    return Intrinsics(width=width, height=height, K=to_resized @ intrinsics.K, P=to_resized @ intrinsics.P,
                      R=intrinsics.R, D=intrinsics.D, distortion_model=intrinsics.distortion_model)


def fixed_canvas(rig: Rig, name: str, policy: CropPolicy, resize: tuple[float, float]) -> tuple[int, int]:
    """The one canvas size of a camera under a fixed-canvas contract (geometry.largest_canvas), from the rig's
    intrinsics; InputError when the camera has none or the canvas exceeds input.max_image_pixels."""
    intrinsics = rig.camera(name).intrinsics
    if intrinsics is None:
        raise InputError(f"{rig.source}: camera {name}: a fixed canvas is computed from the rig's intrinsics, "
                         "and this camera has none")
    height, width = largest_canvas(resized_intrinsics(intrinsics, resize, name), policy)
    if height * width > rig.max_image_pixels:
        raise InputError(f"{rig.source}: camera {name}: fixed canvas {width} x {height} ({height * width} pixels) "
                         f"exceeds input.max_image_pixels {rig.max_image_pixels}")
    return height, width


def view_rules(rig: Rig, info: ModelInfo) -> dict[str, ViewRules]:
    """The model's input contract applied to each camera of the rig; InputError when a rig camera is not
    one the contract names."""
    contract = info.contract
    unfit = contract.unfit_camera(rig.camera_names)
    if unfit is not None:
        raise InputError(f"{rig.source}: camera {unfit} is not one the model was made for "
                         f"({', '.join(c.name for c in contract.cameras)})")
    base = CropPolicy(
        stride=contract.pad_multiple or max(rig.crop.stride, info.stride),
        size=tuple(info.fixed_size) if info.fixed_size else (rig.crop.size if contract.canvas == "cac" else None),
        extend_above=rig.crop.extend_above if contract.keep == "image" else 0,
        keep=contract.keep,
        canvas=contract.canvas,
        rounding=contract.pixel_rounding,
        min_lidar_x=contract.min_lidar_x,
    )
    camera_frame = info.feature_frame == FeatureFrame.CAMERA
    rules = {}
    for name in rig.camera_names:
        camera = contract.camera(name)
        policy = replace(base, half_angle=camera.half_angle)
        if contract.fixed_canvas:
            policy = replace(policy, fixed_canvas=fixed_canvas(rig, name, policy, tuple(camera.resize)))
        rules[name] = ViewRules(
            policy=policy,
            resize=tuple(camera.resize),
            camera_frame_features=camera_frame,
            depth_origin=contract.depth_origin,
            winner=contract.pixel_winner,
        )
    return rules


def camera_coverage(frame: Frame, rig: Rig, info: ModelInfo | None = None) -> np.ndarray:
    """The points inside at least one camera's view (CAC's, or the one `info`'s contract keeps): those the
    fusion network labels, and the points a front-view evaluation scores (the paper's SemanticKITTI-FV
    protocol)."""
    points = validate_points(frame.points)
    # Models with the default contract are scored where they always were: the rig's CAC views.
    rules = view_rules(rig, info) if info is not None and info.contract != InputContract() else None
    covered = np.zeros(len(points), dtype=bool)
    for name in rig.camera_names:
        view = frame.views.get(name)
        if view is not None:
            policy = rig.crop if rules is None else rules[name].policy
            if rules is not None:
                view = resize_view(replace(view, image=None), rules[name].resize)
            covered[view_geometry(points, view, policy, rig.min_depth)[1].index] = True
    return covered


def prepare_view(
    points: np.ndarray,
    view: CameraView,
    policy: CropPolicy,
    normalization: Normalization,
    min_depth: float = 0.1,
    camera_frame_features: bool = False,
    resize: tuple[float, float] = (1.0, 1.0),
    depth_origin: DepthOrigin = "lidar",
    winner: PixelWinner = "nearest",
    canvases: CameraCanvases | None = None,
    xyz64: np.ndarray | None = None,
    scratch: Scratch | None = None,
) -> ModelInputs:
    """Project (Eq. 1), crop (CAC) and gather what the two input tensors of one camera are painted from (they
    are painted on first use); `resize`, `depth_origin` and `winner` as ViewRules (a model's input contract)
    say. `canvases`: this camera's tensors of the last frame, reused where nobody holds them any more
    (epmf_ros.core.canvases); `xyz64` and `scratch` as view_geometry's."""
    intrinsics = view.intrinsics
    if view.image is not None:
        if view.image.ndim != 3 or view.image.shape[2] != 3:
            raise InputError(f"camera {view.name}: image must be H x W x 3 RGB, got shape {view.image.shape}")
        if view.image.shape[:2] != (intrinsics.height, intrinsics.width):
            raise InputError(
                f"camera {view.name}: image is {view.image.shape[1]} x {view.image.shape[0]} but CameraInfo "
                f"says {intrinsics.width} x {intrinsics.height}"
            )
    # The geometry needs only the resized camera; the image is resized when (and where) it is painted.
    image = view.image
    if tuple(resize) != (1.0, 1.0):
        view = replace(view, image=None, intrinsics=resized_intrinsics(intrinsics, resize, view.name))
    points, geometry = view_geometry(points, view, policy, min_depth, xyz64, scratch)
    coords = None
    if camera_frame_features:
        coords = camera_frame_xyz(points, geometry.index, view.T_cam_lidar)
    scan = lidar_image(points, geometry, coords, depth_from_xyz=coords is not None and depth_origin == "camera",
                       winner=winner)
    canvas = ViewCanvas(
        window=geometry.window, content=geometry.content, lidar_target=scan.target,
        lidar_values=scan.values, image=image, image_size=(view.intrinsics.height, view.intrinsics.width),
        normalization=normalization,
    )
    return ModelInputs(
        camera=view.name,
        window=geometry.window,
        index=geometry.index,
        pixel=scan.pixel,
        winner=scan.winner,
        canvas=canvas,
        blank=image is None,
        image_size=(intrinsics.height, intrinsics.width),
        resize=tuple(resize),
        outside=geometry.outside,
        extent=geometry.extent or (geometry.window.height, geometry.window.width),
        canvases=canvases,
    )


class ViewLabels(NamedTuple):
    """What one camera's pass labels."""

    index: np.ndarray  # the points of the cloud this view labels
    labels: np.ndarray  # one training id per index
    confidence: np.ndarray  # float32, the LiDAR stream's maximum softmax probability per index


def merge_views(n_points: int, views: Sequence[ViewLabels]) -> tuple[np.ndarray, np.ndarray]:
    """Each view's labels to one label per point: where views overlap, the most confident wins (Sec. 3.5);
    points outside every view keep label 0 and confidence 0."""
    labels, confidence, _ = merge_views_with_source(n_points, views)
    return labels, confidence


def merge_views_with_source(n_points: int, views: Sequence[ViewLabels]
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """merge_views, and per point the position in `views` of the view that won it (int16, -1: none)."""
    labels = np.zeros(n_points, dtype=np.uint16)
    confidence = np.zeros(n_points, dtype=np.float32)
    source = np.full(n_points, -1, dtype=np.int16)
    for k, (index, view_labels, view_confidence) in enumerate(views):
        better = view_confidence > confidence[index]
        chosen = index[better]
        labels[chosen] = view_labels[better]
        confidence[chosen] = view_confidence[better]
        source[chosen] = k
    return labels, confidence, source


def winning_pixels(views: Sequence[ModelInputs], source: np.ndarray, rig_cameras: Sequence[str]
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per point, the rig camera whose view won the merge (`source`: position in `views`) and the point's
    row and column in that camera's image; -1 for each where there is none."""
    camera = np.full(len(source), -1, dtype=np.int16)
    row = np.full(len(source), -1, dtype=np.int32)
    col = np.full(len(source), -1, dtype=np.int32)
    for k, inputs in enumerate(views):
        won = source[inputs.index] == k
        points = inputs.index[won]
        height, width = inputs.image_size
        row[points], col[points] = image_pixels(inputs.window, inputs.pixel[won], inputs.resize, width, height)
        camera[points] = list(rig_cameras).index(inputs.camera)
    return camera, row, col


def image_pixels(window: CropWindow, pixel: np.ndarray, resize: tuple[float, float], width: int, height: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Row and column (int32) in the camera's own image (width x height) of flat pixels of the model's
    window; -1 where a pixel lies outside the image. For a model that resizes the image, the resized
    pixel's centre scaled back (exact to one resized pixel)."""
    rows, cols = unflat_pixel(pixel, window.width)
    rows = rows + window.row
    cols = cols + window.col
    if resize != (1.0, 1.0):
        rows = np.floor((rows + 0.5) / resize[0])
        cols = np.floor((cols + 0.5) / resize[1])
    rows, cols = rows.astype(np.int32), cols.astype(np.int32)
    outside = (rows < 0) | (rows >= height) | (cols < 0) | (cols >= width)
    rows[outside] = -1
    cols[outside] = -1
    return rows, cols


class FusionPipeline:
    """Frame -> Segmentation for one rig and one engine."""

    def __init__(self, rig: Rig, engine: Engine):
        self.rig = rig
        self.engine = engine
        info = engine.info
        unit = info.contract.image_scaling == "unit"
        self.normalization = Normalization(
            lidar_mean=np.asarray(info.lidar_mean), lidar_std=np.asarray(info.lidar_std),
            image_mean=(0.0, 0.0, 0.0) if unit else tuple(info.image_mean),
            image_std=(1.0, 1.0, 1.0) if unit else tuple(info.image_std),
        )
        self.rules = view_rules(rig, info)  # raises when the rig's cameras do not fit the model
        first = self.rules[rig.camera_names[0]]
        # The first camera's policy and feature frame, for callers that build one view by hand.
        self.policy = first.policy
        self.camera_frame_features = first.camera_frame_features
        self.canvases = {name: CameraCanvases() for name in rig.camera_names}
        self.reported_outside: set[str] = set()  # cameras whose points fell outside their fixed canvas
        self.scratch = Scratch()  # the whole-cloud float64 arrays, reused frame to frame
        self.fixed_canvas = info.contract.fixed_canvas  # the engine is told each view's own canvas

    def prepare_view(self, points: np.ndarray, view: CameraView, xyz64: np.ndarray | None = None) -> ModelInputs:
        """One camera's inputs under the model's contract (`points` already validated; `xyz64` as
        view_geometry's)."""
        rules = self.rules.get(view.name)
        if rules is None:
            raise InputError(f"camera {view.name} is not a camera of the rig {self.rig.source}")
        inputs = prepare_view(points, view, rules.policy, self.normalization, self.rig.min_depth,
                              rules.camera_frame_features, rules.resize, rules.depth_origin, rules.winner,
                              self.canvases[view.name], xyz64, self.scratch)
        if inputs.outside and view.name not in self.reported_outside:
            self.reported_outside.add(view.name)  # once per camera: a changed calibration repeats every frame
            logging.getLogger(__name__).warning(
                "camera %s: %d kept points fall outside its fixed canvas %d x %d (has the calibration changed?); "
                "they stay unlabelled", view.name, inputs.outside, inputs.window.width, inputs.window.height)
        return inputs

    def prepare(self, frame: Frame) -> list[ModelInputs]:
        """Every present camera's inputs, in the rig's camera order. One thread: on the shared 2-core machine
        (load 7) preparing the cameras side by side in threads was slower, not faster."""
        points = validate_points(frame.points)
        xyz64 = None
        if usable_points(points) is None:
            xyz64 = xyz_float64(points, out=self.scratch.array("xyz", len(points)))
        return [
            self.prepare_view(points, view, xyz64)
            for name in self.rig.camera_names
            if (view := frame.views.get(name)) is not None
        ]

    def paint(self, views: Sequence[ModelInputs]) -> None:
        """Paint the views' tensors now, where the engine takes them painted (the CPU route), so that a caller
        timing its stages counts the painting as preparation, not inference."""
        if not self.engine_prepares:
            for view in views:
                view.lidar  # noqa: B018 (cached on the view)
                if self.needs_rgb:
                    view.rgb  # noqa: B018

    def coverage(self, frame: Frame) -> np.ndarray:
        """The points some camera's view keeps under the model's contract (camera_coverage)."""
        return camera_coverage(frame, self.rig, self.engine.info)

    def infer(self, inputs: ModelInputs) -> tuple[np.ndarray, np.ndarray]:
        extent = {"extent": inputs.extent} if self.fixed_canvas else {}  # test fakes take no extent
        if self.engine_prepares:
            return self.engine.run_canvas(inputs.canvas, inputs.pixel, **extent)
        return self.engine.run(inputs.lidar, inputs.rgb if self.needs_rgb else None, inputs.pixel, **extent)

    @property
    def engine_prepares(self) -> bool:
        """Whether the engine paints the tensors from each view's ViewCanvas itself (core.prepare_graph)."""
        return getattr(self.engine, "prepares", False)

    @property
    def needs_rgb(self) -> bool:
        return getattr(self.engine, "needs_rgb", True)

    def infer_views(self, views: Sequence[ModelInputs]) -> list[ViewLabels]:
        """Each view's labels, in the views' order. Views of one shape run as one batch in one engine call
        when the model file has a batch dimension (format 4); otherwise, and for engines without
        `run_batch` (test fakes), one call per view."""
        if not getattr(self.engine, "batched", False) or self.engine_prepares:
            # The engine's preparation graph paints one view at a time (batching those is not built yet).
            return [ViewLabels(v.index, *self.infer(v)) for v in views]
        groups: dict[tuple[int, int], list[int]] = {}
        for i, view in enumerate(views):
            groups.setdefault(view.lidar.shape[2:], []).append(i)
        out: list[ViewLabels | None] = [None] * len(views)
        for members in groups.values():
            lidar = np.concatenate([views[i].lidar for i in members])
            rgb = np.concatenate([views[i].rgb for i in members]) if self.needs_rgb else None
            pixels = [views[i].pixel for i in members]
            answers = (self.engine.run_batch(lidar, rgb, pixels, extents=[views[i].extent for i in members])
                       if self.fixed_canvas else self.engine.run_batch(lidar, rgb, pixels))
            for i, (labels, confidence) in zip(members, answers, strict=True):
                out[i] = ViewLabels(views[i].index, labels, confidence)
        return out

    def __call__(self, frame: Frame) -> Segmentation:
        views = self.prepare(frame)
        per_view = self.infer_views(views)
        labels, confidence, source = merge_views_with_source(len(frame.points), per_view)
        return Segmentation(labels=labels, confidence=confidence, views=tuple(views), source=source,
                            rig_cameras=tuple(self.rig.camera_names))
