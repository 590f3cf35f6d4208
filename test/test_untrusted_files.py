"""Files from elsewhere run no code and cannot exhaust memory (issue 38): a checkpoint whose pickle would call
os.system is refused by a weights-only load, and an image file claiming 20,000 x 20,000 pixels is refused
from its header, before anything is decoded."""

from __future__ import annotations

import dataclasses
import os
import struct
import subprocess
import sys
import textwrap
import zlib
from pathlib import Path

import numpy as np
import pytest

from .conftest import REPO

RIG = str(REPO / "config" / "synthetic.yaml")
MODEL = str(REPO / "models" / "epmf_synthetic.onnx")
BOMB_SIDE = 20_000
PEAK_LIMIT_MB = 300
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


class _RunsCode:
    """What an attacker pickles: unpickling it calls os.system."""

    def __init__(self, command: str):
        self.command = command

    def __reduce__(self):
        return (os.system, (self.command,))


def crafted_checkpoint(path: Path, marker: Path) -> Path:
    """A training checkpoint whose 'model' entry runs `touch marker` when a full unpickler reads it."""
    torch = pytest.importorskip("torch")
    torch.save({"model": _RunsCode(f"touch {marker}"), "kind": "epmf", "epoch": 1}, path)
    return path


def _chunk(kind: bytes, data: bytes) -> bytes:
    crc = zlib.crc32(kind + data) & 0xFFFFFFFF
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)


def png_claiming(path: Path, width: int, height: int) -> Path:
    """A PNG whose IHDR says width x height RGB but whose image data is a few hundred bytes."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    rows = zlib.compress(b"\x00" + b"\x80" * 3 * 64)  # one row's start: the rest is missing
    path.write_bytes(PNG_SIGNATURE + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", rows) + _chunk(b"IEND", b""))
    return path


def png_bomb(path: Path, side: int) -> Path:
    """A valid side x side 8-bit grey PNG of zeros: a few hundred KB that decode to side^2 bytes (and three
    times that as the RGB OpenCV makes of it)."""
    packer = zlib.compressobj(9)
    block = b"\x00" * ((side + 1) * 500)  # 500 rows, each a filter byte and its zero pixels
    stream = b"".join(packer.compress(block) for _ in range(side // 500)) + packer.flush()
    ihdr = struct.pack(">IIBBBBB", side, side, 8, 0, 0, 0, 0)
    path.write_bytes(PNG_SIGNATURE + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", stream) + _chunk(b"IEND", b""))
    return path


def jpeg_claiming(path: Path, width: int, height: int) -> Path:
    """A baseline JPEG whose SOF0 says width x height (three components) and which ends right after it."""
    sof = struct.pack(">BHHB", 8, height, width, 3) + b"".join(bytes([i, 0x11, 0]) for i in (1, 2, 3))
    path.write_bytes(b"\xff\xd8" + b"\xff\xc0" + struct.pack(">H", len(sof) + 2) + sof + b"\xff\xd9")
    return path


def _one_line(stderr: str) -> str:
    lines = [line for line in stderr.strip().splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    return lines[0]


def epmf_with_peak(*argv: str, cwd: Path) -> tuple[subprocess.CompletedProcess, float]:
    """`epmf ARGV` in a fresh interpreter whose only child it is, and that child's peak RSS in MB."""
    script = textwrap.dedent(f"""
        import resource, subprocess, sys
        done = subprocess.run([sys.executable, "-m", "epmf_ros.tools.cli", *{list(argv)!r}],
                              cwd={str(REPO)!r}, capture_output=True, text=True)
        sys.stdout.write(str(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss))
        sys.stderr.write(done.stderr)
        sys.exit(done.returncode)
    """)
    result = subprocess.run([sys.executable, "-c", script], cwd=cwd, capture_output=True, text=True,
                            timeout=300)
    return result, int(result.stdout.strip() or 0) / 1024


# -- checkpoints ------------------------------------------------------------------------------------------

def test_a_checkpoint_that_would_run_code_is_refused_by_export_and_runs_nothing(tmp_path):
    marker = tmp_path / "PWNED"
    ckpt = crafted_checkpoint(tmp_path / "best.pt", marker)
    result = subprocess.run([sys.executable, "-m", "epmf_ros.tools.cli", "export", "--checkpoint", str(ckpt),
                             "--out", str(tmp_path / "x.onnx")], cwd=REPO, capture_output=True, text=True,
                            timeout=300)
    assert not marker.exists(), "the checkpoint's pickle ran code"
    assert result.returncode == 2, result.stderr
    line = _one_line(result.stderr)
    assert str(ckpt) in line and "posix.system" in line
    assert not (tmp_path / "x.onnx").exists()


