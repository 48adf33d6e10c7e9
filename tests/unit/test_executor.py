"""Run store keys, skipping, failures, resume after a kill, and a Dask study."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from comparisons import executor
from comparisons.executor import (
    ExecutorError,
    execute_spec,
    is_failure,
    register_solver,
    run_specs,
)
from comparisons.store import MissingRunError, RunSpec, RunSpecError, RunStore, run_key
from mps.io import grid_dataset, read_run
from mps.scene import load_scene

SCENE = load_scene("hot_blob")
REPO = Path(__file__).resolve().parents[2]


def fake_solver(scene, options, path):
    """A cheap stand-in for a solver: logs each call, optionally sleeps or fails."""
    if "log" in options:
        with open(options["log"], "a") as log:
            log.write(f"{options.get('value')}\n")
    time.sleep(options.get("sleep", 0.0))
    if options.get("fail"):
        raise FloatingPointError(f"blew up at value {options.get('value')}")
    n = 4
    c = (np.arange(n) + 0.5) / n
    T = np.full((1, n, n), float(options.get("value", 0.0)))
    return grid_dataset(
        scene=scene,
        solver="fake",
        options=options,
        times=np.array([0.0]),
        x=c,
        y=c,
        fields={"T": T},
        t_diag=np.array([0.0]),
        diagnostics={"kinetic_energy": np.array([0.0])},
    )


@pytest.fixture(scope="module")
def in_process():
    """The address of an in-process Dask cluster (threads): cheap follow-up runs in tests."""
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0"
    ) as cluster:
        yield cluster.scheduler_address


@pytest.fixture(autouse=True)
def _fake_registered():
    register_solver("fake", fake_solver)
    yield
    executor.SOLVERS.pop("fake", None)


def fixed_hash(solver):
    return "code-v1"


def spec(value, log=None, **extra):
    options = {"value": value, **extra}
    if log is not None:
        options["log"] = str(log)
    return RunSpec("fake", SCENE, options, label=f"v{value}")


def calls(log):
    return sorted(log.read_text().split()) if log.exists() else []


# --------------------------------------------------------------------------- store


def test_key_depends_on_scene_options_solver_and_code():
    base = RunSpec("mps", SCENE, {"particles": 2500, "courant": 0.3})
    key = run_key(base, fixed_hash)
    assert key == run_key(
        RunSpec("mps", SCENE.to_toml(), {"courant": 0.3, "particles": 2500}, label="other label"),
        fixed_hash,
    )
    # MPS options are completed with their defaults: the full dict is the same run.
    from mps.options import MPSOptions

    full = MPSOptions(particles=2500, courant=0.3).to_dict()
    assert run_key(RunSpec("mps", SCENE, full), fixed_hash) == key
    changed = [
        RunSpec("mps", SCENE.replace(Ra=1e4), base.options),
        RunSpec("mps", SCENE, {"particles": 2500, "courant": 0.2}),
        RunSpec("projection", SCENE, base.options),
    ]
    assert all(run_key(s, fixed_hash) != key for s in changed)
    assert run_key(base, lambda s: "code-v2") != key
    # TOML layout (comments, order) does not change the key: it is canonicalised.
    assert run_key(RunSpec("mps", "# note\n" + SCENE.to_toml(), base.options), fixed_hash) == key


def test_key_of_a_file_arrangement_follows_the_file(tmp_path):
    arrangement = tmp_path / "relaxed_N2500.nc"
    arrangement.write_bytes(b"first")
    s = RunSpec("mps", SCENE, {"particles": 2500, "arrangement": str(arrangement)})
    before = run_key(s, fixed_hash)
    arrangement.write_bytes(b"regenerated")
    assert run_key(s, fixed_hash) != before


def test_spec_validation_names_the_field():
    with pytest.raises(RunSpecError, match="options = .*JSON"):
        RunSpec("mps", SCENE, {"f": object()})
    with pytest.raises(RunSpecError, match="scene = int"):
        RunSpec("mps", 3, {})
    with pytest.raises(RunSpecError, match="courant"):
        run_key(RunSpec("mps", SCENE, {"courant": 5.0}))
    with pytest.raises(ExecutorError, match="solver = 'nope': not a registered solver"):
        run_specs([RunSpec("nope", SCENE, {})], store=RunStore("/nonexistent"), progress=False)


def test_store_has_get_and_changed_code(tmp_path):
    store = RunStore(tmp_path, code_hash=fixed_hash)
    s = spec(1.0)
    assert not store.has(s)
    with pytest.raises(MissingRunError, match="no stored run for fake v1.0"):
        store.get(s)
    path = execute_spec(s, store.path_for(s), store_key=store.key(s))
    assert path == store.path_for(s) and store.has(s)
    assert float(store.get(s)["T"].max()) == 1.0
    # A changed solver code hash never reuses the stale file, even at the same path.
    changed = RunStore(tmp_path, code_hash=lambda solver: "code-v2")
    assert not changed.has(s)
    os.replace(path, changed.path_for(s))
    assert not changed.has(s)


def test_skips_stored_runs_and_records_failures(tmp_path, in_process):
    store = RunStore(tmp_path / "runs", code_hash=fixed_hash)
    log = tmp_path / "log"
    specs = [spec(1.0, log), spec(2.0, log, fail=True), spec(1.0, log)]  # one duplicate
    # Run the first one in-process beforehand: it must not run again.
    execute_spec(specs[0], store.path_for(specs[0]), store_key=store.key(specs[0]))
    mtime = store.path_for(specs[0]).stat().st_mtime_ns
    paths = run_specs(specs, store=store, workers=1, progress=False)
    assert paths[0] == paths[2] == store.path_for(specs[0])
    assert store.path_for(specs[0]).stat().st_mtime_ns == mtime
    assert is_failure(paths[1]) and not is_failure(paths[0])
    record = json.loads(paths[1].read_text())
    assert record["kind"] == "exception"
    assert record["error"] == "FloatingPointError: blew up at value 2.0"
    assert calls(log) == ["1.0", "2.0"]  # 1.0 in-process once, 2.0 in the pool once
    # A recorded solver failure is a result: not rerun unless asked.
    run_specs(specs, store=store, workers=1, progress=False)
    assert calls(log) == ["1.0", "2.0"]
    run_specs(specs, store=store, scheduler=in_process, progress=False, retry_failed=True)
    assert calls(log) == ["1.0", "2.0", "2.0"]


def crashing_solver(scene, options, path):
    os._exit(3)  # the worker process dies without a Python exception


def test_a_lost_worker_is_recorded_and_retried(tmp_path, in_process):
    register_solver("crash", crashing_solver)
    try:
        store = RunStore(tmp_path, code_hash=fixed_hash)
        s = RunSpec("crash", SCENE, {"value": 1.0})
        [path] = run_specs([s], store=store, workers=1, progress=False)
        record = json.loads(path.read_text())
        assert record["kind"] == "worker-died" and "BrokenProcessPool" in record["error"]
        register_solver("crash", fake_solver)  # "fixed": a lost worker is retried
        [path] = run_specs([s], store=store, scheduler=in_process, progress=False)
        assert path == store.path_for(s) and store.has(s)
        assert store.failure(s) is None  # the stale record is gone
    finally:
        executor.SOLVERS.pop("crash", None)


def test_resume_after_a_kill_runs_only_what_is_missing(tmp_path, in_process):
    root, log = tmp_path / "runs", tmp_path / "log"
    script = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_executor import fake_solver, spec, fixed_hash
        from comparisons.executor import register_solver, run_specs
        from comparisons.store import RunStore
        from pathlib import Path
        if __name__ == "__main__":
            register_solver("fake", fake_solver)
            specs = [spec(1.0, {str(log)!r}), spec(2.0, {str(log)!r}, sleep=60.0),
                     spec(3.0, {str(log)!r})]
            run_specs(specs, store=RunStore({str(root)!r}, code_hash=fixed_hash),
                      workers=1, progress=False)
        """
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    study = subprocess.Popen(
        [sys.executable, "-c", script], env=env, cwd=tmp_path, start_new_session=True
    )
    store = RunStore(root, code_hash=fixed_hash)
    specs = [spec(1.0, log), spec(2.0, log, sleep=60.0), spec(3.0, log)]
    try:
        deadline = time.monotonic() + 60.0  # generous: a loaded CI machine
        # Wait until run 1 is stored and run 2 (60 s) has started, then kill the study.
        while not (store.has(specs[0]) and "2.0" in calls(log)):
            assert time.monotonic() < deadline, "the study did not start"
            assert study.poll() is None, "the study ended early"
            time.sleep(0.1)
    finally:
        os.killpg(study.pid, signal.SIGKILL)
        study.wait()
    assert store.has(specs[0]) and not store.has(specs[1]) and not store.has(specs[2])
    # Restart without the slow run: only run 3 is missing and runs.
    fast = [specs[0], specs[2]]
    paths = run_specs(fast, store=store, scheduler=in_process, progress=False)
    assert calls(log) == ["1.0", "2.0", "3.0"]
    assert [read_run(p)["T"].values.max() for p in paths] == [1.0, 3.0]


