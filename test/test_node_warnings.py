"""The node sends Python's warnings to its throttled ROS log while it exists, and gives the process its own
`warnings.showwarning` back when it is destroyed (a library that makes and destroys nodes keeps its hook)."""

from __future__ import annotations

import os
import random
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

SCRIPT = """
import warnings
import rclpy
from epmf_ros.ros.node import Segmenter

def own(message, category, filename, lineno, file=None, line=None):
    pass

warnings.showwarning = own
rclpy.init()
first = Segmenter(managed=True)
second = Segmenter(managed=True)
print("installed", warnings.showwarning is not own)
second.destroy_node()
first.destroy_node()
print("restored", warnings.showwarning is own)
rclpy.shutdown()
"""


def test_destroying_the_node_restores_the_process_warning_hook():
    path = os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))  # this tree's epmf_ros
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(101, 200)),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONPATH=path)
    done = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, cwd=REPO,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert "installed True" in done.stdout, done.stdout
    assert "restored True" in done.stdout, done.stdout
