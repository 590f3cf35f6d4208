"""Benchmark of the running `segmenter` node over DDS (prints; not a timed test):

    python -m epmf_ros.ros.bench_node --rig config/kitti.yaml --model small.onnx --rate 10 --seconds 20

Starts the installed `segmenter` in its own process on the caller's ROS_DOMAIN_ID, else a random one within
1-101 (localhost only), publishes
frames of an HDL-64E-like sweep and noise images at the rig's camera sizes at `--rate`, and reports the
end-to-end latency (publish here -> labelled cloud received here, through DDS both ways), the node's own
receive -> publish latency from /diagnostics, the sustained output rate and the drops. The node's counts are
the run's: the five warm-up frames before it are taken off. A compressed camera's image goes as a jpeg
CompressedImage; `--frame FOLDER` sends a real frame (the shared nuScenes sample's six jpegs as they are),
and the node's per-stage times (take, decode, paint, infer, publish) come from its /diagnostics.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from epmf_ros.base.errors import InputError
from epmf_ros.base.system import NS_PER_S

# Fast DDS profile with a shared-memory segment that holds a whole sweep (see the file).
LARGE_MESSAGES = Path(__file__).resolve().parents[2] / "config" / "fastdds_large_messages.xml"


class _NoAliases(yaml.SafeDumper):
    """rcl's params-file parser refuses YAML anchors, which PyYAML writes for repeated lists."""

    def ignore_aliases(self, data) -> bool:
        return True


def _rig_copy(rig: Path, model: Path | None, threads: int | None, folder: Path,
              overrides: dict[str, Any] | None = None) -> Path:
    """The rig YAML with the model path made absolute (and the threads and `overrides` set), in `folder`."""
    from epmf_ros.core.rig import flatten

    document = yaml.safe_load(rig.read_text())
    (node,) = document
    params = flatten(document[node]["ros__parameters"])  # ROS 2 reads dotted keys as the nested ones
    params["model.path"] = str(model.resolve() if model else (rig.parent / params["model.path"]).resolve())
    if threads is not None:
        params["model.threads"] = threads
    params["diagnostics.period"] = 1.0
    params.update(overrides or {})  # only keys given: a node of an older checkout refuses one it lacks
    out = folder / rig.name
    out.write_text(yaml.dump({node: {"ros__parameters": params}}, Dumper=_NoAliases))
    return out


@dataclass
class _Messages:
    """One frame of the bench as rclpy messages, restamped before each publish."""

    points: int
    cameras: dict[str, str]  # name -> "WIDTHxHEIGHT"
    cloud: Any
    images: dict[str, Any]
    infos: dict[str, Any]

    def stamp(self, stamp: int) -> None:
        sec, nanosec = divmod(stamp, NS_PER_S)
        for msg in (self.cloud, *self.images.values(), *self.infos.values()):
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec


def _messages(rig: Any, frame_folder: Path | None = None) -> _Messages:
    """A random frame at the rig's camera sizes (core.bench_frames.random_frame) as messages, or the frame
    in `frame_folder` (bench_frame_folder); a compressed camera's image as a CompressedImage (the folder's
    own jpeg bytes, or the random image encoded as jpeg)."""
    from epmf_ros.core.bench_frames import random_frame
    from epmf_ros.ros.bench_node_inputs import bench_frame_folder, compressed_msg
    from epmf_ros.ros.msgs.camera_info import make_camera_info
    from epmf_ros.ros.msgs.image import make_image
    from epmf_ros.ros.msgs.pointcloud import build_cloud, make_header, make_pointcloud2

    frame = random_frame(rig, seed=0)
    points, jpegs = frame.points, {}
    if frame_folder is not None:
        points, jpegs = bench_frame_folder(rig, frame_folder)
    columns = {"x": points[:, 0], "y": points[:, 1], "z": points[:, 2], "intensity": points[:, 3]}
    return _Messages(
        points=len(points),
        cameras={name: f"{v.intrinsics.width}x{v.intrinsics.height}" for name, v in frame.views.items()},
        cloud=make_pointcloud2(build_cloud(columns), make_header(0, rig.lidar_frame)),
        images={c.name: (compressed_msg(frame.views[c.name].image, jpegs.get(c.name), make_header(0, c.name))
                         if c.compressed else make_image(frame.views[c.name].image, make_header(0, c.name)))
                for c in rig.cameras},
        infos={name: make_camera_info(view.intrinsics, make_header(0, name)) for name, view in frame.views.items()},
    )