def test_a_tiny_study_on_a_dask_local_cluster(tmp_path, in_process):
    store = RunStore(tmp_path, code_hash=fixed_hash)
    log = tmp_path / "log"
    specs = [spec(float(v), log) for v in range(3)] + [spec(9.0, log, fail=True)]
    paths = run_specs(specs, store=store, scheduler=in_process, progress=False)
    assert [store.has(s) for s in specs] == [True, True, True, False]
    assert is_failure(paths[3])
    assert calls(log) == ["0.0", "1.0", "2.0", "9.0"]
    assert [float(read_run(p)["T"].max()) for p in paths[:3]] == [0.0, 1.0, 2.0]
    assert read_run(paths[1]).attrs["run_key"] == store.key(specs[1])


def bar_solver(scene, options, path):
    """The fake solver with a run bar, shown when the executor asks for progress."""
    from mps.progress import run_bar, run_progress

    with run_bar(scene.end_time, "fake bar", enabled=run_progress()) as bar:
        bar.update(scene.end_time)
    return fake_solver(scene, options, path)


def test_with_a_dask_scheduler_only_the_overall_bar_shows(tmp_path, in_process, capfd):
    register_solver("fake", bar_solver)
    store = RunStore(tmp_path, code_hash=fixed_hash)
    paths = run_specs([spec(1.0), spec(2.0)], store=store, scheduler=in_process, progress=True)
    assert [store.has(s) for s in (spec(1.0), spec(2.0))] == [True, True], paths
    err = capfd.readouterr().err
    assert "runs: 100%" in err and "2/2" in err
    assert "fake bar" not in err  # the runs are quiet on a Dask worker
    # The same solver in-process with progress: its bar does show (the check above can fail).
    execute_spec(spec(3.0), store.path_for(spec(3.0)), progress=True)
    assert "v3.0: fake bar" in capfd.readouterr().err


