"""Benchmark of the running `segmenter` node over DDS (prints; not a timed test):

    python -m epmf_ros.ros.bench_node --rig config/kitti.yaml --model small.onnx --rate 10 --seconds 20

Starts the installed `segmenter` in its own process on a random ROS domain (localhost only), publishes
frames of an HDL-64E-like sweep and noise images at the rig's camera sizes at `--rate`, and reports the
end-to-end latency (publish here -> labelled cloud received here, through DDS both ways), the node's own
receive -> publish latency from /diagnostics, the sustained output rate and the drops.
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
from pathlib import Path

import numpy as np
import yaml

from epmf_ros.errors import InputError

# Fast DDS profile with a shared-memory segment that holds a whole sweep (see the file).
LARGE_MESSAGES = Path(__file__).resolve().parents[2] / "config" / "fastdds_large_messages.xml"


class _NoAliases(yaml.SafeDumper):
    """rcl's params-file parser refuses YAML anchors, which PyYAML writes for repeated lists."""

    def ignore_aliases(self, data) -> bool:
        return True


def _rig_copy(rig: Path, model: Path | None, threads: int | None, folder: Path) -> Path:
    """The rig YAML with the model path made absolute (and the threads overridden), in `folder`."""
    from epmf_ros.rig import flatten

    document = yaml.safe_load(rig.read_text())
    (node,) = document
    params = flatten(document[node]["ros__parameters"])  # ROS 2 reads dotted keys as the nested ones
    params["model.path"] = str(model.resolve() if model else (rig.parent / params["model.path"]).resolve())
    if threads is not None:
        params["model.threads"] = threads
    params["diagnostics.period"] = 1.0
    out = folder / rig.name
    out.write_text(yaml.dump({node: {"ros__parameters": params}}, Dumper=_NoAliases))
    return out


