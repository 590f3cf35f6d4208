"""Every `epmf` subcommand fails like a tool: a missing input, an output where a file stands in the way and an
output nobody can write all end in exit code 2 and one line on stderr, before any work, with nothing written."""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml

from epmf_ros.tools.cli import build_parser, has_default
from epmf_ros.tools.cli import main as epmf

from .conftest import REPO

RIG = str(REPO / "config" / "synthetic.yaml")
MODEL = str(REPO / "models" / "epmf_synthetic.onnx")
UNWRITABLE = "/proc/epmf-unwritable"  # even root cannot create anything in /proc

# (subcommand, argv). {missing}: a path that does not exist; {file}: an existing file standing where a folder
# must be; {tmp}: the test's (existing, writable) folder; {points}: a valid cloud file. Subcommands added to
# `epmf` get their rows here.
WALK: list[tuple[str, list[str]]] = [
    ("sim dataset", ["sim", "dataset", "--rig", "{missing}", "--frames", "1", "--out", "{tmp}/data"]),
    ("sim dataset", ["sim", "dataset", "--frames", "1", "--out", "{file}"]),
    ("sim dataset", ["sim", "dataset", "--frames", "1", "--out", f"{UNWRITABLE}/data"]),
    ("sim bag", ["sim", "bag", "--rig", "{missing}", "--frames", "1", "--out", "{tmp}/bag"]),
    ("sim bag", ["sim", "bag", "--frames", "1", "--out", "{file}"]),
    ("sim bag", ["sim", "bag", "--frames", "1", "--out", f"{UNWRITABLE}/bag"]),
    ("sim preview", ["sim", "preview", "--rig", "{missing}", "--out", "{tmp}/p.png"]),
    ("sim preview", ["sim", "preview", "--out", "{file}/p.png"]),
    ("sim preview", ["sim", "preview", "--out", f"{UNWRITABLE}/p.png"]),
    ("sim stats", ["sim", "stats", "--rig", "{missing}", "--frames", "1"]),
    ("train", ["train", "--config", "{missing}"]),
    ("train", ["train", "--config", "{tmp}/config-out-existing.yaml"]),  # its `out` is {file}
    ("train", ["train", "--config", f"{{tmp}}/config-out-{UNWRITABLE.strip('/').replace('/', '-')}.yaml"]),
    ("export", ["export", "--checkpoint", "{missing}", "--out", "{tmp}/m.onnx"]),
    ("export", ["export", "--init", "random", "--out", "{file}/m.onnx"]),
    ("export", ["export", "--init", "random", "--out", f"{UNWRITABLE}/m.onnx"]),
    ("eval", ["eval", "--bag", "{missing}", "--rig", RIG, "--model", MODEL, "--report", "{tmp}/report"]),
    ("eval", ["eval", "--bag", "{tmp}", "--rig", RIG, "--model", MODEL, "--report", "{file}"]),
    ("eval", ["eval", "--bag", "{tmp}", "--rig", RIG, "--model", MODEL, "--report", f"{UNWRITABLE}/report"]),
    ("segment", ["segment", "--rig", RIG, "--model", MODEL, "--points", "{missing}", "--image", "image_2={points}",
                 "--out", "{tmp}/labels"]),
    ("segment", ["segment", "--rig", RIG, "--model", MODEL, "--points", "{points}", "--image", "image_2={points}",
                 "--out", "{file}"]),
    ("segment", ["segment", "--rig", RIG, "--model", MODEL, "--dataset", "{tmp}", "--out", f"{UNWRITABLE}/labels"]),
    ("overlay", ["overlay", "--rig", RIG, "--points", "{missing}", "--out", "{tmp}/overlay"]),
    ("overlay", ["overlay", "--rig", RIG, "--points", "{points}", "--out", "{file}"]),
    ("overlay", ["overlay", "--rig", RIG, "--points", "{points}", "--out", f"{UNWRITABLE}/overlay"]),
    ("bench engine", ["bench", "engine", "--model", "{missing}", "--rig", RIG]),
    ("bench node", ["bench", "node", "--rig", "{missing}"]),
    ("bench preprocess", ["bench", "preprocess", "--rig", "{missing}"]),
    ("play", ["play", "{missing}"]),
    ("import", ["import", "--authors-checkpoint", "{missing}", "--profile", "semantickitti-pmf",
                "--out", "{tmp}/m.onnx"]),
    ("import", ["import", "--authors-checkpoint", "{points}", "--profile", "semantickitti-pmf",
                "--out", "{file}/m.onnx"]),
    ("import", ["import", "--authors-checkpoint", "{points}", "--profile", "nuscenes-epmf",
                "--out", f"{UNWRITABLE}/m.onnx"]),
    ("convert semantickitti", ["convert", "semantickitti", "{missing}", "--out", "{tmp}/bag"]),
    ("convert semantickitti", ["convert", "semantickitti", "{tmp}", "--out", "{file}"]),
    ("convert semantickitti", ["convert", "semantickitti", "{tmp}", "--out", f"{UNWRITABLE}/bag"]),
    ("convert nuscenes", ["convert", "nuscenes", "--dataroot", "{missing}", "--scene", "scene-0061",
                          "--out", "{tmp}/bag"]),
    ("convert nuscenes", ["convert", "nuscenes", "--dataroot", "{tmp}", "--scene", "scene-0061", "--out", "{file}"]),
    ("convert nuscenes", ["convert", "nuscenes", "--dataroot", "{tmp}", "--scene", "scene-0061",
                          "--out", f"{UNWRITABLE}/bag"]),
    ("rig from-bag", ["rig", "from-bag", "{missing}", "--out", "{tmp}/rig.yaml"]),
    ("rig from-bag", ["rig", "from-bag", "{tmp}", "--out", "{file}/rig.yaml"]),
    ("rig from-bag", ["rig", "from-bag", "{tmp}", "--out", f"{UNWRITABLE}/rig.yaml"]),
    ("record", ["record", "--topic", "/points", "--out", "{file}"]),
    ("record", ["record", "--topic", "/points", "--out", f"{UNWRITABLE}/bag"]),
]


