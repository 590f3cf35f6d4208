"""`epmf eval --ray` and `epmf segment --ray` on a real Ray cluster: the report and the files equal the serial
run's, a worker killed during its task loses and doubles nothing, bad input stops the run in one line, Ctrl-C
shuts a local cluster down. Every Ray process runs in a network namespace of its own with only `lo`
(test/ray_helpers.py); the module shares one cluster (`ray start --head`) across its tests."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from epmf_ros.evaluation.ray_jobs import bag_tasks, frame_chunks
from epmf_ros.evaluation.sources import Source, Task

from . import ray_helpers as rh
from .conftest import CONFIG, REPO

RIG = CONFIG / "synthetic.yaml"
MODEL = REPO / "models" / "epmf_synthetic.onnx"


def test_chunks_cut_at_sequences_and_bags_keep_their_end_open():
    assert frame_chunks(0, 7, 3) == [(0, 3), (3, 6), (6, 7)]
    assert frame_chunks(0, 7, 3, (0, 4)) == [(0, 3), (3, 4), (4, 7)]
    assert frame_chunks(2, 5, 200, (0, 4)) == [(2, 4), (4, 5)]
    assert bag_tasks("b", 5, None, None) == [Task(Source.BAG, "b")]
    assert bag_tasks("b", 5, 2, None) == [Task(Source.BAG, "b", 0, 2), Task(Source.BAG, "b", 2, 4),
                                          Task(Source.BAG, "b", 4, None)]
    assert bag_tasks("b", 5, 2, 5)[-1] == Task(Source.BAG, "b", 4, 5)


def test_without_ray_the_flag_names_the_install(tmp_path):
    code = ("import sys; sys.modules['ray'] = None; from epmf_ros.tools.cli import main; "
            "sys.exit(main(sys.argv[1:]))")
    run = subprocess.run([sys.executable, "-c", code, "eval", "--dataset", str(tmp_path), "--rig", str(RIG),
                          "--model", str(MODEL), "--report", str(tmp_path / "r"), "--ray"],
                         cwd=REPO, capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        "epmf eval: error: --ray needs Ray, which is not installed here: "
        "pip install -r requirements/cluster.txt"]


def test_workers_are_given_the_package_path_only_where_ray_does_not_give_it(tmp_path, monkeypatch):
    from epmf_ros.evaluation.ray_runner import workers_env

    root = str(REPO.resolve())
    monkeypatch.chdir(REPO)
    monkeypatch.setenv("PYTHONPATH", "/elsewhere")
    assert workers_env(local=False) is None  # Ray puts the driver's working directory on its workers' path
    monkeypatch.chdir(tmp_path)
    assert workers_env(local=False) == {"env_vars": {"PYTHONPATH": f"{root}{os.pathsep}/elsewhere"}}
    assert workers_env(local=True) == {"env_vars": {"PYTHONPATH": f"{root}{os.pathsep}/elsewhere"}}
    monkeypatch.setenv("PYTHONPATH", root)
    assert workers_env(local=True) is None  # a local cluster's workers inherit this process's environment
    assert workers_env(local=False) == {"env_vars": {"PYTHONPATH": root}}  # a remote node's workers do not


# --- on a cluster --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def namespace():
    pytest.importorskip("ray")
    holder = rh.start_namespace()
    if holder is None:
        pytest.skip("a network namespace of its own (unshare --net, as root) is not permitted here, and Ray "
                    "must not bind this machine's interface")
    yield holder.pid
    holder.kill()
    holder.wait()


@pytest.fixture(scope="module")
def cluster(namespace):
    temp = Path(tempfile.mkdtemp(prefix=f"ray-{os.getuid()}-test-", dir="/tmp"))
    head = rh.start_head(namespace, temp)
    yield f"127.0.0.1:{rh.HEAD_PORT}"
    rh.stop(head)
    subprocess.run(["rm", "-rf", str(temp)], check=False)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """Two simulated bags of four frames, and a dataset folder of two sequences (three frames each)."""
    from dataclasses import replace

    from epmf_ros.core.rig import load_rig
    from epmf_ros.sim.dataset import write_dataset
    from epmf_ros.sim.lidar import HDL64E
    from epmf_ros.sim.simulate import Simulator
    from epmf_ros.tools.cli import main

    root = tmp_path_factory.mktemp("ray_data")
    bags = [root / f"bag{seed}" for seed in (1, 2)]
    for seed, bag in zip((1, 2), bags, strict=True):
        assert main(["sim", "bag", "--rig", str(RIG), "--seed", str(seed), "--frames", "4", "--azimuth-steps",
                     "512", "--out", str(bag), "--no-progress"]) == 0
    sim = Simulator(load_rig(RIG), seed=3, lidar=replace(HDL64E, azimuth_steps=512))
    for sequence, frames in (("00", range(3)), ("01", range(3, 6))):
        write_dataset(root / "dataset", sim, frames, sequence=sequence, progress=False)
    return {"bags": bags, "dataset": root / "dataset"}


def epmf(argv: list, namespace_pid: int | None = None, timeout: float = 300, cwd: Path = REPO
         ) -> subprocess.CompletedProcess:
    """`epmf argv` (in the cluster's namespace); away from the repository (`cwd`), with it on PYTHONPATH."""
    command = [*rh.EPMF, *map(str, argv)]
    if namespace_pid is not None:
        command = rh.inside(namespace_pid, command)
    env = rh.ENV if cwd == REPO else {**rh.ENV, "PYTHONPATH": str(REPO)}
    return subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def eval_args(data, report: Path, *extra, progress: bool = False) -> list:
    bags = [arg for bag in data["bags"] for arg in ("--bag", bag)]
    quiet = [] if progress else ["--no-progress"]
    return ["eval", *bags, "--rig", RIG, "--model", MODEL, "--report", report, *quiet, *extra]


@pytest.fixture(scope="module")
def serial(data, tmp_path_factory):
    """The serial report of the bags, per frame and with the saved predictions."""
    folder = tmp_path_factory.mktemp("serial")
    run = epmf(eval_args(data, folder / "report", "--per-frame", "--save-predictions", folder / "npz"))
    assert run.returncode == 0, run.stderr
    return folder, run.stdout


def assert_same_files(a: Path, b: Path, *names: str) -> None:
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def assert_same_report(a: Path, b: Path) -> None:
    assert_same_files(a, b, "report.json", "report.md")


def assert_same_npz(a: Path, b: Path) -> None:
    """The arrays' bytes (np.savez stamps each member with the time it was written, so not the zip's)."""
    with zipfile.ZipFile(a) as za, zipfile.ZipFile(b) as zb:
        assert za.namelist() == zb.namelist()
        for member in za.namelist():
            assert za.read(member) == zb.read(member), (a, member)


def distance_table(stdout: str) -> str:
    return stdout.split("report:")[0].split("ray:")[0]


@pytest.mark.parametrize("chunk", [None, 3])
def test_eval_on_ray_reports_what_the_serial_run_does(data, serial, cluster, namespace, tmp_path, chunk):
    extra = ["--per-frame", "--save-predictions", tmp_path / "npz", "--ray", cluster]
    extra += ["--ray-chunk-frames", chunk] if chunk else []
    run = epmf(eval_args(data, tmp_path / "report", *extra, progress=chunk is not None), namespace)
    assert run.returncode == 0, run.stderr
    if chunk is not None:  # the bar counts the cluster's frames, with their rate, as the serial one
        assert "eval: 100%" in run.stderr and "8/8 [" in run.stderr
        assert "frame/s" in run.stderr or "s/frame" in run.stderr
    folder, stdout = serial
    assert_same_report(folder / "report", tmp_path / "report")
    assert_same_files(folder / "report", tmp_path / "report", "per_frame.csv")
    assert distance_table(run.stdout) == distance_table(stdout)
    names = sorted(p.name for p in (folder / "npz").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "npz").iterdir()) and len(names) == 8
    for name in names:
        assert_same_npz(folder / "npz" / name, tmp_path / "npz" / name)
    stats = json.loads((tmp_path / "report" / "ray.json").read_text())
    assert stats["jobs"] == (2 if chunk is None else 4) and stats["workers"] == 2 and stats["retried"] == 0
    assert "ray: " in run.stdout and "0 retried" in run.stdout


