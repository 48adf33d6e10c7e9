"""The composition study's bookkeeping: its runs, series, labels and the equal-time answer."""

import math

import numpy as np
import pytest

from comparisons.studies import composition_after_overturn as after_overturn
from comparisons.studies.composition import (
    MPS_ARRANGEMENT,
    PARETO_MEASURES,
    SECOND_OVERTURN_END_TIME,
    SECOND_OVERTURN_PARTICLES,
    SECOND_OVERTURN_SMOOTHED_PARTICLES,
    SMOOTHING,
    equal_time_answer,
    plan,
    resolution_of,
    second_overturn_label,
    second_overturn_specs,
    series_of,
    study_specs,
)
from comparisons.studies.composition_numbers import (
    LATE_WINDOW,
    SECOND_OVERTURN_PROMINENCE,
    after_overturn_measures,
)
from comparisons.studies.measures import agreement_label
from comparisons.studies.method_variants import STOKES


def test_every_solver_runs_the_same_scene_and_mps_runs_from_the_hex_lattice():
    specs = study_specs(plan(quick=True))
    scenes = {spec.scene_object().name for spec in specs.values()}
    assert scenes == {"rayleigh_taylor"}
    mps = [s for label, s in specs.items() if label.startswith("MPS")]
    assert mps and all(s.options["arrangement"] == MPS_ARRANGEMENT for s in mps)
    # Two resolutions per solver, so that every finding is shown at two or more.
    for series in {series_of(label) for label in specs}:
        assert sum(series_of(label) == series for label in specs) >= 2


def test_series_and_resolution_come_from_the_label():
    assert series_of("MPS seed's method N=2500") == "MPS seed's method"
    assert resolution_of("MPS seed's method N=2500") == pytest.approx(50.0)
    assert series_of("projection 64") == "projection"
    assert resolution_of("fipy 128") == 128.0


def test_agreement_is_judged_on_the_two_finest_resolutions():
    assert agreement_label([0.0033, 0.00312, 0.003121]).startswith("converged")
    assert agreement_label([0.0031, 0.0033]).startswith("not converged")
    assert agreement_label([0.0031]) == "one resolution only"


def test_the_equal_time_answer_compares_runs_that_took_no_longer():
    rows = [
        {"label": "MPS x N=2500", "series": "MPS x", "wall_time": 100.0},
        {"label": "projection 32", "series": "projection", "wall_time": 1.0},
        {"label": "projection 64", "series": "projection", "wall_time": 200.0},
    ]
    errors = {"MPS x N=2500": 0.1, "projection 32": 0.01, "projection 64": 0.001}
    for r in rows:
        r.update({m: errors[r["label"]] for m in PARETO_MEASURES})
    answer = equal_time_answer(rows)[PARETO_MEASURES[0]]
    # projection 64 is more accurate but slower than the MPS run, so it is not the comparison.
    assert "projection 32: 1.00e-02" in answer and "grid closer by 10.0x" in answer
    assert "cheapest grid run at least as accurate: projection 32" in answer
    rows[1][PARETO_MEASURES[0]] = math.nan
    assert "no grid run" not in equal_time_answer(rows)[PARETO_MEASURES[0]]


def test_the_default_set_runs_the_stokes_preset_at_a_third_count_shared_with_the_full_set():
    quick, full = study_specs(plan(quick=True)), study_specs(plan(quick=False))
    assert "MPS stokes N=10000" in quick
    assert "MPS best N=10000" not in quick and "MPS seed's method N=10000" not in quick
    # The same spec in both sets, so one stored run serves both.
    assert quick["MPS stokes N=10000"] == full["MPS stokes N=10000"]


def test_the_second_overturn_runs_are_the_stokes_preset_from_both_interfaces_at_two_counts():
    for quick in (True, False):
        late = second_overturn_specs(plan(quick=quick))
        assert set(late) == {
            second_overturn_label(smoothing, n)
            for smoothing in (0.0, SMOOTHING)
            for n in SECOND_OVERTURN_PARTICLES
        } | {second_overturn_label(SMOOTHING, n) for n in SECOND_OVERTURN_SMOOTHED_PARTICLES}
        for label, spec in late.items():
            scene = spec.scene_object()
            assert scene.end_time == SECOND_OVERTURN_END_TIME == LATE_WINDOW[1]
            expected = SMOOTHING if "smoothed" in label else 0.0
            assert [r.smoothing for r in scene.composition] == [expected]
            assert spec.options["pressure_increment"] == STOKES.changes["pressure_increment"]
            assert spec.options["ppe_source"] == STOKES.changes["ppe_source"]
    # Their labels are not the main set's: the main table and its Pareto stay at t = 300.
    assert not set(second_overturn_specs(plan(quick=True))) & set(study_specs(plan(quick=True)))


def _bump(t, centre, width):
    """A smooth bump of height 1 (no exp: the tests raise on underflow)."""
    return 1.0 / (1.0 + ((t - centre) / width) ** 2) ** 2


def _two_overturns(t, second_height):
    """A first overturn at t = 200 and a later bump of `second_height` at t = 700."""
    return 3e-3 * _bump(t, 200.0, 40.0) + 5e-4 + second_height * _bump(t, 700.0, 60.0)


