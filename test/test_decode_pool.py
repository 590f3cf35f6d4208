"""The decode pool (ros/decode.py): the same pixels as the sequential decode, threads side by side, nothing
kept or decoded for an image nobody holds any more, a bounded queue under a burst, and the route chosen for
input.gpu_decode with its one-line fallback (ros/gpu_decode.py)."""

from __future__ import annotations

import gc
import threading
import time
from dataclasses import replace
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from epmf_ros.base.errors import InputError
from epmf_ros.base.system import available_cores
from epmf_ros.core.rig import load_rig
from epmf_ros.core.rig_params import CPU_PROVIDER, CUDA_PROVIDER
from epmf_ros.ros import gpu_decode
from epmf_ros.ros.decode import (
    DecodePool,
    Decoding,
    ahead_unless,
    decode_route,
    decoded,
    make_pool,
    pool_threads,
    settle,
)
from epmf_ros.ros.msgs.image import from_compressed_image

from .conftest import CONFIG


def jpeg_msg(seed: int = 0, size: tuple[int, int] = (48, 64)) -> SimpleNamespace:
    rgb = np.random.default_rng(seed).integers(0, 256, (*size, 3), dtype=np.uint8)
    ok, data = cv2.imencode(".jpg", rgb[:, :, ::-1])
    assert ok
    return SimpleNamespace(header=SimpleNamespace(frame_id=f"cam{seed}"), format="jpeg", data=data.tobytes())


class Gate:
    """A decoder that waits for `open` before decoding, counting what it decoded and how many ran at once."""

    def __init__(self) -> None:
        self.open = threading.Event()
        self.lock = threading.Lock()
        self.running = self.most = 0
        self.decoded: list[str] = []

    def __call__(self, msg) -> np.ndarray:
        with self.lock:
            self.running += 1
            self.most = max(self.most, self.running)
        self.open.wait(10)
        time.sleep(0.02)  # long enough for two threads to overlap
        with self.lock:
            self.running -= 1
            self.decoded.append(msg.header.frame_id)
        return from_compressed_image(msg)


def test_the_pool_gives_the_sequential_decode_byte_for_byte():
    pool = DecodePool(2, 8, from_compressed_image)
    try:
        messages = [jpeg_msg(seed) for seed in range(4)]
        handles = [pool.submit(msg) for msg in messages]
        for msg, handle in zip(messages, handles, strict=True):
            assert np.array_equal(handle.result(), from_compressed_image(msg))
            assert handle.header is msg.header
        assert np.array_equal(decoded(messages[0], compressed=True), from_compressed_image(messages[0]))
    finally:
        pool.stop()


def test_a_bad_image_raises_its_input_error_where_the_frame_asks_and_the_pool_goes_on():
    pool = DecodePool(1, 4, from_compressed_image)
    try:
        bad = pool.submit(SimpleNamespace(header=None, format="jpeg", data=b"\xff\xd8not a jpeg at all"))
        with pytest.raises(InputError, match="could not be decoded"):
            bad.result()
        bomb = jpeg_msg(1)
        data = bytearray(bomb.data)  # claim 60000 x 60000 pixels in its start-of-frame header
        at = next(i for i in range(len(data) - 1) if data[i] == 0xFF and data[i + 1] == 0xC0)
        data[at + 5:at + 9] = (60000).to_bytes(2, "big") * 2
        with pytest.raises(InputError, match="claims 60000 x 60000 pixels"):
            pool.submit(replace_data(bomb, bytes(data))).result()
        assert pool.submit(jpeg_msg(2)).result().shape == (48, 64, 3)
    finally:
        pool.stop()


def replace_data(msg: SimpleNamespace, data: bytes) -> SimpleNamespace:
    return SimpleNamespace(header=msg.header, format=msg.format, data=data)


def test_threads_decode_side_by_side():
    gate = Gate()
    pool = DecodePool(2, 8, gate)
    try:
        handles = [pool.submit(jpeg_msg(seed)) for seed in range(4)]
        time.sleep(0.1)
        gate.open.set()
        for handle in handles:
            handle.result()
        assert gate.most == 2
    finally:
        pool.stop()


def test_an_image_nobody_holds_is_never_decoded_and_its_pixels_not_kept():
    gate = Gate()
    pool = DecodePool(1, 8, gate)
    try:
        first = pool.submit(jpeg_msg(0))  # the one thread waits in it
        dropped = pool.submit(jpeg_msg(1))  # the synchroniser pruned it, or the worker dropped its frame
        kept = pool.submit(jpeg_msg(2))
        watch = __import__("weakref").ref(dropped)
        del dropped
        gc.collect()
        assert watch() is None  # nothing but the caller held it: the queue holds weak references only
        gate.open.set()
        first.result(), kept.result()
        assert gate.decoded == ["cam0", "cam2"]
        deadline = time.monotonic() + 5
        while pool.counts.unused < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert (pool.counts.decoded, pool.counts.unused) == (2, 1)
    finally:
        pool.stop()