def test_scheduler_local_starts_a_local_cluster(tmp_path):
    pytest.importorskip("dask.distributed")
    store = RunStore(tmp_path, code_hash=fixed_hash)
    paths = run_specs(
        [spec(4.0), spec(5.0)], store=store, scheduler="local", workers=1, progress=False
    )
    assert [float(read_run(p)["T"].max()) for p in paths] == [4.0, 5.0]


def test_bad_worker_count_and_scheduler(tmp_path):
    store = RunStore(tmp_path, code_hash=fixed_hash)
    with pytest.raises(ExecutorError, match="workers = 0"):
        run_specs([spec(1.0)], store=store, workers=0, progress=False)
    with pytest.raises(ExecutorError, match="scheduler = ''"):
        run_specs([spec(1.0)], store=store, scheduler="", progress=False)


@pytest.mark.slow
def test_the_projection_reference_runs_through_the_executor(tmp_path):
    # The real dispatch: options {"grid": 32} -> run_projection(scene, (32, 32), ...).
    store = RunStore(tmp_path)
    s = RunSpec("projection", SCENE, {"grid": 32}, label="projection 32")
    [path] = run_specs([s], store=store, workers=1, progress=False)
    assert not is_failure(path), path.read_text() if is_failure(path) else ""
    ds = store.get(s)
    assert ds["T"].shape == (len(SCENE.output_times), 32, 32)
    assert ds.attrs["run_key"] == store.key(s)


def test_outcomes_tells_run_files_from_failure_records(tmp_path):
    store = RunStore(tmp_path, code_hash=fixed_hash)
    good, bad = spec(1.0), spec(2.0, fail=True)
    paths = [execute_spec(s, store.path_for(s), store_key=store.key(s)) for s in (good, bad)]
    assert executor.outcomes(paths) == {paths[0]: True, paths[1]: False}


