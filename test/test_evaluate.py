"""The evaluator: scoring samples through the real FusionPipeline, saving predictions, the CLI's checks,
and (once bags exist) `epmf eval` end to end on simulator bags."""

from __future__ import annotations

import numpy as np
import pytest

from epmf_ros.base.errors import InputError
from epmf_ros.core.frame import Frame
from epmf_ros.core.fusion import FusionPipeline
from epmf_ros.core.labels import CLASS_COLORS, CLASS_NAMES
from epmf_ros.core.metrics import iou_per_class, mean_iou
from epmf_ros.core.model_info import ModelInfo
from epmf_ros.core.rig import load_rig
from epmf_ros.evaluation.evaluate import (
    Sample,
    StageTimes,
    TimedEngine,
    label_lut,
    model_names,
    model_predictor,
    number_saved,
    point_range,
    recorded_predictor,
    safe_name,
    score_samples,
)
from epmf_ros.evaluation.sources import to_training

from .conftest import CONFIG

N_CLASSES = 20


class ConstantEngine:
    """Labels every pixel `label` with confidence 1: a deliberately wrong model whose errors a test can count."""

    def __init__(self, label: int):
        self.label = label
        self.info = ModelInfo(kind="epmf", classes=CLASS_NAMES, palette=CLASS_COLORS, lidar_mean=(0.0,) * 5,
                              lidar_std=(1.0,) * 5, image_mean=(0.5,) * 3, image_std=(0.25,) * 3, fixed_size=None)

    def run(self, lidar, rgb, pixel):
        return np.full(len(pixel), self.label, np.uint16), np.ones(len(pixel), np.float32)


def kitti_frame(rng, n=3000) -> tuple[Frame, np.ndarray]:
    """Points ahead of the KITTI camera (x forward) at 2-90 m, and as many behind it, which no camera sees."""
    rig = load_rig(CONFIG / "kitti.yaml")
    ahead = np.column_stack([rng.uniform(2, 90, n), rng.uniform(-1, 1, n), rng.uniform(-1.5, 0.5, n)])
    behind = ahead * [-1, 1, 1]
    xyz = np.vstack([ahead, behind])
    points = np.column_stack([xyz, rng.uniform(0, 1, 2 * n)]).astype(np.float32)
    view = rig.camera("image_2").view(None)
    return Frame(points, {"image_2": view}), np.r_[np.ones(n, bool), np.zeros(n, bool)]


def test_recorded_ground_truth_scores_100_in_every_bin():
    rng = np.random.default_rng(0)
    samples = []
    for _ in range(3):
        frame, _ = kitti_frame(rng)
        gt = rng.integers(0, N_CLASSES, len(frame.points)).astype(np.uint16)
        samples.append(Sample(frame, gt, recorded=gt.copy()))
    partial = score_samples(samples, {"/labels": recorded_predictor}, N_CLASSES)
    acc = partial.accumulators["/labels"]
    assert partial.frames == acc.frames == 3
    for confusion in acc.confusion:
        assert mean_iou(confusion) == pytest.approx(1.0)
    assert acc.overall.sum() == sum(int((s.gt != 0).sum()) for s in samples)


def test_constant_model_through_the_pipeline_scores_what_we_count_by_hand():
    rng = np.random.default_rng(1)
    rig = load_rig(CONFIG / "kitti.yaml")
    times = StageTimes()
    pipeline = FusionPipeline(rig, TimedEngine(ConstantEngine(9), times))  # "road" everywhere in view
    frame, ahead = kitti_frame(rng)
    gt = rng.choice([9, 13], len(frame.points)).astype(np.uint16)  # road and building
    in_view = np.zeros(len(frame.points), bool)
    in_view[pipeline.prepare(frame)[0].index] = True
    assert in_view[~ahead].sum() == 0 and in_view.sum() > 100
    partial = score_samples([Sample(frame, gt)], {"const": model_predictor(pipeline, times)}, N_CLASSES,
                            edges=(0.0, 30.0), times=times)
    confusion = partial.accumulators["const"].overall
    road, building = gt == 9, gt == 13
    # road: hit where seen, missed (label 0) elsewhere; building: always wrong, as road where seen
    assert confusion[9, 9] == (road & in_view).sum()
    assert confusion[9, 0] == (road & ~in_view).sum()
    assert confusion[13, 9] == (building & in_view).sum()
    assert confusion[13, 0] == (building & ~in_view).sum()
    iou = iou_per_class(confusion)
    expected_road = (road & in_view).sum() / (road.sum() + (building & in_view).sum())
    assert iou[9] == pytest.approx(expected_road, abs=1e-12)
    assert mean_iou(confusion) == pytest.approx(expected_road / 2, abs=1e-12)
    near = point_range(frame.points) < 30
    assert partial.accumulators["const"].confusion[0].sum() == (near & (gt != 0)).sum()
    assert times.seconds["inference"] > 0 and times.seconds["preprocess"] > 0