def test_eval_of_a_dataset_on_ray_in_chunks_equals_the_serial_run(data, cluster, namespace, tmp_path):
    common = ["eval", "--dataset", data["dataset"], "--rig", RIG, "--model", MODEL, "--no-progress"]
    assert epmf([*common, "--report", tmp_path / "one"]).returncode == 0
    run = epmf([*common, "--report", tmp_path / "ray", "--ray", cluster, "--ray-chunk-frames", 2], namespace)
    assert run.returncode == 0, run.stderr
    assert_same_report(tmp_path / "one", tmp_path / "ray")
    assert json.loads((tmp_path / "ray" / "ray.json").read_text())["jobs"] == 4  # 2 + 1 per sequence


def tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("source", ["bag", "dataset"])
def test_segment_on_ray_writes_the_serial_run_files_bit_for_bit(data, cluster, namespace, tmp_path, source):
    given = ["--bag", data["bags"][0]] if source == "bag" else ["--dataset", data["dataset"]]
    common = ["segment", *given, "--rig", RIG, "--model", MODEL, "--format", "ply", "--no-progress"]
    serial = epmf([*common, "--out", tmp_path / "one"])
    assert serial.returncode == 0, serial.stderr
    # The dataset's run starts away from the repository: its workers get the package through a runtime_env.
    run = epmf([*common, "--out", tmp_path / "ray", "--ray", cluster, "--ray-chunk-frames", 2], namespace,
               cwd=tmp_path if source == "dataset" else REPO)
    assert run.returncode == 0, run.stderr
    one, ray = tree(tmp_path / "one"), tree(tmp_path / "ray")
    assert len(one) == (4 if source == "bag" else 6) and one == ray
    labelled = [r.stdout.splitlines()[0].rsplit(": ", 1)[1] for r in (serial, run)]  # L of P points labelled
    assert labelled[0] == labelled[1]


