"""Atomic file writes: a temporary file beside the target, then a rename.

An interrupted write (a killed study, a full disk) keeps any earlier file intact, so a
reader never sees half a run file, scene or table.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path


def atomic_replace(path: str | Path, write_temp: Callable[[Path], object]) -> None:
    """Write `path` by calling write_temp(temporary path) and renaming the result over it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write_temp(Path(tmp))
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; a run file is for everyone to read
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_replace(path, lambda tmp: tmp.write_text(text))