# ROS 2 maps a domain to UDP ports; on Linux, ids above 101 collide with the ephemeral port range (and 233 and
# beyond have no ports at all), so a random pick stays within 1-101.
MAX_SAFE_DOMAIN = 101
MAX_DOMAIN = 232


def pick_domain() -> int:
    """The caller's ROS_DOMAIN_ID (a bench beside other ROS work on purpose), else a random safe one."""
    given = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if not given:
        return random.randint(1, MAX_SAFE_DOMAIN)
    if not given.isdigit() or int(given) > MAX_DOMAIN:
        raise InputError(f"ROS_DOMAIN_ID={given!r}: expected a whole number 0-{MAX_DOMAIN} "
                         f"(0-{MAX_SAFE_DOMAIN} on Linux)")
    return int(given)


def _start_segmenter(rig_file: Path, domain: int, large_messages: bool,
                     node_path: Path | None = None) -> tuple[subprocess.Popen, Any]:
    """The installed `segmenter` on `domain` (localhost only), logging beside the rig file; with
    `node_path`, importing epmf_ros from that checkout (PYTHONPATH: another branch's node, to compare)."""
    segmenter = Path(sys.executable).parent / "segmenter"
    if not segmenter.exists():
        raise InputError(f"{segmenter} not installed: pip install --no-deps --no-build-isolation -e .")
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    if large_messages:
        os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(LARGE_MESSAGES)
    log = open(rig_file.parent / "segmenter.log", "w")
    env = dict(os.environ) if node_path is None else dict(os.environ, PYTHONPATH=str(node_path.resolve()))
    process = subprocess.Popen([str(segmenter), "--ros-args", "--params-file", str(rig_file)],
                               stdout=log, stderr=subprocess.STDOUT, env=env)
    return process, log


class _Probe:
    """The bench's side of DDS: publishers for the rig's topics, the labels and diagnostics it hears."""

    def __init__(self, rig: Any, domain: int):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import CameraInfo, CompressedImage, Image, PointCloud2

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("bench_node", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received: dict[int, float] = {}  # stamp -> perf_counter when its labels came
        self.diagnostics: dict[str, str] = {}
        # reliable: count what the node sent
        self.labels_topic = rig.labels_topic
        self.node.create_subscription(PointCloud2, self.labels_topic, self._on_labels, 10)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)
        self.cloud_pub = self.node.create_publisher(PointCloud2, rig.lidar_topic, 5)
        self.image_pubs = {c.name: self.node.create_publisher(CompressedImage if c.compressed else Image,
                                                              c.image_topic, 5) for c in rig.cameras}
        self.info_pubs = {c.name: self.node.create_publisher(CameraInfo, c.info_topic, 5) for c in rig.cameras}

    def _on_labels(self, msg: Any) -> None:
        from epmf_ros.ros.msgs.pointcloud import stamp_ns

        self.received[stamp_ns(msg.header)] = time.perf_counter()

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            if status.name.lstrip("/").startswith("segmenter"):
                self.diagnostics.update({kv.key: kv.value for kv in status.values})

    def connected(self) -> bool:
        return self.node.count_publishers(self.labels_topic) > 0 and self.cloud_pub.get_subscription_count() > 0

    def spin_for(self, duration: float) -> None:
        end = time.perf_counter() + duration
        while time.perf_counter() < end:
            self.executor.spin_once(timeout_sec=max(0.0, min(0.005, end - time.perf_counter())))

    def publish(self, messages: _Messages, stamp: int) -> None:
        """CameraInfo and image of every camera, then the cloud, all stamped `stamp`."""
        messages.stamp(stamp)
        for name in messages.images:
            self.info_pubs[name].publish(messages.infos[name])
            self.image_pubs[name].publish(messages.images[name])
        self.cloud_pub.publish(messages.cloud)

    def close(self) -> None:
        import rclpy

        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def _wait_for_node(probe: _Probe, process: subprocess.Popen, messages: _Messages, log_path: Path) -> None:
    """Until the node and the probe see each other, then five warm-up frames (discovery completes, first-frame
    allocations)."""
    deadline = time.monotonic() + 60
    while not probe.connected():
        if process.poll() is not None or time.monotonic() > deadline:
            raise InputError(f"segmenter did not start: {log_path.read_text()[-400:]}")
        probe.spin_for(0.1)
    for _ in range(5):
        probe.publish(messages, time.time_ns())
        probe.spin_for(1.0)
    probe.spin_for(1.5)  # a status after the last warm-up frame: the counts the run's are taken from
    probe.received.clear()


