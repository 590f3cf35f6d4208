"""The node's stages (ros/stages.py with frame_worker.py and decode.py): frames served in stamp order,
preparation of frame k+1 overlapping inference of frame k, bounded depth under a burst, and on the shared
nuScenes frame's six JPEGs the same published bytes as the sequential path."""

from __future__ import annotations

import logging
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from epmf_ros.core.rig import load_rig
from epmf_ros.core.sync import Match, MatchedSet
from epmf_ros.ros.diagnostics import NodeCounts
from epmf_ros.ros.frame_worker import FrameWorker
from epmf_ros.ros.stages import InferStage, StageTimes, staged
from epmf_ros.ros.throttle import Throttle

from .conftest import CONFIG

THROTTLE = Throttle(logging.getLogger("test_stages"))


class Recorder:
    """Prepare and finish steps that take `prepare_s` and `infer_s`, recording when each ran and how many
    frames were between the worker's take and the end of their inference at once."""

    def __init__(self, prepare_s: float, infer_s: float) -> None:
        self.prepare_s, self.infer_s = prepare_s, infer_s
        self.lock = threading.Lock()
        self.spans: dict[str, list[tuple[float, float]]] = {"prepare": [], "infer": []}
        self.published: list[int] = []
        self.in_stages = self.deepest = 0

    def _span(self, name: str, seconds: float) -> None:
        start = time.perf_counter()
        time.sleep(seconds)
        with self.lock:
            self.spans[name].append((start, time.perf_counter()))

    def prepare(self, matched) -> SimpleNamespace:
        with self.lock:
            self.in_stages += 1
            self.deepest = max(self.deepest, self.in_stages)
        self._span("prepare", self.prepare_s)
        return SimpleNamespace(stamp_ns=matched.stamp_ns, times={"paint": self.prepare_s})

    def finish(self, job) -> None:
        self._span("infer", self.infer_s)
        job.times["infer"] = self.infer_s
        with self.lock:
            self.published.append(job.stamp_ns)
            self.in_stages -= 1


def pipeline_of(recorder: Recorder, max_pending: int) -> tuple[FrameWorker, InferStage, NodeCounts]:
    counts = NodeCounts()
    stage = InferStage(recorder.finish, counts, THROTTLE, lambda: True, StageTimes())
    worker = FrameWorker(staged(recorder.prepare, stage), SimpleNamespace(max_pending=max_pending), counts,
                         THROTTLE, lambda: True)
    return worker, stage, counts


def until(condition, timeout: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.01)
    return condition()


def matched(stamp: int) -> MatchedSet:
    return MatchedSet(stamp, None, {}, {})


def test_frames_come_out_in_order_and_preparing_overlaps_inferring():
    recorder = Recorder(prepare_s=0.05, infer_s=0.05)
    worker, stage, counts = pipeline_of(recorder, max_pending=10)
    try:
        for stamp in range(1, 9):
            worker.queue([matched(stamp)])
        assert until(lambda: len(recorder.published) == 8)
        assert recorder.published == list(range(1, 9))
        overlaps = sum(1 for p0, p1 in recorder.spans["prepare"] for i0, i1 in recorder.spans["infer"]
                       if p0 < i1 and i0 < p1)
        assert overlaps >= 5, recorder.spans  # frame k+1 prepared while frame k is inferred
        assert recorder.deepest <= 2  # one preparing (or handed over) and one inferring, never more
        assert counts.dropped_behind == 0
    finally:
        stage.stop(), worker.stop()


def test_a_burst_keeps_the_queues_bounded_drops_the_oldest_counted_and_serves_the_newest():
    recorder = Recorder(prepare_s=0.01, infer_s=0.1)
    worker, stage, counts = pipeline_of(recorder, max_pending=2)
    try:
        longest = 0
        for stamp in range(1, 41):
            worker.queue([matched(stamp)])
            longest = max(longest, len(worker.pending))
            time.sleep(0.005)
        assert until(lambda: not worker.pending and stage.slot is None and recorder.in_stages == 0)
        assert longest <= 2 and recorder.deepest <= 2
        assert recorder.published == sorted(recorder.published) and recorder.published[-1] == 40
        assert len(recorder.published) + counts.dropped_behind == 40  # every frame served or counted
        assert counts.dropped_behind > 20
    finally:
        stage.stop(), worker.stop()


