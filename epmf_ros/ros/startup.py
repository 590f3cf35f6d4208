"""How the `segmenter` process starts and ends: a usage line for --help or no arguments, params files checked
before rcl sees them, rclpy.init without its log line on failure, a signal handler that lets the first Ctrl-C
stop the node and ignores the rest, and `run_node`, the executable's whole life (one line for any failure)."""

from __future__ import annotations

import os
import signal
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import rclpy
from rclpy.executors import ExternalShutdownException

from epmf_ros.base.errors import InputError
from epmf_ros.base.input_files import existing_file
from epmf_ros.core.rig import NODE_NAME

USAGE = "usage: segmenter --ros-args --params-file RIG.yaml [-p KEY:=VALUE ...]"
HELP = f"""{USAGE}

Camera-LiDAR fusion semantic segmentation (EPMF) as a ROS 2 node: subscribes to the rig's PointCloud2 and
camera topics, publishes per-point labels and confidence on /segmenter/labels.

  --params-file RIG.yaml   the rig (topics, cameras, calibration, model): config/*.yaml
  -p KEY:=VALUE            override one rig parameter (README, "Rig files")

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
        path = existing_file(argv[i + 1], "params file")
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


def _shutdown(node: Any) -> None:
    if node is not None:
        node.stop()
        node.destroy_node()
    rclpy.try_shutdown()


def run_node(argv: list[str], make_node: Callable[..., Any]) -> int:
    """Exit 0 after Ctrl-C, 2 with one line for bad input (parameters, params files, the model), 1 with one
    line for any other start-up failure. `make_node` builds the node from the params file (the managed
    executable passes its own) and raises InputError for a bad rig or model; the node is spun until
    Ctrl-C, then stopped and destroyed."""
    if (code := usage_exit(argv)) is not None:
        return code
    interrupts = FirstInterruptOnly()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, interrupts)
    node = None
    try:
        check_params_files(argv)
        init_quietly(argv)
        node = make_node(params_file(argv), paths=tuple(given_paths(argv)))
        rclpy.spin(node)
    except InputError as error:
        print(f"{NODE_NAME}: error: {error}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as error:  # rcl, DDS, ONNX Runtime failing at start: one line, as for bad input
        text = str(error).strip().splitlines()
        print(f"{NODE_NAME}: error: {type(error).__name__}: {text[0] if text else ''}", file=sys.stderr)
        return 1
    finally:
        interrupts.seen += 1  # from here on every signal is ignored, the first included
        _shutdown(node)
        # Python resets its own handlers to the default (death by SIGINT) while the interpreter finalises,
        # but leaves SIG_IGN alone: a late Ctrl-C must not kill a process that is exiting cleanly.
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, signal.SIG_IGN)
    return 0


# Parameters that name a file or folder: a relative one is taken from where it was given.
PATH_KEYS = ("model.path", "model.provider_options.TensorrtExecutionProvider.trt_engine_cache_path")


class GivenPath(NamedTuple):
    key: str
    path: Path  # resolved
    source: str  # the params file that gave it, or "-p KEY"
    text: str  # as written there


def given_paths(argv: list[str]) -> list[GivenPath]:
    """Where each PATH_KEYS value of this command line comes from, resolved: a params file's relative path
    from that file's folder (the last file giving the key wins, as in rcl), a `-p KEY:=VALUE` from the
    working directory (rcl applies `-p` after every file)."""
    import yaml

    from epmf_ros.core.rig import flatten

    ros_args = argv[argv.index("--ros-args") + 1:] if "--ros-args" in argv else []
    found: dict[str, GivenPath] = {}
    for flag, value in zip(ros_args, ros_args[1:], strict=False):
        if flag == "--params-file":
            path = Path(value).resolve()
            for section in (yaml.safe_load(path.read_text()) or {}).values():
                values = flatten((section or {}).get("ros__parameters") or {}) if isinstance(section, dict) else {}
                for key in PATH_KEYS:
                    if values.get(key):
                        found[key] = GivenPath(key, (path.parent / str(values[key])).resolve(), str(path),
                                               str(values[key]))
    for flag, value in zip(ros_args, ros_args[1:], strict=False):
        key, sep, text = value.partition(":=")
        if flag in ("-p", "--param") and sep and key in PATH_KEYS and text:
            found[key] = GivenPath(key, (Path.cwd() / text).resolve(), f"-p {key}", text)
    return list(found.values())
