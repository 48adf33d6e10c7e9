"""Run independent solver runs in parallel, skipping what the store already holds.

`run_specs` runs every missing spec, each in its own process: a local
``ProcessPoolExecutor`` (spawn context, one worker per core by default) or,
with ``scheduler``, a dask.distributed cluster (an address, or ``"local"`` for
a LocalCluster started here). With progress on, an overall bar counts the
runs; in the local pool each running run also shows its own bar (simulated
time, named by its label) on its worker's line below (mps.progress). Each
finished run is written atomically by its worker, so a study that is killed
keeps everything that finished and a rerun does only what is missing. A
solver exception is recorded next to the would-be run file
(``<file>.failed.json``) and returned, never raised, so a stability study can
classify it.

Solvers are looked up in `SOLVERS` (name -> function(scene, options, path) ->
Dataset), which holds one such function per solver of the registry
(comparisons.solvers), calling it by its layout; `register_solver` adds one
(tests register a cheap fake). An MPS run from arrangement "relaxed" needs that
arrangement stored: a missing one is made here, in this process and once per
particle count and box, before any run is dispatched.
"""

from __future__ import annotations

import functools
import multiprocessing
import os
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import xarray as xr
from tqdm import tqdm

from comparisons import solvers as registry
from comparisons.store import (
    FAILURE_SUFFIX,
    RunSpec,
    RunSpecError,
    RunStore,
    failure_path,
    run_key,
    write_failure_record,
)
from mps import progress as progress_bars
from mps.driver import RunStopped, lastgood_path
from mps.io import write_run
from mps.scene import Scene

SolverFunction = Callable[[Scene, dict[str, Any], Path], xr.Dataset]
Job = tuple[str, RunSpec, Path, SolverFunction]  # run key, spec, file to write, solver


class ExecutorError(ValueError):
    """Bad executor input (unknown solver, scheduler or worker count)."""


# --------------------------------------------------------------------------- solvers


def _solve_particles(solver: str, scene: Scene, options: dict[str, Any], path: Path) -> xr.Dataset:
    from mps.options import MPSOptions
    from mps.run import checkpoint_path

    # The run function writes `path` itself (the executor then rewrites it with the run
    # key), keeps its last good state beside it on a blow-up, and resumes from its
    # checkpoint there if a killed study left one (the path holds the key, so the
    # checkpoint is for this very run).
    return registry.run_function(solver)(
        scene,
        MPSOptions.from_dict(options),
        out=path,
        progress=progress_bars.run_progress(),
        resume=checkpoint_path(path).exists(),
    )


def _grid_of(scene: Scene, options: dict[str, Any]) -> tuple[int, int]:
    from reference.grid import parse_grid

    if "grid" not in options:
        raise RunSpecError(
            "options.grid: required for a grid solver, e.g. {'grid': 200} or {'grid': [200, 200]}"
        )
    grid = options.pop("grid")
    if isinstance(grid, (list, tuple)):
        if len(grid) != 2:
            raise RunSpecError(f"options.grid = {grid!r}: give N or [nx, ny]")
        return parse_grid(f"{int(grid[0])}x{int(grid[1])}", scene)
    return parse_grid(grid, scene)


def _solve_grid(solver: str, scene: Scene, options: dict[str, Any], path: Path) -> xr.Dataset:
    options = dict(options)
    grid = _grid_of(scene, options)
    run = registry.run_function(solver)
    progress = progress_bars.run_progress()
    if options:
        return run(scene, grid, progress=progress, options=options)
    return run(scene, grid, progress=progress)


_SOLVE_BY_LAYOUT = {registry.PARTICLES: _solve_particles, registry.GRID: _solve_grid}

# Solver functions by name: one per registered solver, plus any `register_solver` adds.
# Each is a module-level function (or a partial of one) so that it can be sent to a
# worker process by reference.
SOLVERS: dict[str, SolverFunction] = {
    name: functools.partial(_SOLVE_BY_LAYOUT[solver.layout], name)
    for name, solver in registry.SOLVERS.items()
}


def register_solver(name: str, function: SolverFunction) -> None:
    """Add (or replace) a solver: function(scene, options, path) -> run Dataset."""
    if not isinstance(name, str) or not name:
        raise ExecutorError(f"solver name = {name!r}: must be a non-empty string")
    if not callable(function):
        raise ExecutorError(f"solver {name}: {function!r} is not callable")
    SOLVERS[name] = function