def _flood(probe: _Probe, messages: _Messages, rate: float, count: int) -> list[tuple[float, float]]:
    """`count` frames at `rate`; the (latency, arrival) of each one answered, in seconds."""
    sent: dict[int, float] = {}
    period = 1.0 / rate
    start = time.perf_counter()
    for k in range(count):
        stamp = time.time_ns()
        sent[stamp] = time.perf_counter()
        probe.publish(messages, stamp)
        probe.spin_for(max(0.0, start + (k + 1) * period - time.perf_counter()))
    probe.spin_for(2.0)
    return sorted((probe.received[s] - t, probe.received[s]) for s, t in sent.items() if s in probe.received)


# The node's counts since its start, reported for the run alone (the warm-up frames taken off).
RUN_COUNTS = {"node_clouds_received": "clouds/received", "node_frames_published": "frames/published",
              "dropped_inference_behind": "frames/dropped/inference_behind"}


def run_counts(before: dict[str, str], after: dict[str, str]) -> dict[str, int | None]:
    """RUN_COUNTS between two /diagnostics statuses (None where the node did not say)."""
    counts: dict[str, int | None] = {}
    for name, key in RUN_COUNTS.items():
        start, end = _number(before.get(key, "0")), _number(after.get(key))
        counts[name] = end - start if isinstance(end, int) and isinstance(start, int) else None
    return counts


def printable(value: Any) -> Any:
    """A figure as the text report shows it: a mapping as `name value, ...`, anything else as it is."""
    if isinstance(value, dict):
        return ", ".join(f"{k} {v}" for k, v in value.items())
    return value


def _report(rig_path: Path, rig: Any, messages: _Messages, rate: float, count: int,
            answered: list[tuple[float, float]], diagnostics: dict[str, str], large_messages: bool,
            before: dict[str, str]) -> dict:
    """The figures: end-to-end latency and sustained rate measured here, the node's own from /diagnostics."""
    from epmf_ros.base.system import available_cores
    from epmf_ros.ros.bench_node_inputs import stage_figures

    latencies = np.array([latency for latency, _ in answered]) * 1000
    arrivals = sorted(at for _, at in answered)
    sustained = (len(arrivals) - 1) / (arrivals[-1] - arrivals[0]) if len(arrivals) > 1 else 0.0
    return {
        "rig": str(rig_path), "model": rig.model_path.name, "points": messages.points,
        "cameras": messages.cameras,
        "input_rate_hz": rate, "frames_sent": count, "frames_answered": len(answered),
        "sustained_rate_hz": round(sustained, 2),
        "end_to_end_p50_ms": round(float(np.percentile(latencies, 50)), 1) if len(latencies) else None,
        "end_to_end_p99_ms": round(float(np.percentile(latencies, 99)), 1) if len(latencies) else None,
        "node_latency_p50_ms": _number(diagnostics.get("latency/p50")),
        "node_latency_p99_ms": _number(diagnostics.get("latency/p99")),
        "node_pipeline_p50_ms": _number(diagnostics.get("pipeline/p50")),
        **run_counts(before, diagnostics),
        **stage_figures(diagnostics),  # bench_node_inputs
        "transports": "default" if not large_messages else LARGE_MESSAGES.name,
        "cores": available_cores(), "load_average": round(os.getloadavg()[0], 2),
    }


