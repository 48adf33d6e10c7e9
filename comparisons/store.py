"""A content-addressed store of run files: a run is computed once and reused while valid.

A run is identified by its key: the SHA-256 of the scene (canonical TOML), the
options (JSON, sorted keys), the solver name and the hash of the code that
computes that solver's runs (`code_hash_of`: `mps.provenance.code_hash` of the
solver's entry modules, i.e. the content of their import closure and the data it
loads). Editing code outside that closure (the command line, a benchmark, a
study, the progress bar) or moving a file without changing the closure's content
keeps every stored run valid. The key is written into the run file (attribute
``run_key``); a file whose key does not match, e.g. after the solver's code
changed, is never reused. A failed run leaves a small JSON record
(``<file>.failed.json``) with the error text instead of a run file.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import xarray as xr

from comparisons.solvers import code_entry_modules, solver_names
from mps import provenance
from mps.io import atomic_write_text, json_default, read_run
from mps.scene import Scene, loads_scene

DEFAULT_ROOT = Path(__file__).resolve().parent.parent / "runs"
CHECKOUT = DEFAULT_ROOT.parent
FAILURE_SUFFIX = ".failed.json"
# "exception": the solver raised (deterministic: not retried unless asked);
# "worker-died": the worker process was lost (retried on the next call);
# "not-made": a report rendered from the store alone found no run (`RunStore.record_not_made`;
# kept apart from the store's records, so that it never stands for the run).
FAILURE_KINDS = ("exception", "worker-died", "not-made")
NOT_MADE_DIR = "not-made"


class RunSpecError(ValueError):
    """A run specification is invalid: the message names the field and what is allowed."""


class MissingRunError(LookupError):
    """The store holds no valid run file for a specification."""


def options_json(options: Mapping[str, Any]) -> str:
    """The options as canonical JSON (sorted keys, compact)."""
    try:
        return json.dumps(
            dict(options), sort_keys=True, separators=(",", ":"), default=json_default
        )
    except (TypeError, ValueError) as exc:
        raise RunSpecError(f"options = {options!r}: must be JSON-serialisable ({exc})") from None


@dataclass(frozen=True, eq=False)
class RunSpec:
    """One run: which solver, on which scene, with which options.

    `scene` is a Scene or its TOML text; `options` is MPSOptions.to_dict() for
    "mps", or {"grid": ..., **solver options} for grid solvers. `label` names
    the run for people and is not part of its identity.
    """

    solver: str
    scene: Scene | str
    options: Mapping[str, Any] = field(default_factory=dict)
    label: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.solver, str) or not self.solver:
            raise RunSpecError(f"solver = {self.solver!r}: must be a solver name such as 'mps'")
        if not isinstance(self.scene, (Scene, str)):
            raise RunSpecError(
                f"scene = {type(self.scene).__name__}: must be an mps.scene.Scene or its TOML text"
            )
        if not isinstance(self.options, Mapping):
            raise RunSpecError(f"options = {self.options!r}: must be a mapping (dict)")
        options_json(self.options)  # fail now, not in a worker

    @property
    def scene_toml(self) -> str:
        """The scene as canonical TOML (so layout differences of a text do not change the key)."""
        return _canonical_toml(self.scene)

    def scene_object(self) -> Scene:
        return self.scene if isinstance(self.scene, Scene) else loads_scene(self.scene)

    @property
    def options_json(self) -> str:
        return options_json(self.options)

    @property
    def scene_name(self) -> str:
        return self.scene_object().name

    def describe(self) -> dict[str, Any]:
        return {
            "solver": self.solver,
            "label": self.label,
            "scene_name": self.scene_name,
            "options": json.loads(self.options_json),
        }

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, RunSpec):
            return NotImplemented
        return (self.solver, self.scene_toml, self.options_json) == (
            other.solver,
            other.scene_toml,
            other.options_json,
        )

    def __hash__(self) -> int:
        return hash((self.solver, self.scene_toml, self.options_json))


def _canonical_toml(scene: Scene | str) -> str:
    return (scene if isinstance(scene, Scene) else loads_scene(scene)).to_toml()


# What a run's key holds for an arrangement given as a file path: the file's content is keyed
# by its SHA-256 beside it (canonical_options).
FILE_ARRANGEMENT = "file"


def canonical_options(solver: str, options: Mapping[str, Any], scene: Scene) -> str:
    """The options as they decide the run of `scene`, as canonical JSON.

    For "mps" the options are completed with MPSOptions' defaults (so {} and the
    full default dict are one run), and a run that starts from a file (a relaxed
    arrangement or a given run file) adds that file's SHA-256: a regenerated
    arrangement is a different run, and a missing one (None) is not the file it
    will become.
    """
    if solver != "mps":
        return options_json(options)
    from mps.arrangements import arrangement_file, arrangement_sha256
    from mps.options import MPSOptions

    try:
        resolved = MPSOptions.from_dict(dict(options))
    except ValueError as exc:
        raise RunSpecError(f"options of an mps run: {exc}") from None
    full = resolved.to_dict()
    try:
        starts_from_file = arrangement_file(scene, resolved) is not None
    except ValueError:
        starts_from_file = False  # no such arrangement in this box: the run says so itself
    if starts_from_file:
        full["arrangement_sha256"] = arrangement_sha256(scene, resolved)
        if resolved.arrangement_is_file:
            # A given file is its content, not where a checkout keeps it: with its path in
            # the key, a clone elsewhere remade the arrangement study's route-check runs
            # (mps/data/route_check/, found 2026-12-18), the same runs under other keys.
            full["arrangement"] = FILE_ARRANGEMENT
    return options_json(full)


def entry_modules(solver: str) -> tuple[str, ...]:
    """The modules whose import closure computes `solver`'s runs (the one place the store
    learns them): the solver registry's run entry for a registered solver; any other name
    (a solver registered at run time, e.g. in tests) gets all built-in entry modules (see
    mps.provenance.solver_entry_modules)."""
    if solver in solver_names():
        return code_entry_modules(solver)
    return provenance.solver_entry_modules(solver)


def code_hash_of(solver: str) -> str:
    """The code hash in `solver`'s run keys: mps.provenance.code_hash of its entry modules."""
    return provenance.code_hash(entry_modules(solver))


