"""The `epmf` command. Each subcommand lives beside the code it drives and registers itself here; heavy
imports (torch, rclpy, onnxruntime) happen inside the subcommand, so `epmf --help` stays instant."""

from __future__ import annotations

import argparse
import importlib
import sys

from epmf_ros import __version__
from epmf_ros.base.errors import InputError

# Each module has `register(subparsers)`, which adds its parsers and sets `run(args) -> exit code`.
SUBCOMMAND_MODULES = (
    "epmf_ros.sim.cli",  # sim dataset | bag | preview
    "epmf_ros.nn.cli",  # train, export, import
    "epmf_ros.evaluation.cli",  # eval
    "epmf_ros.evaluation.segment",  # segment
    "epmf_ros.tools.overlay",  # overlay
    "epmf_ros.tools.bench",  # bench preprocess | engine | flops
    "epmf_ros.ros.play",  # play
    "epmf_ros.ros.record",  # record
    "epmf_ros.ros.convert",  # convert semantickitti | nuscenes
    "epmf_ros.ros.rig_from_bag",  # rig from-bag
)


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Descriptions as written, and every option's default in its help (unless the help already says it)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "default" in text or not has_default(action):
            return text
        default = action.default
        shown = " ".join(map(str, default)) if isinstance(default, (list, tuple)) else "%(default)s"
        return f"{text} (default: {shown})".lstrip()


def has_default(action: argparse.Action) -> bool:
    """An option whose default is worth showing (not unset, not off, not empty)."""
    default = action.default  # identity, not equality: a default of 0 is worth showing, False (a flag) not
    unset = (argparse.SUPPRESS, None, False)
    return bool(action.option_strings) and all(default is not none for none in unset) \
        and default not in ("", [])


def _one_line_errors(parser: argparse.ArgumentParser) -> None:
    """argparse's errors as the commands' own: `epmf <cmd>: error: ...`, one line, exit code 2."""
    def error(message: str) -> None:
        print(f"{parser.prog}: error: {message} (see {parser.prog} --help)", file=sys.stderr)
        sys.exit(2)

    parser.error = error  # type: ignore[method-assign]


def _finish(parser: argparse.ArgumentParser) -> None:
    """One help and error style for the whole tree, and each leaf's prog kept for its InputErrors."""
    parser.formatter_class = HelpFormatter
    _one_line_errors(parser)
    for action in parser._actions:
        if action.help is None and has_default(action):
            action.help = "(default: %(default)s)"  # argparse prints no help line at all for None
    children = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not children:
        parser.set_defaults(prog=parser.prog)
    for action in children:
        for child in dict.fromkeys(action.choices.values()):
            _finish(child)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="epmf", description="EPMF camera-LiDAR fusion: simulate, train, export, evaluate, benchmark."
    )
    parser.add_argument("--version", action="version", version=f"epmf {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    _finish(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, unknown = parser.parse_known_args(argv)
    prog = getattr(args, "prog", f"epmf {args.command}")
    if unknown:  # argparse would report these from the top parser, as `epmf: error:`
        print(f"{prog}: error: unrecognized arguments: {' '.join(unknown)} (see {prog} --help)",
              file=sys.stderr)
        sys.exit(2)
    try:
        return int(args.run(args) or 0)
    except InputError as error:
        print(f"{prog}: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:  # a file the checks up front could not foresee (a disk filling, a mount gone)
        where = f": {error.filename}" if error.filename else ""
        print(f"{prog}: error: {error.strerror or error}{where}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # the commands that keep partial output say what they kept themselves
        print(f"\n{prog}: interrupted", file=sys.stderr)  # on its own line, after any progress bar
        return 130


if __name__ == "__main__":
    sys.exit(main())
