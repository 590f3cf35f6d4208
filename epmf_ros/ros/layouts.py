"""RViz2 and Foxglove layouts of what a rig's segmenter publishes: the labelled cloud coloured by its `rgb`
field, the input cloud, one overlay image per camera and (Foxglove) /diagnostics, in the LiDAR's frame.

One function per tool, from the rig alone, so a layout names exactly the topics and the frame the node
publishes for that rig. The files shipped in rviz/ and foxglove/ are these for the launch file's default
rig (config/kitti.yaml); `ros2 launch epmf_ros segmenter.launch.py rig:=X rviz:=true` renders X's.
The overlay displays are there whatever output.overlay says: it can be switched on live.
"""

from __future__ import annotations

import json
from typing import Any, NamedTuple

import yaml

from epmf_ros.core.rig import NODE_NAME, Rig

DIAGNOSTICS = "/diagnostics"


class LayoutTopics(NamedTuple):
    labels: str  # sensor_msgs/PointCloud2 with rgb
    cloud: str  # the rig's LiDAR input
    overlays: dict[str, str]  # camera -> sensor_msgs/Image
    frame: str  # the LiDAR's frame: the fixed frame (no tf is needed to draw the clouds)


def layout_topics(rig: Rig) -> LayoutTopics:
    return LayoutTopics(
        labels=rig.labels_topic,
        cloud=rig.lidar_topic,
        overlays={camera.name: f"/{NODE_NAME}/overlay/{camera.name}" for camera in rig.cameras},
        frame=rig.lidar_frame,
    )


def _topic(name: str) -> dict[str, Any]:
    # Best effort matches the node's reliable publishers and the best-effort drivers alike.
    return {"Value": name, "Depth": 5, "History Policy": "Keep Last", "Reliability Policy": "Best Effort",
            "Durability Policy": "Volatile"}


def _cloud(name: str, topic: str, colour: dict[str, Any], enabled: bool) -> dict[str, Any]:
    return {"Class": "rviz_default_plugins/PointCloud2", "Name": name, "Enabled": enabled,
            "Topic": _topic(topic), "Style": "Points", "Size (Pixels)": 3, "Alpha": 1, "Decay Time": 0,
            "Position Transformer": "XYZ", "Selectable": True, **colour}


def rviz_config(rig: Rig) -> str:
    """An RViz2 display config (YAML, as rviz2 -d reads) for the rig's segmenter."""
    topics = layout_topics(rig)
    displays = [
        {"Class": "rviz_default_plugins/Grid", "Name": "Grid", "Enabled": True,
         "Reference Frame": "<Fixed Frame>", "Cell Size": 10, "Plane Cell Count": 20},
        _cloud("labels", topics.labels, {"Color Transformer": "RGB8"}, True),  # the packed `rgb` field
        _cloud("input cloud", topics.cloud,
               {"Color Transformer": "Intensity", "Channel Name": "intensity", "Use rainbow": True,
                "Autocompute Intensity Bounds": True},
               False),
        *({"Class": "rviz_default_plugins/Image", "Name": f"overlay {camera}", "Enabled": True,
           "Topic": _topic(topic), "Normalize Range": True} for camera, topic in topics.overlays.items()),
    ]
    config = {
        "Panels": [{"Class": "rviz_common/Displays", "Name": "Displays"}],
        "Visualization Manager": {
            "Class": "",
            "Displays": displays,
            "Enabled": True,
            "Global Options": {
                "Fixed Frame": topics.frame, "Background Color": "48; 48; 48", "Frame Rate": 30,
            },
            "Name": "root",
            "Tools": [
                {"Class": "rviz_default_plugins/Interact"},
                {"Class": "rviz_default_plugins/MoveCamera"},
                {"Class": "rviz_default_plugins/Select"},
                {"Class": "rviz_default_plugins/FocusCamera"},
                {"Class": "rviz_default_plugins/Measure"},
            ],
            "Views": {"Current": {
                "Class": "rviz_default_plugins/Orbit", "Name": "Current View",
                "Target Frame": "<Fixed Frame>", "Distance": 40, "Pitch": 0.6, "Yaw": 3.14,
            }},
        },
        "Window Geometry": {"Width": 1600, "Height": 900},
    }
    header = f"# RViz2 layout of the segmenter for {rig.source} (epmf_ros/ros/layouts.py writes it)\n"
    return header + yaml.safe_dump(config, sort_keys=False, width=120)


def foxglove_layout(rig: Rig) -> str:
    """A Foxglove layout (JSON, Layouts > Import from file): a 3D panel with the labelled cloud coloured by
    `rgb` beside the input cloud, one image panel per overlay and a diagnostics summary."""
    topics = layout_topics(rig)
    three_d = "3D!segmenter"
    images = [f"Image!overlay_{camera}" for camera in topics.overlays]
    diagnostics = "DiagnosticSummary!segmenter"
    config: dict[str, Any] = {
        three_d: {
            "followMode": "follow-pose",
            "followTf": topics.frame,
            "scene": {},
            "topics": {
                topics.labels: {"visible": True, "colorField": "rgb", "colorMode": "rgb", "pointSize": 3},
                topics.cloud: {"visible": False, "colorField": "intensity", "colorMode": "colormap",
                               "colorMap": "turbo", "pointSize": 2},
            },
        },
        **{panel: {"imageMode": {"imageTopic": topic}}
           for panel, topic in zip(images, topics.overlays.values(), strict=True)},
        diagnostics: {"topicToRender": DIAGNOSTICS},
    }
    side: Any = diagnostics
    for panel in reversed(images):  # images stacked above the diagnostics
        side = {"first": panel, "second": side, "direction": "column"}
    document = {"configById": config, "globalVariables": {}, "userNodes": {},
                "layout": {"first": three_d, "second": side, "direction": "row", "splitPercentage": 65}}
    return json.dumps(document, indent=2) + "\n"


def named_topics(document: Any) -> set[str]:
    """Every topic name a layout document (either tool's, parsed) mentions: the strings starting with '/'."""
    if isinstance(document, dict):
        return set().union(*(named_topics(key) | named_topics(value) for key, value in document.items()))
    if isinstance(document, list):
        return set().union(*(named_topics(item) for item in document))
    return {document} if isinstance(document, str) and document.startswith("/") else set()
