"""The stability study across particle counts: the resolution agreement of each sweep value,
the one-line answer, the best preset's Courant sweep, and the plans' counts."""

from __future__ import annotations

import math

from comparisons import verdict
from comparisons.studies import stability
from comparisons.studies.stability import COURANT_BEST, DRIFTING, OUTSIDE, WITHIN

LATTICE, JITTER = "(b) lattice", "jitter 0.1"


def _row(sweep, value, n, outcome, error=math.nan, series="", tag="", wall=1.0):
    return {
        "run": f"MPS hot_blob N={n} {sweep} {series} {value:g}",
        "sweep": sweep,
        "value": float(value),
        "particles": n,
        "tag": tag or f"{sweep} {value:g}",
        "series": series,
        "outcome": outcome,
        "error": error,
        "wall_time": wall,
        "file_problems": "none",
    }


def _best(n, series, errors, outcomes=None):
    """Courant-sweep rows of the best preset: error by Courant number (None: stopped)."""
    outcomes = outcomes or {}
    return [
        _row(COURANT_BEST, c, n, outcomes.get(c, OUTSIDE), math.nan if e is None else e, series)
        for c, e in errors.items()
    ]


def test_the_agreement_label_says_same_or_not_converged_with_each_counts_outcome():
    same = stability.resolution_agreement({2500: OUTSIDE, 625: OUTSIDE})
    assert same == "same outcome at N = 625 and 2,500"
    differ = stability.resolution_agreement({625: "stopped: left_box", 2500: WITHIN})
    assert differ == ("not converged: stopped: left_box at N = 625, within tolerance at N = 2,500")
    # a stopped run's cause is part of its outcome
    causes = stability.resolution_agreement({625: "stopped: left_box", 2500: "stopped: dt"})
    assert causes.startswith("not converged:")
    assert "resolution not checked" in stability.resolution_agreement({2500: OUTSIDE})


def test_every_row_of_a_sweep_value_carries_its_agreement():
    rows = [
        _row("courant", 0.2, 625, "stopped: left_box"),
        _row("courant", 0.2, 2500, OUTSIDE, 4.6e-2),
        _row("jitter", 0.1, 625, OUTSIDE, 3.2e-2),
        _row("jitter", 0.1, 2500, OUTSIDE, 3.4e-2),
    ]
    agreement = stability.add_agreement(rows)
    assert list(agreement) == ["courant 0.2", "jitter 0.1"]
    assert agreement["courant 0.2"].startswith("not converged: stopped: left_box at N = 625")
    assert agreement["jitter 0.1"] == "same outcome at N = 625 and 2,500"
    assert [r["resolution_agreement"] for r in rows] == [agreement["courant 0.2"]] * 2 + [
        agreement["jitter 0.1"]
    ] * 2


def test_the_answer_names_each_count_and_the_values_that_are_not_converged():
    rows = [
        _row("courant", 0.2, 625, "stopped: left_box"),
        _row("courant", 0.2, 2500, WITHIN, 1e-3),
        _row("Pr", 100, 625, "stopped: left_box"),
        _row("Pr", 100, 2500, DRIFTING, 2e-2),
        _row("jitter", 0.1, 625, OUTSIDE, 3e-2),
        _row("jitter", 0.1, 2500, OUTSIDE, 3e-2),
    ]
    answer = stability.stability_answer(rows)
    assert "at N = 625, 2 of 3 runs did not finish and 0 of the 1 that did are within" in answer
    assert "at N = 2,500, 0 of 3 runs did not finish and 1 of the 3 that did are within" in answer
    assert "not converged (outcome differs between N = 625 and 2,500) for 2 of 3 sweep " in answer
    assert answer.endswith("no run file holds a NaN or a particle outside the box")
    assert "courant 0.2, Pr 100" in answer and "jitter 0.1" not in answer
    agreed = stability.stability_answer(rows[4:])
    assert "all 1 sweep values have the same outcome at N = 625 and 2,500" in agreed
    assert "not converged" not in agreed
    # the verdict row's answer is the study's own line
    numbers = {"outcomes": {r["run"]: r["outcome"] for r in rows}, "tolerance": 2e-3}
    numbers.update(tolerance_run="fipy 50", answer=answer)
    assert verdict.stability_verdict(numbers).answer == answer


def test_the_courant_trend_falls_stays_flat_or_rises_from_the_largest_to_the_smallest():
    assert stability.courant_trend({0.8: 4e-2, 0.2: 2e-2, 0.05: 1e-2}) == "falls"
    # within SAME_ERROR (10 %) of the error at the largest Courant number: flat
    assert stability.courant_trend({0.8: 4e-2, 0.4: 3e-2, 0.05: 4.3e-2}) == "stays flat"
    assert stability.courant_trend({0.8: 1e-2, 0.05: 2e-2}) == "rises"
    assert stability.courant_trend({0.05: 1e-2}) is None


