"""CI holds the accuracy of a small hot_blob set against a grid-converged reference (one-sided).

The errors (at-particles RMS of T for MPS, RMS of T on the cells for the projection and
FiPy references at 50) may not grow, and the best variant's observed order from N = 625 to
2500 may not fall, by more than the margin stored beside each in
baselines/accuracy_small.json: 10 x the largest spread measured between repeated runs at 1
and 2 Numba threads, MPS solver tolerances 1e-8 and 1e-10 and the projection solver's two
direct solves, at least 1e-11 relative (tests/regression/accuracy_study.py). An improvement
passes; the exact tier (test_arrangement_regression.py) is what catches every change.
"""

import json
import math

import pytest

from tests.regression.accuracy_study import (
    BASELINE,
    accuracy_metrics,
    converged_reference,
    worse_than_baselines,
)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    return converged_reference(tmp_path_factory.mktemp("converged"))


def test_errors_and_orders_are_no_worse_than_baselines(reference):
    stored = json.loads(BASELINE.read_text())["metrics"]
    got = accuracy_metrics(reference)
    assert set(got) == set(stored), f"quantities changed: {sorted(set(got) ^ set(stored))}"
    rows = worse_than_baselines(got, stored)
    failures = [r for r in rows if r[0] > 1.0]
    report = "\n".join(
        f"{k}: got {g:.10g}, baseline {b:.10g}, worse by {ratio:.3g} margins (margin {m:.3g})"
        for ratio, k, g, b, m in rows[:8]
    )
    assert not failures, f"{len(failures)} quantities worse than their margin:\n{report}"


def test_the_comparison_is_one_sided():
    stored = {
        "a_rms_T": {"value": 1.0, "margin": 0.1},
        "a_order_625_2500": {"value": 2.0, "margin": 0.1},
    }
    better = {"a_rms_T": 0.5, "a_order_625_2500": 3.0}
    assert all(ratio <= 1.0 for ratio, *_ in worse_than_baselines(better, stored))
    worse = {"a_rms_T": 1.2, "a_order_625_2500": 1.8}
    assert [round(ratio, 9) for ratio, *_ in worse_than_baselines(worse, stored)] == [2.0, 2.0]
    lost = {"a_rms_T": math.nan, "a_order_625_2500": 2.0}
    assert worse_than_baselines(lost, stored)[0][:2] == (math.inf, "a_rms_T")