def test_saved_predictions_are_index_aligned_and_numbered_in_order(tmp_path):
    from epmf_ros.evaluation.evaluate import _saver

    rng = np.random.default_rng(2)
    frames = [kitti_frame(rng, 50)[0] for _ in range(4)]
    samples = [Sample(f, rng.integers(0, N_CLASSES, len(f.points)), rng.integers(0, N_CLASSES, len(f.points)))
               for f in frames]
    first = score_samples(samples[:2], {"t": recorded_predictor}, N_CLASSES, save=_saver(tmp_path, 0, False))
    second = score_samples(samples[2:], {"t": recorded_predictor}, N_CLASSES, save=_saver(tmp_path, 1, False))
    merged = first.merge(second)
    number_saved(merged)
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{i:06d}_frame_0.npz" for i in range(4)]
    for i, sample in enumerate(samples):
        data = np.load(tmp_path / f"{i:06d}_frame_0.npz")
        np.testing.assert_array_equal(data["label"], sample.recorded)
        np.testing.assert_array_equal(data["gt"], sample.gt)
        np.testing.assert_allclose(data["range_m"], np.linalg.norm(sample.frame.points[:, :3], axis=1), rtol=1e-6)
    assert merged.accumulators["t"].frames == 4


def test_max_frames_and_misaligned_labels():
    rng = np.random.default_rng(3)
    frame, _ = kitti_frame(rng, 20)
    gt = np.ones(len(frame.points), np.uint16)
    partial = score_samples([Sample(frame, gt, gt)] * 5, {"t": recorded_predictor}, N_CLASSES, max_frames=2)
    assert partial.frames == 2
    with pytest.raises(InputError, match="ground truth has 3 labels"):
        score_samples([Sample(frame, gt[:3], gt)], {"t": recorded_predictor}, N_CLASSES)
    with pytest.raises(InputError, match="5 predicted labels"):
        score_samples([Sample(frame, gt, gt[:5])], {"t": recorded_predictor}, N_CLASSES)
    with pytest.raises(InputError, match="no recorded prediction"):
        score_samples([Sample(frame, gt)], {"t": recorded_predictor}, N_CLASSES)


def test_label_maps(tmp_path):
    raw = np.array([0, 10, 40, 252, (7 << 16) | 10], np.uint32)  # instance ids in the upper 16 bits
    np.testing.assert_array_equal(to_training(raw, label_lut(None)), [0, 1, 9, 1, 1])
    np.testing.assert_array_equal(to_training(np.array([3, 19]), label_lut("identity")), [3, 19])
    semantic_kitti = tmp_path / "sk.yaml"
    semantic_kitti.write_text("labels: {0: unlabeled}\nlearning_map:\n  0: 0\n  10: 2\n  40: 1\n")
    np.testing.assert_array_equal(to_training(raw, label_lut(str(semantic_kitti))), [0, 2, 1, 0, 2])
    plain = tmp_path / "plain.yaml"
    plain.write_text("5: 3\n")
    np.testing.assert_array_equal(to_training(np.array([5, 6]), label_lut(str(plain))), [3, 0])
    bad = tmp_path / "bad.yaml"
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(InputError, match="bad.yaml"):
        label_lut(str(bad))
    with pytest.raises(InputError, match="no such file"):
        label_lut(str(tmp_path / "missing.yaml"))


def test_model_names():
    assert model_names(["a/epmf.onnx", "b/epmf.onnx", "lidar.onnx"], "/segmenter/labels") == [
        "epmf", "epmf-2", "lidar", "/segmenter/labels"]
    assert safe_name("/segmenter/labels") == "segmenter_labels"


# --- `epmf eval` on bags written with the ROS-IO helpers (ros/bags.BagWriter, ros/msgs builders) ---------

GT_TOPIC, PRED_TOPIC = "/points_gt", "/segmenter/labels"
RAW_CHOICES = np.array([0, 10, 40, 48, 50, 70, 80])  # unlabeled, car, road, sidewalk, building, vegetation, pole
MS = 1_000_000


def covered(points, rig_path, intrinsics=None) -> np.ndarray:
    """The points some camera of the rig sees: the only ones `epmf eval` scores (front-view protocol)."""
    from epmf_ros.core.fusion import camera_coverage

    rig = load_rig(rig_path)
    views = {camera.name: camera.view(None, intrinsics) for camera in rig.cameras}
    return camera_coverage(Frame(points=points, views=views), rig)


