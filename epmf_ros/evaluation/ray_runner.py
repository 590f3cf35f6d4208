"""Jobs on a Ray cluster: the same jobs as epmf_ros.base.workers, with the same per-job results, each served
by a worker (a Ray actor) that builds its state once (rig, engines: `factory()`) and keeps it across jobs.

A local cluster (`--ray` alone) starts on this machine and is shut down at the end; `--ray auto` or
`--ray HOST:PORT` / `ray://HOST:PORT` joins a running one (`ray start --head`). Progress travels through a
small board actor: each worker sets its job's running frame count, the driver polls the sum. A worker
killed during a job is restarted and the job retried on it (max_restarts, max_task_retries): the job starts
again from its first frame, so nothing is lost or counted twice; the board counts the retries. Ray is
imported only here, and only when `--ray` is given.
"""

from __future__ import annotations

import os
import resource
import shutil
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from epmf_ros.base.errors import InputError
from epmf_ros.base.system import available_cores

INSTALL = "pip install -r requirements/cluster.txt"
LOCAL = "local"  # --ray without an address: a cluster of this machine alone, started and shut down here
DEFAULT_CHUNK_FRAMES = 200  # a dataset task's frames at most (a sequence or scene is cut into such chunks)
POLL_S = 0.25  # how often the driver reads the progress board
TICK_S = 0.2  # a worker tells the board at most this often (and at a job's end)


@dataclass(frozen=True)
class RayOptions:
    """Where and how the jobs run (the `--ray*` flags)."""

    address: str = LOCAL
    workers: int | None = None  # None: as many as the cluster's CPUs (and GPUs) fit
    cpus_per_worker: float = 1.0
    gpus_per_worker: float = 0.0
    chunk_frames: int | None = None  # None: whole bags, datasets in chunks of DEFAULT_CHUNK_FRAMES
    retries: int = 3  # restarts of a killed worker, and retries of the job it was running
    object_store_mb: int = 128  # a local cluster's object store (results are small: confusion matrices)

    @property
    def threads(self) -> int:
        """ONNX Runtime intra-op threads of a worker: the whole CPUs it is given, at least one."""
        return max(1, int(self.cpus_per_worker))


@dataclass
class RayStats:
    """What the cluster did, for the closing lines and REPORT/ray.json (the report itself stays the serial
    run's)."""

    workers: int = 0
    jobs: int = 0
    retried: int = 0  # jobs started again after their worker died
    start_s: float = 0.0  # ray.init: a local cluster's start-up, or joining one
    load_s: list[float] = field(default_factory=list)  # each worker's rig and model loading
    worker_peak_mb: list[float] = field(default_factory=list)  # each worker's peak resident memory
    driver_peak_mb: float = 0.0

    def line(self) -> str:
        load = max(self.load_s, default=0.0)
        return (f"ray: {self.jobs} task(s) on {self.workers} worker(s), {self.retried} retried; "
                f"cluster start {self.start_s:.1f} s, model loading {load:.1f} s (slowest worker)")


def add_arguments(parser) -> None:
    """The `--ray*` flags of `epmf eval` and `epmf segment`."""
    group = parser.add_argument_group(f"Ray cluster (needs `{INSTALL}`)")
    group.add_argument("--ray", nargs="?", const=LOCAL, metavar="ADDRESS",
                       help="run the tasks on Ray: alone, a local cluster on this machine (shut down at the "
                            "end); `auto`, HOST:PORT or ray://HOST:PORT: join a running cluster "
                            "(`ray start --head`)")
    group.add_argument("--ray-workers", type=int, metavar="N",
                       help="Ray workers (actors); default: as many as the cluster's CPUs and GPUs fit")
    group.add_argument("--ray-cpus-per-worker", type=float, default=1.0, metavar="C",
                       help="CPUs a worker reserves; its ONNX Runtime threads are the whole CPUs of it")
    group.add_argument("--ray-gpus-per-worker", type=float, default=0.0, metavar="G",
                       help="GPUs a worker reserves; fractions share a GPU (0.25: four workers on one)")
    group.add_argument("--ray-chunk-frames", type=int, metavar="N",
                       help="cut bags and dataset sequences or scenes into tasks of N frames (default: whole "
                            f"bags; datasets in tasks of {DEFAULT_CHUNK_FRAMES}); a bag's chunk re-reads the "
                            "bag from its start, since the synchroniser must see what came before")


def options_from(args) -> RayOptions | None:
    """The flags as RayOptions (None without --ray); a bad value, or Ray not installed, is an InputError."""
    given = [flag for flag in ("ray_workers", "ray_chunk_frames") if getattr(args, flag) is not None]
    if args.ray is None:
        if given or args.ray_cpus_per_worker != 1.0 or args.ray_gpus_per_worker != 0.0:
            raise InputError("the --ray-* options go with --ray")
        return None
    if args.ray_workers is not None and args.ray_workers < 1:
        raise InputError(f"--ray-workers must be at least 1, got {args.ray_workers}")
    if args.ray_cpus_per_worker <= 0 or args.ray_gpus_per_worker < 0:
        raise InputError("--ray-cpus-per-worker must be above 0 and --ray-gpus-per-worker at least 0")
    if args.ray_chunk_frames is not None and args.ray_chunk_frames < 1:
        raise InputError(f"--ray-chunk-frames must be at least 1, got {args.ray_chunk_frames}")
    import_ray()
    return RayOptions(args.ray, args.ray_workers, args.ray_cpus_per_worker, args.ray_gpus_per_worker,
                      args.ray_chunk_frames)


