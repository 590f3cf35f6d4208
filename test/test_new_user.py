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


def test_pcd_label_is_the_uint32_pcl_reads_and_unseen_points_stay_expressible(tmp_path):
    import numpy as np

    from epmf_ros.evaluation.prediction_files import UNSEEN_PCD_LABEL, PointPredictions, write_pcd

    n = 3
    predictions = PointPredictions(np.array([4, -1, 0], np.int32), np.array([0.9, 0, 0.5], np.float32),
                                   np.array([0, -1, 0], np.int16), np.zeros(n, np.int32), np.zeros(n, np.int32))
    points = np.arange(n * 4, dtype=np.float32).reshape(n, 4)
    data = write_pcd(tmp_path / "f.pcd", points, predictions, ((0, 0, 0),) * 5).read_bytes()
    header, _, body = data.partition(b"DATA binary\n")
    lines = dict(line.split(" ", 1) for line in header.decode().splitlines() if not line.startswith("#"))
    fields, types = lines["FIELDS"].split(), lines["TYPE"].split()
    assert types[fields.index("label")] == "U"  # PCL's PointXYZL / PointXYZRGBL: uint32_t label
    record = np.frombuffer(body, dtype=[(f, "<u4" if f == "label" else "<f4") for f in fields])
    assert record["label"].tolist() == [4, UNSEEN_PCD_LABEL, 0]


