"""The report folder from hand-built accumulators: the JSON schema, the tables and the two figures."""

from __future__ import annotations

import json

import numpy as np
import pytest

from epmf_ros.core.metrics import MetricsAccumulator
from epmf_ros.evaluation.report import build_report, distance_table, write_report

NAMES = ("unlabeled", "car", "road", "building")


def accumulator(pred, gt, range_m) -> MetricsAccumulator:
    acc = MetricsAccumulator(len(NAMES), (0.0, 10.0, 20.0))
    acc.add(np.array(pred), np.array(gt), np.array(range_m, dtype=float))
    return acc


def test_report_json_schema_and_values(tmp_path):
    # bin 0-10: car right, road right; bin 10-20: road half wrong; 20+: empty
    perfect = accumulator([1, 2, 2, 2], [1, 2, 2, 2], [1.0, 2.0, 15.0, 16.0])
    wrong = accumulator([1, 2, 3, 2], [1, 2, 2, 2], [1.0, 2.0, 15.0, 16.0])
    report = write_report(tmp_path, {"a": perfect, "b": wrong}, NAMES, ["x.mcap"])
    on_disk = json.loads((tmp_path / "report.json").read_text())
    assert on_disk == report
    assert set(on_disk) == {"frames", "models", "score", "score_definition", "classes", "not_scored"}
    assert on_disk["not_scored"] == []
    assert on_disk["score"] == "ours" and on_disk["classes"] == list(NAMES)
    assert on_disk["frames"] == 1
    a = on_disk["models"]["a"]
    assert set(a) == {"overall", "bins"}
    assert a["overall"] == {"points": 4, "miou": 100.0, "iou": {"car": 100.0, "road": 100.0}}
    assert [b["range_m"] for b in a["bins"]] == [[0.0, 10.0], [10.0, 20.0], [20.0, None]]
    assert [b["points"] for b in a["bins"]] == [2, 2, 0]
    assert [b["share"] for b in a["bins"]] == [0.5, 0.5, 0.0]
    assert a["bins"][2]["miou"] is None and a["bins"][2]["iou"] == {}
    b = on_disk["models"]["b"]
    # overall road: tp 2, fn 1 -> 2/3; car 1; building only predicted: not in the mean
    assert b["overall"]["iou"] == pytest.approx({"car": 100.0, "road": 200 / 3})
    assert b["overall"]["miou"] == pytest.approx((100 + 200 / 3) / 2)
    assert b["bins"][1]["iou"] == pytest.approx({"road": 50.0})
    assert b["bins"][1]["miou"] == pytest.approx(50.0)
    assert set(b["bins"][0]) == {"range_m", "points", "share", "miou", "iou"}
    for name in ("report.md", "per_distance.png", "confusion.png"):
        assert (tmp_path / name).stat().st_size > 0
    md = (tmp_path / "report.md").read_text()
    assert "percent" in md
    assert "| b | 100.0 | 66.7 | 83.3 |" in md
    assert "| b | 100.0 | 50.0 | - | 83.3 |" in md


def test_distance_table_lists_every_bin_and_the_shares():
    acc = accumulator([1, 2], [1, 2], [5.0, 25.0])
    report = build_report({"lidar_only": acc}, NAMES)
    table = distance_table(report)
    lines = table.splitlines()
    assert lines[0].startswith("score: ours (")  # which score, since ours and the authors' differ
    assert lines[1].split()[-4:] == ["0-10", "10-20", "20+", "all"]
    assert lines[2].split() == ["lidar_only", "100.0", "-", "100.0", "100.0"]
    assert lines[3].split()[-4:] == ["50.0", "0.0", "50.0", "100.0"]
