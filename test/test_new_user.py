"""Issue 36: the rough edges a new user met following the README, each held by a test."""

from __future__ import annotations

import pytest

from epmf_ros.tools.cli import build_parser


def help_text(capsys, *argv: str) -> str:
    with pytest.raises(SystemExit):
        build_parser().parse_args([*argv, "--help"])
    return capsys.readouterr().out


def test_sim_stats_runs_as_the_readme_writes_it_without_frames():
    from epmf_ros.sim.cli import STATS_FRAMES

    args = build_parser().parse_args(["sim", "stats", "--rare", "3"])
    assert args.frames == STATS_FRAMES and args.rare == 3.0


def test_segmenter_help_points_to_a_readme_section_that_exists():
    import re

    from epmf_ros.ros.startup import HELP
    from test.conftest import REPO

    sections = {line.lstrip("#").strip() for line in (REPO / "README.md").read_text().splitlines()
                if line.startswith("#")}
    named = re.findall(r'README, "([^"]+)"', HELP)
    assert named and all(name in sections for name in named), named
