"""How the `segmenter` process starts, before any DDS traffic: a usage line for --help or no arguments, and a
params file whose values ROS 2 cannot type stopped with the one line (exit 2) any other bad rig gets."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from . import node_clients as nc
from .conftest import CONFIG, REPO

SEGMENTER = Path(sys.executable).parent / "segmenter"


def segmenter(*argv: str) -> subprocess.CompletedProcess:
    if not SEGMENTER.exists():
        pytest.skip(f"{SEGMENTER} not installed")
    env = dict(os.environ, ROS_DOMAIN_ID=str(nc.random_domain(1, 100)),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return subprocess.run([str(SEGMENTER), *argv], capture_output=True, text=True, env=env, timeout=60, cwd=REPO)


def test_help_prints_the_usage_and_exits_0():
    result = segmenter("--help")
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("usage: segmenter --ros-args --params-file ")
    assert "cameras: missing" not in result.stdout + result.stderr


def test_no_arguments_prints_the_usage_line_and_exits_2():
    result = segmenter()
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert lines[0].startswith("usage: segmenter --ros-args --params-file ")
    assert lines[-1].startswith("segmenter: error: ") and "--params-file" in lines[-1]
    assert "cameras: missing" not in result.stderr


@pytest.mark.parametrize("key, value, words", [
    ("cameras", [], "cameras: at least one camera is needed"),
    ("model.providers", [], "model.providers: an empty list"),
])
def test_an_empty_list_in_a_params_file_names_the_key_and_the_file(tmp_path, key, value, words):
    document = yaml.safe_load((CONFIG / "synthetic.yaml").read_text())
    section = document["segmenter"]["ros__parameters"]
    *parents, leaf = key.split(".")
    for name in parents:
        section = section[name]
    section[leaf] = value
    rig = tmp_path / "rig.yaml"
    rig.write_text(yaml.safe_dump(document))
    result = segmenter("--ros-args", "--params-file", str(rig))
    assert result.returncode == 2, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith(f"segmenter: error: {rig}: ") and words in line


def test_an_empty_list_given_with_minus_p_names_the_key():
    result = segmenter("--ros-args", "--params-file", str(CONFIG / "synthetic.yaml"), "-p", "cameras:=[]")
    assert result.returncode == 2, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert line == "segmenter: error: -p cameras:=[]: at least one camera is needed"


@pytest.mark.parametrize("remap, node", [("__ns:=/car1", "/car1/segmenter"), ("__node:=seg_front", "/seg_front")])
def test_a_file_keyed_for_another_node_name_says_how_to_key_it(remap, node):
    """Defect 6: `-r __ns:=/car1` with the shipped file (keyed `segmenter:`) said `cameras: missing`."""
    rig = CONFIG / "synthetic.yaml"
    result = segmenter("--ros-args", "--params-file", str(rig), "-r", remap)
    assert result.returncode == 2, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith(f"segmenter: error: {rig}: no section for node {node}") and "cameras" not in line
    assert f"key it `/**:` (every node) or `{node}:`" in line, line


def test_relative_paths_are_taken_from_where_they_were_given(tmp_path):
    """Issue 33, defect 5; issue 36, item 1: a second params file elsewhere does not move the first's
    model.path, and a `-p model.path:=` is the working directory's (here, the repository)."""
    over = tmp_path / "over.yaml"
    over.write_text(yaml.safe_dump({"segmenter": {"ros__parameters": {"sync": {"slop": 0.08}}}}))
    result = segmenter("--ros-args", "--params-file", str(CONFIG / "synthetic.yaml"), "--params-file", str(over),
                       "-p", "model.path:=models/no_such_model.onnx")
    assert result.returncode == 2, result.stderr
    (line,) = result.stderr.strip().splitlines()
    missing = REPO / "models" / "no_such_model.onnx"
    assert line == f"segmenter: error: -p model.path: model.path: file not found: {missing}", line
    result = segmenter("--ros-args", "--params-file", str(CONFIG / "synthetic.yaml"), "--params-file", str(over),
                       "-p", "model.path:=models")
    assert result.stderr.strip().endswith(f"{REPO / 'models'}: is a folder, not a model file"), result.stderr


def test_a_second_params_file_elsewhere_does_not_move_the_first_files_model_path(tmp_path):
    over = tmp_path / "over.yaml"
    over.write_text(yaml.safe_dump({"segmenter": {"ros__parameters": {"sync": {"slop": 5.0}}}}))
    result = segmenter("--ros-args", "--params-file", str(CONFIG / "synthetic.yaml"), "--params-file", str(over))
    assert result.returncode == 2, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert "model.path" not in line and "sync.slop" in line, line  # the model was found; the bad value named
