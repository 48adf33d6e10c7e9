"""Where a result came from: code version, solver-code hash, library versions, machine."""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import platform
import subprocess
from pathlib import Path

PACKAGE_ROOT = Path(__file__).resolve().parent.parent
LIBRARIES = ("numpy", "scipy", "numba", "fipy", "py-pde", "xarray", "netCDF4", "pyamg")

# The source packages whose code decides each solver's numbers. A change to any
# file in them makes stored runs of that solver stale.
SOLVER_SOURCES = {
    "mps": ("mps",),
    "projection": ("reference", "mps/scene.py"),
    "fipy": ("reference", "mps/scene.py"),
    "pypde": ("reference", "mps/scene.py"),
}


@functools.cache
def code_version() -> str:
    """The git commit (with -dirty) of the checkout, or the installed package version."""
    try:
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--abbrev=12"],
            cwd=PACKAGE_ROOT,
            capture_output=True,
            text=True,
            timeout=10,
        )
        if out.returncode == 0 and out.stdout.strip():
            return "git:" + out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    try:
        return "mpsbench " + importlib.metadata.version("mpsbench")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


@functools.cache
def library_versions() -> dict[str, str]:
    versions = {}
    for lib in LIBRARIES:
        try:
            versions[lib] = importlib.metadata.version(lib)
        except importlib.metadata.PackageNotFoundError:
            versions[lib] = "not installed"
    return versions


@functools.cache
def solver_code_hash(solver: str) -> str:
    """SHA-256 over the source files that decide a solver's numbers."""
    digest = hashlib.sha256()
    for entry in SOLVER_SOURCES.get(solver.split(":")[0], ("mps", "reference")):
        root = PACKAGE_ROOT / entry
        # Code and shipped data (the relaxed arrangement) decide the numbers; scene TOML is in
        # every run key already, so built-in scene files are not hashed here.
        files = (
            [root]
            if root.is_file()
            else sorted(f for f in root.rglob("*") if f.suffix in (".py", ".nc") and f.is_file())
        )
        for f in files:
            digest.update(str(f.relative_to(PACKAGE_ROOT)).encode())
            digest.update(f.read_bytes())
    return digest.hexdigest()[:16]


def machine() -> str:
    import os

    cores = os.cpu_count()
    python = platform.python_version()
    return f"{platform.machine()} {platform.system()}, {cores} cores, Python {python}"


def provenance_attrs(solver: str) -> dict[str, str]:
    attrs = {
        "code_version": code_version(),
        "solver_code_hash": solver_code_hash(solver),
        "machine": machine(),
    }
    for lib, version in library_versions().items():
        attrs[f"version_{lib.replace('-', '_')}"] = version
    return attrs
