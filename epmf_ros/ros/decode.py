"""Compressed images decoded as they arrive, on a bounded pool of threads, so that a frame reaches the worker
with its pixels ready and no decoding happens on the thread that prepares and infers.

The intake hands each CompressedImage to `DecodePool.submit`, which queues it and gives back a `Decoding`,
what the synchroniser holds in the message's place; the frame's assembly asks each for its `result()`.
`cv2.imdecode` releases the GIL, so the pool's threads decode side by side (size: `input.decode_threads`,
default the cores this process may use).

Memory stays bounded: the pool's queue holds weak references only, so an image the synchroniser pruned or
whose frame the worker dropped (drop-oldest) is never decoded when its turn comes (`unused`), and its pixels,
if already decoded, go with the last reference to it. Under a burst the queue keeps the newest `limit`
images; the older ones are left to their frame (`left_to_frame`). While frames wait for the worker (the
node is behind and drops the oldest), new images are not queued at once but when their frame is taken
(`deferred`, ahead_unless): most of them belong to frames that will be dropped unserved. A frame taken has
its images that no thread has begun put first in the queue, and the worker decodes one beside the pool.

Route: the CPU (OpenCV's libjpeg-turbo and libpng, the exact route and the default), or with
`input.gpu_decode` and a CUDA session, jpeg on the GPU through nvImageCodec (ros/gpu_decode.py).
"""

from __future__ import annotations

import threading
import time
import weakref
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from epmf_ros.base.errors import InputError
from epmf_ros.base.system import available_cores
from epmf_ros.ros.msgs.image import from_compressed_image, from_image
from epmf_ros.ros.parts import Part, join_thread

Decoder = Callable[[Any], np.ndarray]  # a CompressedImage -> H x W x 3 uint8 RGB; InputError when bad
TIMES_WINDOW = 500  # decodes the per-image time percentiles are taken over


class Decoding:
    """One compressed image on its way to pixels, decoded once: by a pool thread when its turn comes, or
    by the first `result()` when none has started it."""

    def __init__(self, msg: Any, decode: Decoder, pool: DecodePool | None = None) -> None:
        self.msg, self.decode, self.pool = msg, decode, pool
        self.header = msg.header  # the message's, kept when its bytes are let go
        self.lock = threading.Lock()
        self.done = threading.Event()
        self.started = False
        self.image: np.ndarray | None = None
        self.error: InputError | None = None
        self.seconds = 0.0  # spent decoding (where it ran)

    def _claim(self) -> bool:
        with self.lock:
            claimed, self.started = not self.started, True
            return claimed

    def request(self) -> None:
        """Its frame is taken: to the front of the pool's queue, unless a thread has begun it."""
        if not self.started and self.pool is not None:
            self.pool.push(self)

    def run(self) -> bool:
        """Decode now unless someone has already begun; True when this call decoded it."""
        if not self._claim():
            return False
        start = time.perf_counter()
        try:
            self.image = self.decode(self.msg)
        except InputError as error:
            self.error = error
        except Exception as error:  # a decoder's own failure is this image's, not the pool thread's end
            first = str(error).splitlines()[0] if str(error) else ""
            self.error = InputError(f"{type(error).__name__}: {first}")
        self.seconds = time.perf_counter() - start
        self.msg = None  # the compressed bytes are not needed any more
        self.done.set()
        return True

    def result(self) -> np.ndarray:
        """H x W x 3 uint8 RGB, waiting for a pool thread that has started it; its InputError if bad."""
        self.run()
        self.done.wait()
        if self.error is not None:
            raise self.error
        return self.image


def decoded(image: Any, compressed: bool) -> np.ndarray:
    """A matched image's pixels: a Decoding's result, else the message decoded here (the sequential route:
    bags, tools and a node without a pool)."""
    if isinstance(image, Decoding):
        return image.result()
    return from_compressed_image(image) if compressed else from_image(image)


def settle(matched: Any) -> float:
    """Seconds waited until every image of a MatchedSet that the pool decodes is decoded (or has failed:
    its error is raised where the frame is assembled, naming the camera)."""
    start = time.perf_counter()
    images = [m.image for m in matched.matches.values() if m is not None and isinstance(m.image, Decoding)]
    for image in images:
        image.request()  # deferred, or pushed out by a burst: the pool's threads take them first
    for image in images:
        image.run()  # one no thread has begun yet: this thread decodes it, beside the pool's
        image.done.wait()
    return time.perf_counter() - start


@dataclass
class DecodeCounts:
    """What the pool did with what it was given."""

    submitted: int = 0
    decoded: int = 0  # by a pool thread
    unused: int = 0  # pruned or its frame dropped before its turn: never decoded
    left_to_frame: int = 0  # pushed out of a full queue (a burst): decoded when its frame is taken, if ever
    deferred: int = 0  # came while frames waited for the worker: decoded when its frame is taken, if ever