def run(rig_path: Path, model: Path | None, rate: float, seconds: float, threads: int | None,
        large_messages: bool = True, frame_folder: Path | None = None, overrides: dict[str, Any] | None = None,
        node_path: Path | None = None) -> dict:
    """Start the node, flood it with `rate` Hz of frames for `seconds`, and return the figures (module
    docstring). `frame_folder`: the frame to send (bench_frame_folder); `overrides`: rig keys set for the
    run; `node_path`: the checkout the node imports. Raises InputError when the node is not installed or
    does not start."""
    from epmf_ros.core.rig import load_rig

    folder = Path(tempfile.mkdtemp(prefix="bench_node_"))
    rig_file = _rig_copy(rig_path, model, threads, folder, overrides)
    rig = load_rig(rig_file, require_model=True)
    messages = _messages(rig, frame_folder)
    domain = pick_domain()
    process, log = _start_segmenter(rig_file, domain, large_messages, node_path)
    probe = _Probe(rig, domain)
    try:
        _wait_for_node(probe, process, messages, Path(log.name))
        before = dict(probe.diagnostics)  # the warm-up frames' counts, taken off the run's
        count = int(seconds * rate)
        answered = _flood(probe, messages, rate, count)
        return _report(rig_path, rig, messages, rate, count, answered, probe.diagnostics, large_messages, before)
    finally:
        probe.close()
        process.terminate()
        process.wait(10)
        log.close()


def _number(value: str | None) -> int | float | str | None:
    """A diagnostic value as a number for the report (diagnostic_msgs/KeyValue values are strings)."""
    if value is None:
        return None
    for kind in (int, float):
        try:
            return kind(value)
        except ValueError:
            pass
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The benchmark's flags, on `epmf bench node` and on this module run as a script."""
    parser.add_argument("--rig", required=True, type=Path, metavar="RIG.yaml",
                        help="rig YAML (its cameras need intrinsics)")
    parser.add_argument("--model", default=None, type=Path, metavar="MODEL.onnx",
                        help="default: the rig's model.path")
    parser.add_argument("--rate", type=float, default=10.0, help="input rate in Hz (default 10)")
    parser.add_argument("--seconds", type=float, default=20.0, help="seconds to publish for (default 20)")
    parser.add_argument("--threads", type=int, default=None, help="ONNX Runtime threads (default: the rig's)")
    parser.add_argument("--default-transports", action="store_true",
                        help="Fast DDS's default transports instead of config/fastdds_large_messages.xml")
    parser.add_argument("--frame", type=Path, default=None, metavar="FOLDER",
                        help="send this frame instead of a random one: FOLDER/LIDAR_TOP.bin and <camera>.jpg "
                             "per camera (the shared nuScenes sample), jpeg bytes as they are")
    parser.add_argument("--prepare", choices=("auto", "cpu", "engine"), default=None,
                        help="model.prepare for the run (default: the rig's)")
    parser.add_argument("--decode-threads", type=int, default=None, help="input.decode_threads for the run")
    parser.add_argument("--node-pythonpath", type=Path, default=None, metavar="CHECKOUT",
                        help="the node imports epmf_ros from this checkout (to compare branches)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The rig keys the flags set; only those given (an older node refuses a key it does not know)."""
    given = {"model.prepare": args.prepare, "input.decode_threads": args.decode_threads}
    return {key: value for key, value in given.items() if value is not None}


def main(args: argparse.Namespace) -> int:
    """Run the benchmark and print its figures (one JSON object with --json); 2 with one line for bad
    input."""
    try:
        result = run(args.rig, args.model, args.rate, args.seconds, args.threads, not args.default_transports,
                     args.frame, _overrides(args), args.node_pythonpath)
    except InputError as error:
        print(f"bench_node: error: {error}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:>26}: {printable(value)}")
    return 0


if __name__ == "__main__":
    script = argparse.ArgumentParser(prog="bench_node", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(script)
    sys.exit(main(script.parse_args()))