def test_a_frame_that_fails_in_either_stage_is_counted_and_the_next_one_served():
    recorder = Recorder(0.0, 0.0)
    prepare, finish = recorder.prepare, recorder.finish

    def fail_prepare(m):
        if m.stamp_ns == 2:
            raise ValueError("bad cloud")
        return prepare(m)

    def fail_finish(job):
        if job.stamp_ns == 3:
            recorder.in_stages -= 1
            raise RuntimeError("engine failed")
        finish(job)

    counts = NodeCounts()
    stage = InferStage(fail_finish, counts, THROTTLE, lambda: True, StageTimes())
    worker = FrameWorker(staged(fail_prepare, stage), SimpleNamespace(max_pending=10), counts, THROTTLE,
                         lambda: True)
    try:
        worker.queue([matched(s) for s in (1, 2, 3, 4)])
        assert until(lambda: 4 in recorder.published)
        assert recorder.published == [1, 4] and counts.dropped_bad == 2
    finally:
        stage.stop(), worker.stop()


def test_deactivate_and_stop_let_a_waiting_worker_go():
    recorder = Recorder(prepare_s=0.0, infer_s=1.0)
    worker, stage, _ = pipeline_of(recorder, max_pending=4)
    worker.queue([matched(s) for s in (1, 2, 3)])
    assert until(lambda: stage.slot is not None)  # 1 inferring, 2 waiting in the slot
    stage.deactivate()
    worker.deactivate()
    assert stage.slot is None
    start = time.perf_counter()
    stage.stop()
    worker.stop()
    assert time.perf_counter() - start < 3.0 and not worker.thread.is_alive() and not stage.thread.is_alive()
    assert recorder.published == [1]


def test_frames_prepared_but_not_inferred_at_stop_are_counted_for_the_account():
    recorder = Recorder(prepare_s=0.0, infer_s=1.0)
    worker, stage, _ = pipeline_of(recorder, max_pending=4)
    worker.queue([matched(s) for s in (1, 2, 3)])
    # 1 inferring, 2 in the slot, 3 waiting: the worker takes it only once 2 is inferring
    assert until(lambda: stage.slot is not None and recorder.in_stages == 2)
    time.sleep(0.2)
    assert len(worker.pending) == 1
    stage.stop()
    worker.stop()
    assert recorder.published == [1]
    # pending at stop: 2 (prepared) and 3 (still waiting, or taken by the worker before it was told to stop)
    assert stage.let_go + len(worker.pending) == 2


# -- the real task on the shared nuScenes frame ------------------------------------------------------------


class Captured:
    """A publisher factory that keeps what is published (as the node's would send it)."""

    def __init__(self) -> None:
        self.sent: list = []

    def make(self, msg_type, topic, depth):
        return SimpleNamespace(topic_name=topic, publish=self.sent.append, get_subscription_count=lambda: 1)


@pytest.fixture(scope="module")
def nuscenes(tmp_path_factory):
    from .conftest import REALDATA

    folder = REALDATA / "nuscenes_n015_1532402927"
    if not folder.is_dir():
        pytest.skip(f"real frames not found at {REALDATA}")
    from epmf_ros.core.bench_model import contract_model
    from epmf_ros.core.engine import Engine
    from epmf_ros.core.fusion import FusionPipeline
    from epmf_ros.core.profiles import PROFILES, profile_info

    rig = load_rig(CONFIG / "nuscenes.yaml")
    info = profile_info(PROFILES["nuscenes-epmf"])
    model = contract_model(tmp_path_factory.mktemp("model") / "argmax.onnx", info)
    engine = Engine(model, providers=["CPUExecutionProvider"], threads=1)
    return rig, engine, FusionPipeline(rig, engine), folder