# --------------------------------------------------------------------------- arrangements


def relaxed_spec(particles, **extra):
    options = {"particles": particles, "arrangement": "relaxed", "max_steps": 1, **extra}
    return RunSpec("mps", SCENE, options, label=f"relaxed N={particles}")


def test_missing_relaxed_arrangements_are_made_once_each_before_dispatch(tmp_path, monkeypatch):
    from comparisons import relaxation

    made = []
    monkeypatch.setattr(
        relaxation,
        "make_relaxed_arrangement",
        lambda box, n, **kw: made.append((box.Lx, box.Ly, n)) or tmp_path / f"N{n}.nc",
    )
    store = RunStore(tmp_path, code_hash=fixed_hash)
    specs = [
        relaxed_spec(256),
        relaxed_spec(256, courant=0.1),  # the same arrangement: made once
        relaxed_spec(400),
        RunSpec("mps", SCENE, {"particles": 256}),  # a lattice: nothing to make
        RunSpec("mps", SCENE, {"particles": 256, "arrangement": "relaxed", "courant": 5.0}),
        spec(1.0),  # not an MPS run
    ]
    # specs[4] is bad input (Courant 5): left to its run, which reports it.
    assert executor._make_missing_arrangements(specs, store, False, progress=False) == {}
    assert made == [(1.0, 1.0, 256), (1.0, 1.0, 400)]


def test_an_arrangement_that_cannot_be_made_fails_the_runs_that_need_it(tmp_path, monkeypatch):
    from comparisons import relaxation

    attempts = []

    def unsteady(box, n, **kwargs):
        attempts.append(n)
        raise relaxation.RelaxedArrangementError(f"benard with {n} particles was not steady")

    monkeypatch.setattr(relaxation, "make_relaxed_arrangement", unsteady)
    store = RunStore(tmp_path, code_hash=fixed_hash)
    log = tmp_path / "log"
    specs = [relaxed_spec(256), relaxed_spec(256, courant=0.1), spec(1.0, log)]
    paths = run_specs(specs, store=store, workers=1, progress=False)
    assert attempts == [256]  # tried once for both runs
    assert [is_failure(p) for p in paths] == [True, True, False]
    record = json.loads(paths[0].read_text())
    assert record["kind"] == "exception" and "RelaxedArrangementError" in record["error"]
    assert "not steady" in record["traceback"]
    assert calls(log) == ["1.0"]  # the other runs went ahead


# --------------------------------------------------------------------------- from the store


def test_without_make_missing_nothing_runs_and_a_missing_run_reads_not_made(
    tmp_path, monkeypatch, in_process
):
    from comparisons import relaxation

    monkeypatch.setattr(
        relaxation,
        "make_relaxed_arrangement",
        lambda *a, **kw: pytest.fail("a render from the store made an arrangement"),
    )
    store = RunStore(tmp_path / "runs", code_hash=fixed_hash)
    log = tmp_path / "log"
    stored, missing, failed = spec(1.0, log), spec(2.0, log), spec(3.0, log, fail=True)
    execute_spec(stored, store.path_for(stored), store_key=store.key(stored))
    store.record_failure(failed, "FloatingPointError: blew up at value 3.0", kind="exception")
    specs = [stored, missing, failed, relaxed_spec(256)]
    paths = run_specs(specs, store=store, workers=1, progress=False, make_missing=False)
    assert calls(log) == ["1.0"]  # only the in-process run beforehand: nothing ran here
    assert paths[0] == store.path_for(stored)
    assert paths[2] == store.failure_path_for(failed)  # a real failure stays a failure
    for path, missing_spec in ((paths[1], missing), (paths[3], specs[3])):
        record = json.loads(path.read_text())
        assert record["kind"] == "not-made" and record["error"] == executor.NOT_MADE_ERROR
        assert record["run_key"] == store.key(missing_spec)
        # kept apart: the store still lacks the run, so the next render that runs makes it
        assert store.failure(missing_spec) is None and not store.has(missing_spec)
    assert store.not_made_records() == sorted([paths[1], paths[3]])
    store.clear_not_made()
    assert store.not_made_records() == []
    run_specs([missing], store=store, scheduler=in_process, progress=False)
    assert calls(log) == ["1.0", "2.0"]