def import_ray() -> Any:
    """The ray module, or an InputError naming the install."""
    try:
        import ray
    except ImportError:
        raise InputError(f"--ray needs Ray, which is not installed here: {INSTALL}") from None
    return ray


def peak_mb() -> float:
    """This process's peak resident memory (MB): VmHWM, which starts anew at exec (ru_maxrss keeps the
    high-water mark of the process that forked it)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


class ProgressBoard:
    """Frames done per job (set by the job's worker, reset when the job starts again) and starts per job."""

    def __init__(self):
        self.done: dict[int, int] = {}
        self.starts: Counter = Counter()

    def started(self, job: int) -> None:
        self.starts[job] += 1
        self.done[job] = 0

    def set(self, job: int, frames: int) -> None:
        self.done[job] = frames

    def read(self) -> tuple[int, int]:
        """(frames done over all jobs, jobs started more than once)."""
        return sum(self.done.values()), sum(n > 1 for n in self.starts.values())


class TaskWorker:
    """One Ray actor: `factory()` once (rig, engines), then `run_job(*job, progress)` per job."""

    def __init__(self, factory: Callable[[], Callable[..., Any]], board: str, cwd: str):
        import ray

        if os.path.isdir(cwd):  # relative paths of the command line mean what they mean to the driver
            os.chdir(cwd)
        start = time.perf_counter()
        self.run_job = factory()
        self.load_s = time.perf_counter() - start
        self.board = ray.get_actor(board)  # by name: a handle among the arguments keeps them in the store

    def facts(self) -> tuple[int, float, float]:
        """(pid, loading seconds, peak resident MB): for the tests' fault injection and the closing note."""
        return os.getpid(), self.load_s, peak_mb()

    def run(self, index: int, job: tuple) -> Any:
        import ray

        ray.get(self.board.started.remote(index))  # counted before any frame: a retry is always seen as one
        done, told = 0, time.perf_counter()

        def progress(n: int) -> None:
            nonlocal done, told
            done += n
            if time.perf_counter() - told >= TICK_S:
                self.board.set.remote(index, done)
                told = time.perf_counter()

        try:
            result = self.run_job(*job, progress)
        except InputError as error:  # name the task and the frame, as one line for the driver
            where = f"{describe(job[0])}, frame {getattr(job[0], 'start', 0) + done}"
            text, path = str(error), getattr(job[0], "path", None)
            text = text[len(path) + 2:] if path and text.startswith(f"{path}: ") else text  # named once
            raise InputError(f"{where}: {text}") from None
        self.board.set.remote(index, done)
        return result


def describe(task: Any) -> str:
    """A task as the user knows it: its bag or dataset (and first frame when it is a chunk)."""
    path = getattr(task, "path", str(task))
    start, stop = getattr(task, "start", 0), getattr(task, "stop", None)
    return path if start == 0 and stop is None else f"{path} (frames {start}:{'' if stop is None else stop})"


@dataclass
class Cluster:
    """A connection to Ray; `close` shuts a local cluster down and removes its temporary folder."""

    ray: Any
    temp_dir: Path | None
    start_s: float

    def close(self) -> None:
        self.ray.shutdown()
        if self.temp_dir is not None:
            shutil.rmtree(self.temp_dir, ignore_errors=True)


def workers_env(local: bool) -> dict | None:
    """The runtime_env that lets Ray's workers import this package as the driver does, or None where they
    already can: Ray puts the driver's working directory on its workers' path, and a local cluster's
    workers inherit this process's PYTHONPATH. (A runtime_env costs each job's workers about 1 s to start.)"""
    import epmf_ros

    root = str(Path(epmf_ros.__file__).resolve().parents[1])
    inherited = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    if root == str(Path.cwd().resolve()) or (local and root in map(_resolved, inherited)):
        return None
    return {"env_vars": {"PYTHONPATH": os.pathsep.join([root, *(p for p in inherited if _resolved(p) != root)])}}


def _resolved(path: str) -> str:
    return str(Path(path).resolve())


def connect(options: RayOptions) -> Cluster:
    """ray.init: a local cluster (small object store, no dashboard, its files in /tmp/ray-<uid>-*), or the
    cluster at options.address. The workers import this package as the driver does (`workers_env`)."""
    import logging

    ray = import_ray()
    common = {"logging_level": logging.ERROR, "log_to_driver": True}
    env = workers_env(local=options.address == LOCAL)
    if env is not None:
        common["runtime_env"] = env
    start = time.perf_counter()
    temp_dir = None
    if options.address == LOCAL:
        temp_dir = Path(tempfile.mkdtemp(prefix=f"ray-{os.getuid()}-", dir="/tmp"))
        try:
            ray.init(num_cpus=available_cores(), include_dashboard=False, _temp_dir=str(temp_dir),
                     object_store_memory=options.object_store_mb << 20, **common)
        except Exception as error:  # a cluster that did not start leaves nothing behind
            shutil.rmtree(temp_dir, ignore_errors=True)
            why = str(error).splitlines()[0]
            raise InputError(f"--ray: a local Ray cluster did not start ({why})") from None
    else:
        try:
            ray.init(address=options.address, **common)
        except (ConnectionError, RuntimeError, ValueError) as error:
            why = str(error).splitlines()[0]
            raise InputError(f"--ray {options.address}: no Ray cluster there ({why})") from None
    return Cluster(ray, temp_dir, time.perf_counter() - start)


def fitting_workers(ray: Any, options: RayOptions, jobs: int) -> int:
    """--ray-workers, else as many as the cluster's CPUs and GPUs fit; never more than the jobs."""
    if options.workers is not None:
        return max(1, min(options.workers, jobs))
    resources = ray.cluster_resources()
    fit = int(resources.get("CPU", 1) // options.cpus_per_worker)
    if options.gpus_per_worker > 0:
        fit = min(fit, int(resources.get("GPU", 0) // options.gpus_per_worker))
        if fit < 1:
            raise InputError(f"--ray-gpus-per-worker {options.gpus_per_worker:g}: the cluster has "
                             f"{resources.get('GPU', 0):g} GPU(s)")
    return max(1, min(fit, jobs))


def run_on_ray(factory: Callable[[], Callable[..., Any]], jobs: Sequence[tuple], options: RayOptions,
               progress: Callable[[int], None] | None, stats: RayStats | None = None) -> list:
    """`factory()(*job, progress)` for each job on Ray workers; the results in job order.

    Args:
        factory: builds a worker's state once and returns the callable that runs one job (pickled by
            name or by value: a functools.partial of a module-level class or function).
        jobs: each job's arguments; job[0] says what it reads (a Task: its path names it in errors).
        options: the cluster and each worker's resources.
        progress: called in this process with the frames done since the last call, across the cluster.
        stats: filled with what the cluster did (workers, retries, start-up, loading, peak memory).
    """
    stats = stats if stats is not None else RayStats()
    cluster = connect(options)
    stats.start_s = cluster.start_s
    try:
        return _drive(cluster.ray, factory, list(jobs), options, progress, stats)
    finally:
        cluster.close()
        stats.driver_peak_mb = peak_mb()


def _drive(ray: Any, factory, jobs: list, options: RayOptions, progress, stats: RayStats) -> list:
    """Start the workers, keep one job in flight per worker (so the driver never holds more), gather."""
    name = f"epmf-progress-{os.getpid()}-{time.monotonic_ns()}"
    board = ray.remote(num_cpus=0)(ProgressBoard).options(name=name).remote()
    actor = ray.remote(TaskWorker).options(num_cpus=options.cpus_per_worker, num_gpus=options.gpus_per_worker,
                                           max_restarts=options.retries, max_task_retries=options.retries)
    count = fitting_workers(ray, options, len(jobs))
    workers = [actor.remote(factory, name, os.getcwd()) for _ in range(count)]
    stats.workers, stats.jobs = len(workers), len(jobs)
    results: list = [None] * len(jobs)
    waiting = list(range(len(jobs)))[::-1]
    running: dict[Any, tuple[int, Any]] = {}
    idle = list(workers)
    shown = 0
    try:
        while waiting or running:
            while idle and waiting:
                index, worker = waiting.pop(), idle.pop()
                running[worker.run.remote(index, jobs[index])] = (index, worker)
            done, _ = ray.wait(list(running), num_returns=1, timeout=POLL_S)
            for ref in done:
                index, worker = running.pop(ref)
                results[index] = _result(ray, ref, options.retries)
                idle.append(worker)
            frames, stats.retried = ray.get(board.read.remote())
            if progress is not None and frames > shown:  # a retried job counts again from 0: hold the bar
                progress(frames - shown)
                shown = frames
        facts = ray.get([worker.facts.remote() for worker in workers])
        stats.load_s = [load for _, load, _ in facts]
        stats.worker_peak_mb = [peak for _, _, peak in facts]
    except BaseException:  # Ctrl-C or a failed job: stop the workers' jobs before the cluster goes
        for worker in workers:
            ray.kill(worker, no_restart=True)
        raise
    return results


def _result(ray: Any, ref: Any, retries: int) -> Any:
    """A job's result; a worker's InputError as the driver's own one-line error."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as error:
        if isinstance(error.cause, InputError):
            raise InputError(str(error.cause)) from None
        raise
    except ray.exceptions.RayActorError as error:
        raise InputError(f"a Ray worker died more than {retries} times: "
                         f"{str(error).splitlines()[0]}") from None
