"""The node's output publishers: the labelled cloud, and one overlay image per camera when asked.

Publishers come from the node's factory (`make`, `destroy`), so the managed node's lifecycle publishers
(switched on at activate, off at deactivate) plug in unchanged. The messages themselves are built in
`outputs.py`. Room for this round's outputs: a class-filtered cloud is one more publisher here, fed by the
same Segmentation; a lazy output skips building its message while it has no subscriber.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from sensor_msgs.msg import Image, PointCloud2

from epmf_ros.core.fusion import Segmentation
from epmf_ros.core.rig import Rig
from epmf_ros.ros.frames import AssembledFrame
from epmf_ros.ros.outputs import Palette, labelled_cloud, overlay_image
from epmf_ros.ros.parts import Part

MakePublisher = Callable[[type, str, int], Any]  # (message type, topic, depth) -> publisher
LABELS_DEPTH = 5
OVERLAY_DEPTH = 2


class Publishers(Part):
    """The labels publisher, made at configure; the overlays, made the first time output.overlay is true."""

    def __init__(self, rig: Rig, palette: Palette, make: MakePublisher,
                 destroy: Callable[[Any], None]) -> None:
        self.palette, self.make, self.destroy = palette, make, destroy
        self.overlays: dict[str, Any] = {}
        self.labels = make(PointCloud2, rig.output_topic, LABELS_DEPTH)
        self.apply(rig)

    @property
    def topic(self) -> str:
        """The labelled cloud's topic, resolved (`~/labels` as /segmenter/labels)."""
        return self.labels.topic_name

    def apply(self, rig: Rig) -> None:
        """Overlays on (made once, at start or live); once made they stay, published while asked for."""
        self.rig = rig
        if rig.overlay and not self.overlays:
            self.overlays = {camera.name: self.make(Image, f"~/overlay/{camera.name}", OVERLAY_DEPTH)
                             for camera in rig.cameras}

    def publish_labels(self, msg: PointCloud2, assembled: AssembledFrame, segmentation: Segmentation) -> None:
        """The input cloud with label, confidence and rgb, in its order and with its header."""
        self.labels.publish(labelled_cloud(msg, assembled, segmentation, self.palette))

    def publish_overlays(self, msg: PointCloud2, assembled: AssembledFrame,
                         segmentation: Segmentation) -> None:
        """Each view's camera image with its labelled points, while output.overlay is true."""
        if not self.rig.overlay:
            return
        for view in segmentation.views:
            if view.camera in self.overlays:
                image = overlay_image(msg, assembled, view, segmentation, self.palette)
                self.overlays[view.camera].publish(image)

    def cleanup(self) -> None:
        """Every publisher destroyed through the node's factory."""
        for publisher in [self.labels, *self.overlays.values()]:
            self.destroy(publisher)
        self.overlays = {}