def test_the_courant_line_per_arrangement_and_count_and_the_largest_same_error_courant():
    falls = {0.8: 4e-2, 0.4: 2e-2, 0.2: 1.05e-2, 0.1: 1.0e-2, 0.05: 1.0e-2}
    flat = {0.8: None, 0.4: 1.02e-2, 0.2: 1.01e-2, 0.1: 1.0e-2, 0.05: 1.0e-2}
    rows = (
        _best(2500, LATTICE, falls)
        + _best(10000, LATTICE, falls)
        + _best(2500, JITTER, falls)
        + _best(10000, JITTER, flat, {0.8: "stopped: left_box"})
    )
    line = stability.courant_trend_text(rows)
    assert line.startswith("Error of the best preset as the Courant number goes from 0.8 to 0.05")
    assert f"{LATTICE}: falls at N = 2,500 and 10,000 (N = 2,500: 4.00e-02 at 0.8 -> " in line
    assert f"{JITTER}: not converged: falls at N = 2,500, stays flat at N = 10,000 (" in line
    assert "N = 10,000: 1.02e-02 at 0.4 -> 1.00e-02 at 0.05, not finished: 0.8 " in line
    limit = stability.same_error_courant_text(rows)
    # lattice: 0.2 is at most 10 % above 0.05's error at both counts, 0.4 is not
    # jitter: 0.2 at N = 2,500 (0.4 falls outside there), whatever N = 10,000 allows
    assert limit == (
        "largest Courant number of the best preset whose error is at most 10% above Courant "
        f"0.05's at N = 2,500 and 10,000: 0.2 from {LATTICE}, 0.2 from {JITTER}"
    )
    # One-sided: a larger step whose error is lower than the smallest step's passes.
    lower = _best(2500, JITTER, {0.4: 1.2e-2, 0.2: 0.8e-2, 0.05: 1.0e-2})
    assert stability.same_error_courant(_series_rows_of(lower)) == 0.2
    stopped_smallest = _best(2500, LATTICE, {0.8: 4e-2, 0.05: None}, {0.05: "stopped: x"})
    stopped_smallest += _best(10000, LATTICE, {0.8: 4e-2, 0.05: 1e-2})
    assert (
        "not measured from (b) lattice (Courant 0.05 did not finish"
        in stability.same_error_courant_text(stopped_smallest)
    )
    assert "largest Courant" not in stability.stability_answer([_row("Ra", 1e3, 625, OUTSIDE)])
    assert limit in stability.stability_answer(rows)


def _series_rows_of(rows):
    return next(iter(stability._series_rows(rows).values()))


def _sweep_counts(runs):
    counts = {}
    for s in runs:
        counts.setdefault((s.sweep, s.series, s.value), set()).add(s.run.particles)
    return counts


def test_the_quick_plan_runs_every_sweep_value_at_both_counts():
    p = stability.plan(quick=True)
    assert p.counts == (625, 2500)
    counts = _sweep_counts(stability.stress_runs(p))
    assert {s for s, _, _ in counts} == {"courant", "Ra", "Pr", "jitter", "variant"}
    assert all(c == {625, 2500} for c in counts.values()), counts


def test_the_full_plan_sweeps_the_best_preset_courant_at_its_own_counts():
    runs = stability.stress_runs(stability.plan(quick=False))
    counts = _sweep_counts(runs)
    best = {k: c for k, c in counts.items() if k[0] == COURANT_BEST}
    assert {(series, v) for _, series, v in best} == {
        (series, c) for series in (LATTICE, JITTER) for c in (0.05, 0.1, 0.2, 0.4, 0.8)
    }
    assert all(c == {2500, 10000} for c in best.values())
    assert all(c == {625, 2500} for k, c in counts.items() if k[0] != COURANT_BEST)
    spec = next(s.run.spec for s in runs if s.sweep == COURANT_BEST and s.value == 0.05)
    assert spec.options["gradient"] == "corrected" and spec.options["courant"] == 0.05


def test_the_report_shows_each_runs_error_wall_time_and_agreement(tmp_path):
    rows = (
        [
            _row("courant", 0.2, 625, "stopped: left_box", wall=1.6),
            _row("courant", 0.2, 2500, OUTSIDE, 4.64e-2, wall=4.8),
        ]
        + _best(2500, LATTICE, {0.8: 4e-2, 0.05: 1e-2})
        + _best(10000, LATTICE, {0.8: 4e-2})
    )
    rows[0].update(reason="particle left", step=60, stop_time=0.0034)
    stability.add_agreement(rows)
    text = stability._markdown(rows, "fipy 50", 2.3e-3, stability.plan(quick=False), "make")
    assert "| resolution agreement |" in text
    assert "| not converged: stopped: left_box at N = 625, completed, outside tolerance at " in text
    assert "| 0.8 | 4.00e-02, 1.0 s | 4.00e-02, 1.0 s |" in text
    assert "| 0.05 | 1.00e-02, 1.0 s | - |" in text
    assert "**Answer:** at N = 625," in text
    out = stability.figure_maps(rows, tmp_path / "maps.png", "make")
    assert out.exists()