def write_eval_bag(path, seed=0, frames=5, n=400, predict=None, gt=True, gt_shift_ns=0, storage="sqlite3",
                   rig=None):
    """Clouds at 10 Hz with two cameras, a ground-truth cloud (raw ids) and, where `predict(gt_train, range)`
    is given, a recorded prediction cloud (training ids) per frame. Returns [(range_m, gt_train, scored)] per
    frame, `scored` marking the points in a camera's view of `rig` (all of them without a rig)."""
    from epmf_ros.core.labels import to_training_ids
    from epmf_ros.ros.bags import BagWriter
    from epmf_ros.ros.msgs.camera_info import make_camera_info
    from epmf_ros.ros.msgs.image import make_image
    from epmf_ros.ros.msgs.pointcloud import build_cloud, make_header, make_pointcloud2

    from . import ros_helpers as rh

    def cloud(points, stamp, ts, **extra):
        columns = {"x": points[:, 0], "y": points[:, 1], "z": points[:, 2], "intensity": points[:, 3], **extra}
        return make_pointcloud2(build_cloud(columns), make_header(stamp, "lidar", ts), typestore=ts)

    rng = np.random.default_rng(seed)
    truth = []
    with BagWriter(path, storage) as bag:
        ts = bag.typestore
        for k in range(frames):
            t = 1_000_000_000 + k * 100 * MS
            points = rh.points(seed * 100 + k, n)
            points[: n // 10, :2] *= 3.0  # some returns beyond 60 m
            raw = rng.choice(RAW_CHOICES, n).astype(np.uint32)
            train = to_training_ids(raw).astype(np.uint16)
            range_m = np.linalg.norm(points[:, :3].astype(np.float64), axis=1)
            scored = covered(points, rig, rh.intrinsics()) if rig else np.ones(n, bool)
            truth.append((range_m, train, scored))
            bag.write("/points", cloud(points, t, ts), t + 2 * MS)
            for j, name in enumerate(rh.CAMERAS):
                header = make_header(t + 8 * MS, name, ts)
                bag.write(f"/{name}/camera_info", make_camera_info(rh.intrinsics(), header, ts), t + (9 + j) * MS)
                bag.write(f"/{name}/image", make_image(rh.image(k), header, typestore=ts), t + (9 + j) * MS)
            if gt:
                bag.write(GT_TOPIC, cloud(points, t + gt_shift_ns, ts, label=raw), t + 20 * MS)
            if predict is not None:
                labels = predict(train, range_m).astype(np.uint16)
                bag.write(PRED_TOPIC, cloud(points, t, ts, label=labels,
                                            confidence=np.ones(n, np.float32)), t + 30 * MS)
    return truth


def eval_cli(capsys, bags, rig, report, *extra):
    from epmf_ros.tools.cli import main

    args = ["eval", "--rig", str(rig), "--report", str(report), "--gt-topic", GT_TOPIC, "--no-progress"]
    for bag in bags:
        args += ["--bag", str(bag)]
    rc = main(args + [str(e) for e in extra])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture
def bag_rig(tmp_path):
    from . import ros_helpers as rh

    return rh.write_rig(tmp_path)


def test_perfect_recorded_predictor_gives_100_in_every_bin(tmp_path, capsys, bag_rig):
    import json

    write_eval_bag(tmp_path / "bag", predict=lambda gt, r: gt)
    rc, out, err = eval_cli(capsys, [tmp_path / "bag"], bag_rig, tmp_path / "report", "--predictions-topic",
                            PRED_TOPIC)
    assert rc == 0, err
    report = json.loads((tmp_path / "report" / "report.json").read_text())
    assert report["frames"] == 5
    model = report["models"][PRED_TOPIC]
    assert model["overall"]["miou"] == 100.0
    assert all(b["miou"] == 100.0 for b in model["bins"] if b["points"])
    assert sum(b["points"] for b in model["bins"]) == model["overall"]["points"] > 0
    assert model["bins"][-1]["points"] > 0 and model["bins"][-1]["range_m"] == [60.0, None]
    assert "60+" in out and "100.0" in out


def test_wrong_recorded_predictor_scores_what_we_count_by_hand(tmp_path, capsys, bag_rig):
    import json

    def wrong(gt, range_m):  # right within 15 m; beyond, every label one class off; and road always missed
        pred = np.where(range_m > 15.0, gt % 19 + 1, gt)
        return np.where(gt == 9, 0, pred)

    truth = write_eval_bag(tmp_path / "bag", seed=3, predict=wrong, rig=bag_rig)
    rc, _, err = eval_cli(capsys, [tmp_path / "bag"], bag_rig, tmp_path / "report", "--predictions-topic",
                          PRED_TOPIC, "--bins", 0, 15, 40)
    assert rc == 0, err
    report = json.loads((tmp_path / "report" / "report.json").read_text())["models"][PRED_TOPIC]
    range_m = np.concatenate([r for r, _, _ in truth])
    gt = np.concatenate([g for _, g, _ in truth]).astype(np.int64)
    pred = wrong(gt, range_m)
    gt = np.where(np.concatenate([s for _, _, s in truth]), gt, 0)  # only points a camera sees are scored

    def by_hand(inside):
        iou = {}
        for c in np.unique(gt[inside & (gt != 0)]):
            tp = np.sum(inside & (gt == c) & (pred == c))
            fn = np.sum(inside & (gt == c) & (pred != c))
            fp = np.sum(inside & (gt != 0) & (gt != c) & (pred == c))
            iou[CLASS_NAMES[c]] = 100.0 * tp / (tp + fp + fn)
        return iou

    everything = np.ones(len(gt), bool)
    assert report["overall"]["iou"] == pytest.approx(by_hand(everything), abs=1e-9)
    assert report["overall"]["iou"]["road"] == 0.0
    for b, (lo, hi) in zip(report["bins"], [(0, 15), (15, 40), (40, np.inf)], strict=True):
        inside = (range_m >= lo) & (range_m < hi)
        expected = by_hand(inside)
        assert b["iou"] == pytest.approx(expected, abs=1e-9)
        assert b["miou"] == pytest.approx(sum(expected.values()) / len(expected), abs=1e-9)
        assert b["points"] == int(np.sum(inside & (gt != 0)))


def test_workers_and_saved_predictions_match_a_single_process(tmp_path, capsys, bag_rig):
    import json

    truths = [write_eval_bag(tmp_path / f"bag{i}", seed=i, frames=3, predict=lambda gt, r: gt[::-1].copy(),
                             storage=storage, rig=bag_rig) for i, storage in enumerate(["sqlite3", "mcap"])]
    bags = [tmp_path / "bag0", tmp_path / "bag1"]
    one = eval_cli(capsys, bags, bag_rig, tmp_path / "one", "--predictions-topic", PRED_TOPIC)
    two = eval_cli(capsys, bags, bag_rig, tmp_path / "two", "--predictions-topic", PRED_TOPIC, "--workers", 2,
                   "--save-predictions", tmp_path / "saved")
    assert one[0] == two[0] == 0, two[2]
    assert (json.loads((tmp_path / "one" / "report.json").read_text())
            == json.loads((tmp_path / "two" / "report.json").read_text()))
    files = sorted(p.name for p in (tmp_path / "saved").iterdir())
    assert [name.split("_")[:2] for name in files] == [[f"{i:06d}", f"bag{i // 3}"] for i in range(6)]
    stamps = [int(name[:-4].rsplit("_", 1)[1]) for name in files]
    assert stamps[:3] == sorted(stamps[:3]) and stamps[3:] == sorted(stamps[3:])  # each bag's frames by stamp
    for i, (range_m, gt, scored) in enumerate(truths[0] + truths[1]):  # bags in command-line order
        saved = np.load(tmp_path / "saved" / files[i])
        np.testing.assert_array_equal(saved["gt"], np.where(scored, gt, 0))
        np.testing.assert_array_equal(saved["label"], gt[::-1])
        np.testing.assert_allclose(saved["range_m"], range_m, rtol=1e-6)


def _one_line_error(rc, err):
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("epmf eval: error: "), err
    return lines[0]


def test_bad_bags_exit_2_with_one_line(tmp_path, capsys, bag_rig):
    write_eval_bag(tmp_path / "nogt", gt=False)
    line = _one_line_error(*eval_cli(capsys, [tmp_path / "nogt"], bag_rig, tmp_path / "r",
                                     "--predictions-topic", PRED_TOPIC)[::2])
    assert "no topic" in line and GT_TOPIC in line

    write_eval_bag(tmp_path / "cut", frames=20, predict=lambda gt, r: gt)
    (data,) = [p for p in (tmp_path / "cut").iterdir() if p.suffix == ".db3"]
    data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])
    line = _one_line_error(*eval_cli(capsys, [tmp_path / "cut"], bag_rig, tmp_path / "r",
                                     "--predictions-topic", PRED_TOPIC)[::2])
    assert "cut" in line

    write_eval_bag(tmp_path / "shifted", gt_shift_ns=3 * MS, predict=lambda gt, r: gt)
    line = _one_line_error(*eval_cli(capsys, [tmp_path / "shifted"], bag_rig, tmp_path / "r",
                                     "--predictions-topic", PRED_TOPIC)[::2])
    assert "matches no cloud" in line

    line = _one_line_error(*eval_cli(capsys, [tmp_path / "shifted"], bag_rig, tmp_path / "r")[::2])
    assert "--model" in line
    line = _one_line_error(*eval_cli(capsys, [tmp_path / "absent"], bag_rig, tmp_path / "r",
                                     "--predictions-topic", PRED_TOPIC)[::2])
    assert "absent" in line
    line = _one_line_error(*eval_cli(capsys, [tmp_path / "shifted"], bag_rig, tmp_path / "r",
                                     "--predictions-topic", PRED_TOPIC, "--bins", 5, 10)[::2])
    assert "start at 0" in line
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "000000.npz").write_bytes(b"")
    line = _one_line_error(*eval_cli(capsys, [tmp_path / "shifted"], bag_rig, tmp_path / "r",
                                     "--predictions-topic", PRED_TOPIC, "--save-predictions", tmp_path / "old")[::2])
    assert "holds .npz files" in line


