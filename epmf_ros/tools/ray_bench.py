"""Serial against Ray on this machine: simulated bags scored serially (one process, one ONNX Runtime
thread) and with `--ray` on a local cluster of two workers (one thread each), the two alternated, each run
in a fresh process so that its peak memory is its own. Prints the steady frames per second of each run
(the frames between 10 % and 90 % of the run, so start-up and model loading stay out of it), the cluster's
start-up and the workers' model loading apart, and the driver's and workers' peak memory.

    python -m epmf_ros.tools.ray_bench --out runs/ray_bench [--bags 4 --frames 50 --rounds 2]

Ray binds the machine's interface address: the benchmark runs itself in a network namespace of its own
with only `lo` (`unshare --net`, as root), where Ray's node address is 127.0.0.1."""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import yaml

ISOLATED = "EPMF_RAY_BENCH_ISOLATED"


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m epmf_ros.tools.ray_bench", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True, help="folder for the bags and the results (bags are reused)")
    parser.add_argument("--rig", default="config/synthetic.yaml")
    parser.add_argument("--model", default="models/epmf_synthetic.onnx")
    parser.add_argument("--bags", type=int, default=4)
    parser.add_argument("--frames", type=int, default=50, help="frames per bag")
    parser.add_argument("--rounds", type=int, default=2, help="serial, Ray pairs, alternated")
    parser.add_argument("--one", choices=("serial", "ray"), help=argparse.SUPPRESS)  # a child's single run
    return parser.parse_args(argv)


def isolate(argv: list[str]) -> None:
    """Re-run this command in a network namespace with only `lo`, unless it already runs in one."""
    if os.environ.get(ISOLATED) or sorted(os.listdir("/sys/class/net")) == ["lo"]:
        return
    if not shutil.which("unshare"):
        sys.exit("ray_bench: needs unshare (util-linux) for a network namespace of its own")
    up = "ip link set lo up" if shutil.which("ip") else "ifconfig lo up"
    command = ["unshare", "--net", "sh", "-c", f'{up} && exec "$0" "$@"', sys.executable, "-m",
               "epmf_ros.tools.ray_bench", *argv]
    sys.exit(subprocess.run(command, env={**os.environ, ISOLATED: "1"}).returncode)


def make_bags(args) -> list[str]:
    from epmf_ros.tools.cli import main

    bags = []
    for k in range(args.bags):
        bag = Path(args.out) / "bags" / f"bag{k}_{args.frames}"
        if not (bag / "metadata.yaml").is_file():
            shutil.rmtree(bag, ignore_errors=True)
            assert main(["sim", "bag", "--rig", args.rig, "--seed", str(101 + k), "--frames",
                         str(args.frames), "--out", str(bag), "--no-progress"]) == 0
        bags.append(str(bag))
    return bags


def one_thread_rig(args) -> str:
    """The rig with model.threads 1: the serial run's single ONNX Runtime thread."""
    document = yaml.safe_load(Path(args.rig).read_text())
    params = document["segmenter"]["ros__parameters"]
    params.setdefault("model", {})["threads"] = 1
    model = params["model"].get("path")
    if model and not Path(model).is_absolute():  # the copy lives elsewhere: keep the path the rig meant
        params["model"]["path"] = str((Path(args.rig).parent / model).resolve())
    path = Path(args.out) / "rig_one_thread.yaml"
    path.write_text(yaml.safe_dump(document))
    return str(path)


def steady_rate(ticks: list[tuple[float, int]], total: int) -> float:
    """Frames per second between the 10 % and 90 % marks of the run's frames."""
    low, high = next(t for t in ticks if t[1] >= 0.1 * total), next(t for t in ticks if t[1] >= 0.9 * total)
    return (high[1] - low[1]) / max(high[0] - low[0], 1e-9)


