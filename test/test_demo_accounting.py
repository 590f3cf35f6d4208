"""`make demo`'s frame count adds up: every frame played is scored, listed by eval as not scored, or named as
never received by the recorder."""

from __future__ import annotations

from epmf_ros.ros.bags import BagWriter
from epmf_ros.tools.demo import frames_summary

from . import ros_helpers as rh
from .test_bags import MS, cloud_msg, write_demo_bag


def test_frames_the_recorder_never_received_are_named_and_the_count_adds_up(tmp_path):
    write_demo_bag(tmp_path / "played", "mcap", frames=6, gt=False)
    with BagWriter(tmp_path / "recorded", "mcap") as bag:
        for k in (0, 1, 2, 4):  # frames 3 and 5 lost on the way to the recorder
            t = 1_000_000_000 + k * 100 * MS
            bag.write("/points", cloud_msg(rh.points(k, 500), t, bag.typestore), t + 2 * MS)
    line = frames_summary(tmp_path / "played", tmp_path / "recorded", "/points", scored=3)
    assert "6 frames played: 3 scored, 1 not scored (listed in report.md), 2 never received by the recorder" in line
    assert "1.300000 s" in line and "1.500000 s" in line


def test_the_demo_prints_paths_inside_the_repository_relative_to_it():
    from epmf_ros.tools.demo import REPO, shown

    line = shown([str(REPO / ".venv" / "bin" / "epmf"), "play", str(REPO / "bags" / "demo"), "--rate", "1.0"])
    assert line == ".venv/bin/epmf play bags/demo --rate 1.0"
    assert shown("/elsewhere/out") == "/elsewhere/out"