# --- on a simulator bag (`epmf sim bag`), with predictions written back onto it ------------------------

SIM_RIG = CONFIG / "synthetic.yaml"
SIM_PRED = "/segmenter/labels"


@pytest.fixture(scope="module")
def sim_bag(tmp_path_factory):
    from epmf_ros.tools.cli import main

    path = tmp_path_factory.mktemp("sim") / "bag"
    assert main(["sim", "bag", "--rig", str(SIM_RIG), "--frames", "3", "--seed", "5", "--out", str(path),
                 "--no-progress"]) == 0
    return path


def with_predictions(source, target, predict):
    """A copy of `source` plus, per ground-truth cloud, a labelled cloud like the node's output on SIM_PRED
    carrying `predict(training ids, range_m)`; returns [(range_m, training ids, scored)] per frame."""
    from epmf_ros.core.labels import to_training_ids
    from epmf_ros.core.topics import ground_truth_topic
    from epmf_ros.ros.bags import BagWriter, open_bag
    from epmf_ros.ros.msgs.pointcloud import build_cloud, from_pointcloud2, make_pointcloud2

    gt_topic = ground_truth_topic(load_rig(SIM_RIG).lidar_topic)
    reader = open_bag(source)
    truth = []
    try:
        with BagWriter(target, "mcap") as bag:
            for connection, timestamp, raw in reader.messages():
                msg = reader.deserialize(raw, connection.msgtype)
                bag.write(connection.topic, msg, timestamp)
                if connection.topic != gt_topic:
                    continue
                cloud = from_pointcloud2(msg, ("label",))
                train = to_training_ids(cloud.extras["label"]).astype(np.uint16)
                range_m = np.linalg.norm(cloud.points[:, :3].astype(np.float64), axis=1)
                truth.append((range_m, train, covered(cloud.points, SIM_RIG)))
                p = cloud.points
                columns = {"x": p[:, 0], "y": p[:, 1], "z": p[:, 2], "intensity": p[:, 3],
                           "label": predict(train, range_m).astype(np.uint16),
                           "confidence": np.ones(len(p), np.float32)}
                bag.write(SIM_PRED, make_pointcloud2(build_cloud(columns), msg.header, typestore=bag.typestore),
                          timestamp + 1)
    finally:
        reader.close()
    return truth