def _solver_function(name: str) -> SolverFunction:
    try:
        return SOLVERS[name]
    except KeyError:
        raise ExecutorError(
            f"solver = {name!r}: not a registered solver; registered: {', '.join(SOLVERS)}"
        ) from None


def _make_missing_arrangements(
    specs: Iterable[RunSpec], store: RunStore, retry_failed: bool, progress: bool
) -> dict[int, tuple[BaseException, str, float]]:
    """Make each relaxed arrangement that MPS specs ask for and that is not stored, once.

    Before the run keys are taken, since a run that starts from an arrangement is keyed on
    that file's content; and here rather than in the workers, since runs of the same count
    would otherwise each make the same arrangement at the same time. A spec whose run
    already failed with an exception is left alone unless `retry_failed`. Returns, by
    position in `specs`, the exception, traceback and wall time of each making that failed:
    it fails the runs that need it, recorded as their own exception would be.
    """
    from mps.arrangements import arrangement_file, relaxed_count
    from mps.options import MPSOptions

    made: dict[tuple[float, float, int], tuple[BaseException, str, float] | None] = {}
    failed: dict[int, tuple[BaseException, str, float]] = {}
    for index, spec in enumerate(specs):
        solver = registry.SOLVERS.get(spec.solver)
        if solver is None or solver.layout != registry.PARTICLES:
            continue  # a registered fake, or a grid solver: no particle arrangement
        if spec.options.get("arrangement") != "relaxed":
            continue
        try:
            scene = spec.scene_object()
            options = MPSOptions.from_dict(spec.options)
            request = (scene.Lx, scene.Ly, relaxed_count(scene, options))
            missing = not arrangement_file(scene, options).exists()
        except ValueError:
            continue  # bad input: the run reports it itself, in its worker
        if not missing:
            continue
        failure = store.failure(spec)
        if failure is not None and failure["kind"] == "exception" and not retry_failed:
            continue  # reused as it is by run_specs
        if request not in made:
            # Only now: making one runs MPS, whose modules this process need not load.
            from comparisons.relaxation import ensure_relaxed_arrangement

            started = time.perf_counter()
            try:
                ensure_relaxed_arrangement(scene, options, progress=progress)
                made[request] = None
            except Exception as exc:  # recorded for each run that needs it, not raised
                trace = traceback.format_exc(limit=20)
                made[request] = (exc, trace, time.perf_counter() - started)
        if made[request] is not None:
            failed[index] = made[request]
    return failed


# --------------------------------------------------------------------------- one run


def execute_spec(
    spec: RunSpec,
    path: str | Path,
    *,
    store_key: str | None = None,
    solver: SolverFunction | None = None,
    progress: bool = False,
) -> Path:
    """Run one spec and write its file atomically to `path`; returns the path written.

    On a solver exception, writes ``<path>.failed.json`` (error text, traceback,
    wall time, and the last good state if the solver left one beside `path`) and returns that
    path instead. `store_key` is the key stamped into the file (default: the
    store key of `spec`); `solver` overrides the registry lookup. With
    `progress`, the built-in solvers show their run bar (mps.progress.run_bar),
    named by the spec's label.
    """
    path = Path(path)
    key = store_key if store_key is not None else run_key(spec)
    function = solver if solver is not None else _solver_function(spec.solver)
    started = time.perf_counter()
    try:
        with progress_bars.executing(spec.label, progress=progress):
            ds = function(spec.scene_object(), dict(spec.options), path)
        if not isinstance(ds, xr.Dataset):
            raise TypeError(f"solver {spec.solver} returned {type(ds).__name__}, not a Dataset")
        ds = ds.assign_attrs(
            run_key=key,
            run_label=spec.label,
            run_wall_time=time.perf_counter() - started,
        )
        write_run(ds, path)
    except Exception as exc:  # recorded for the study to classify, not raised
        extra: dict[str, Any] = {"traceback": traceback.format_exc(limit=20)}
        last_good = lastgood_path(path)
        if last_good.exists():
            extra["last_good_state"] = str(last_good)
        for name in ("step", "time", "reason"):  # e.g. a safety stop's details
            if hasattr(exc, name):
                extra[name] = getattr(exc, name)
        extra = {k: v for k, v in extra.items() if _plain(v)}
        if isinstance(exc, RunStopped):  # errors as data: the stop's fields, as they are
            extra["stop"] = exc.to_record()
        return write_failure_record(
            path,
            key,
            spec,
            f"{type(exc).__name__}: {exc}",
            kind="exception",
            wall_time=time.perf_counter() - started,
            **extra,
        )
    failure_path(path).unlink(missing_ok=True)
    return path