def test_a_burst_keeps_the_queue_bounded_and_what_it_pushed_out_is_decoded_on_first_use():
    gate = Gate()
    pool = DecodePool(1, 4, gate)
    try:
        handles = [pool.submit(jpeg_msg(seed)) for seed in range(20)]
        assert len(pool.queue) <= 4
        assert pool.counts.left_to_frame >= 15
        gate.open.set()
        oldest = handles[1]  # pushed out of the queue: no pool thread will start it
        assert oldest.result().shape == (48, 64, 3)  # decoded by its caller
        matched = SimpleNamespace(matches={"a": SimpleNamespace(image=handles[2]), "b": None})
        assert settle(matched) >= 0.0 and handles[2].done.is_set()
    finally:
        pool.stop()


def test_stop_lets_go_of_the_threads_and_a_handle_still_answers():
    pool = DecodePool(2, 4, from_compressed_image)
    pool.stop()
    pool.stop()  # idempotent
    assert not any(thread.is_alive() for thread in pool.threads)
    handle = Decoding(jpeg_msg(3), from_compressed_image)
    assert handle.result().shape == (48, 64, 3)


def test_pool_size_defaults_to_the_cores_and_a_rig_without_compressed_cameras_has_no_pool():
    rig = load_rig(CONFIG / "nuscenes.yaml")
    assert rig.decode_threads == 0 and not rig.gpu_decode
    assert pool_threads(rig) == available_cores()
    assert pool_threads(replace(rig, decode_threads=3)) == 3
    pool, words, warning = make_pool(rig, [CPU_PROVIDER])
    try:
        assert pool is not None and pool.limit == 12 and len(pool.threads) == available_cores()
        assert words == f"decoding on {available_cores()} threads (cpu)" and warning == ""
    finally:
        pool.stop()
    raw = replace(rig, cameras=tuple(replace(camera, compressed=False) for camera in rig.cameras))
    assert make_pool(raw, [CPU_PROVIDER])[0] is None
    with pytest.raises(ValueError, match="threads 0"):
        DecodePool(0, 4, from_compressed_image)


# -- input.gpu_decode: which route, and the fallback --------------------------------------------------------


@pytest.fixture
def rig():
    return replace(load_rig(CONFIG / "nuscenes.yaml"), gpu_decode=True)


def test_the_cpu_route_is_the_default_and_says_nothing(rig):
    decode, route, warning = decode_route(replace(rig, gpu_decode=False), [CUDA_PROVIDER, CPU_PROVIDER])
    assert (decode, route, warning) == (from_compressed_image, "cpu", "")


def test_gpu_decode_without_a_cuda_session_falls_back_with_one_line(rig):
    decode, route, warning = decode_route(rig, [CPU_PROVIDER])
    assert (decode, route) == (from_compressed_image, "cpu")
    assert warning == ("input.gpu_decode: the model runs on CPUExecutionProvider, not CUDA; "
                       "decoding on the CPU")


def test_gpu_decode_without_nvimagecodec_falls_back_with_one_line(rig, monkeypatch):
    def missing():
        raise ImportError("No module named 'nvidia.nvimgcodec'")

    monkeypatch.setattr(gpu_decode, "import_codec", missing)
    decode, route, warning = decode_route(rig, [CUDA_PROVIDER, CPU_PROVIDER])
    assert (decode, route) == (from_compressed_image, "cpu")
    assert "nvImageCodec is not installed" in warning and "\n" not in warning
    assert warning.endswith("decoding on the CPU")


def test_gpu_decode_where_the_device_does_not_open_falls_back(rig, monkeypatch):
    class NoDevice:
        def Decoder(self, device_id):  # noqa: N802 (nvImageCodec's name)
            raise RuntimeError(f"nvImageCodec: no CUDA device {device_id}\nmore lines")

    monkeypatch.setattr(gpu_decode, "import_codec", NoDevice)
    _, route, warning = decode_route(rig, [CUDA_PROVIDER])
    assert route == "cpu" and "could not open GPU 0 (nvImageCodec: no CUDA device 0)" in warning