def test_the_later_maximum_is_the_most_prominent_after_the_first_overturn():
    t = np.arange(0.0, 2000.5, 0.5)
    vrms = _two_overturns(t, 3e-4)
    # A wiggle beside the first peak, as MPS's step-to-step noise makes.
    vrms[(t > 230) & (t < 232)] += 2e-5
    m = after_overturn_measures(t, vrms)
    assert m["later_max_time"] == pytest.approx(700.0, abs=1.0)
    # 3e-4 over the largest vrms (3.5e-3) stands above the second-overturn rule.
    assert m["second_overturn_time"] == m["later_max_time"]
    # The bump's prominence over the largest vrms: its height over the base beside it (the
    # base falls to 5e-4 between the two), to the bump's own tails.
    assert m["later_max_prominence"] == pytest.approx(3e-4 / vrms.max(), rel=0.02)
    # The mean over the late window, against the trapezoid rule's own value of the curve.
    inside = (t >= LATE_WINDOW[0]) & (t <= LATE_WINDOW[1])
    expected = np.trapezoid(vrms[inside], t[inside]) / (LATE_WINDOW[1] - LATE_WINDOW[0])
    assert m["late_mean_vrms"] == pytest.approx(expected, rel=1e-12)


def test_a_run_without_a_later_maximum_or_short_of_the_window_says_so():
    t = np.arange(0.0, 2000.5, 0.5)
    m = after_overturn_measures(t, _two_overturns(t, 0.0))
    assert math.isnan(m["later_max_time"]) and math.isnan(m["later_max_prominence"])
    # A bump below the rule is the later maximum but not a second overturn.
    m = after_overturn_measures(t, _two_overturns(t, 0.5 * SECOND_OVERTURN_PROMINENCE * 3.5e-3))
    assert m["later_max_time"] == pytest.approx(700.0, abs=1.0)
    assert math.isnan(m["second_overturn_time"]) and math.isnan(m["second_overturn"])
    short = t <= 800.0
    m = after_overturn_measures(t[short], _two_overturns(t[short], 3e-4))
    assert math.isnan(m["late_mean_vrms"])


def test_a_grid_run_is_read_only_up_to_where_the_mps_runs_end():
    # A bump after LATE_WINDOW[1] (the MPS runs' end) is not a later maximum of a grid run.
    t = np.arange(0.0, 2000.5, 0.5)
    vrms = _two_overturns(t, 0.0) + 4e-4 * _bump(t, 1500.0, 60.0)
    assert math.isnan(after_overturn_measures(t, vrms)["later_max_time"])


def test_after_the_overturn_each_run_is_against_the_finest_reference_of_its_interface():
    def row(label, series, interface, res, mean, t_later, prominence):
        return {
            "label": label,
            "series": f"{series} {interface}",
            "interface": interface,
            "resolution": res,
            "late_mean_vrms": mean,
            "later_max_time": t_later,
            "later_max_prominence": prominence,
            "second_overturn_time": t_later
            if prominence >= SECOND_OVERTURN_PROMINENCE
            else math.nan,
        }

    rows = after_overturn.with_reference_differences(
        [
            row(
                "reference (projection) 128",
                "reference (projection)",
                "smoothed",
                128,
                6.6e-4,
                875.5,
                0.09,
            ),
            row(
                "reference (projection) 256",
                "reference (projection)",
                "smoothed",
                256,
                6.64e-4,
                873.5,
                0.09,
            ),
            row(
                "reference (projection) 256",
                "reference (projection)",
                "sharp",
                256,
                5.4e-4,
                924.0,
                0.001,
            ),
            row("MPS stokes smoothed N=625", "MPS stokes", "smoothed", 25, 5.6e-4, 539.0, 0.015),
            row("MPS stokes smoothed N=2500", "MPS stokes", "smoothed", 50, 6.5e-4, 536.5, 0.011),
            row("MPS stokes sharp N=2500", "MPS stokes", "sharp", 50, 5.94e-4, 908.0, 0.006),
        ]
    )
    by_label = {(r["label"], r["interface"]): r for r in rows}
    smoothed_mps = by_label[("MPS stokes smoothed N=2500", "smoothed")]
    assert smoothed_mps["late_mean_vrms_difference"] == pytest.approx(6.5e-4 / 6.64e-4 - 1.0)
    sharp_mps = by_label[("MPS stokes sharp N=2500", "sharp")]
    assert sharp_mps["late_mean_vrms_difference"] == pytest.approx(0.1)
    agreement = after_overturn.series_agreement(rows)
    assert agreement["reference (projection) smoothed"]["late_mean_vrms"].startswith("converged")
    assert agreement["MPS stokes smoothed"]["late_mean_vrms"].startswith("not converged")
    assert agreement["MPS stokes sharp"]["late_mean_vrms"] == "one resolution only"
    # The second overturn's time is judged only where the finest run has one.
    assert agreement["reference (projection) smoothed"]["second_overturn_time"].startswith(
        "converged"
    )
    assert agreement["MPS stokes smoothed"]["second_overturn_time"] == (
        "none at the finest resolution"
    )
    text = after_overturn.answer(rows, agreement)
    assert "reference (projection) 256 0.000664" in text and "-2.1%" in text
    assert "at t = 874 standing 0.090 of the largest vrms for the reference" in text
    assert "none (its most prominent later maximum stands 0.011, at t = 536) for MPS" in text