def run_one(args) -> dict:
    """One run in this process: serial or on a local Ray cluster; its figures as a dict."""
    from epmf_ros.core.rig import load_rig
    from epmf_ros.evaluation.evaluate import evaluate
    from epmf_ros.evaluation.ray_jobs import eval_tasks, evaluate_on_ray
    from epmf_ros.evaluation.ray_runner import RayOptions, RayStats, peak_mb
    from epmf_ros.evaluation.settings import Settings
    from epmf_ros.evaluation.sources import make_tasks

    bags = make_bags(args)
    settings = Settings(rig=one_thread_rig(args), models=(args.model,), threads=1)
    lidar_topic = load_rig(settings.rig).lidar_topic
    ticks: list[tuple[float, int]] = []

    def progress(n: int) -> None:
        ticks.append((time.perf_counter(), (ticks[-1][1] if ticks else 0) + n))

    start = time.perf_counter()
    stats = RayStats()
    if args.one == "serial":
        tasks, total = make_tasks(bags, None, 1, None, lidar_topic, settings)
        result = evaluate(tasks, settings, 1, progress)
    else:
        options = RayOptions(workers=2, cpus_per_worker=1.0)
        tasks, total = eval_tasks(bags, None, options, None, lidar_topic, settings)
        result = evaluate_on_ray(tasks, settings, options, progress, stats)
    confusion = b"".join(acc.overall.tobytes() for acc in result.accumulators.values())
    return {"run": args.one, "frames": result.frames, "wall_s": time.perf_counter() - start,
            "first_frame_s": ticks[0][0] - start, "steady_fps": steady_rate(ticks, result.frames),
            "cluster_start_s": stats.start_s, "load_s": stats.load_s, "worker_peak_mb": stats.worker_peak_mb,
            "driver_peak_mb": peak_mb(), "confusion_sha256": hashlib.sha256(confusion).hexdigest()}


def child(args, mode: str) -> dict:
    argv = [sys.executable, "-m", "epmf_ros.tools.ray_bench", "--out", args.out, "--rig", args.rig, "--model",
            args.model, "--bags", str(args.bags), "--frames", str(args.frames), "--one", mode]
    done = subprocess.run(argv, capture_output=True, text=True, env={**os.environ, ISOLATED: "1"})
    if done.returncode != 0:
        sys.exit(f"ray_bench: the {mode} run failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def mean_fps(runs: list[dict]) -> float:
    return sum(r["steady_fps"] for r in runs) / len(runs)


def summary(runs: list[dict]) -> str:
    serial = [r for r in runs if r["run"] == "serial"]
    ray = [r for r in runs if r["run"] == "ray"]
    lines = [f"{'run':<7} {'frames':>6} {'wall s':>7} {'1st frame s':>11} {'steady fps':>10} {'start s':>8} "
             f"{'load s':>12} {'driver MB':>9} {'workers MB':>14}"]
    for r in runs:
        load = "/".join(f"{s:.1f}" for s in r["load_s"]) or "-"
        workers = "/".join(f"{m:.0f}" for m in r["worker_peak_mb"]) or "-"
        start = f"{r['cluster_start_s']:.1f}" if r["run"] == "ray" else "-"
        lines.append(f"{r['run']:<7} {r['frames']:>6} {r['wall_s']:>7.1f} {r['first_frame_s']:>11.1f} "
                     f"{r['steady_fps']:>10.2f} {start:>8} {load:>12} {r['driver_peak_mb']:>9.0f} "
                     f"{workers:>14}")
    ratio = mean_fps(ray) / mean_fps(serial)
    same = len({r["confusion_sha256"] for r in runs}) == 1
    lines.append(f"steady frames/s, Ray (2 workers x 1 thread) / serial (1 process x 1 thread): "
                 f"{ratio:.2f}x; confusion matrices {'identical' if same else 'DIFFERENT'} across all runs")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parse_args(argv)
    if args.one:
        print(json.dumps(run_one(args)))
        return 0
    isolate(argv)
    Path(args.out).mkdir(parents=True, exist_ok=True)
    make_bags(args)
    print(f"load before: {os.getloadavg()[0]:.2f} (1 min), {os.cpu_count()} CPUs", flush=True)
    runs = []
    for _ in range(args.rounds):
        for mode in ("serial", "ray"):
            runs.append(child(args, mode))
            print(json.dumps(runs[-1]), flush=True)
    text = summary(runs)
    print(text)
    (Path(args.out) / "ray_bench.json").write_text(json.dumps(runs, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
