"""The node's output publishers: the labelled cloud, the class-filtered cloud when the rig names classes,
and one overlay image per camera when asked.

Publishers come from the node's factory (`make`, `destroy`), so the managed node's lifecycle publishers
(switched on at activate, off at deactivate) plug in unchanged; the factory gives each its QoS (qos.py:
reliable by default, overridable by `qos_overrides.` parameters). The messages themselves are built in
`outputs.py`. With `output.lazy`, `wanted()` says whether any subscription matches an output (the frame is
then inferred), and an output without a subscriber is not built.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from sensor_msgs.msg import Image, PointCloud2

from epmf_ros.core.class_filter import ClassFilter
from epmf_ros.core.fusion import Segmentation
from epmf_ros.core.rig import Rig
from epmf_ros.ros.frames import AssembledFrame
from epmf_ros.ros.msgs.appended_fields import clashes
from epmf_ros.ros.outputs import LABEL_FIELDS, Palette, labelled_cloud, overlay_image
from epmf_ros.ros.parts import Part

MakePublisher = Callable[[type, str, int], Any]  # (message type, topic, depth) -> publisher
LABELS_DEPTH = 5
OVERLAY_DEPTH = 2


class Publishers(Part):
    """The labels publisher and the filtered one (`class_filter` given), made at configure; the overlays,
    made the first time output.overlay is true. `warn` says (once) that an input field is named like one
    of the label fields."""

    def __init__(self, rig: Rig, palette: Palette, make: MakePublisher, destroy: Callable[[Any], None],
                 class_filter: ClassFilter | None, warn: Callable[[str], None]) -> None:
        self.palette, self.make, self.destroy, self.warn = palette, make, destroy, warn
        self.class_filter = class_filter
        self.overlays: dict[str, Any] = {}
        self.labels = make(PointCloud2, rig.output_topic, LABELS_DEPTH)
        self.filtered = make(PointCloud2, rig.filtered.topic, LABELS_DEPTH) if class_filter else None
        self.clashes_said: set[tuple[str, ...]] = set()
        self.apply(rig)

    @property
    def topic(self) -> str:
        """The labelled cloud's topic, resolved (`~/labels` as /segmenter/labels), and the filtered one's."""
        filtered = f", filtered {self.filtered.topic_name}" if self.filtered else ""
        return self.labels.topic_name + filtered

    def apply(self, rig: Rig) -> None:
        """Overlays on (made once, at start or live); once made they stay, published while asked for."""
        self.rig = rig
        if rig.overlay and not self.overlays:
            self.overlays = {camera.name: self.make(Image, f"~/overlay/{camera.name}", OVERLAY_DEPTH)
                             for camera in rig.cameras}

    def _outputs(self) -> list[Any]:
        overlays = list(self.overlays.values()) if self.rig.overlay else []
        return [p for p in (self.labels, self.filtered, *overlays) if p is not None]

    def wanted(self) -> bool:
        """Whether some subscription matches one of the outputs (the frame is worth inferring)."""
        return any(publisher.get_subscription_count() > 0 for publisher in self._outputs())

    def _builds(self, publisher: Any) -> bool:
        return not self.rig.lazy or publisher.get_subscription_count() > 0

    def publish_labels(self, msg: PointCloud2, segmentation: Segmentation) -> None:
        """The input cloud with label, confidence and rgb, in its order and layout and with its header; and
        the points of the filter's classes alone, in the same layout."""
        said = tuple(clashes(msg, LABEL_FIELDS))
        if said and said not in self.clashes_said:
            self.clashes_said.add(said)
            self.warn(f"the input cloud has fields named {', '.join(said)}: the output's {', '.join(said)} "
                      "are the node's, the input's bytes stay in place unnamed")
        if self._builds(self.labels):
            self.labels.publish(labelled_cloud(msg, segmentation, self.palette))
        if self.filtered is not None and self._builds(self.filtered):
            rows = self.class_filter.mask(segmentation.labels, segmentation.seen)
            self.filtered.publish(labelled_cloud(msg, segmentation, self.palette, rows))

    def publish_overlays(self, msg: PointCloud2, assembled: AssembledFrame,
                         segmentation: Segmentation) -> None:
        """Each view's camera image with its labelled points, while output.overlay is true."""
        if not self.rig.overlay:
            return
        for view in segmentation.views:
            publisher = self.overlays.get(view.camera)
            if publisher is not None and self._builds(publisher):
                publisher.publish(overlay_image(msg, assembled, view, segmentation, self.palette))

    def cleanup(self) -> None:
        """Every publisher destroyed through the node's factory."""
        for publisher in [self.labels, self.filtered, *self.overlays.values()]:
            if publisher is not None:
                self.destroy(publisher)
        self.overlays = {}
