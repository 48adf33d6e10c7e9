"""The run bars: one per run below the overall bar in a local pool, silent when off, never fatal."""

import io
import multiprocessing
import time
import warnings

import pytest

from comparisons.executor import run_specs
from comparisons.store import RunSpec, RunStore
from mps import progress
from mps.options import MPSOptions
from mps.progress import MIN_INTERVAL, advance_to, executing, init_pool_worker, run_bar
from mps.scene import load_scene

SCENE = load_scene("hot_blob")
CURSOR_UP = "\x1b[A"  # tqdm moves back up after drawing a bar on a line below the first


@pytest.fixture
def as_pool_worker(monkeypatch):
    """This process made a pool worker (slot 2 of 2), undone after the test."""
    monkeypatch.setattr(progress, "_worker_slot", None)
    lock_before = progress.tqdm.get_lock()
    counter = multiprocessing.Value("i", 1)  # one worker already started
    init_pool_worker(multiprocessing.RLock(), counter, 2)
    yield
    progress.tqdm.set_lock(lock_before)


def test_a_disabled_bar_writes_nothing():
    stream = io.StringIO()
    with run_bar(1.0, "mps hot_blob", enabled=False, file=stream) as bar:
        for _ in range(100):
            bar.update(0.01)
    assert stream.getvalue() == ""


def test_a_bar_is_named_by_the_run_label_and_placed_on_the_worker_line(as_pool_worker):
    assert progress.worker_slot() == 2
    stream = io.StringIO()
    with executing("N=100 relaxed", progress=True):
        assert progress.run_progress()
        bar = run_bar(0.5, "mps hot_blob", initial=0.1, file=stream)
    assert not progress.run_progress()  # only while the spec runs
    assert bar.pos == -2 and bar.leave is False  # tqdm stores a fixed position negated
    bar.update(0.4)
    bar.close()
    text = stream.getvalue()
    assert "N=100 relaxed: mps hot_blob" in text and "t=0.1/0.5" in text
    assert text.count(CURSOR_UP) >= 2  # drawn on line 2, then back up to the overall bar
    with executing("fipy", progress=True):  # a label the bar's name holds: not repeated
        assert progress.bar_name("fipy hot_blob 64x64") == "fipy hot_blob 64x64"


def test_redraws_are_rate_limited():
    stream = io.StringIO()
    updates = 20000
    started = time.perf_counter()
    with run_bar(1.0, "rate", file=stream) as bar:
        for _ in range(updates):
            bar.update(1.0 / updates)
    elapsed = time.perf_counter() - started
    redraws = stream.getvalue().count("\r")
    # One redraw at the start, one at the close, and at most one per MIN_INTERVAL between.
    assert redraws <= elapsed / MIN_INTERVAL + 3, (redraws, elapsed)
    assert redraws < updates / 100


def test_round_off_never_moves_a_bar_past_its_end():
    stream = io.StringIO()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # tqdm warns when clamping a bar past 100%
        with run_bar(0.3, "end", file=stream) as bar:
            advance_to(bar, 0.1)
            advance_to(bar, 0.1 + 0.2)  # 0.30000000000000004
            assert bar.n == 0.3


def test_a_closed_stream_does_not_break_the_run():
    stream = io.StringIO()
    bar = run_bar(1.0, "closed", file=stream)
    stream.close()
    for _ in range(10):
        bar.update(0.1)
        time.sleep(0.01)
    bar.refresh()
    bar.close()


def tiny_mps(steps: int, label: str) -> RunSpec:
    return RunSpec("mps", SCENE, MPSOptions(particles=100, max_steps=steps).to_dict(), label=label)


def test_a_local_pool_study_shows_a_bar_per_run_and_one_overall(tmp_path, capfd):
    labels = ["tiny three", "tiny four", "tiny five"]
    specs = [tiny_mps(steps, label) for steps, label in zip((3, 4, 5), labels)]
    paths = run_specs(specs, store=RunStore(tmp_path / "on"), workers=2, progress=True)
    assert all(p.suffix == ".nc" for p in paths), paths
    err = capfd.readouterr().err
    assert "runs: 100%" in err and "3/3" in err  # the overall bar, on the first line
    for label in labels:
        assert f"{label}: mps hot_blob" in err  # each run's own bar ...
    assert CURSOR_UP in err  # ... drawn on its worker's line below the overall bar

    # Off: not a character, from the overall bar or the runs (one worker: a spawn costs ~3 s CPU).
    run_specs(specs[:2], store=RunStore(tmp_path / "off"), workers=1, progress=False)
    captured = capfd.readouterr()
    assert captured.err == "" and captured.out == ""