def files_under(folder: Path) -> dict[str, int]:
    return {str(p.relative_to(folder)): p.stat().st_size for p in folder.rglob("*")}


@pytest.mark.parametrize("command, argv", WALK, ids=[" ".join(argv) for _, argv in WALK])
def test_a_bad_path_is_one_line_and_exit_2_with_nothing_written(tmp_path, capsys, command, argv):
    (tmp_path / "existing").write_text("not a folder\n")
    for name, out in (("existing", tmp_path / "existing"), (UNWRITABLE.strip("/").replace("/", "-"), UNWRITABLE)):
        config = {"rig": RIG, "out": str(out), "data": {"train": {"root": str(tmp_path)}}}
        (tmp_path / f"config-out-{name}.yaml").write_text(yaml.safe_dump(config))
    (tmp_path / "points.bin").write_bytes(np.random.default_rng(0).normal(0, 10, (100, 4)).astype(np.float32))
    values = {"missing": str(tmp_path / "missing.yaml"), "file": str(tmp_path / "existing"), "tmp": str(tmp_path),
              "points": str(tmp_path / "points.bin")}
    argv = [arg.format(**values) for arg in argv]
    before = files_under(tmp_path)
    code = epmf(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    (line,) = err.strip().splitlines()
    assert line.startswith(f"epmf {command}: error: ")
    bad = [arg for arg in argv if any(word in arg for word in ("missing", "existing", UNWRITABLE,
                                                                UNWRITABLE.strip("/").replace("/", "-")))][-1]
    assert bad in line  # the path at fault is named
    assert files_under(tmp_path) == before  # nothing half-written
    assert not Path(UNWRITABLE).exists()


def test_the_walk_covers_every_subcommand():
    leaves = set()

    def walk(parser: argparse.ArgumentParser) -> None:
        children = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not children:
            leaves.add(parser.prog.removeprefix("epmf "))
        for action in children:
            for child in action.choices.values():
                walk(child)

    walk(build_parser())
    without_files = {"bench flops"}  # it reads and writes no file
    assert leaves - without_files == {command for command, _ in WALK}


def test_preview_that_cannot_be_written_is_not_reported_written(tmp_path, capsys, monkeypatch):
    """cv2.imwrite returns False rather than raising: the writer checks, and the command says so."""
    import cv2

    monkeypatch.setattr(cv2, "imwrite", lambda *args, **kwargs: False)
    code = epmf(["sim", "preview", "--out", str(tmp_path / "p.png")])
    captured = capsys.readouterr()
    assert code == 2 and "wrote" not in captured.out
    assert "could not be written" in captured.err and not (tmp_path / "p.png").exists()


def leaf_parsers() -> list[argparse.ArgumentParser]:
    found = []

    def walk(parser: argparse.ArgumentParser) -> None:
        children = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        found.append(parser) if not children else None
        for action in children:
            for child in dict.fromkeys(action.choices.values()):
                walk(child)

    walk(build_parser())
    return found


@pytest.mark.parametrize("parser", leaf_parsers(), ids=lambda p: p.prog)
def test_help_shows_every_default(parser):
    text = " ".join(parser.format_help().split())
    for action in parser._actions:
        if has_default(action):
            default = action.default
            shown = " ".join(map(str, default)) if isinstance(default, (list, tuple)) else str(default)
            assert f"default: {shown}" in text or "default" in (action.help or ""), (action.dest, text)


@pytest.mark.parametrize("parser", leaf_parsers(), ids=lambda p: p.prog)
def test_argument_errors_use_the_commands_prefix_on_one_line(parser, capsys):
    argv = parser.prog.split()[1:] + ["--no-such-option"]
    with pytest.raises(SystemExit) as exit_info:
        epmf(argv)
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert exit_info.value.code == 2 and line.startswith(f"{parser.prog}: error: ")


def test_input_errors_of_nested_commands_name_the_whole_command(capsys):
    assert epmf(["bench", "engine", "--model", "/nonexistent.onnx", "--rig", RIG]) == 2
    assert capsys.readouterr().err.startswith("epmf bench engine: error: ")


# -- record and play: bad types, Ctrl-C at any moment -------------------------------------------------------

@pytest.fixture()
def ros_env(monkeypatch):
    pytest.importorskip("rclpy")
    from . import node_clients as nc

    monkeypatch.setenv("ROS_DOMAIN_ID", str(nc.random_domain(101, 200)))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return dict(os.environ)


@pytest.mark.parametrize("msgtype, words", [
    ("not/a/Type", "unknown message type 'not/a/Type'"),
    ("sensor_msgs/msg/Imag", "did you mean sensor_msgs/msg/Image?"),
    ("Image", "unknown message type 'Image'"),
])
def test_record_with_an_unknown_type_is_one_line(tmp_path, capsys, ros_env, msgtype, words):
    assert epmf(["record", "--topic", f"/x={msgtype}", "--out", str(tmp_path / "bag")]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("epmf record: error: /x: ") and words in line
    assert not (tmp_path / "bag").exists()


def interrupted(command: list[str], env: dict, ready: str | Callable[[str], bool], stream: str, signals: int = 1,
                wait: float = 20) -> tuple[int, str, str]:
    """Run `epmf command`, send SIGINT(s) once `ready` shows on its `stream` (stdout or stderr; a callable is
    asked with the stream's text so far), or after `wait` seconds: exit code, stdout, stderr."""
    import threading

    process = subprocess.Popen([sys.executable, "-m", "epmf_ros.tools.cli", *command], cwd=REPO, env=env, text=True,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    seen = {"stdout": [], "stderr": []}
    threads = [threading.Thread(target=lambda name=name: seen[name].extend(getattr(process, name)), daemon=True)
               for name in seen]
    for thread in threads:
        thread.start()
    end = time.monotonic() + wait
    def is_ready() -> bool:
        lines = list(seen[stream])
        return ready("".join(lines)) if callable(ready) else any(ready in line for line in lines)

    while not is_ready() and process.poll() is None and time.monotonic() < end:
        time.sleep(0.05)
    for _ in range(signals):
        process.send_signal(signal.SIGINT)
        time.sleep(0.05)
    code = process.wait(30)
    for thread in threads:
        thread.join(5)
    return code, "".join(seen["stdout"]), "".join(seen["stderr"])


def test_ctrl_c_before_discovery_leaves_a_valid_empty_bag(tmp_path, ros_env):
    from epmf_ros.ros.bags import open_bag

    code, _, err = interrupted(["record", "--topic", "/nobody/publishes", "--out", str(tmp_path / "bag")], ros_env,
                               "waiting up to 30 s for a publisher on /nobody/publishes", "stderr")
    assert code == 130 and "Traceback" not in err, err
    assert err.strip().splitlines()[-1] == f"epmf record: interrupted: {tmp_path / 'bag'} holds 0 messages", err
    assert (tmp_path / "bag" / "metadata.yaml").is_file()
    reader = open_bag(tmp_path / "bag")
    assert reader.message_count == 0
    reader.close()


def test_ctrl_c_on_a_looping_play_ends_quietly(tmp_path, ros_env):
    from .test_bags import write_demo_bag

    write_demo_bag(tmp_path / "bag", "mcap", frames=3, gt=False)
    play = ["play", str(tmp_path / "bag"), "--loop", "--delay", "0", "--wait-for-subscribers", "0"]
    code, out, err = interrupted(play, ros_env, "played", "stdout", signals=2)
    assert code == 130 and "Traceback" not in err and "RCLError" not in err, err
    assert err.strip().splitlines()[-1] == "epmf play: interrupted", err
    assert out.strip().splitlines()[-1].endswith("(interrupted)")
