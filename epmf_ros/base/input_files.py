"""Input paths, checked before they are read: a missing file and a folder where a file belongs are told
apart."""

from __future__ import annotations

from pathlib import Path

from epmf_ros.base.errors import InputError


def existing_file(path: str | Path, what: str) -> Path:
    """`path` as a Path when it is a file; an InputError saying it is missing or a folder (`what`: rig
    file)."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a folder, not a {what}")
    if not path.is_file():
        raise InputError(f"{path}: {what} not found")
    return path