def _plain(value: Any) -> bool:
    return isinstance(value, (str, int, float, bool, type(None)))


# --------------------------------------------------------------------------- many runs


def _check_workers(workers: int | None) -> int:
    if workers is None:
        return os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ExecutorError(f"workers = {workers!r}: must be an integer >= 1")
    return workers


# MPS option sets whose Numba kernels a pool worker compiles (or loads from the cache)
# before its first run, so that no run's recorded wall and CPU times include compilation.
# Without it, in a fresh clone (cold cache) the first two hot_blob N = 2500 runs took
# 18 s instead of ~7 s, and the variants study's per-step costs of the seed's method were
# inflated by ~1.7x against every variant (make compare, 2026-12-15).
WARM_UP_OPTIONS: tuple[dict[str, Any], ...] = (
    {},
    {"viscosity": "explicit", "diffusion": "explicit"},
    {"gradient": "corrected", "shifting": "fickian"},
    {"gradient": "lsmps", "laplacian": "lsmps"},
    {"ppe_source": "hs"},
    {"ppe_source": "hs-ecs"},
    {"ppe_source": "mixed", "ppe_compressibility": 1.0},
)
WARM_UP_SOLVERS = tuple(name for name, s in registry.SOLVERS.items() if s.warm_up)


def warm_up_numba() -> float:
    """Compile (or load from the cache) every Numba kernel of MPS and the projection solver
    on tiny runs; return the seconds it took."""
    import time

    from mps.options import MPSOptions
    from mps.run import run_mps
    from mps.scene import load_scene
    from reference.projection import run_projection

    start = time.perf_counter()
    scene = load_scene("hot_blob")
    for changes in WARM_UP_OPTIONS:
        run_mps(scene, MPSOptions(particles=100, max_steps=2, **changes), progress=False)
    run_projection(scene.replace(end_time=1e-5, output_times=(0.0, 1e-5)), 16, progress=False)
    return time.perf_counter() - start


def _init_worker(lock: Any, slot_counter: Any, workers: int, warm_up: bool) -> None:
    progress_bars.init_pool_worker(lock, slot_counter, workers)
    if warm_up:
        warm_up_numba()


def _run_local(
    jobs: list[Job], workers: int, progress: bool
) -> Iterator[tuple[str, Path | BaseException]]:
    context = multiprocessing.get_context("spawn")
    workers = min(workers, len(jobs))
    # One write lock for the bars of every process (as tqdm documents for
    # multiprocessing); each worker takes its own line below the overall bar.
    lock, lock_before = context.RLock(), tqdm.get_lock()
    tqdm.set_lock(lock)
    try:
        with ProcessPoolExecutor(
            max_workers=workers,
            mp_context=context,
            initializer=_init_worker,
            initargs=(
                lock,
                context.Value("i", 0),
                workers,
                any(spec.solver in WARM_UP_SOLVERS for _, spec, _, _ in jobs),
            ),
        ) as pool:
            futures = {
                pool.submit(
                    execute_spec, spec, path, store_key=key, solver=fn, progress=progress
                ): key
                for key, spec, path, fn in jobs
            }
            for future in as_completed(futures):
                try:
                    yield futures[future], future.result()
                except Exception as exc:  # the worker process died or could not start
                    yield futures[future], exc
    finally:
        tqdm.set_lock(lock_before)


def _run_dask(
    jobs: list[Job], scheduler: str, workers: int
) -> Iterator[tuple[str, Path | BaseException]]:
    try:
        from dask.distributed import Client, LocalCluster
        from dask.distributed import as_completed as dask_completed
    except ImportError:
        raise ExecutorError(
            f"scheduler = {scheduler!r}: needs dask.distributed "
            "(pip install 'mpsbench[distributed]')"
        ) from None
    cluster = None
    try:
        if scheduler == "local":
            cluster = LocalCluster(
                n_workers=min(workers, len(jobs)),
                threads_per_worker=1,
                processes=True,
                dashboard_address=":0",  # any free port: never clash with a running cluster
            )
            client = Client(cluster)
        else:
            try:
                client = Client(scheduler, timeout="20s")
            except OSError as exc:
                raise ExecutorError(
                    f"scheduler = {scheduler!r}: cannot connect to a Dask scheduler ({exc})"
                ) from None
        try:
            futures = {
                client.submit(execute_spec, spec, path, store_key=key, solver=fn, pure=False): key
                for key, spec, path, fn in jobs
            }
            for future in dask_completed(list(futures)):
                try:
                    yield futures[future], future.result()
                except Exception as exc:  # e.g. KilledWorker
                    yield futures[future], exc
        finally:
            client.close()
    finally:
        if cluster is not None:
            cluster.close()


