"""The package builds with colcon as an ament_python package and installs what `ros2 run` needs."""

import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from .conftest import REPO


def test_package_xml_declares_the_runtime_dependencies():
    root = ET.parse(REPO / "package.xml").getroot()
    assert root.get("format") == "3"
    assert root.findtext("name") == "epmf_ros"
    depends = {e.text for e in root.findall("exec_depend")}
    assert {"rclpy", "sensor_msgs", "std_msgs", "builtin_interfaces", "diagnostic_msgs", "lifecycle_msgs",
            "rcl_interfaces", "rosgraph_msgs", "python3-numpy", "python3-opencv", "python3-yaml"} <= depends
    assert root.find("export/build_type").text == "ament_python"


def tracked_files() -> list[str]:
    result = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=REPO, capture_output=True,
                            text=True, check=True)
    return [line for line in result.stdout.splitlines() if (REPO / line).is_file()]


@pytest.mark.slow
def test_colcon_build_installs_the_node_configs_and_the_cli(tmp_path):
    colcon = shutil.which("colcon", path=str(Path(sys.executable).parent)) or shutil.which("colcon")
    if colcon is None:
        pytest.fail("colcon is not installed: requirements/dev.txt installs colcon-core and colcon-ros")
    source = tmp_path / "ws" / "src" / "epmf_ros"
    for name in tracked_files():
        if name.startswith(("bags/", "models/")) and not name.endswith((".md", ".onnx")):
            continue
        target = source / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / name, target)
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    result = subprocess.run([colcon, "build", "--event-handlers", "console_direct-"], cwd=tmp_path / "ws",
                            capture_output=True, text=True, env=env, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    install = tmp_path / "ws" / "install" / "epmf_ros"
    assert (install / "lib" / "epmf_ros" / "segmenter").is_file()
    assert (install / "lib" / "epmf_ros" / "epmf").is_file()
    assert (install / "lib" / "epmf_ros" / "segmenter_managed").is_file()
    assert (install / "share" / "epmf_ros" / "rviz" / "segmenter.rviz").is_file()
    assert (install / "share" / "epmf_ros" / "foxglove" / "segmenter.json").is_file()
    assert (install / "share" / "epmf_ros" / "launch" / "segmenter.launch.py").is_file()
    configs = sorted(p.name for p in (install / "share" / "epmf_ros" / "config").glob("*.yaml"))
    assert {"kitti.yaml", "nuscenes.yaml"} <= set(configs)
    assert (install / "share" / "epmf_ros" / "package.xml").is_file()
    assert (install / "share" / "ament_index" / "resource_index" / "packages" / "epmf_ros").is_file()
    site = next((install / "lib").glob("python3*/site-packages"))
    run_env = dict(env, PYTHONPATH=str(site))
    help_run = subprocess.run([sys.executable, str(install / "lib" / "epmf_ros" / "epmf"), "--help"],
                              capture_output=True, text=True, env=run_env, cwd=tmp_path, timeout=120)
    assert help_run.returncode == 0, help_run.stderr
    assert "usage: epmf" in help_run.stdout
    # The installed copy, not the source tree, answered.
    where = subprocess.run([sys.executable, "-c", "import epmf_ros; print(epmf_ros.__file__)"],
                           capture_output=True, text=True, env=run_env, cwd=tmp_path, timeout=60)
    assert str(site) in where.stdout


def test_the_launch_file_declares_its_arguments_and_starts_installed_executables():
    """No launch or launch_ros in this environment: the file is compiled and read, not run. Its arguments and
    the executables it starts must exist (setup.py's console scripts, rviz2)."""
    import ast

    source = (REPO / "launch" / "segmenter.launch.py").read_text()
    tree = ast.parse(source)
    compile(tree, "segmenter.launch.py", "exec")
    calls = [node for node in ast.walk(tree) if isinstance(node, ast.Call)]
    declared = {call.args[0].value for call in calls
                if getattr(call.func, "id", "") == "DeclareLaunchArgument" and isinstance(call.args[0], ast.Constant)}
    assert declared == {"rig", "points", "managed", "autostart", "rviz", "enclave"}
    executables = {kw.value.value for call in calls for kw in call.keywords
                   if kw.arg == "executable" and isinstance(kw.value, ast.Constant)}
    setup = (REPO / "setup.py").read_text()
    assert executables == {"segmenter", "segmenter_managed", "rviz2"}
    assert all(f'"{name} = ' in setup for name in executables - {"rviz2"})


def test_the_launch_files_enclave_argument_becomes_the_nodes_enclave_ros_argument():
    """launch imports stay inside its functions, so the file loads without launch; `enclave:=` gives the
    node `--ros-args --enclave NAME` (launch_ros' ros_arguments), nothing when empty."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("segmenter_launch", REPO / "launch" / "segmenter.launch.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.enclave_arguments("/epmf/segmenter") == ["--enclave", "/epmf/segmenter"]
    assert module.enclave_arguments("") == [] and module.enclave_arguments("  ") == []
    assert "ros_arguments=enclave_arguments(" in (REPO / "launch" / "segmenter.launch.py").read_text()