def run_key(spec: RunSpec, code_hash: Callable[[str], str] = code_hash_of) -> str:
    """SHA-256 of scene TOML, sorted options JSON, solver name and solver code hash."""
    digest = hashlib.sha256()
    options = canonical_options(spec.solver, spec.options, spec.scene_object())
    for part in (spec.scene_toml, options, spec.solver, code_hash(spec.solver)):
        digest.update(part.encode())
        digest.update(b"\0")  # a separator, so no two part lists hash alike
    return digest.hexdigest()


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "-" for c in text)[:60] or "run"


class RunStore:
    """Run files under `root`, one per key: root/<solver>/<scene>-<key[:20]>.nc."""

    def __init__(
        self,
        root: str | Path = DEFAULT_ROOT,
        *,
        code_hash: Callable[[str], str] = code_hash_of,
    ) -> None:
        self.root = Path(root)
        self.code_hash = code_hash

    def key(self, spec: RunSpec) -> str:
        return run_key(spec, self.code_hash)

    def path_for(self, spec: RunSpec) -> Path:
        return self.root / _slug(spec.solver) / f"{_slug(spec.scene_name)}-{self.key(spec)[:20]}.nc"

    def failure_path_for(self, spec: RunSpec) -> Path:
        return failure_path(self.path_for(spec))

    def stored_key(self, path: Path) -> str | None:
        """The run_key attribute of a run file, or None if it is missing or unreadable."""
        if not path.is_file():
            return None
        try:
            with xr.open_dataset(path, engine="netcdf4") as ds:
                return ds.attrs.get("run_key")
        except (OSError, ValueError):
            return None

    def has(self, spec: RunSpec) -> bool:
        """True if the run file exists and was made for exactly this key."""
        return self.stored_key(self.path_for(spec)) == self.key(spec)

    def get(self, spec: RunSpec) -> xr.Dataset:
        if not self.has(spec):
            failure = self.failure(spec)
            detail = f"; it failed: {failure['error']}" if failure else ""
            raise MissingRunError(
                f"no stored run for {spec.solver} {spec.label or spec.scene_name} "
                f"(key {self.key(spec)[:20]}) under {self.root}{detail}"
            )
        return read_run(self.path_for(spec))

    def failure(self, spec: RunSpec) -> dict[str, Any] | None:
        """The failure record of this key, or None."""
        path = self.failure_path_for(spec)
        if not path.is_file():
            return None
        try:
            record = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            return None
        return record if record.get("run_key") == self.key(spec) else None

    def record_failure(
        self, spec: RunSpec, error: str, *, kind: str, wall_time: float | None = None, **extra: Any
    ) -> Path:
        """Write the failure record atomically; `kind` is "exception" or "worker-died"."""
        return write_failure_record(
            self.path_for(spec),
            self.key(spec),
            spec,
            error,
            kind=kind,
            wall_time=wall_time,
            **extra,
        )

    def clear_failure(self, spec: RunSpec) -> None:
        self.failure_path_for(spec).unlink(missing_ok=True)

    def record_not_made(self, spec: RunSpec, why: str) -> Path:
        """Record that a render from the store alone found no run for `spec` (`why` says
        how to make it); the record goes under ``<root>/not-made/``, never where the run's
        own failure record would, so the run is still made by the next render that runs."""
        path = self.root / NOT_MADE_DIR / self.path_for(spec).relative_to(self.root)
        return write_failure_record(path, self.key(spec), spec, why, kind="not-made")

    def not_made_records(self) -> list[Path]:
        """The not-made records of renders from the store alone (see `record_not_made`)."""
        return sorted((self.root / NOT_MADE_DIR).glob(f"*/*{FAILURE_SUFFIX}"))

    def clear_not_made(self) -> None:
        """Forget earlier renders' not-made records (a render from the store starts here)."""
        for path in self.not_made_records():
            path.unlink(missing_ok=True)


def checkout_relative(text: str) -> str:
    """`text` with this checkout's own location taken off the paths in it: the report names
    a run file of the default store as ``runs/mps/<scene>-<key>.nc``, so that a clone in
    another folder, with the same code and so the same keys, writes the same report."""
    return text.replace(f"{CHECKOUT}/", "")


def failure_path(path: str | Path) -> Path:
    """Where the failure record of the run file `path` goes."""
    path = Path(path)
    return path.with_name(path.name + FAILURE_SUFFIX)


def write_failure_record(
    path: str | Path,
    key: str,
    spec: RunSpec,
    error: str,
    *,
    kind: str,
    wall_time: float | None = None,
    **extra: Any,
) -> Path:
    """Record atomically that the run for `path` failed; returns the record's path."""
    if kind not in FAILURE_KINDS:
        raise ValueError(f"kind = {kind!r}: allowed: {', '.join(FAILURE_KINDS)}")
    record = {
        "run_key": key,
        "kind": kind,
        "error": error,
        "wall_time": None if wall_time is None or not math.isfinite(wall_time) else wall_time,
        **spec.describe(),
        **extra,
    }
    target = failure_path(path)
    atomic_write_text(target, json.dumps(record, indent=2, default=json_default) + "\n")
    return target