def run_specs(
    specs: Iterable[RunSpec],
    *,
    store: RunStore,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    retry_failed: bool = False,
    make_missing: bool = True,
) -> list[Path]:
    """Run what is missing from `store`; returns, per spec in order, the file that holds it.

    That is the run file for a run that is stored or finished, or its
    ``.failed.json`` record for one that failed. Runs with a matching run file
    are skipped; so are runs whose solver raised before (same key), unless
    `retry_failed`. Runs lost with their worker process are retried next time.

    With `progress`, an overall bar on stderr counts the runs; in the local
    pool every running run shows its own bar below it (simulated time out of
    the end time, named by the spec's label). With a Dask `scheduler` only the
    overall bar is shown and the runs are quiet: Dask workers share no bar
    lock or terminal line with this process. A relaxed arrangement that a run
    to do needs is made first, here, with its own bar when `progress`.
    """
    specs = list(specs)
    for spec in specs:
        if not isinstance(spec, RunSpec):
            raise ExecutorError(f"specs: {spec!r} is not a RunSpec")
        _solver_function(spec.solver)
    workers = _check_workers(workers)
    if scheduler is not None and not (isinstance(scheduler, str) and scheduler):
        raise ExecutorError(f"scheduler = {scheduler!r}: give an address or 'local'")
    unmade = (
        _make_missing_arrangements(specs, store, retry_failed, progress) if make_missing else {}
    )
    keys = [store.key(spec) for spec in specs]
    done: dict[str, Path] = {}
    jobs: dict[str, Job] = {}
    for index, (key, spec) in enumerate(zip(keys, specs)):
        if key in done or key in jobs:
            continue  # the same run asked for twice: run it once
        path = store.path_for(spec)
        failure = store.failure(spec)
        if store.has(spec):
            done[key] = path
        elif failure is not None and failure["kind"] == "exception" and not retry_failed:
            done[key] = store.failure_path_for(spec)
        elif index in unmade:
            exc, trace, wall_time = unmade[index]
            done[key] = write_failure_record(
                path,
                key,
                spec,
                f"{type(exc).__name__}: {exc}",
                kind="exception",
                wall_time=wall_time,
                traceback=trace,
            )
        elif not make_missing:
            done[key] = store.record_not_made(spec, NOT_MADE_ERROR)
        else:
            jobs[key] = (key, spec, path, _solver_function(spec.solver))
    total = len(done) + len(jobs)
    with tqdm(
        total=total,
        initial=len(done),
        desc="runs",
        unit="run",
        disable=not progress,
        file=sys.stderr,
    ) as bar:
        if jobs:
            job_list = list(jobs.values())
            results = (
                _run_local(job_list, workers, progress)
                if scheduler is None
                else _run_dask(job_list, scheduler, workers)
            )
            for key, outcome in results:
                _, spec, path, _ = jobs[key]
                if isinstance(outcome, BaseException):
                    outcome = write_failure_record(
                        path,
                        key,
                        spec,
                        f"{type(outcome).__name__}: {outcome}",
                        kind="worker-died",
                    )
                done[key] = outcome
                bar.update(1)
    return [done[key] for key in keys]


NOT_MADE_ERROR = (
    "not made: the run store holds no run for it and this report was rendered from the store "
    "alone (`mpsbench compare --from-store`); `make compare` without it makes the run"
)


def is_failure(path: str | Path) -> bool:
    """True if a path returned by `run_specs` is a failure record, not a run file."""
    return str(path).endswith(FAILURE_SUFFIX)


def outcomes(paths: Iterable[str | Path]) -> dict[Path, bool]:
    """For each path returned by `run_specs`: True for a run file, False for a failure record."""
    return {Path(p): not is_failure(p) for p in paths}
