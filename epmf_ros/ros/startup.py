"""How the `segmenter` process starts: a usage line for --help or no arguments, params files checked before rcl
sees them, rclpy.init without its log line on failure, and a signal handler that lets the first Ctrl-C stop the
node and ignores the rest."""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path
from typing import Any

import rclpy

from epmf_ros.base.errors import InputError

USAGE = "usage: segmenter --ros-args --params-file RIG.yaml [-p KEY:=VALUE ...]"
HELP = f"""{USAGE}

Camera-LiDAR fusion semantic segmentation (EPMF) as a ROS 2 node: subscribes to the rig's PointCloud2 and
camera topics, publishes per-point labels and confidence on /segmenter/labels.

  --params-file RIG.yaml   the rig (topics, cameras, calibration, model): config/*.yaml
  -p KEY:=VALUE            override one rig parameter (README, "Rig parameters")

Example: ros2 run epmf_ros segmenter --ros-args --params-file config/synthetic.yaml"""


def usage_exit(argv: list[str]) -> int | None:
    """The exit code when `argv` asks for help (0) or gives the node nothing to run on (2), with the usage
    printed; None when the node should start. Arguments after --ros-args are rcl's and left to it."""
    ours = argv[1:argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    if "-h" in ours or "--help" in ours:
        print(HELP)
        return 0
    if "--ros-args" not in argv:
        print(USAGE, file=sys.stderr)
        print("segmenter: error: no rig given: pass --ros-args --params-file RIG.yaml", file=sys.stderr)
        return 2
    return None


def params_file(argv: list[str]) -> Path | None:
    """The last --params-file given (ROS 2 reads them in order, the last one wins)."""
    files = [argv[i + 1] for i, arg in enumerate(argv[:-1]) if arg == "--params-file"]
    return Path(files[-1]).resolve() if files else None


def check_params_files(argv: list[str]) -> None:
    """Every --params-file exists and is YAML, checked here so that rcl's 13-line error never shows; no value
    (in a file or a `-p KEY:=VALUE`) is an empty list."""
    import yaml

    check_empty_overrides(argv)
    for i, arg in enumerate(argv):
        if arg != "--params-file":
            continue
        if i + 1 >= len(argv):
            raise InputError("--params-file: no file given")
        path = Path(argv[i + 1])
        if not path.is_file():
            raise InputError(f"{path}: params file not found")
        try:
            document = yaml.safe_load(path.read_text())
        except (yaml.YAMLError, UnicodeDecodeError) as error:
            raise InputError(f"{path}: not valid YAML ({str(error).splitlines()[0]})") from None
        check_empty_lists(path, document)


def check_empty_overrides(argv: list[str]) -> None:
    """`-p KEY:=[]` fails in rclpy as an empty list in a file does (PARAMETER_NOT_SET): name it here."""
    for flag, value in zip(argv, argv[1:], strict=False):
        key, sep, given = value.partition(":=")
        if flag in ("-p", "--param") and sep and given.strip() == "[]":
            raise InputError(f"{flag} {value}: {_empty_list_problem(key)}")


def check_empty_lists(path: Path, document: Any) -> None:
    """An empty list in a params file has no type for ROS 2 (rclpy then fails with PARAMETER_NOT_SET, naming
    neither key nor file): name the key here, as the rig reader names any other bad value."""
    if not isinstance(document, dict):
        return
    for section in document.values():
        if isinstance(section, dict) and isinstance(section.get("ros__parameters"), dict):
            key = _first_empty_list(section["ros__parameters"])
            if key is not None:
                raise InputError(f"{path}: {key}: {_empty_list_problem(key)}")


def _empty_list_problem(key: str) -> str:
    if key == "cameras":  # the rig reader's words for the same mistake
        return "at least one camera is needed"
    return "an empty list has no type for ROS 2; give at least one value, or leave the key out for its default"


def _first_empty_list(tree: dict, prefix: str = "") -> str | None:
    for name, value in tree.items():
        if isinstance(value, dict):
            found = _first_empty_list(value, f"{prefix}{name}.")
            if found is not None:
                return found
        elif isinstance(value, list) and not value:
            return f"{prefix}{name}"
    return None


class FirstInterruptOnly:
    """SIGINT / SIGTERM handler: the first one stops the node (KeyboardInterrupt), later ones are ignored.

    Under `ros2 launch`, Ctrl-C comes twice (the terminal's and launch's own); the second lands during the
    shutdown and must not turn it into a traceback. Installed before rclpy.init, so rclpy's own handler
    (which wakes the executor) chains to it."""

    def __init__(self) -> None:
        self.seen = 0

    def __call__(self, signum: int, frame: Any) -> None:
        self.seen += 1
        if self.seen == 1:
            raise KeyboardInterrupt


def init_quietly(argv: list[str]) -> None:
    """rclpy.init; when it fails, rcl's own log line on stderr is held back (the caller prints one line)."""
    saved = os.dup(2)
    with tempfile.TemporaryFile() as captured:
        os.dup2(captured.fileno(), 2)
        try:
            rclpy.init(args=argv)
            failed = False
        except BaseException:
            failed = True
            raise
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            if not failed:
                captured.seek(0)
                sys.stderr.write(captured.read().decode(errors="replace"))
