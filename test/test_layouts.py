"""The RViz2 and Foxglove layouts name exactly the topics and the frame the shipped rigs' segmenter publishes,
and the shipped files are the generator's for the launch file's default rig."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from epmf_ros.core.rig import load_rig
from epmf_ros.ros.layouts import DIAGNOSTICS, foxglove_layout, named_topics, rviz_config

from .conftest import CONFIG, REPO

RIGS = sorted(path for path in CONFIG.glob("*.yaml") if not path.name.startswith("train"))
DEFAULT_RIG = CONFIG / "synthetic.yaml"  # launch/segmenter.launch.py's default: the rig of the shipped model


def published(rig) -> set[str]:
    """What the segmenter publishes for `rig` with output.overlay on (it can be switched on live)."""
    return {rig.labels_topic, *(f"/segmenter/overlay/{name}" for name in rig.camera_names)}


def test_the_rigs_are_found():
    assert {path.name for path in RIGS} >= {"kitti.yaml", "nuscenes.yaml", "synthetic.yaml"}


@pytest.mark.parametrize("path", RIGS, ids=lambda path: path.stem)
def test_the_rviz_layout_names_the_rigs_topics_and_frame(path):
    rig = load_rig(path)
    config = yaml.safe_load(rviz_config(rig))
    assert named_topics(config) == published(rig) | {rig.lidar_topic}
    manager = config["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == rig.lidar_frame
    (labels,) = [d for d in manager["Displays"] if d["Name"] == "labels"]
    assert labels["Class"] == "rviz_default_plugins/PointCloud2" and labels["Color Transformer"] == "RGB8"
    assert labels["Topic"]["Value"] == rig.labels_topic
    images = {d["Topic"]["Value"] for d in manager["Displays"] if d["Class"] == "rviz_default_plugins/Image"}
    assert images == published(rig) - {rig.labels_topic}


@pytest.mark.parametrize("path", RIGS, ids=lambda path: path.stem)
def test_the_foxglove_layout_names_the_rigs_topics_and_frame(path):
    rig = load_rig(path)
    layout = json.loads(foxglove_layout(rig))
    assert named_topics(layout) == published(rig) | {rig.lidar_topic, DIAGNOSTICS}
    panels = layout["configById"]
    assert panels["3D!segmenter"]["followTf"] == rig.lidar_frame
    assert panels["3D!segmenter"]["topics"][rig.labels_topic]["colorField"] == "rgb"
    images = {config["imageMode"]["imageTopic"] for panel, config in panels.items() if panel.startswith("Image!")}
    assert images == published(rig) - {rig.labels_topic}
    assert panels["DiagnosticSummary!segmenter"]["topicToRender"] == DIAGNOSTICS

    def leaves(node) -> list[str]:
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)  # every panel placed, none twice


@pytest.mark.parametrize("shipped, render", [("rviz/segmenter.rviz", rviz_config),
                                             ("foxglove/segmenter.json", foxglove_layout)])
def test_the_shipped_layouts_are_the_default_rigs(shipped, render, monkeypatch):
    monkeypatch.chdir(REPO)  # the header names the rig as the generator was given it
    assert (REPO / shipped).read_text() == render(load_rig(Path("config") / DEFAULT_RIG.name)), \
        f"{shipped} is stale: write it again with epmf_ros.ros.layouts"