def test_a_checkpoint_that_would_run_code_is_refused_on_resume_and_runs_nothing(tmp_path):
    from . import nn_helpers as nh

    marker = tmp_path / "PWNED"
    nh.write_folder(tmp_path, frames=2, sequences=("00",))
    nh.write_rig(tmp_path / "rig.yaml")
    out = tmp_path / "run"
    out.mkdir()
    crafted_checkpoint(out / "last.pt", marker)
    config = tmp_path / "train.yaml"
    config.write_text(f"rig: rig.yaml\nout: {out}\nmodel: epmf\npreset: small\nepochs: 2\nbatch_size: 2\n"
                      "crop: [32, 128]\nworkers: 0\nthreads: 1\ndata:\n  train:\n    root: .\n"
                      "    sequences: ['00']\n")
    result = subprocess.run([sys.executable, "-m", "epmf_ros.tools.cli", "train", "--config", str(config),
                             "--resume"], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert not marker.exists(), "the checkpoint's pickle ran code"
    assert result.returncode == 2, result.stderr
    line = _one_line(result.stderr)
    assert str(out / "last.pt") in line and "posix.system" in line


def test_a_checkpoint_that_would_run_code_is_refused_by_import_and_runs_nothing(tmp_path, capsys):
    from epmf_ros.tools.cli import main

    marker = tmp_path / "PWNED"
    pth = crafted_checkpoint(tmp_path / "best_IOU_model.pth", marker)
    rc = main(["import", "--authors-checkpoint", str(pth), "--profile", "semantickitti-pmf",
               "--out", str(tmp_path / "x.onnx")])
    assert not marker.exists() and rc == 2
    line = _one_line(capsys.readouterr().err)
    assert str(pth) in line and "posix.system" in line


def _malformed(tmp_path: Path, kind: str) -> Path:
    torch = pytest.importorskip("torch")
    import pickle

    from epmf_ros.nn.presets import preset

    path = tmp_path / f"{kind}.pt"
    good = tmp_path / "good.pt"
    torch.save({"model": {"w": torch.zeros(2)}, "kind": "epmf"}, good)
    if kind == "truncated":
        path.write_bytes(good.read_bytes()[:200])
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "text":
        path.write_text("not a checkpoint\n")
    elif kind == "legacy-pickle":
        path.write_bytes(pickle.dumps({"model": _RunsCode(f"touch {tmp_path / 'PWNED'}")}))
    elif kind == "list":
        torch.save([torch.zeros(1)], path)
    elif kind == "no-model":
        torch.save({"kind": "epmf", "epoch": 3}, path)
    elif kind == "model-not-a-dict":
        torch.save({"model": "weights", "kind": "epmf"}, path)
    elif kind == "net-config-a-list":
        torch.save({"model": {}, "kind": "epmf", "net_config": [1, 2]}, path)
    elif kind == "net-config-unknown":
        torch.save({"model": {}, "kind": "epmf", "net_config": {"wings": 2}}, path)
    elif kind == "unknown-kind":
        torch.save({"model": {}, "kind": "rocket", "net_config": preset("small").to_dict()}, path)
    elif kind == "wrong-weights":
        torch.save({"model": {"w": torch.zeros(2)}, "kind": "epmf", "net_config": preset("small").to_dict()},
                   path)
    return path


MALFORMED = ["truncated", "empty", "text", "legacy-pickle", "list", "no-model", "model-not-a-dict",
             "net-config-a-list", "net-config-unknown", "unknown-kind", "wrong-weights"]


@pytest.mark.parametrize("kind", MALFORMED)
def test_a_malformed_checkpoint_is_one_line_and_exit_2_in_export(kind, tmp_path, capsys):
    from epmf_ros.tools.cli import main

    ckpt = _malformed(tmp_path, kind)
    assert main(["export", "--checkpoint", str(ckpt), "--out", str(tmp_path / "x.onnx")]) == 2
    line = _one_line(capsys.readouterr().err)
    assert str(ckpt) in line
    assert not (tmp_path / "PWNED").exists()


@pytest.mark.parametrize("kind", [*MALFORMED, "no-criterion", "other-optimisers"])
def test_a_malformed_checkpoint_is_an_input_error_on_resume(kind, tmp_path):
    torch = pytest.importorskip("torch")
    from epmf_ros.base.errors import InputError
    from epmf_ros.nn.checkpoints import restore
    from epmf_ros.nn.models import build_model
    from epmf_ros.nn.presets import preset

    config = preset("small")
    model = build_model("lidar_only", config)
    criterion = torch.nn.Linear(1, 1)
    optimizer = torch.optim.SGD(model.parameters(), lr=0.1)
    entries = {"kind": "lidar_only", "net_config": config.to_dict(), "model": model.state_dict(),
               "criterion": criterion.state_dict(), "optimizers": [optimizer.state_dict()], "epoch": 1,
               "step": 2, "best": 0.5}
    if kind == "no-criterion":
        ckpt = tmp_path / "x.pt"
        torch.save({k: v for k, v in entries.items() if k != "criterion"}, ckpt)
    elif kind == "other-optimisers":
        ckpt = tmp_path / "x.pt"
        torch.save({**entries, "optimizers": [optimizer.state_dict()] * 2}, ckpt)
    else:
        ckpt = _malformed(tmp_path, kind)
    with pytest.raises(InputError, match=str(ckpt)):
        restore(ckpt, model, criterion, [optimizer], "lidar_only", config, torch.device("cpu"))
    assert not (tmp_path / "PWNED").exists()


# -- image files ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("write", [png_claiming, jpeg_claiming])
def test_an_image_file_over_max_pixels_is_refused_from_its_header(write, tmp_path):
    from epmf_ros.base.errors import InputError
    from epmf_ros.base.image_files import DEFAULT_MAX_PIXELS, image_size, read_image

    suffix = ".png" if write is png_claiming else ".jpg"
    bomb = write(tmp_path / f"bomb{suffix}", BOMB_SIDE, BOMB_SIDE)
    large = write(tmp_path / f"large{suffix}", 10_000, 8_000)  # under PIL's own ceiling
    assert bomb.stat().st_size < 1000 and large.stat().st_size < 1000
    assert image_size(large, max_pixels=10_000 * 8_000) == (10_000, 8_000)
    with pytest.raises(InputError, match=rf"{large}: .*10000 x 8000.*max_image_pixels {DEFAULT_MAX_PIXELS}"):
        read_image(large)
    with pytest.raises(InputError, match=rf"{bomb}: the file claims more than .*max_image_pixels"):
        read_image(bomb)
    with pytest.raises(InputError, match=rf"{bomb}: the file claims more than .*max_image_pixels 1000"):
        image_size(bomb, max_pixels=1000)


def test_small_images_still_read_and_their_limit_is_the_rigs(tmp_path):
    import cv2

    from epmf_ros.base.errors import InputError
    from epmf_ros.base.image_files import DEFAULT_MAX_PIXELS, image_size, read_image
    from epmf_ros.core.rig import MAX_IMAGE_PIXELS

    assert DEFAULT_MAX_PIXELS == MAX_IMAGE_PIXELS
    rgb = np.random.default_rng(0).integers(0, 255, (30, 40, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "a.png"), rgb[:, :, ::-1])
    assert np.array_equal(read_image(tmp_path / "a.png"), rgb)
    assert image_size(tmp_path / "a.png") == (40, 30)
    with pytest.raises(InputError, match="40 x 30"):
        read_image(tmp_path / "a.png", max_pixels=40 * 30 - 1)
    (tmp_path / "b.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    with pytest.raises(InputError, match="b.png: not an image"):
        read_image(tmp_path / "b.png")


def test_segment_refuses_an_image_bomb_in_one_line_within_300_mb(tmp_path):
    bomb = png_bomb(tmp_path / "bomb.png", BOMB_SIDE)
    assert bomb.stat().st_size < 1_000_000
    np.zeros((10, 4), np.float32).tofile(tmp_path / "scan.bin")
    result, peak_mb = epmf_with_peak("segment", "--rig", RIG, "--model", MODEL, "--points",
                                     str(tmp_path / "scan.bin"), "--image", f"image_2={bomb}",
                                     "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    line = _one_line(result.stderr)
    assert str(bomb) in line and "max_image_pixels" in line
    assert peak_mb < PEAK_LIMIT_MB, f"peak {peak_mb:.0f} MB"
    print(f"segment on a 20000 x 20000 PNG claim: refused, peak {peak_mb:.0f} MB")


def test_the_training_loader_refuses_an_image_bomb(tmp_path):
    pytest.importorskip("torch")
    from epmf_ros.base.errors import InputError
    from epmf_ros.core.rig import load_rig
    from epmf_ros.nn.dataset import FolderDataset, model_info_for

    from . import nn_helpers as nh

    nh.write_folder(tmp_path, frames=2, sequences=("00",))
    nh.write_rig(tmp_path / "rig.yaml")
    rig = load_rig(tmp_path / "rig.yaml")
    tight = dataclasses.replace(rig, max_image_pixels=100)  # the rig's own limit is the one applied
    with pytest.raises(InputError, match=r"000001.png: the file claims .* input.max_image_pixels 100;"):
        FolderDataset(str(tmp_path), ["00"], tight, model_info_for(rig, "epmf"), crop=(32, 128))[1]
    bomb = png_claiming(tmp_path / "sequences" / "00" / "image_2" / "000000.png", BOMB_SIDE, BOMB_SIDE)
    rig = load_rig(tmp_path / "rig.yaml")
    dataset = FolderDataset(str(tmp_path), ["00"], rig, model_info_for(rig, "epmf"), crop=(32, 128))
    with pytest.raises(InputError, match=rf"{bomb}: the file claims more than"):
        dataset[0]