def test_with_a_codec_the_gpu_route_takes_jpeg_and_leaves_png_and_bombs_to_the_cpu_checks(rig, monkeypatch):
    """The selection and routing logic, with a host-side stand-in for nvImageCodec's Decoder (this machine
    has no GPU): jpeg bytes go to it, already checked; png goes to the CPU decoder."""
    seen = []

    class HostImage:
        def __init__(self, pixels):
            self.pixels = pixels

        def cpu(self):
            return self.pixels

    class StandIn:
        def Decoder(self, device_id):  # noqa: N802
            return SimpleNamespace(decode=lambda data: seen.append(len(data)) or HostImage(
                cv2.imdecode(data, cv2.IMREAD_COLOR)[:, :, ::-1]))

    monkeypatch.setattr(gpu_decode, "import_codec", StandIn)
    decode, route, warning = decode_route(rig, ["TensorrtExecutionProvider", CUDA_PROVIDER])
    assert (route, warning) == ("gpu", "")
    msg = jpeg_msg(4)
    assert np.array_equal(decode(msg), from_compressed_image(msg)) and seen == [len(msg.data)]
    ok, png = cv2.imencode(".png", np.zeros((8, 8, 3), np.uint8))
    assert decode(SimpleNamespace(header=None, format="png", data=png.tobytes())).shape == (8, 8, 3)
    assert len(seen) == 1
    with pytest.raises(InputError, match="no jpeg or png header"):
        decode(SimpleNamespace(header=None, format="jpeg", data=b"GIF89a"))


def test_which_pil_runs_is_named_pillow_simd_where_make_simd_installed_it(monkeypatch):
    from importlib import metadata

    import PIL

    from epmf_ros.base.image_files import pil_build

    real = metadata.distribution

    def simd_installed(name):
        if name == "pillow-simd":
            return real("pillow")  # any distribution: installed is all pil_build asks
        return real(name)

    plain = pil_build()
    assert plain in (f"Pillow {PIL.__version__}", f"Pillow-SIMD {PIL.__version__}")
    monkeypatch.setattr(metadata, "distribution", simd_installed)
    assert pil_build() == f"Pillow-SIMD {PIL.__version__}"


def test_while_frames_wait_images_are_decoded_only_when_their_frame_is_taken():
    gate = Gate()
    gate.open.set()
    pool = DecodePool(1, 8, gate)
    behind = [True]
    ahead = ahead_unless(pool, lambda: behind[0])
    try:
        served = [ahead(jpeg_msg(seed)) for seed in (0, 1, 2)]
        unserved = ahead(jpeg_msg(3))  # its frame is dropped: nobody ever asks for it
        time.sleep(0.2)
        assert gate.decoded == [] and pool.counts.deferred == 4
        del unserved
        matched = SimpleNamespace(matches={f"c{i}": SimpleNamespace(image=h) for i, h in enumerate(served)})
        settle(matched)  # the frame taken: its images first in the queue, the caller decoding one beside
        assert sorted(gate.decoded) == ["cam0", "cam1", "cam2"]
        assert all(h.done.is_set() for h in served)
        behind[0] = False
        caught_up = ahead(jpeg_msg(5))
        assert until_done(caught_up) and gate.decoded[-1] == "cam5"  # the node keeps up: decoded at once
    finally:
        pool.stop()


def until_done(decoding, timeout: float = 5.0) -> bool:
    return decoding.done.wait(timeout)


def test_the_rgb_decode_gives_the_bgr_decodes_bytes_reversed(realdata, monkeypatch):
    """OpenCV's IMREAD_COLOR_RGB against IMREAD_COLOR reversed (what an OpenCV before 4.10 does), on the
    shared frame's six jpegs and on png (colour, grey, 16-bit)."""
    blobs = [path.read_bytes() for path in sorted((realdata / "nuscenes_n015_1532402927").glob("*.jpg"))]
    rng = np.random.default_rng(0)
    for image in (rng.integers(0, 256, (30, 40, 3), dtype=np.uint8),
                  rng.integers(0, 256, (30, 40), dtype=np.uint8),
                  rng.integers(0, 65536, (30, 40, 3), dtype=np.uint16)):
        blobs.append(cv2.imencode(".png", image)[1].tobytes())
    msgs = [SimpleNamespace(header=None, format="jpeg", data=blob) for blob in blobs]
    direct = [from_compressed_image(msg) for msg in msgs]
    monkeypatch.delattr(cv2, "IMREAD_COLOR_RGB", raising=False)
    for msg, rgb in zip(msgs, direct, strict=True):
        reversed_bgr = from_compressed_image(msg)
        assert rgb.flags.c_contiguous and rgb.dtype == np.uint8 and np.array_equal(rgb, reversed_bgr)
