"""Per-frame checks of input that parses but may be wrong: said (throttled or once), never refused.

A cloud in another frame than the rig's LiDAR, points that are no measurement (they stay in place, label 0,
confidence 0, counted), and intensities on another scale than the model's (a 1/64 sample of each cloud
until that has warned once).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from epmf_ros.core.fusion import usable_points
from epmf_ros.core.plausibility import intensity_warning
from epmf_ros.core.rig import Rig
from epmf_ros.ros.diagnostics import NodeCounts
from epmf_ros.ros.throttle import Throttle

INTENSITY_SAMPLE = 64  # every 64th usable point's intensity is enough to tell its scale


class FrameChecks:
    """The checks of one configured node: its rig's LiDAR, its model's intensity scale."""

    def __init__(self, rig: Rig, info: Any, counts: NodeCounts, throttle: Throttle, logger: Any,
                 lidar_topic: str = "") -> None:
        # the LiDAR's topic as the node subscribes it (resolved: namespace and remaps applied)
        self.lidar_topic, self.lidar_frame = lidar_topic or rig.lidar_topic, rig.lidar_frame
        self.info, self.counts, self.throttle, self.logger = info, counts, throttle, logger
        self.intensity_checked = False  # warn once when the rig's intensities are not the model's scale

    def frame_id(self, frame_id: str) -> None:
        """A cloud stamped in another frame than lidar.frame_id: the extrinsics may not apply."""
        if frame_id != self.lidar_frame:
            self.throttle.warn(f"cloud frame_id {frame_id!r} is not lidar.frame_id "
                               f"{self.lidar_frame!r}: the rig's extrinsics may not apply")

    def points(self, points: np.ndarray) -> None:
        """Count the points that are no measurement, and check the intensities' scale until it warned."""
        usable = usable_points(points)
        if usable is not None:
            unusable = int(len(points) - usable.sum())
            self.counts.unusable_points += unusable
            if unusable == len(points):
                self.throttle.warn(f"{self.lidar_topic}: no point of the cloud is finite and within range: "
                                   "published unlabelled")
        if not self.intensity_checked and "r" in self.info.lidar_channels:
            self._intensity(points if usable is None else points[usable])

    def _intensity(self, usable: np.ndarray) -> None:
        k = self.info.lidar_channels.index("r")
        warning = intensity_warning(usable[::INTENSITY_SAMPLE, 3], float(self.info.lidar_mean[k]),
                                    float(self.info.lidar_std[k]), self.lidar_topic)
        if warning:
            self.intensity_checked = True
            self.logger.warning(warning)