def pool_threads(rig: Any) -> int:
    """input.decode_threads, or the cores this process may use when it is 0."""
    return rig.decode_threads or available_cores()


class DecodePool(Part):
    """`threads` threads decoding what `submit` queues, oldest first, at most `limit` waiting."""

    def __init__(self, threads: int, limit: int, decode: Decoder) -> None:
        if threads < 1 or limit < 1:
            raise ValueError(f"a decode pool needs a thread and a queue: threads {threads}, limit {limit}")
        self.decode, self.limit = decode, limit
        self.queue: deque[weakref.ref[Decoding]] = deque()
        self.wake = threading.Condition()
        self.running = True
        self.counts = DecodeCounts()
        self.seconds: deque[float] = deque(maxlen=TIMES_WINDOW)  # per image decoded by the pool
        self.threads = [threading.Thread(target=self._work, name=f"segmenter-decode-{i}", daemon=True)
                        for i in range(threads)]
        for thread in self.threads:
            thread.start()

    def submit(self, msg: Any, now: bool = True) -> Decoding:
        """Executor thread: one CompressedImage, queued (`now`) or left until its frame is taken; what to hand
        the synchroniser in its place."""
        decoding = Decoding(msg, self.decode, self)
        with self.wake:
            self.counts.submitted += 1
            if not now:
                self.counts.deferred += 1
                return decoding
            self.queue.append(weakref.ref(decoding))
            while len(self.queue) > self.limit:
                self.queue.popleft()
                self.counts.left_to_frame += 1
            self.wake.notify()
        return decoding

    def push(self, decoding: Decoding) -> None:
        """The worker's thread: an image of the frame it has taken, decoded before any other."""
        with self.wake:
            self.queue.appendleft(weakref.ref(decoding))
            self.wake.notify()

    def deactivate(self) -> None:
        """What waits is forgotten (its frames are dropped too)."""
        with self.wake:
            self.queue.clear()

    def cleanup(self) -> None:
        """The threads stopped and joined."""
        self.stop()

    def stop(self) -> None:
        """Idempotent: the threads are told once and joined."""
        with self.wake:
            self.running = False
            self.queue.clear()
            self.wake.notify_all()
        for thread in self.threads:
            join_thread(thread)

    def _work(self) -> None:
        while True:
            with self.wake:
                while self.running and not self.queue:
                    self.wake.wait()
                if not self.running:
                    return
                decoding = self.queue.popleft()()
                if decoding is None:
                    self.counts.unused += 1
                    continue
            if decoding.run():  # False: taken already (by the worker, or queued twice)
                with self.wake:
                    self.counts.decoded += 1
                    self.seconds.append(decoding.seconds)
            del decoding  # no reference of this thread keeps the pixels of a frame that is dropped


def ahead_unless(pool: DecodePool, behind: Callable[[], bool]) -> Callable[[Any], Decoding]:
    """The intake's hand-off to the pool: an image is decoded at once while no frame waits for the worker,
    and while frames wait (the node behind its sensors, dropping the oldest) only when its frame is taken,
    in parallel on the pool and the worker, so that a frame dropped unserved costs no decoding."""
    return lambda msg: pool.submit(msg, now=not behind())


def decode_route(rig: Any, providers: tuple[str, ...] | list[str]) -> tuple[Decoder, str, str]:
    """(decoder, route, warning) for compressed images: "cpu" unless input.gpu_decode asks for the GPU and
    it can be had (ros/gpu_decode.py: a CUDA session and nvImageCodec); a one-line warning when it was asked
    for and cannot be had, else ""."""
    if not rig.gpu_decode:
        return from_compressed_image, "cpu", ""
    from epmf_ros.ros.gpu_decode import gpu_decoder

    decoder, why = gpu_decoder(rig, providers)
    if decoder is None:
        return from_compressed_image, "cpu", f"input.gpu_decode: {why}; decoding on the CPU"
    return decoder, "gpu", ""


def make_pool(rig: Any, providers: tuple[str, ...] | list[str]) -> tuple[DecodePool | None, str, str]:
    """(pool, words for the start-up line, warning) for the rig: None where no camera is compressed. The
    queue holds two frames' images of the compressed cameras."""
    compressed = sum(camera.compressed for camera in rig.cameras)
    if not compressed:
        return None, "", ""
    decode, route, warning = decode_route(rig, providers)
    threads = pool_threads(rig)
    return DecodePool(threads, 2 * compressed, decode), f"decoding on {threads} threads ({route})", warning
