"""What `ros2 lifecycle` and `ros2 param` do, as rclpy clients of a node's services, and how the node tests
start a node process of their own (a random ROS domain, localhost discovery, a log file)."""

from __future__ import annotations

import os
import random
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from .conftest import REPO

SEGMENTER_MANAGED = [sys.executable, "-m", "epmf_ros.ros.managed"]  # the segmenter_managed console script


def node_env(domain: int) -> dict[str, str]:
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                FASTRTPS_DEFAULT_PROFILES_FILE=str(REPO / "config" / "fastdds_large_messages.xml"))


def _worker() -> tuple[int, int]:
    """(this pytest-xdist worker's index, the number of workers); (0, 1) without xdist."""
    name = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    return int(name.removeprefix("gw") or 0), max(int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")), 1)


def random_domain(low: int = 1, high: int = 200) -> int:
    """A random ROS domain in [low, high] that no other xdist worker draws (ids split by worker, modulo the
    worker count), so two workers' nodes never share a domain."""
    index, count = _worker()
    return random.choice([d for d in range(low, high + 1) if d % count == index % count])


def start(command: list[str], log: Path, domain: int) -> subprocess.Popen:
    """A node process writing to `log`."""
    with open(log, "w") as out:
        return subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT, env=node_env(domain), cwd=REPO)


def wait_for_log(log: Path, words: str, timeout: float = 60, process: subprocess.Popen | None = None) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end and (process is None or process.poll() is None):
        if words in log.read_text():
            return True
        time.sleep(0.1)
    return words in log.read_text()


def call(tester: Any, srv_type: type, name: str, request: Any, timeout: float = 20, tries: int = 1) -> Any:
    """One service call, spinning the tester's executor while it waits. `tries` > 1 only for a request that
    changes nothing (a query): the server may see a new client's request before it has matched the client's
    response reader, and then drops the response ("failed to send response (timeout)"); asking again after
    timeout / tries seconds is then safe."""
    client = tester.node.create_client(srv_type, name)
    try:
        assert client.wait_for_service(timeout_sec=timeout), f"no service {name}"
        for _ in range(tries):
            future = client.call_async(request)
            if tester.spin_until(future.done, timeout / tries):
                return future.result()
        raise AssertionError(f"{name} did not answer")
    finally:
        tester.node.destroy_client(client)


# -- ros2 lifecycle ---------------------------------------------------------------------------------------

def lifecycle_state(tester: Any, node: str = "/segmenter") -> str:
    """`ros2 lifecycle get /segmenter`: the state's label."""
    from lifecycle_msgs.srv import GetState

    return call(tester, GetState, f"{node}/get_state", GetState.Request(), tries=4).current_state.label


def change_state(tester: Any, transition: str, node: str = "/segmenter") -> bool:
    """`ros2 lifecycle set /segmenter configure` (activate, deactivate, cleanup, shutdown): success."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState

    ids = {"configure": Transition.TRANSITION_CONFIGURE, "activate": Transition.TRANSITION_ACTIVATE,
           "deactivate": Transition.TRANSITION_DEACTIVATE, "cleanup": Transition.TRANSITION_CLEANUP,
           "shutdown": Transition.TRANSITION_UNCONFIGURED_SHUTDOWN}
    request = ChangeState.Request()
    request.transition.id = ids[transition]
    if transition == "shutdown":
        request.transition.label = "shutdown"  # from any primary state, as `ros2 lifecycle set ... shutdown`
    return call(tester, ChangeState, f"{node}/change_state", request).success


# -- ros2 param -------------------------------------------------------------------------------------------

def set_parameter(tester: Any, name: str, value: Any, node: str = "/segmenter") -> tuple[bool, str]:
    """`ros2 param set /segmenter NAME VALUE`: (successful, reason)."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    (result,) = call(tester, SetParameters, f"{node}/set_parameters", request).results
    return result.successful, result.reason


def dump_parameters(tester: Any, node: str = "/segmenter") -> dict:
    """`ros2 param dump /segmenter`: list, get, and nest the dotted names into a params file's document."""
    from rcl_interfaces.srv import GetParameters, ListParameters
    from rclpy.parameter import parameter_value_to_python

    listed = call(tester, ListParameters, f"{node}/list_parameters", ListParameters.Request(), tries=4)
    names = listed.result.names
    request = GetParameters.Request(names=names)
    values = call(tester, GetParameters, f"{node}/get_parameters", request, tries=4).values
    params: dict = {}
    for name, value in zip(names, values, strict=True):  # rclpy answers no values if one is unset
        python = parameter_value_to_python(value)
        python = python if isinstance(python, (str, bool, int, float)) or python is None else list(python)
        branch = params
        *path, leaf = name.split(".")
        for part in path:
            branch = branch.setdefault(part, {})
        branch[leaf] = python
    return {node: {"ros__parameters": params}}
