"""`make demo`: the whole job on the embedded default, as a user would run it on a car.

Starts `segmenter` as a real ROS 2 process with config/synthetic.yaml and the shipped model, plays the demo
bag onto its topics at sensor rate (`epmf play`), records the node's labelled output (`epmf record`),
evaluates the recording (`epmf eval --predictions-topic`) and prints the per-distance table. Every process
it starts is stopped on exit and on Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from epmf_ros.base.system import NS_PER_S
from epmf_ros.core.rig import Rig, load_rig

REPO = Path(__file__).resolve().parents[2]
RIG = REPO / "config" / "synthetic.yaml"
BAG = REPO / "bags" / "demo"
DEMO_SEED = 2026
DEMO_FRAMES = 80
GROUND_TRUTH_SUFFIX = "/ground_truth"


def tool(name: str) -> str:
    """A console script of this environment (the venv's bin beside the running interpreter)."""
    path = Path(sys.executable).parent / name
    return str(path) if path.exists() else name


class Processes:
    """Children started in their own process groups, all stopped (SIGINT, then SIGKILL) on close."""

    def __init__(self, env: dict[str, str]):
        self.env = env
        self.children: list[tuple[str, subprocess.Popen]] = []

    def start(self, label: str, command: list[str], log: Path) -> subprocess.Popen:
        print(f"[demo] {label}: {shown(command)}", flush=True)
        handle = log.open("w")
        child = subprocess.Popen(command, env=self.env, stdout=handle, stderr=subprocess.STDOUT,
                                 start_new_session=True, cwd=REPO)
        self.children.append((label, child))
        return child

    def stop(self, child: subprocess.Popen, timeout: float = 10.0) -> None:
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGINT)
            try:
                child.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(child.pid, signal.SIGKILL)
                child.wait()

    def close(self) -> None:
        for _, child in reversed(self.children):
            self.stop(child)


def shown(command: list[str] | str | Path) -> str:
    """A command (or path) as the user would type it in the repository: paths inside it relative to it, so
    what the demo prints is the same on every machine. The children run there (cwd=REPO) alike."""
    words = [command] if isinstance(command, (str, Path)) else command
    return " ".join(str(relative(word)) for word in words)


def relative(word: str | Path) -> str | Path:
    path = Path(word)
    return path.relative_to(REPO) if path.is_absolute() and path.is_relative_to(REPO) else word


def run(command: list[str], env: dict[str, str]) -> None:
    print(f"[demo] {shown(command)}", flush=True)
    subprocess.run(command, env=env, check=True, cwd=REPO)


def main(argv: list[str] | None = None) -> int:
    """Run the demo (module docstring); 0 when the report is written. A failing step raises
    CalledProcessError, after every child has been stopped."""
    parser = argparse.ArgumentParser(prog="make demo", description=__doc__)
    parser.add_argument("--out", default=str(REPO / "out" / "demo"),
                        help="folder for logs, recording and report")
    parser.add_argument("--frames", type=int, default=DEMO_FRAMES,
                        help="frames of a newly generated demo bag")
    args = parser.parse_args(argv)

    rig = load_rig(RIG)
    out = Path(args.out)
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    env = demo_environment()
    started = time.monotonic()
    model = model_and_bag(rig, out, args.frames, env)
    recording = out / "recorded"
    run_live(env, model, out, record_topics(rig), recording)

    report = out / "report"
    run([tool("epmf"), "eval", "--bag", shown(recording), "--rig", shown(RIG), "--predictions-topic",
         rig.labels_topic, "--report", shown(report), "--no-progress"], env)
    scored = json.loads((report / "report.json").read_text())["frames"]
    print(f"[demo] node's {node_account(out / 'segmenter.log')}", flush=True)
    print(f"[demo] {frames_summary(BAG, recording, rig.lidar_topic, scored)}", flush=True)
    print(f"[demo] done in {time.monotonic() - started:.0f} s: {shown(report / 'report.md')}, "
          f"{shown(report / 'per_distance.png')}; node log {shown(out / 'segmenter.log')}", flush=True)
    return 0


def demo_environment() -> dict[str, str]:
    """This environment, on a ROS domain and transport of the demo's own unless the caller chose them."""
    env = dict(os.environ)
    env.setdefault("ROS_DOMAIN_ID", str(random.randint(1, 100)))  # not the car's bus, unless asked
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    # Clouds of 2 MB at 10 Hz need Fast DDS's large shared-memory segment in every process.
    env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(REPO / "config" / "fastdds_large_messages.xml"))
    env["PYTHONUNBUFFERED"] = "1"
    return env


