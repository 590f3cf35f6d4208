"""Give this Python the tf2_msgs/msg/TFMessage type: the distro's where it is importable, else built here.

The ROS 2 wheels on the package index carry no tf2_msgs. This script builds interfaces/tf2_msgs (the
one-message package, from its definition) with colcon and the rosidl generators of requirements/build.txt,
then copies the result into the virtual environment's own prefix, which is an ament prefix like a distro's
(`lib/`, `share/<pkg>`, site-packages): its libraries beside the other interfaces' in `lib/` (the wheels'
start-up hook puts that folder on the library path), the Python package into site-packages, `share/tf2_msgs`
and the ament index entries beside the others. It then imports with no environment variable set.

Run by the Makefile (`$(TF2_STAMP)`) with the venv's Python: `python interfaces/install_tf2_msgs.py`.
Standard library only: it runs before anything of epmf_ros is importable.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

HERE = Path(__file__).resolve().parent
PACKAGE = "tf2_msgs"
INDEX_KINDS = ("packages", "rosidl_interfaces", "package_run_dependencies", "parent_prefix_path")


def importable_from(python: str, prefix: Path) -> str | None:
    """Where `python` imports tf2_msgs from, when that is outside `prefix` (a distro's), else None."""
    probe = subprocess.run([python, "-c", "import tf2_msgs.msg, tf2_msgs; print(tf2_msgs.__file__)"],
                           capture_output=True, text=True)
    if probe.returncode != 0:
        return None
    where = Path(probe.stdout.strip()).resolve()
    return None if where.is_relative_to(prefix.resolve()) else str(where)


def colcon_build(prefix: Path, work: Path) -> Path:
    """Build interfaces/tf2_msgs in `work` against the ament prefix `prefix`; returns its install folder."""
    bin_dir = prefix / "bin"
    python = bin_dir / "python"
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix), VIRTUAL_ENV=str(prefix),
               PATH=f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}")
    env.pop("PYTHONHOME", None)
    install = work / "install"
    command = [str(bin_dir / "colcon"), "--log-base", str(work / "log"), "build",
               "--base-paths", str(HERE), "--packages-select", PACKAGE,
               "--build-base", str(work / "build"), "--install-base", str(install),
               "--event-handlers", "console_direct-", "console_start_end-",
               "--cmake-args", f"-DPython3_EXECUTABLE={python}", f"-DPYTHON_EXECUTABLE={python}",
               "-DPython3_FIND_VIRTUALENV=ONLY", "-DBUILD_TESTING=OFF"]
    result = subprocess.run(command, env=env, cwd=work, capture_output=True, text=True)
    if result.returncode != 0:
        log = result.stdout[-4000:] + result.stderr[-4000:]
        raise SystemExit(f"building {PACKAGE} failed (logs in {work / 'log'}):\n{log}")
    return install / PACKAGE


def replace_tree(source: Path, target: Path) -> None:
    if target.exists():
        shutil.rmtree(target)
    shutil.copytree(source, target, symlinks=False)


def copy_into_prefix(built: Path, prefix: Path, site_packages: Path) -> list[Path]:
    """Copy the built package into the prefix's own folders; returns what was written."""
    written = []
    for library in sorted((built / "lib").glob(f"lib{PACKAGE}__*.so")):
        shutil.copy2(library, prefix / "lib" / library.name)
        written.append(prefix / "lib" / library.name)
    built_python = next((built / "lib").glob(f"python3*/site-packages/{PACKAGE}"))
    for source, target in ((built_python, site_packages / PACKAGE),
                           (built / "share" / PACKAGE, prefix / "share" / PACKAGE),
                           (built / "include" / PACKAGE, prefix / "include" / PACKAGE)):
        if source.is_dir():
            replace_tree(source, target)
            written.append(target)
    index = prefix / "share" / "ament_index" / "resource_index"
    for kind in INDEX_KINDS:
        marker = built / "share" / "ament_index" / "resource_index" / kind / PACKAGE
        if marker.is_file():
            (index / kind).mkdir(parents=True, exist_ok=True)
            # parent_prefix_path names colcon's install tree; the copy's parent is the prefix itself
            text = "" if kind == "parent_prefix_path" else marker.read_text()
            (index / kind / PACKAGE).write_text(text)
            written.append(index / kind / PACKAGE)
    return written


def check_import(python: str) -> None:
    """The copied type must import, with its C type support, in a fresh interpreter with no variable set."""
    code = ("from tf2_msgs.msg import TFMessage; from rclpy.type_support import check_for_type_support; "
            "check_for_type_support(TFMessage); print(TFMessage.__module__)")
    # the wheels' start-up hook re-executes Python once with the library path set, unless told it has
    unset = ("PYTHONPATH", "LD_LIBRARY_PATH", "AMENT_PREFIX_PATH", "_ROS_WHEELS_BOOTSTRAP_COMPLETE")
    env = {key: value for key, value in os.environ.items() if key not in unset}
    probe = subprocess.run([python, "-c", code], capture_output=True, text=True, env=env, cwd="/")
    if probe.returncode != 0:
        raise SystemExit(f"the installed {PACKAGE} does not import: {probe.stderr.strip()[-2000:]}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=HERE.parent / "build" / "interfaces",
                        help="colcon's build, install and log folders (default build/interfaces)")
    args = parser.parse_args(argv)
    prefix = Path(sys.prefix)
    if prefix == Path(sys.base_prefix):
        raise SystemExit("run this with a virtual environment's Python: it installs into that environment")
    distro = importable_from(sys.executable, prefix)
    if distro is not None:
        print(f"{PACKAGE}: the distro's, {distro}")
        return 0
    args.work.mkdir(parents=True, exist_ok=True)
    built = colcon_build(prefix, args.work.resolve())
    written = copy_into_prefix(built, prefix, Path(sysconfig.get_path("purelib")))
    check_import(sys.executable)
    print(f"{PACKAGE}: built from interfaces/{PACKAGE}, {len(written)} items copied into {prefix}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