def test_sim_bag_perfect_predictor_gives_100_in_every_bin(tmp_path, capsys, sim_bag):
    import json

    from epmf_ros.tools.cli import main

    with_predictions(sim_bag, tmp_path / "bag", lambda gt, r: gt)
    rc = main(["eval", "--bag", str(tmp_path / "bag"), "--rig", str(SIM_RIG), "--predictions-topic", SIM_PRED,
               "--report", str(tmp_path / "report"), "--no-progress"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    report = json.loads((tmp_path / "report" / "report.json").read_text())
    assert report["frames"] == 3
    model = report["models"][SIM_PRED]
    assert model["overall"]["miou"] == 100.0 and len(model["overall"]["iou"]) >= 8
    assert [b["miou"] for b in model["bins"]] == [100.0] * 7  # the simulator fills every bin
    assert "| " + SIM_PRED + " | 100.0 | 100.0 |" in (tmp_path / "report" / "report.md").read_text()


def test_sim_bag_wrong_predictor_scores_what_we_count_by_hand(tmp_path, capsys, sim_bag):
    import json

    from epmf_ros.tools.cli import main

    def wrong(gt, range_m):  # vegetation called terrain; everything beyond 30 m called road
        pred = np.where(gt == 15, 17, gt)
        return np.where(range_m >= 30, 9, pred)

    truth = with_predictions(sim_bag, tmp_path / "bag", wrong)
    rc = main(["eval", "--bag", str(tmp_path / "bag"), "--rig", str(SIM_RIG), "--predictions-topic", SIM_PRED,
               "--report", str(tmp_path / "report"), "--no-progress", "--save-predictions", str(tmp_path / "npz")])
    assert rc == 0, capsys.readouterr().err
    model = json.loads((tmp_path / "report" / "report.json").read_text())["models"][SIM_PRED]
    range_m = np.concatenate([r for r, _, _ in truth])
    gt = np.concatenate([g for _, g, _ in truth]).astype(np.int64)
    pred = wrong(gt, range_m)
    gt = np.where(np.concatenate([s for _, _, s in truth]), gt, 0)  # only points a camera sees are scored
    for b, lo in zip(model["bins"], range(0, 70, 10), strict=True):
        inside = (range_m >= lo) & (range_m < (lo + 10 if lo < 60 else np.inf)) & (gt != 0)
        classes = np.unique(gt[inside])
        iou = [np.sum(inside & (gt == c) & (pred == c))
               / np.sum(inside & ((gt == c) | (pred == c))) for c in classes]
        assert b["points"] == inside.sum()
        assert b["miou"] == pytest.approx(100 * np.mean(iou), abs=1e-9)
        if lo >= 30:
            assert set(b["iou"]) == {CLASS_NAMES[c] for c in classes}
            assert all(v == 0.0 for name, v in b["iou"].items() if name != "road")
    assert model["overall"]["iou"]["vegetation"] == 0.0
    for i, (r, g, scored) in enumerate(truth):
        (path,) = (tmp_path / "npz").glob(f"{i:06d}_bag_*.npz")
        saved = np.load(path)
        np.testing.assert_array_equal(saved["gt"], np.where(scored, g, 0))
        np.testing.assert_array_equal(saved["label"], wrong(g, r))


# --- a dataset folder through a real (tiny, hand-built) ONNX model and the Engine ----------------------


def tiny_model(path, info=None):
    """An ONNX graph with the exported models' contract: label = argmax over the five LiDAR channels,
    confidence = its softmax probability (the rgb input is read, times zero); `info`: other metadata (a
    profile's input contract)."""
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper

    from epmf_ros.core.features import IMAGE_MEAN, IMAGE_STD
    from epmf_ros.core.model_info import METADATA_KEY

    lidar = helper.make_tensor_value_info("lidar", TensorProto.FLOAT, [1, 5, "h", "w"])
    rgb = helper.make_tensor_value_info("rgb", TensorProto.FLOAT, [1, 3, "h", "w"])
    pixel = helper.make_tensor_value_info("pixel", TensorProto.INT64, ["n"])
    nodes = [
        helper.make_node("ArgMax", ["lidar"], ["arg"], axis=1, keepdims=0),
        helper.make_node("Softmax", ["lidar"], ["prob"], axis=1),
        helper.make_node("ReduceMax", ["prob"], ["best"], axes=[1], keepdims=0),
        helper.make_node("ReduceMean", ["rgb"], ["grey"], axes=[1], keepdims=0),
        helper.make_node("Mul", ["grey", "zero"], ["nothing"]),
        helper.make_node("Add", ["best", "nothing"], ["dense_confidence"]),
        helper.make_node("Reshape", ["arg", "flat"], ["flat_label"]),
        helper.make_node("Reshape", ["dense_confidence", "flat"], ["flat_confidence"]),
        helper.make_node("Gather", ["flat_label", "pixel"], ["label"]),
        helper.make_node("Gather", ["flat_confidence", "pixel"], ["confidence"]),
    ]
    graph = helper.make_graph(
        nodes, "tiny", [lidar, rgb, pixel],
        [helper.make_tensor_value_info("label", TensorProto.INT64, ["n"]),
         helper.make_tensor_value_info("confidence", TensorProto.FLOAT, ["n"])],
        initializer=[helper.make_tensor("zero", TensorProto.FLOAT, [], [0.0]),
                     helper.make_tensor("flat", TensorProto.INT64, [1], [-1])],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    info = info or ModelInfo(kind="epmf", classes=CLASS_NAMES, palette=CLASS_COLORS,
                             lidar_mean=(10.0, 9.0, 0.0, -1.2, 0.4), lidar_std=(5.0, 5.0, 4.0, 0.5, 0.2),
                             image_mean=IMAGE_MEAN, image_std=IMAGE_STD, fixed_size=None)
    helper.set_model_props(model, {METADATA_KEY: info.to_json()})
    onnx.save(model, path)
    return path


def test_dataset_folder_through_the_engine_matches_the_pipeline(tmp_path, capsys):
    import json

    from epmf_ros.core.engine import Engine
    from epmf_ros.datasets.semantickitti import load_frame, open_sequence
    from epmf_ros.tools.cli import main

    from . import nn_helpers

    root = nn_helpers.write_folder(tmp_path / "data", frames=4)
    rig_path = nn_helpers.write_rig(tmp_path / "rig.yaml")
    model = tiny_model(tmp_path / "tiny.onnx")
    common = ["eval", "--dataset", str(root), "--rig", str(rig_path), "--model", str(model), "--no-progress"]
    assert main([*common, "--report", str(tmp_path / "one"), "--save-predictions", str(tmp_path / "npz")]) == 0
    assert main([*common, "--report", str(tmp_path / "two"), "--workers", "2"]) == 0
    assert main([*common, "--report", str(tmp_path / "three"), "--max-frames", "3"]) == 0
    out = capsys.readouterr().out
    assert "tiny" in out and "points (%)" in out
    one = json.loads((tmp_path / "one" / "report.json").read_text())
    assert one == json.loads((tmp_path / "two" / "report.json").read_text())
    assert one["frames"] == 4 and list(one["models"]) == ["tiny"]
    assert json.loads((tmp_path / "three" / "report.json").read_text())["frames"] == 3
    rig = load_rig(rig_path)
    pipeline = FusionPipeline(rig, Engine(model, threads=1))
    sequence = open_sequence(root / "sequences" / "00")
    for i, frame_id in enumerate(sequence.frame_ids):
        (path,) = (tmp_path / "npz").glob(f"{i:06d}_00_*.npz")  # run order, sequence, stamp from times.txt
        saved = np.load(path)
        segmentation = pipeline(load_frame(sequence, frame_id, rig))
        expected = np.where(segmentation.seen, segmentation.labels.astype(np.int32), -1)
        np.testing.assert_array_equal(saved["label"], expected)
        assert (saved["label"] > 0).sum() > 100


def test_a_model_beside_recorded_labels_on_a_two_camera_bag(tmp_path, capsys, bag_rig):
    import json

    model = tiny_model(tmp_path / "tiny.onnx")
    write_eval_bag(tmp_path / "bag", predict=lambda gt, r: gt)
    rc, out, err = eval_cli(capsys, [tmp_path / "bag"], bag_rig, tmp_path / "report", "--model", model,
                            "--predictions-topic", PRED_TOPIC, "--save-predictions", tmp_path / "npz")
    assert rc == 0, err
    report = json.loads((tmp_path / "report" / "report.json").read_text())
    assert list(report["models"]) == ["tiny", PRED_TOPIC] and report["frames"] == 5
    assert report["models"][PRED_TOPIC]["overall"]["miou"] == 100.0
    assert report["models"]["tiny"]["overall"]["miou"] < 100.0
    assert sorted(p.name for p in (tmp_path / "npz").iterdir()) == ["segmenter_labels", "tiny"]
    assert len(list((tmp_path / "npz" / "tiny").glob("*.npz"))) == 5
    assert "tiny" in out and PRED_TOPIC in out


def test_only_points_a_camera_sees_are_scored():
    """The front-view protocol: a fusion network leaves points outside every camera unlabelled by design, so
    they are left out of the metrics rather than counted as misses."""
    from epmf_ros.evaluation.evaluate import in_camera_view

    rng = np.random.default_rng(4)
    frame, ahead = kitti_frame(rng)
    gt = rng.integers(1, N_CLASSES, len(frame.points)).astype(np.uint16)
    (sample,) = in_camera_view([Sample(frame, gt)], load_rig(CONFIG / "kitti.yaml"))
    assert np.all(sample.gt[~ahead] == 0)  # behind the camera: not scored
    seen = sample.gt != 0
    assert seen[ahead].mean() > 0.3 and np.array_equal(sample.gt[seen], gt[seen])
    pred = np.where(ahead, gt, 0)  # right in view, unlabelled behind: a perfect front-view score
    partial = score_samples([Sample(frame, sample.gt, recorded=pred)], {"/labels": recorded_predictor}, N_CLASSES)
    assert mean_iou(partial.accumulators["/labels"].overall) == pytest.approx(1.0)


def test_a_rig_whose_cameras_fit_no_dataset_folder_stops_with_one_line(tmp_path, capsys):
    from epmf_ros.tools.cli import main

    from . import ros_helpers as rh

    sequence = tmp_path / "data" / "sequences" / "00"
    for folder in ("velodyne", "labels", "image_2"):
        (sequence / folder).mkdir(parents=True)
    (sequence / "velodyne" / "000000.bin").write_bytes(rh.points(0).tobytes())
    rig = rh.write_rig(tmp_path)  # cameras front and left
    model = CONFIG.parent / "models" / "epmf_synthetic.onnx"
    rc = main(["eval", "--dataset", str(tmp_path / "data"), "--rig", str(rig), "--model", str(model),
               "--report", str(tmp_path / "r"), "--no-progress"])
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and "rig's cameras (front, left)" in line and "folders found: image_2, labels, velodyne" in line
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("override, words", [
    ({"lidar.topic": "/velodyne_points"}, "no /velodyne_points (the rig's lidar.topic) in the bag; its topics: "),
    ({"camera.front.image_topic": "/cam0/image", "camera.left.image_topic": "/cam1/image"},
     "no image topic for camera front, left (the rig's cameras: front: /cam0/image; left: /cam1/image)"),
    ({"camera.left.image_topic": "/cam1/image"}, "no image topic for camera left (the rig's cameras: front: "),
])
def test_a_rig_whose_topics_a_bag_lacks_stops_with_one_line(tmp_path, capsys, override, words):
    from . import ros_helpers as rh

    write_eval_bag(tmp_path / "bag", frames=1, predict=lambda gt, r: gt)
    rig = rh.write_rig(tmp_path, **override)
    rc, _, err = eval_cli(capsys, [tmp_path / "bag"], rig, tmp_path / "r", "--predictions-topic", PRED_TOPIC)
    (line,) = err.strip().splitlines()
    assert rc == 2 and words in line and "/front/image" in line  # what the bag has



def test_an_inverted_extrinsic_is_named_at_the_first_frame(tmp_path, capsys):
    from . import ros_helpers as rh

    write_eval_bag(tmp_path / "bag", frames=2, predict=lambda gt, r: gt)
    inverted = np.linalg.inv(np.array(rh.T_FRONT, float).reshape(4, 4)).ravel().tolist()
    rig = rh.write_rig(tmp_path, **{"camera.front.T_cam_lidar": inverted})
    rc, _, err = eval_cli(capsys, [tmp_path / "bag"], rig, tmp_path / "r", "--predictions-topic", PRED_TOPIC)
    assert rc == 0 and err.count("epmf eval: warning: camera front: only") == 1, err
    assert "the inverse of its T_cam_lidar puts" in err and "camera left" not in err


def test_saved_predictions_tell_unseen_points_from_class_0_and_keep_confidence_and_pixel(tmp_path):
    """Issue 26, defect 1: `--save-predictions` wrote uint16 `pred` with 0 where no camera saw the point (the
    value of class 0) and no confidence. Now: label int32 -1 there, confidence, camera, row, col, and gt."""
    from epmf_ros.core.engine import Engine
    from epmf_ros.datasets.semantickitti import load_frame, open_sequence
    from epmf_ros.tools.cli import main

    from . import nn_helpers

    root = nn_helpers.write_folder(tmp_path / "data", frames=2)
    rig_path = nn_helpers.write_rig(tmp_path / "rig.yaml")
    model = tiny_model(tmp_path / "tiny.onnx")
    assert main(["eval", "--dataset", str(root), "--rig", str(rig_path), "--model", str(model), "--no-progress",
                 "--report", str(tmp_path / "report"), "--save-predictions", str(tmp_path / "npz")]) == 0
    rig = load_rig(rig_path)
    pipeline = FusionPipeline(rig, Engine(model, threads=1))
    sequence = open_sequence(root / "sequences" / "00")
    for i, frame_id in enumerate(sequence.frame_ids):
        (path,) = (tmp_path / "npz").glob(f"{i:06d}_00_*.npz")
        saved = np.load(path)
        assert {"label", "confidence", "camera", "row", "col", "gt", "range_m"} <= set(saved.files)
        assert saved["label"].dtype == np.int32 and saved["confidence"].dtype == np.float32
        assert saved["camera"].dtype == np.int16 and saved["row"].dtype == saved["col"].dtype == np.int32
        segmentation = pipeline(load_frame(sequence, frame_id, rig))
        seen = np.zeros(len(segmentation.labels), dtype=bool)
        for view in segmentation.views:
            seen[view.index] = True
        assert 0 < seen.sum() < len(seen)  # some points lie outside the camera
        np.testing.assert_array_equal(saved["label"], np.where(seen, segmentation.labels.astype(np.int32), -1))
        np.testing.assert_array_equal(saved["camera"], np.where(seen, 0, -1))
        assert (saved["confidence"][~seen] == 0).all() and (saved["confidence"][seen] > 0).all()
        assert ((saved["row"] >= 0) == seen).all() and ((saved["col"] >= 0) == seen).all()
        assert len(saved["gt"]) == len(seen)


def test_an_eval_that_scores_nothing_exits_1_naming_why(tmp_path, capsys):
    """Issue 26, defect 2: ground truth all 0, or no labelled point in any camera's view, wrote an empty
    report and exited 0."""
    from epmf_ros.tools.cli import main

    from . import nn_helpers

    root = nn_helpers.write_folder(tmp_path / "data", frames=2)
    rig_path = nn_helpers.write_rig(tmp_path / "rig.yaml")
    model = tiny_model(tmp_path / "tiny.onnx")
    labels = sorted((root / "sequences" / "00" / "labels").glob("*.label"))
    for path in labels:
        np.zeros(len(np.fromfile(path, dtype=np.uint32)), dtype=np.uint32).tofile(path)
    common = ["eval", "--dataset", str(root), "--rig", str(rig_path), "--model", str(model), "--no-progress"]
    assert main([*common, "--report", str(tmp_path / "zero")]) == 1
    err = capsys.readouterr().err
    assert "no point scored" in err and "ground truth of the 2 frames is 0 (unlabelled) everywhere" in err
    assert not (tmp_path / "zero" / "report.json").exists()
    for path in sorted((root / "sequences" / "00" / "velodyne").glob("*.bin")):  # every point behind the camera
        points = np.fromfile(path, dtype=np.float32).reshape(-1, 4)
        points[:, 0] = -np.abs(points[:, 0]) - 1
        points.tofile(path)
        np.full(len(points), 40, dtype=np.uint32).tofile(root / "sequences" / "00" / "labels" / f"{path.stem}.label")
    assert main([*common, "--report", str(tmp_path / "behind")]) == 1
    err = capsys.readouterr().err
    assert "no point scored" in err and "none of the 2 frames' labelled points lies in a camera's view" in err
