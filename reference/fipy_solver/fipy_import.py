"""Importing FiPy: lazily, with the scipy solvers, and without the caller's command line."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def _bare_argv() -> Iterator[None]:
    """FiPy parses sys.argv on import (--petsc, --cache, ...): hide the caller's arguments."""
    saved = sys.argv
    sys.argv = saved[:1]
    try:
        yield
    finally:
        sys.argv = saved


def import_fipy():
    """Import FiPy lazily with the scipy back-end and without the caller's command line."""
    if "fipy" in sys.modules:
        return sys.modules["fipy"]
    os.environ.setdefault("FIPY_SOLVERS", "scipy")
    with _bare_argv():
        import fipy
    return fipy