def model_and_bag(rig: Rig, out: Path, frames: int, env: dict[str, str]) -> Path:
    """The model the node runs (the rig's, or an untrained one written to `out`); the demo bag made if
    absent."""
    model = rig.model_path
    if model is None or not model.is_file():
        # Until a trained model ships, run the whole chain with an untrained network: the plumbing is real,
        # the labels are noise.
        model = out / "untrained_small.onnx"
        print(f"[demo] no trained model at {rig.model_path}: using an UNTRAINED small EPMF, labels are noise",
              flush=True)
        run([tool("epmf"), "export", "--init", "random", "--preset", "small", "--out", str(model)], env)
    if not BAG.exists():
        run([tool("epmf"), "sim", "bag", "--rig", shown(RIG), "--frames", str(frames),
             "--seed", str(DEMO_SEED), "--storage", "mcap", "--out", shown(BAG)], env)
    return model


def record_topics(rig: Rig) -> list[str]:
    """`TOPIC=TYPE` for `epmf record`: the cloud, the node's labels, the ground truth and every camera."""
    cloud = "sensor_msgs/msg/PointCloud2"
    topics = [f"{rig.lidar_topic}={cloud}", f"{rig.labels_topic}={cloud}",
              f"{rig.lidar_topic}{GROUND_TRUTH_SUFFIX}={cloud}"]
    for camera in rig.cameras:
        topics += [f"{camera.image_topic}=sensor_msgs/msg/Image",
                   f"{camera.info_topic}=sensor_msgs/msg/CameraInfo"]
    return topics


def run_live(env: dict[str, str], model: Path, out: Path, topics: list[str], recording: Path) -> None:
    """The node and the recorder as processes, the bag played onto the node; every child stopped after."""
    processes = Processes(env)
    try:
        node = processes.start("node", [tool("segmenter"), "--ros-args", "--params-file", str(RIG), "-p",
                                 f"model.path:={model.resolve()}"], out / "segmenter.log")
        recorder = processes.start(
            "recorder",
            [tool("epmf"), "record", *sum((["--topic", t] for t in topics), []),
             "--out", str(recording), "--discovery-timeout", "60"],
            out / "record.log",
        )
        wait_for_log(out / "record.log", recorder, "recording")
        wait_for_log(out / "segmenter.log", node, "segmenting")
        run([tool("epmf"), "play", shown(BAG), "--rate", "1.0", "--delay", "2.0"], env)
        time.sleep(2.0)  # the last frames' labels are still on their way
        processes.stop(recorder)
    finally:
        processes.close()


def cloud_stamps(bag: Path, topic: str) -> list[int]:
    """Header stamps (ns) of the clouds on `topic`, in bag order."""
    from epmf_ros.ros.bags import open_bag
    from epmf_ros.ros.msgs.pointcloud import stamp_ns

    reader = open_bag(bag)
    try:
        connections = [c for c in reader.connections if c.topic == topic]
        return [stamp_ns(reader.deserialize(raw, c.msgtype).header)
                for c, _, raw in reader.messages(connections=connections)]
    finally:
        reader.close()


def frames_summary(played: Path, recorded: Path, topic: str, scored: int) -> str:
    """Where every played frame went: eval scores some and lists why it skipped the others it saw, but a
    cloud DDS never delivered to the recorder is not in the recording at all, so only the two bags name it."""
    sent, received = cloud_stamps(played, topic), set(cloud_stamps(recorded, topic))
    lost = [stamp for stamp in sent if stamp not in received]
    seen = len(sent) - len(lost)
    line = (f"{len(sent)} frames played: {scored} scored, {seen - scored} not scored (listed in report.md), "
            f"{len(lost)} never received by the recorder")
    if lost:
        line += " (stamps " + ", ".join(f"{stamp / NS_PER_S:.6f} s" for stamp in lost) + ")"
    return line


def node_account(log: Path) -> str:
    """The account the node logs when it stops (received, published, and why the rest were not)."""
    lines = [line for line in log.read_text(errors="replace").splitlines() if "account: " in line]
    return lines[-1][lines[-1].index("account: "):] if lines else f"account: none in {shown(log)} (killed?)"


def wait_for_log(log: Path, child: subprocess.Popen, marker: str, timeout: float = 90.0) -> None:
    """Block until a child prints `marker` (it is ready), or fail if it exits first."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if marker in log.read_text(errors="replace"):
            return
        if child.poll() is not None:
            raise SystemExit(f"[demo] {log.stem} exited early:\n{log.read_text(errors='replace')[-2000:]}")
        time.sleep(0.2)
    raise SystemExit(f"[demo] {log.stem} did not get ready in {timeout:.0f} s (see {log})")


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:
        sys.exit(130)
