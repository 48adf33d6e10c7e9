"""The composition study's bookkeeping: its runs, series, labels and the equal-time answer."""

import math

import pytest

from comparisons.studies.composition import (
    MPS_ARRANGEMENT,
    PARETO_MEASURES,
    equal_time_answer,
    plan,
    resolution_of,
    series_of,
    study_specs,
)
from comparisons.studies.measures import agreement_label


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
