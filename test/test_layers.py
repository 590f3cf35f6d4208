"""The folders are the architecture: each package's face (its __init__ docstring) says what it may import,
and these tests read every import statement of the package, lazy ones inside functions included, so an
arrow against the rules, or a loop between two modules, fails here and not in a reader's head."""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

from .conftest import REPO

PACKAGE = REPO / "epmf_ros"

# Which of epmf_ros's packages each may import (itself always). tools/ is absent from every list.
ALLOWED = {
    "base": set(),
    "core": {"base"},
    "datasets": {"base", "core"},
    "sim": {"base", "core"},
    "ros": {"base", "core", "datasets", "sim"},  # sim_bag.py writes the simulator's frames as bags
    "nn": {"base", "core", "datasets", "sim"},
    "evaluation": {"base", "core", "datasets", "ros"},
    "tools": {"base", "core", "datasets", "ros", "nn", "sim", "evaluation"},
}
ROS_MODULES = {"rclpy", "rosbags", "sensor_msgs", "std_msgs", "builtin_interfaces", "diagnostic_msgs",
               "geometry_msgs", "nav_msgs", "rosgraph_msgs", "lifecycle_msgs", "rcl_interfaces"}
TORCH_MODULES = {"torch"}
COMMAND_MAY_ALSO_IMPORT = {"ros"}  # a subsystem's own command (its cli.py) writes and reads bags


def module_name(path: Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(path): path for path in sorted(PACKAGE.rglob("*.py"))}


def imports(path: Path) -> Iterator[str]:
    """Every module an import statement of `path` names, absolute, at any depth of the file."""
    package = module_name(path) if path.name == "__init__.py" else module_name(path).rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            yield base
            yield from (f"{base}.{alias.name}" for alias in node.names)


def layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 2 and parts[0] == "epmf_ros" else None


def test_the_package_top_level_holds_only_subpackages():
    assert sorted(p.name for p in PACKAGE.glob("*.py")) == ["__init__.py"]
    assert {p.name for p in PACKAGE.iterdir() if p.is_dir() and p.name != "__pycache__"} == set(ALLOWED)


def test_each_package_says_what_it_is_and_what_it_may_import():
    for name in ALLOWED:
        assert ast.get_docstring(ast.parse((PACKAGE / name / "__init__.py").read_text())), name


@pytest.mark.parametrize("name", sorted(ALLOWED))
def test_a_package_imports_only_the_packages_its_face_allows(name):
    wrong = []
    for module, path in modules().items():
        if layer(module) != name:
            continue
        for target in imports(path):
            other = layer(target)
            allowed = ALLOWED[name] | (COMMAND_MAY_ALSO_IMPORT if module.endswith(".cli") else set())
            if other is not None and other != name and other not in allowed:
                wrong.append(f"{path.relative_to(REPO)} imports {target}")
    assert not wrong, "\n".join(wrong)


def test_ros_only_under_ros_and_torch_only_under_nn_and_sim():
    wrong = []
    for module, path in modules().items():
        for target in imports(path):
            root = target.split(".")[0]
            if root in ROS_MODULES and layer(module) != "ros":
                wrong.append(f"{path.relative_to(REPO)} imports {target}")
            if root in TORCH_MODULES and layer(module) not in {"nn", "sim"}:
                wrong.append(f"{path.relative_to(REPO)} imports {target}")
    assert not wrong, "\n".join(wrong)


def test_no_import_cycle_between_modules():
    known = modules()
    graph = {module: {t for t in imports(path) if t in known and t != module and not known[t].name == "__init__.py"}
             for module, path in known.items()}
    done: set[str] = set()

    def visit(module: str, trail: list[str]) -> list[str] | None:
        if module in trail:
            return [*trail[trail.index(module):], module]
        if module in done:
            return None
        for target in sorted(graph[module]):
            cycle = visit(target, [*trail, module])
            if cycle:
                return cycle
        done.add(module)
        return None

    for module in sorted(graph):
        cycle = visit(module, [])
        assert cycle is None, " -> ".join(cycle)