def frame_messages(rig, folder, stamp: int) -> tuple:
    from sensor_msgs.msg import CompressedImage

    from epmf_ros.ros.msgs.camera_info import make_camera_info
    from epmf_ros.ros.msgs.pointcloud import build_cloud, make_header, make_pointcloud2

    points = np.fromfile(folder / "LIDAR_TOP.bin", dtype=np.float32).reshape(-1, 5)
    columns = {"x": points[:, 0], "y": points[:, 1], "z": points[:, 2], "intensity": points[:, 3]}
    cloud = make_pointcloud2(build_cloud(columns), make_header(stamp, rig.lidar_frame))
    images = {c.name: CompressedImage(header=make_header(stamp, c.name), format="jpeg",
                                      data=(folder / f"{c.name}.jpg").read_bytes()) for c in rig.cameras}
    infos = {c.name: make_camera_info(c.intrinsics, make_header(stamp, c.name)) for c in rig.cameras}
    return cloud, images, infos


def task_for(rig, engine, pipeline, captured: Captured):
    from epmf_ros.ros.diagnostics import NodeStats
    from epmf_ros.ros.frame_checks import FrameChecks
    from epmf_ros.ros.frame_task import FrameTask
    from epmf_ros.ros.outputs import Palette
    from epmf_ros.ros.publishers import Publishers

    stats = NodeStats()
    publishers = Publishers(rig, Palette(engine.info.palette), captured.make, lambda publisher: None, None,
                            THROTTLE.warn)
    checks = FrameChecks(rig, engine.info, stats.counts, THROTTLE, logging.getLogger("test_stages"))
    return FrameTask(rig, pipeline, checks, stats, publishers, THROTTLE, lambda: True, lambda: 0), stats


def test_the_pool_and_the_stages_publish_what_the_sequential_path_does_on_the_shared_frame(nuscenes):
    from epmf_ros.ros.decode import DecodePool
    from epmf_ros.ros.msgs.image import from_compressed_image

    rig, engine, pipeline, folder = nuscenes
    sequential, pipelined = Captured(), Captured()
    stamps = [1_000_000_000 * k for k in (1, 2, 3)]
    task, _ = task_for(rig, engine, pipeline, sequential)
    for stamp in stamps[:2]:
        cloud, images, infos = frame_messages(rig, folder, stamp)
        task(MatchedSet(stamp, (cloud, 0), {n: Match(stamp, m, infos[n]) for n, m in images.items()}, infos))

    staged_task, stats = task_for(rig, engine, pipeline, pipelined)
    pool = DecodePool(2, 12, from_compressed_image)
    times = StageTimes(pool.seconds)
    stage = InferStage(staged_task.finish, stats.counts, THROTTLE, lambda: True, times)
    worker = FrameWorker(staged(staged_task.prepare, stage), rig, stats.counts, THROTTLE, lambda: True)
    worker.max_pending = 3
    try:
        for stamp in stamps:
            cloud, images, infos = frame_messages(rig, folder, stamp)
            matches = {n: Match(stamp, pool.submit(m), infos[n]) for n, m in images.items()}
            if stamp == stamps[2]:
                matches["CAM_BACK"] = None  # a degraded frame comes out in its place too
            worker.queue([MatchedSet(stamp, (cloud, 0), matches, infos)])
        assert until(lambda: len(pipelined.sent) == 3, timeout=120), stats.counts
    finally:
        stage.stop(), worker.stop(), pool.stop()
    assert [m.header.stamp.sec for m in pipelined.sent] == [1, 2, 3]
    for ours, theirs in zip(pipelined.sent[:2], sequential.sent, strict=True):
        assert bytes(ours.data) == bytes(theirs.data)  # labels, confidences and colours, point for point
    assert stats.counts.published == 3 and stats.counts.degraded == 1
    values = times.values()
    assert {f"stage/{name}/p50" for name in ("decode", "take", "paint", "infer", "publish")} <= set(values)