def test_epmf_version_prints_the_package_version(capsys):
    import epmf_ros

    with pytest.raises(SystemExit) as exit_info:
        build_parser().parse_args(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip() == f"epmf {epmf_ros.__version__}"


def test_overlay_refuses_a_folder_that_holds_files_as_segment_does(tmp_path, capsys):
    from epmf_ros.tools.cli import main

    out = tmp_path / "overlay"
    out.mkdir()
    (out / "front.png").write_bytes(b"an earlier run's picture")
    points = tmp_path / "p.bin"
    points.write_bytes(bytes(16))
    from test.conftest import CONFIG

    code = main(["overlay", "--rig", str(CONFIG / "synthetic.yaml"), "--points", str(points), "--out", str(out)])
    assert code == 2
    assert f"--out {out}: holds files already; choose a new or empty folder" in capsys.readouterr().err
    assert (out / "front.png").read_bytes() == b"an earlier run's picture"


def test_the_same_option_reads_alike_in_every_command(capsys):
    overlay = help_text(capsys, "overlay")
    assert "--point-columns K" in overlay
    convert = help_text(capsys, "convert", "nuscenes")
    segment = help_text(capsys, "segment")
    wording = "--version V           nuScenes table version (default: the only one there)"
    assert wording in convert and wording in segment


@pytest.mark.parametrize("fmt", ["semantickitti", "nuscenes"])
def test_each_convert_format_has_a_description(capsys, fmt):
    text = help_text(capsys, "convert", fmt)
    body = text.split("\n\n")[1]  # usage, then the description, then the options
    assert not body.startswith(("positional", "options")), text


@pytest.mark.parametrize("what", ["points", "model", "image", "rig"])
def test_a_folder_where_a_file_belongs_is_called_a_folder(tmp_path, capsys, what):
    from epmf_ros.tools.cli import main
    from test.conftest import CONFIG

    folder = tmp_path / "a_folder"
    folder.mkdir()
    points = tmp_path / "p.bin"
    points.write_bytes(bytes(16))
    given = {"points": str(points), "model": None, "image": None, "rig": str(CONFIG / "synthetic.yaml"),
             **{what: str(folder)}}
    command = ["overlay", "--rig", given["rig"], "--points", given["points"],
               "--out", str(tmp_path / "o")]
    command += ["--model", given["model"]] if given["model"] else []
    command += ["--image", f"image_2={given['image']}"] if given["image"] else []
    assert main(command) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert f"{folder}: is a folder, not a" in line and "not found" not in line, line


def test_a_params_file_that_is_a_folder_is_called_a_folder(tmp_path):
    from epmf_ros.base.errors import InputError
    from epmf_ros.ros.startup import check_params_files

    with pytest.raises(InputError, match=r"is a folder, not a params file"):
        check_params_files(["segmenter", "--ros-args", "--params-file", str(tmp_path)])


def test_scene_on_a_folder_of_neither_layout_says_it_is_neither(tmp_path, capsys):
    from epmf_ros.tools.cli import main
    from test.conftest import CONFIG

    folder = tmp_path / "some_folder"
    (folder / "whatever").mkdir(parents=True)
    code = main(["segment", "--rig", str(CONFIG / "synthetic.yaml"), "--dataset", str(folder),
                 "--scene", "scene-0061", "--out", str(tmp_path / "o")])
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert code == 2 and "neither a nuScenes dataroot" in line and "SemanticKITTI-layout folder" in line, line
    assert "--scene is for nuScenes" not in line


def test_the_six_camera_preview_is_a_grid_that_fits_a_screen():
    from types import SimpleNamespace

    import numpy as np

    from epmf_ros.core.rig import load_rig
    from epmf_ros.sim.preview import SCREEN, preview_image
    from test.conftest import CONFIG

    rig = load_rig(CONFIG / "nuscenes.yaml")
    rng = np.random.default_rng(0)
    points = np.c_[rng.uniform(-30, 30, (2000, 3)), np.zeros(2000)].astype(np.float32)
    cameras = {c.name: SimpleNamespace(image=np.full((c.intrinsics.height, c.intrinsics.width, 3), 90, np.uint8))
               for c in rig.cameras}
    frame = SimpleNamespace(scan=SimpleNamespace(points=points, labels=np.full(2000, 40, np.uint32)),
                            cameras=cameras, index=0, lighting="day")
    picture = preview_image(frame, rig)
    height, width = picture.shape[:2]
    assert width <= SCREEN[0] and height <= SCREEN[1], picture.shape
    assert 1.0 <= width / height <= 2.0, picture.shape  # a screen's shape, not a 1600 x 10858 strip


@pytest.mark.parametrize("models", [1, 2])
def test_confusion_titles_stay_inside_the_figure_and_clear_of_the_colour_bars(models):
    import numpy as np

    from epmf_ros.core.labels import CLASS_NAMES
    from epmf_ros.evaluation.report import confusion_figure

    class Acc:  # the one field the figure reads
        overall = np.eye(len(CLASS_NAMES), dtype=np.int64) * 10

    names = ["/segmenter/labels", "models/lidar_only_synthetic.onnx"][:models]
    figure = confusion_figure({name: Acc() for name in names}, CLASS_NAMES)
    renderer = figure.canvas.get_renderer()
    whole = figure.bbox
    titles = [ax.title.get_window_extent(renderer) for ax in figure.axes if ax.get_title()]
    bars = [ax.get_window_extent(renderer) for ax in figure.axes if not ax.get_title()]
    assert len(titles) == models and len(bars) == models
    for title in titles:
        assert whole.x0 <= title.x0 and title.x1 <= whole.x1 and title.y1 <= whole.y1, (title, whole)
        assert not any(title.overlaps(bar) for bar in bars), (title, bars)
    for a, b in zip(titles, titles[1:], strict=False):
        assert not a.overlaps(b)


def _rig_with(path, source, **extra):
    """The rig file `source` with more keys under its parameters (`model={"path": ...}`)."""
    import yaml

    document = yaml.safe_load(source.read_text())
    document["segmenter"]["ros__parameters"].update(extra)
    path.write_text(yaml.safe_dump(document))
    return path


def test_eval_runs_the_rigs_model_when_no_model_is_given(tmp_path, capsys):
    import json

    from epmf_ros.tools.cli import main

    from . import nn_helpers
    from .test_evaluate import tiny_model

    root = nn_helpers.write_folder(tmp_path / "data", frames=2)
    model = tiny_model(tmp_path / "tiny.onnx")
    rig = _rig_with(tmp_path / "rig_model.yaml", nn_helpers.write_rig(tmp_path / "rig.yaml"),
                    model={"path": str(model)})
    code = main(["eval", "--dataset", str(root), "--rig", str(rig), "--report", str(tmp_path / "r"),
                 "--no-progress"])
    assert code == 0, capsys.readouterr().err
    assert list(json.loads((tmp_path / "r" / "report.json").read_text())["models"]) == ["tiny"]


def test_eval_warns_of_a_model_made_for_another_rig_as_segment_does(tmp_path, capsys):
    from epmf_ros.tools.cli import main

    from . import nn_helpers
    from .test_evaluate import tiny_model

    root = nn_helpers.write_folder(tmp_path / "data", frames=1)
    model = tiny_model(tmp_path / "tiny.onnx")
    other_sensor = {"normalization": {"mean": [40.0, 9.0, 0.0, -1.2, 0.4], "std": [5.0, 5.0, 4.0, 0.5, 0.2]},
                    "topic": "/points", "frame_id": "lidar"}
    rig = _rig_with(tmp_path / "rig_other.yaml", nn_helpers.write_rig(tmp_path / "rig.yaml"), lidar=other_sensor)
    code = main(["eval", "--dataset", str(root), "--rig", str(rig), "--model", str(model),
                 "--report", str(tmp_path / "r"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 0, err
    assert "epmf eval: warning: " in err and "lidar.normalization (this LiDAR's statistics) is not the model's" in err


def test_bench_engine_shows_its_progress_while_it_measures(tmp_path, capsys):
    from epmf_ros.tools.cli import main

    from . import nn_helpers
    from .test_evaluate import tiny_model

    model = tiny_model(tmp_path / "tiny.onnx")
    rig = nn_helpers.write_rig(tmp_path / "rig.yaml")
    assert main(["bench", "engine", "--model", str(model), "--rig", str(rig), "--frames", "2", "--no-eager"]) == 0
    err = capsys.readouterr().err
    assert "building the engine" in err and "frame/s" in err, err
    assert main(["bench", "engine", "--model", str(model), "--rig", str(rig), "--frames", "2", "--no-eager",
                 "--no-progress", "--json"]) == 0
    assert "frame/s" not in capsys.readouterr().err


def _inverted_rig(tmp_path):
    import numpy as np
    import yaml

    from . import nn_helpers

    path = nn_helpers.write_rig(tmp_path / "rig.yaml")
    document = yaml.safe_load(path.read_text())
    camera = document["segmenter"]["ros__parameters"]["camera"]["image_2"]
    camera["T_cam_lidar"] = np.linalg.inv(np.reshape(camera["T_cam_lidar"], (4, 4))).ravel().tolist()
    path.write_text(yaml.safe_dump(document))
    return path


def test_dataset_says_which_calibration_it_uses_and_warns_when_the_rigs_differs(tmp_path, capsys):
    import numpy as np

    from epmf_ros.tools.cli import main

    from . import nn_helpers
    from .test_evaluate import tiny_model

    root = nn_helpers.write_folder(tmp_path / "data", frames=1)
    model, rig = tiny_model(tmp_path / "tiny.onnx"), _inverted_rig(tmp_path)
    common = ["segment", "--dataset", str(root), "--rig", str(rig), "--model", str(model), "--no-progress"]
    assert main([*common, "--out", str(tmp_path / "dataset")]) == 0
    err = capsys.readouterr().err
    assert "calibration: the dataset's" in err, err
    assert "image_2: the rig's T_cam_lidar differs from the dataset's by" in err, err
    assert main([*common, "--calibration", "rig", "--out", str(tmp_path / "rig")]) == 0
    assert "calibration: the rig's" in capsys.readouterr().err
    (by_dataset,) = (tmp_path / "dataset").rglob("*.npz")
    (by_rig,) = (tmp_path / "rig").rglob("*.npz")
    assert (np.load(by_dataset)["label"] >= 0).sum() > 100
    assert (np.load(by_rig)["label"] >= 0).sum() == 0  # the inverted extrinsic puts no point in view


def test_transform_difference_in_metres_and_degrees():
    import numpy as np

    from epmf_ros.core.transform_difference import transform_difference

    a = np.eye(4)
    b = np.eye(4)
    b[:3, 3] = [0.03, 0.04, 0.0]
    angle = np.radians(0.5)
    b[:3, :3] = [[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]]
    difference = transform_difference(a, b)
    assert difference.metres == pytest.approx(0.05) and difference.degrees == pytest.approx(0.5)
    assert difference.exceeds() and not transform_difference(a, a).exceeds()


def _rig_file(target, **model):
    import yaml

    from test.conftest import CONFIG

    document = yaml.safe_load((CONFIG / "synthetic.yaml").read_text())
    document["segmenter"]["ros__parameters"]["model"] = model
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(yaml.safe_dump(document))
    return target


def test_a_relative_model_path_that_misses_says_it_is_taken_from_the_rig_files_folder(tmp_path, monkeypatch):
    from epmf_ros.base.errors import InputError
    from epmf_ros.core.rig import load_rig

    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "m.onnx").write_bytes(b"")
    monkeypatch.chdir(tmp_path)  # the repository, where the user types
    rig = _rig_file(tmp_path / "config" / "myrig.yaml", path="models/m.onnx")  # README step 4, as a user reads it
    with pytest.raises(InputError, match=r"model.path: file not found: .*config/models/m.onnx \(a relative "
                                         r"model.path is taken from the rig file's folder, .*config/; "
                                         r"write \.\./models/m.onnx\)"):
        load_rig(rig, require_model=True)


def test_a_model_path_naming_a_folder_says_it_is_a_folder(tmp_path):
    from epmf_ros.base.errors import InputError
    from epmf_ros.core.rig import load_rig

    (tmp_path / "models").mkdir()
    rig = _rig_file(tmp_path / "rig.yaml", path="models")
    with pytest.raises(InputError, match=r"model.path: .*models: is a folder, not a model file"):
        load_rig(rig, require_model=True)


def test_relative_paths_are_taken_from_where_they_were_given(tmp_path, monkeypatch):
    """A file's relative path from that file's folder, whichever file comes last; `-p` from the working
    directory (issue 33, defect 5; issue 36, item 1)."""
    import yaml

    from epmf_ros.ros.startup import given_paths

    rig = _rig_file(tmp_path / "config" / "rig.yaml", path="../models/m.onnx")
    over = tmp_path / "elsewhere" / "over.yaml"
    over.parent.mkdir()
    over.write_text(yaml.safe_dump({"segmenter": {"ros__parameters": {"sync": {"slop": 0.08}}}}))
    argv = ["segmenter", "--ros-args", "--params-file", str(rig), "--params-file", str(over)]
    (model,) = [p for p in given_paths(argv) if p.key == "model.path"]
    assert model.path == (tmp_path / "models" / "m.onnx").resolve() and model.source == str(rig)
    monkeypatch.chdir(tmp_path)
    argv += ["-p", "model.path:=models/x.onnx"]
    (model,) = [p for p in given_paths(argv) if p.key == "model.path"]
    assert model.path == (tmp_path / "models" / "x.onnx").resolve() and model.source == "-p model.path"


def test_the_shipped_models_batch_and_a_file_that_cannot_says_how_to_make_one(caplog):
    """Issue 36 gave the shipped models' no-batch line advice; issue 40's `make models` wrote files that
    batch."""
    import logging

    from epmf_ros.core.engine import Engine
    from test.conftest import REPO

    with caplog.at_level(logging.INFO, logger="epmf_ros"):
        shipped = [Engine(REPO / "models" / name, threads=1, warmup=False)
                   for name in ("epmf_synthetic.onnx", "lidar_only_synthetic.onnx")]
        assert all(engine.batched for engine in shipped)
        assert not [r for r in caplog.records if "batch dimension" in r.getMessage()]
        Engine(REPO / "test" / "data" / "format2_epmf_synthetic.onnx", threads=1, warmup=False)
    (line,) = [r.getMessage() for r in caplog.records if "batch dimension" in r.getMessage()]
    assert "export or import it again" not in line  # no checkpoint of a shipped model is shipped
    assert "epmf export --checkpoint" in line and "epmf import" in line, line


def test_bench_node_counts_only_the_run_and_prints_cameras_as_a_person_writes_them():
    from epmf_ros.ros.bench_node import RUN_COUNTS, printable, run_counts

    before = {"clouds/received": "5", "frames/published": "5", "frames/dropped/inference_behind": "0"}
    after = {"clouds/received": "105", "frames/published": "98", "frames/dropped/inference_behind": "2"}
    counts = run_counts(before, after)
    assert counts == {"node_clouds_received": 100, "node_frames_published": 93, "dropped_inference_behind": 2}
    assert set(counts) == set(RUN_COUNTS)
    assert printable({"image_2": "1242x375", "image_3": "1242x375"}) == "image_2 1242x375, image_3 1242x375"


def test_the_nodes_account_says_where_every_cloud_went():
    from epmf_ros.core.sync import SyncStats
    from epmf_ros.ros.diagnostics import NodeCounts, account

    counts = NodeCounts(clouds=80, published=74, dropped_behind=3, dropped_bad=1, degraded=2)
    line = account(counts, SyncStats(clouds_dropped_late=1, clouds_dropped_overflow=1), pending=0)
    assert line == ("account: 80 clouds received, 74 published (2 degraded); not published: 3 inference behind, "
                    "1 bad input, 2 sync (late or queue overflow), 0 off clock, 0 pending at stop")


def test_the_report_lists_the_frames_it_did_not_score(tmp_path):
    import json

    import numpy as np

    from epmf_ros.core.labels import CLASS_NAMES
    from epmf_ros.core.metrics import MetricsAccumulator
    from epmf_ros.evaluation.evaluate import NotScored
    from epmf_ros.evaluation.report import write_report

    acc = MetricsAccumulator(len(CLASS_NAMES))
    acc.add(np.array([1, 2, 9]), np.array([1, 2, 9]), np.array([5.0, 15.0, 25.0]))
    skipped = [NotScored("without recorded prediction", 1_700_000_000_100_000_000, "recorded")]
    write_report(tmp_path, {"m": acc}, CLASS_NAMES, ["recorded"], not_scored=skipped)
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["not_scored"] == [{"stamp_s": 1700000000.1, "source": "recorded",
                                     "reason": "without recorded prediction"}]
    assert "| 1700000000.100000 | recorded | without recorded prediction |" in (tmp_path / "report.md").read_text()