def test_a_worker_killed_during_its_task_is_replaced_and_nothing_is_lost_or_counted_twice(
        data, serial, cluster, namespace, tmp_path):
    argv = [*rh.EPMF, *map(str, eval_args(data, tmp_path / "report", "--per-frame", "--ray", cluster))]
    run = subprocess.Popen(rh.inside(namespace, argv), cwd=REPO, env=rh.ENV, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    victim = rh.wait_for(rh.netns_of(namespace), "ray::TaskWorker.run", running=run)
    time.sleep(0.5)  # into its first frames (a whole bag: four frames of seconds here)
    assert rh.title_of(victim).startswith("ray::TaskWorker.run")
    os.kill(victim, signal.SIGKILL)
    out, err = run.communicate(timeout=300)
    assert run.returncode == 0, err
    folder, _ = serial
    assert_same_report(folder / "report", tmp_path / "report")
    assert_same_files(folder / "report", tmp_path / "report", "per_frame.csv")
    assert json.loads((tmp_path / "report" / "ray.json").read_text())["retried"] == 1
    assert "1 retried" in out


def test_bad_input_in_a_task_names_it_and_its_frame_and_stops_with_one_line(data, cluster, namespace,
                                                                              tmp_path):
    import shutil

    root = tmp_path / "dataset"
    shutil.copytree(data["dataset"], root)
    label = root / "sequences" / "01" / "labels" / "000004.label"
    label.write_bytes(label.read_bytes()[:400])
    run = epmf(["eval", "--dataset", root, "--rig", RIG, "--model", MODEL, "--report", tmp_path / "r",
                "--no-progress", "--ray", cluster, "--ray-chunk-frames", 2], namespace)
    assert run.returncode == 2
    errors = [line for line in run.stderr.splitlines() if "error" in line.lower()]
    assert len(errors) == 1 and "Traceback" not in run.stderr, run.stderr
    assert errors[0].startswith("epmf eval: error: ")
    assert f"{root} (frames 3:5), frame 4: " in errors[0] and "100 labels for a cloud of" in errors[0]
    assert not (tmp_path / "r" / "report.json").exists()


def test_ctrl_c_cancels_the_tasks_shuts_the_local_cluster_down_and_exits_130(data, namespace, tmp_path):
    command = eval_args(data, tmp_path / "r", "--ray", "--ray-chunk-frames", 1)
    argv = rh.isolated([*rh.EPMF, *map(str, command)])
    run = subprocess.Popen(argv, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    netns = None
    while netns is None or netns == rh.netns_of(os.getpid()):  # until unshare has made the namespace
        netns = rh.netns_of(run.pid)
        time.sleep(0.01)
    rh.wait_for(netns, "ray::TaskWorker.run", running=run)
    run.send_signal(signal.SIGINT)
    _, err = run.communicate(timeout=120)
    assert run.returncode == 130, err
    assert "interrupted" in err.splitlines()[-1]
    assert rh.processes_in(netns) == []  # raylet, GCS, workers: all gone with the driver
    assert not (tmp_path / "r" / "report.json").exists()


def test_segment_on_ray_of_the_real_nuscenes_frame_equals_the_serial_run(realdata, cluster, namespace,
                                                                         tmp_path):
    from .dataset_fixtures import nuscenes_from_realdata
    from .tiny_model import tiny_model

    root = nuscenes_from_realdata(realdata / "nuscenes_n015_1532402927", tmp_path / "root")
    model = tiny_model(tmp_path / "tiny.onnx")
    common = ["segment", "--dataset", root, "--scene", "scene-real", "--rig", CONFIG / "nuscenes.yaml",
              "--model", model, "--no-progress"]
    for fmt in ("npz", "ply"):
        assert epmf([*common, "--format", fmt, "--out", tmp_path / f"one-{fmt}"]).returncode == 0
        run = epmf([*common, "--format", fmt, "--out", tmp_path / f"ray-{fmt}", "--ray", cluster], namespace)
        assert run.returncode == 0, run.stderr
    assert tree(tmp_path / "one-ply") == tree(tmp_path / "ray-ply")
    (a,), (b,) = (list((tmp_path / name).rglob("*.npz")) for name in ("one-npz", "ray-npz"))
    assert a.relative_to(tmp_path / "one-npz") == b.relative_to(tmp_path / "ray-npz")
    assert_same_npz(a, b)
    assert np.count_nonzero(np.load(a)["label"] >= 0) > 10_000


def test_nuscenes_scenes_and_kitti_sequences_start_tasks_of_their_own(tmp_path, data):
    from epmf_ros.evaluation.ray_jobs import eval_tasks, sequence_starts
    from epmf_ros.evaluation.ray_runner import RayOptions
    from epmf_ros.evaluation.settings import Settings

    from .dataset_fixtures import write_nuscenes

    root = write_nuscenes(tmp_path / "nus", scenes=2, samples=3, sweeps=0)
    assert sequence_starts(str(root), None) == (0, 3)
    settings = Settings(rig=str(RIG))
    tasks, total = eval_tasks(None, str(root), RayOptions(chunk_frames=2), None, "", settings)
    assert total == 6 and [(t.start, t.stop) for t in tasks] == [(0, 2), (2, 3), (3, 5), (5, 6)]
    tasks, total = eval_tasks(None, str(data["dataset"]), RayOptions(), 5, "", settings)
    assert total == 5 and [(t.start, t.stop) for t in tasks] == [(0, 3), (3, 5)]
