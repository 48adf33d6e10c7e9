"""CI holds the key metrics of a small arrangement study (N = 2500, grid 50) to stored baselines.

Each quantity's tolerance was derived from the spread measured between repeated
runs at 1 and 2 Numba threads (tests/regression/small_study.py); on a mismatch
the test prints the worst differences first.
"""

import json

from tests.regression.small_study import BASELINE, small_study_metrics


def test_small_arrangement_study_matches_baselines():
    stored = json.loads(BASELINE.read_text())["metrics"]
    got = small_study_metrics()
    assert set(got) == set(stored), f"metrics changed: {sorted(set(got) ^ set(stored))}"
    rows = sorted(
        (
            (abs(got[k] - e["value"]) / e["tolerance"], k, got[k], e["value"], e["tolerance"])
            for k, e in stored.items()
        ),
        reverse=True,
    )
    failures = [r for r in rows if r[0] > 1.0]
    report = "\n".join(
        f"{k}: got {g:.10g}, baseline {b:.10g}, |diff| / tolerance = {ratio:.3g} (tol {tol:.3g})"
        for ratio, k, g, b, tol in rows[:8]
    )
    assert not failures, f"{len(failures)} metrics outside tolerance; worst first:\n{report}"
