"""The EPMF authors' two released models as profiles: the network each fits, its classes and palette, LiDAR
normalisation and input contract (facts of shared/reference/AUTHORS-CHECKPOINTS.md). Plain data, no torch:
`epmf import` writes a profile into a model file; tests and tools read the same definitions.
"""

from __future__ import annotations

from dataclasses import dataclass

from epmf_ros.base.errors import InputError
from epmf_ros.core.labels import CLASS_COLORS, CLASS_NAMES, NUSCENES_CLASS_COLORS, NUSCENES_CLASS_NAMES
from epmf_ros.core.model_info import CameraContract, FeatureFrame, InputContract, ModelInfo, input_names
from epmf_ros.core.rig import KITTI_LIDAR_MEAN, KITTI_LIDAR_STD

# nuScenes cameras the authors resize to 0.5 rows x 0.6 columns (900 x 1600 -> 450 x 960); CAM_BACK stays.
NUSCENES_RESIZED = (0.5, 0.6)
# Half-angles (degrees) of the authors' horizontal keep sectors (dataset_nuscenes_v2.py:137-144).
NUSCENES_SECTORS = {"CAM_FRONT": 35.0, "CAM_FRONT_RIGHT": 40.0, "CAM_BACK_RIGHT": 45.0, "CAM_BACK": 50.0,
                    "CAM_BACK_LEFT": 45.0, "CAM_FRONT_LEFT": 40.0}


@dataclass(frozen=True)
class Profile:
    """One released checkpoint: the network it fits and everything around its weights."""

    name: str
    kind: str  # pmf | epmf
    classes: tuple[str, ...]
    palette: tuple[tuple[int, int, int], ...]
    lidar_mean: tuple[float, ...]
    lidar_std: tuple[float, ...]
    feature_frame: FeatureFrame
    stride: int  # the network's: PMF's ResNet needs multiples of 16, EPMF's extra context block 32
    contract: InputContract
    trained_on: str


PROFILES: dict[str, Profile] = {
    "semantickitti-pmf": Profile(
        name="semantickitti-pmf", kind="pmf", classes=CLASS_NAMES, palette=CLASS_COLORS,
        lidar_mean=KITTI_LIDAR_MEAN, lidar_std=KITTI_LIDAR_STD, feature_frame=FeatureFrame.LIDAR, stride=16,
        # The whole image padded centred to the smallest multiple of 16 covering it: the authors' fixed
        # 7-row, 3-column pad for sequence 08's 370 x 1226 images (-> 384 x 1232), and any other size.
        contract=InputContract(image_scaling="unit", depth_origin="lidar", keep="kitti", canvas="image",
                               pad_multiple=16, pixel_winner="last", pixel_rounding="trunc"),
        trained_on="the authors' SemanticKITTI-PMF-ResNet34 (reported 63.9 mIoU on SemanticKITTI-FV val)",
    ),
    "nuscenes-epmf": Profile(
        name="nuscenes-epmf", kind="epmf", classes=NUSCENES_CLASS_NAMES, palette=NUSCENES_CLASS_COLORS,
        lidar_mean=(12.87, 0.01, 0.44, 11.97, 19.07), lidar_std=(13.21, 6.05, 1.96, 12.50, 21.23),
        feature_frame=FeatureFrame.CAMERA, stride=32,
        contract=InputContract(
            image_scaling="unit", depth_origin="camera", keep="sector", canvas="points", pad_multiple=64,
            pixel_winner="last", pixel_rounding="trunc",
            cameras=tuple(CameraContract(name, (1.0, 1.0) if name == "CAM_BACK" else NUSCENES_RESIZED, angle)
                          for name, angle in NUSCENES_SECTORS.items())),
        trained_on="the authors' nuScenes-EPMF-ResNet34 (reported 80.6 mIoU on nuScenes val)",
    ),
}


def profile(name: str) -> Profile:
    if name not in PROFILES:
        raise InputError(f"unknown profile {name!r} (choose from {', '.join(PROFILES)})")
    return PROFILES[name]


def profile_info(p: Profile) -> ModelInfo:
    """The metadata `epmf import` writes for this profile, without the network's settings."""
    return ModelInfo(
        kind=p.kind, classes=p.classes, palette=p.palette, lidar_mean=p.lidar_mean, lidar_std=p.lidar_std,
        image_mean=(0.0, 0.0, 0.0), image_std=(1.0, 1.0, 1.0), fixed_size=None, stride=p.stride,
        preset=f"authors:{p.name}", feature_frame=p.feature_frame, trained_on=p.trained_on,
        input_names=input_names(p.kind), contract=p.contract,
    )
