"""Issue 26, defect 14: the small rough edges a new user meets, each held by a test."""

from __future__ import annotations

import os

import pytest

from epmf_ros.tools.cli import build_parser, main

from .dataset_fixtures import write_kitti_sequence


def help_text(capsys, *argv: str) -> str:
    with pytest.raises(SystemExit):
        build_parser().parse_args([*argv, "--help"])
    return capsys.readouterr().out


def test_convert_creates_a_missing_parent_folder_as_sim_bag_and_eval_do(tmp_path):
    seq = write_kitti_sequence(tmp_path / "08", frames=1)
    out = tmp_path / "not" / "yet" / "bag"
    assert main(["convert", "semantickitti", str(seq), "--out", str(out), "--no-progress"]) == 0
    assert (out / "metadata.yaml").is_file()


def test_convert_nuscenes_on_a_dataroot_that_does_not_exist_says_not_found(tmp_path, capsys):
    missing = tmp_path / "nowhere"
    assert main(["convert", "nuscenes", "--dataroot", str(missing), "--scene", "scene-0001",
                 "--out", str(tmp_path / "bag"), "--no-progress"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert f"{missing}: nuScenes dataroot not found" in line and "v1.0-mini" not in line


def test_export_says_what_it_wrote_also_when_it_verifies(tmp_path, capsys):
    pytest.importorskip("torch")
    out = tmp_path / "m.onnx"
    assert main(["export", "--init", "random", "--preset", "small", "--out", str(out), "--verify"]) == 0
    assert f"wrote {out}" in capsys.readouterr().out


def test_export_of_an_authors_checkpoint_points_to_epmf_import(tmp_path, capsys):
    torch = pytest.importorskip("torch")
    pth = tmp_path / "best_IOU_model.pth"
    torch.save({"lidar_stream.conv1.weight": torch.zeros(2, 2)}, pth)
    assert main(["export", "--checkpoint", str(pth), "--out", str(tmp_path / "m.onnx")]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert f"epmf import --authors-checkpoint {pth} --profile" in line
    assert not (tmp_path / "m.onnx").exists()


def test_the_printed_distance_table_says_which_score_it_is():
    from epmf_ros.evaluation.report import distance_table

    bins = [{"range_m": [0.0, None], "miou": 50.0, "share": 1.0}]
    for score in ("ours", "authors"):
        report = {"score": score, "models": {"m": {"bins": bins, "overall": {"miou": 50.0}}}}
        assert distance_table(report).splitlines()[0].startswith(f"score: {score} (")


def test_printed_report_paths_have_no_double_slash():
    from epmf_ros.evaluation.cli import report_path

    assert report_path("out/report/") == "out/report/report.md"
    assert report_path("out/report") == "out/report/report.md"


@pytest.mark.parametrize("option, default", [
    ("--azimuth-steps", "2048"), ("--max-range", "80"), ("--range-noise", "0.02"), ("--dropout", "0.01")])
def test_sim_help_shows_the_beam_models_defaults(capsys, option, default):
    text = " ".join(help_text(capsys, "sim", "bag").split("options:", 1)[1].split())
    after = text.split(option, 1)[1].split(" --", 1)[0]
    assert "default" in after and default in after, after


@pytest.mark.parametrize("kind", ["engine", "preprocess", "flops"])
def test_every_bench_has_a_description(capsys, kind):
    text = help_text(capsys, "bench", kind)
    body = text.split("\n\n")[1]  # the paragraph after the usage
    assert not body.startswith("options:"), text


def test_bench_node_keeps_the_callers_ros_domain_and_picks_only_valid_ones(monkeypatch):
    from epmf_ros.ros.bench_node import pick_domain

    monkeypatch.setenv("ROS_DOMAIN_ID", "42")
    assert pick_domain() == 42
    monkeypatch.delenv("ROS_DOMAIN_ID")
    assert all(1 <= pick_domain() <= 101 for _ in range(200))  # Linux's port range ends at domain 101
    monkeypatch.setenv("ROS_DOMAIN_ID", "300")
    with pytest.raises(Exception, match="ROS_DOMAIN_ID"):
        pick_domain()
    os.environ.pop("ROS_DOMAIN_ID", None)