def run(rig_path: Path, model: Path | None, rate: float, seconds: float, threads: int | None,
        large_messages: bool = True) -> dict:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import CameraInfo, Image, PointCloud2

    from epmf_ros.engine_bench import random_frame
    from epmf_ros.rig import load_rig
    from epmf_ros.ros.msgs.camera_info import make_camera_info
    from epmf_ros.ros.msgs.image import make_image
    from epmf_ros.ros.msgs.pointcloud import build_cloud, make_header, make_pointcloud2, stamp_ns

    segmenter = Path(sys.executable).parent / "segmenter"
    if not segmenter.exists():
        raise InputError(f"{segmenter} not installed: pip install --no-deps --no-build-isolation -e .")
    folder = Path(tempfile.mkdtemp(prefix="bench_node_"))
    rig_file = _rig_copy(rig_path, model, threads, folder)
    rig = load_rig(rig_file, require_model=True)
    frame = random_frame(rig, seed=0)
    points = frame.points
    cloud = make_pointcloud2(build_cloud({"x": points[:, 0], "y": points[:, 1], "z": points[:, 2],
                                          "intensity": points[:, 3]}), make_header(0, rig.lidar_frame))
    images = {name: make_image(view.image, make_header(0, name)) for name, view in frame.views.items()}
    infos = {name: make_camera_info(view.intrinsics, make_header(0, name)) for name, view in frame.views.items()}

    domain = random.randint(101, 200)
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    if large_messages:
        os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(LARGE_MESSAGES)
    env = dict(os.environ)
    log = open(folder / "segmenter.log", "w")
    process = subprocess.Popen([str(segmenter), "--ros-args", "--params-file", str(rig_file)],
                               stdout=log, stderr=subprocess.STDOUT, env=env)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node("bench_node", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    received: dict[int, float] = {}
    diagnostics: dict[str, str] = {}

    def on_labels(msg):
        received[stamp_ns(msg.header)] = time.perf_counter()

    def on_diagnostics(msg):
        for status in msg.status:
            if status.name.startswith("segmenter"):
                diagnostics.update({kv.key: kv.value for kv in status.values})

    node.create_subscription(PointCloud2, "/segmenter/labels", on_labels, 10)  # reliable: count what the node sent
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 10)
    cloud_pub = node.create_publisher(PointCloud2, rig.lidar_topic, 5)
    image_pubs = {c.name: node.create_publisher(Image, c.image_topic, 5) for c in rig.cameras}
    info_pubs = {c.name: node.create_publisher(CameraInfo, c.info_topic, 5) for c in rig.cameras}

    def spin_for(duration: float) -> None:
        end = time.perf_counter() + duration
        while time.perf_counter() < end:
            executor.spin_once(timeout_sec=max(0.0, min(0.005, end - time.perf_counter())))

    def publish(stamp: int) -> None:
        sec, nanosec = divmod(stamp, 1_000_000_000)
        for msg in (cloud, *images.values(), *infos.values()):
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        for name in images:
            info_pubs[name].publish(infos[name])
            image_pubs[name].publish(images[name])
        cloud_pub.publish(cloud)

    try:
        deadline = time.monotonic() + 60
        while node.count_publishers("/segmenter/labels") == 0 or cloud_pub.get_subscription_count() == 0:
            if process.poll() is not None or time.monotonic() > deadline:
                raise InputError(f"segmenter did not start: {(folder / 'segmenter.log').read_text()[-400:]}")
            spin_for(0.1)
        for _ in range(5):  # warm-up: discovery completes, first-frame allocations
            publish(time.time_ns())
            spin_for(1.0)
        received.clear()
        sent: dict[int, float] = {}
        period = 1.0 / rate
        start = time.perf_counter()
        count = int(seconds * rate)
        for k in range(count):
            stamp = time.time_ns()
            sent[stamp] = time.perf_counter()
            publish(stamp)
            spin_for(max(0.0, start + (k + 1) * period - time.perf_counter()))
        spin_for(2.0)
        answered = sorted((received[s] - t, received[s]) for s, t in sent.items() if s in received)
        latencies = np.array([latency for latency, _ in answered]) * 1000
        arrivals = sorted(at for _, at in answered)
        sustained = (len(arrivals) - 1) / (arrivals[-1] - arrivals[0]) if len(arrivals) > 1 else 0.0
        return {
            "rig": str(rig_path), "model": rig.model_path.name, "points": int(len(points)),
            "cameras": {name: f"{v.intrinsics.width}x{v.intrinsics.height}" for name, v in frame.views.items()},
            "input_rate_hz": rate, "frames_sent": count, "frames_answered": len(answered),
            "sustained_rate_hz": round(sustained, 2),
            "end_to_end_p50_ms": round(float(np.percentile(latencies, 50)), 1) if len(latencies) else None,
            "end_to_end_p99_ms": round(float(np.percentile(latencies, 99)), 1) if len(latencies) else None,
            "node_latency_p50_ms": _number(diagnostics.get("latency/p50")),
            "node_latency_p99_ms": _number(diagnostics.get("latency/p99")),
            "node_pipeline_p50_ms": _number(diagnostics.get("pipeline/p50")),
            "node_clouds_received": _number(diagnostics.get("clouds/received")),
            "node_frames_published": _number(diagnostics.get("frames/published")),
            "dropped_inference_behind": _number(diagnostics.get("frames/dropped/inference_behind")),
            "transports": "default" if not large_messages else LARGE_MESSAGES.name,
            "cores": len(os.sched_getaffinity(0)), "load_average": round(os.getloadavg()[0], 2),
        }
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench_node", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rig", required=True, type=Path, help="rig YAML (its cameras need intrinsics)")
    parser.add_argument("--model", type=Path, help="ONNX model (default: the rig's model.path)")
    parser.add_argument("--rate", type=float, default=10.0, help="input rate in Hz (default 10)")
    parser.add_argument("--seconds", type=float, default=20.0, help="seconds to publish for (default 20)")
    parser.add_argument("--threads", type=int, help="ONNX Runtime threads (default: the rig's)")
    parser.add_argument("--default-transports", action="store_true",
                        help="Fast DDS's default transports instead of config/fastdds_large_messages.xml")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    try:
        result = run(args.rig, args.model, args.rate, args.seconds, args.threads, not args.default_transports)
    except InputError as error:
        print(f"bench_node: error: {error}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:>26}: {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

