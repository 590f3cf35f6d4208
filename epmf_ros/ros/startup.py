"""How the `segmenter` process starts: params files checked before rcl sees them, rclpy.init without its
log line on failure, and a signal handler that lets the first Ctrl-C stop the node and ignores the rest."""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path
from typing import Any

import rclpy

from epmf_ros.base.errors import InputError


def params_file(argv: list[str]) -> Path | None:
    """The last --params-file given (ROS 2 reads them in order, the last one wins)."""
    files = [argv[i + 1] for i, arg in enumerate(argv[:-1]) if arg == "--params-file"]
    return Path(files[-1]).resolve() if files else None


def check_params_files(argv: list[str]) -> None:
    """Every --params-file exists and is YAML, checked here so that rcl's 13-line error never shows."""
    import yaml

    for i, arg in enumerate(argv):
        if arg != "--params-file":
            continue
        if i + 1 >= len(argv):
            raise InputError("--params-file: no file given")
        path = Path(argv[i + 1])
        if not path.is_file():
            raise InputError(f"{path}: params file not found")
        try:
            yaml.safe_load(path.read_text())
        except (yaml.YAMLError, UnicodeDecodeError) as error:
            raise InputError(f"{path}: not valid YAML ({str(error).splitlines()[0]})") from None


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
