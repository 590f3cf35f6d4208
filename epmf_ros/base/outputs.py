"""Output paths, checked before the work starts (image_files.write_image checks that it wrote).

A command that cannot put its result where it was told must say so at once, in one line, and leave nothing
half-written: not after an hour of evaluation, and not with "wrote" printed over a file that never came.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from epmf_ros.base.errors import InputError


def output_folder(path: str | Path, option: str, new: bool = False, empty: bool = False) -> Path:
    """A folder the command will create or fill (`new`: it must not exist yet, as a bag's; `empty`: it may
    exist but hold nothing, so no earlier result is overwritten)."""
    path = Path(path)
    if new and path.exists():
        raise InputError(f"{option} {path}: exists already; choose a new folder")
    if path.exists() and not path.is_dir():
        raise InputError(f"{option} {path}: is a file, not a folder")
    if empty and path.is_dir() and any(path.iterdir()):
        raise InputError(f"{option} {path}: holds files already; choose a new or empty folder")
    _check_writable(path, option)
    return path


def output_file(path: str | Path, option: str) -> Path:
    """A file the command will write (replacing an older one), in a folder it may create."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{option} {path}: is a folder, expected a file name")
    _check_writable(path.parent, option, path)
    return path


def _check_writable(folder: Path, option: str, shown: Path | None = None) -> None:
    """The nearest existing folder at or above `folder` takes a new file: tried, not guessed from the mode
    bits, since root passes every permission check and still cannot write /proc or a read-only mount."""
    shown = folder if shown is None else shown
    existing = folder
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise InputError(f"{option} {shown}: {existing} is a file, not a folder")
    try:
        handle, probe = tempfile.mkstemp(prefix=".epmf-write-check-", dir=existing)
    except OSError as error:
        raise InputError(f"{option} {shown}: cannot write in {existing} ({error.strerror})") from None
    os.close(handle)
    os.unlink(probe)
