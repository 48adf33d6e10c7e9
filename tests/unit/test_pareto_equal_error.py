"""The Pareto study's wall time at equal error: two families' fronts, interpolated in log-log
and read only where both reach (synthetic rows, no solver runs)."""

import math

import numpy as np
import pytest

from comparisons.studies import convergence as conv
from comparisons.studies import pareto
from comparisons.studies.common import study_scene

# The interpolation of a power law is exact in log-log; what is left is float64 rounding of
# log and exp, a few 1e-16 relative: 1e-12 is far above it and far below any real mismatch.
EXACT = 1e-12


def _runs(errors, coefficient, power, **fields):
    """Runs on the power law time = coefficient * error**-power."""
    return [
        {"wall_time": coefficient * e**-power, "rms_T": e, "solver": "x", "variant": "", **fields}
        for e in errors
    ]


def _error(row):
    return row["rms_T"]


def test_the_ratio_of_two_power_laws_is_the_analytic_ratio():
    a = _runs(np.geomspace(1e-4, 1e-2, 5), 3.0, 1.5)
    b = _runs(np.geomspace(3e-4, 3e-2, 4), 0.5, 1.0)
    # Dominated runs (slower and less accurate than a run of their own family) are not on
    # the front and must not bend its curve.
    a.append({"wall_time": 1e9, "rms_T": 5e-3, "solver": "x", "variant": ""})
    out = pareto.equal_error_ratio(a, b, _error)
    assert out["kind"] == "measured"
    assert out["range_a"] == pytest.approx([1e-4, 1e-2], rel=EXACT)
    assert out["range_b"] == pytest.approx([3e-4, 3e-2], rel=EXACT)
    assert (out["front_a"], out["front_b"]) == (5, 4)
    # The common range 3e-4 to 1e-2: its two ends and its geometric middle.
    errors = np.array(out["errors"])
    assert errors == pytest.approx([3e-4, math.sqrt(3e-4 * 1e-2), 1e-2], rel=EXACT)
    assert out["time_a"] == pytest.approx(3.0 * errors**-1.5, rel=EXACT)
    assert out["time_b"] == pytest.approx(0.5 * errors**-1.0, rel=EXACT)
    assert out["ratio"] == pytest.approx(6.0 * errors**-0.5, rel=EXACT)


def test_two_fronts_with_no_common_error_report_both_ranges():
    a = _runs([1e-3, 1e-2], 1.0, 1.0)
    b = _runs([1e-5, 1e-4], 1.0, 1.0)
    out = pareto.equal_error_ratio(a, b, _error)
    assert out["kind"] == "no overlap" and "ratio" not in out
    assert out["range_a"] == pytest.approx([1e-3, 1e-2])
    assert out["range_b"] == pytest.approx([1e-5, 1e-4])
    text = pareto.equal_error_text({"a": "A", "b": "B", **out})
    assert text == "A / B: no common error (A 1.00e-03 to 1.00e-02, B 1.00e-05 to 1.00e-04)"


def test_the_floor_raises_the_low_end_and_can_leave_no_common_error():
    a = _runs([1e-4, 1e-2], 2.0, 1.0)
    b = _runs([1e-4, 1e-2], 1.0, 1.0)
    out = pareto.equal_error_ratio(a, b, _error, error_floor=1e-3)
    assert out["errors"] == pytest.approx([1e-3, math.sqrt(1e-5), 1e-2], rel=EXACT)
    assert out["ratio"] == pytest.approx([2.0, 2.0, 2.0], rel=EXACT)
    out = pareto.equal_error_ratio(a, b, _error, error_floor=0.1)
    assert out["kind"] == "no overlap" and out["error_floor"] == 0.1
    assert "no common error above the resolved floor 1.0e-01" in pareto.equal_error_text(
        {"a": "A", "b": "B", **out}
    )


def test_fronts_that_touch_at_one_error_give_one_ratio():
    a = _runs([1e-3, 1e-2], 4.0, 1.0)
    b = _runs([1e-4, 1e-3], 1.0, 1.0)
    out = pareto.equal_error_ratio(a, b, _error)
    assert out["errors"] == pytest.approx([1e-3]) and out["ratio"] == pytest.approx([4.0])


def test_a_family_of_one_point_has_no_curve_and_says_so():
    a = _runs(np.geomspace(1e-4, 1e-2, 3), 1.0, 1.0)
    one = _runs([1e-3], 1.0, 1.0)
    out = pareto.equal_error_ratio(a, one, _error)
    assert out["kind"] == "no curve" and out["no_curve"] == ["b"]
    assert out["front_b"] == 1 and out["range_b"] == pytest.approx([1e-3, 1e-3])
    assert pareto.equal_error_text({"a": "A", "b": "B", **out}) == (
        "A / B: no error-time curve (B has 1 run(s) on its front; a curve needs two)"
    )
    # Several runs of which one is both fastest and most accurate: a front of one as well.
    dominated = [*one, {"wall_time": 5000.0, "rms_T": 2e-3}, {"wall_time": math.nan, "rms_T": 1e-5}]
    assert pareto.equal_error_ratio(a, dominated, _error)["no_curve"] == ["b"]
    # No usable run at all: no range either.
    out = pareto.equal_error_ratio([], [{"wall_time": 0.0, "rms_T": 1e-3}], _error)
    assert out["no_curve"] == ["a", "b"] and out["range_a"] is None and out["range_b"] is None


def test_a_floor_that_is_not_a_finite_number_at_least_zero_is_refused():
    with pytest.raises(pareto.StudyError, match="error_floor: nan; must be a finite number >= 0"):
        pareto.equal_error_ratio([], [], _error, error_floor=math.nan)


def _mps(arrangement, variant, particles, wall_time, rms_T, at_particles):
    return {
        "solver": "mps",
        "arrangement": arrangement,
        "variant": variant,
        "particles": particles,
        "grid": 0,
        "run": f"MPS {arrangement} N={particles} {variant}".strip(),
        "wall_time": wall_time,
        "rms_T": rms_T,
        "rms_T_at_particles": at_particles,
    }


def _grid(solver, n, wall_time, rms_T):
    return {
        "solver": solver,
        "arrangement": "",
        "variant": "",
        "particles": 0,
        "grid": n,
        "run": f"{solver} {n}",
        "wall_time": wall_time,
        "rms_T": rms_T,
        "rms_T_at_particles": math.nan,
    }


def test_the_best_family_is_every_arrangement_of_the_best_preset_at_the_particles():
    best = conv.SERIES_VARIANT
    rows = [
        # The best preset: relaxed, lattice and jitter together, on time = 1e-2 / error;
        # on the cells each is 10x worse, so the at-particles error must be the one used.
        _mps("relaxed", best, 625, 1.0, 1e-1, 1e-2),
        _mps("lattice", best, 2500, 10.0, 1e-2, 1e-3),
        _mps("jitter", best, 10000, 100.0, 1e-3, 1e-4),
        # The seed's options and an option variant: not in the family (they would lead it).
        _mps("lattice", "", 2500, 0.01, 1e-5, 1e-5),
        _mps("lattice", "courant 0.1", 2500, 0.01, 1e-5, 1e-5),
        # FiPy on time = 1e-3 / error, projection on time = 1e-4 / error.
        *[_grid("fipy", n, 1e-3 / e, e) for n, e in ((50, 1e-2), (100, 1e-3))],
        *[_grid("projection", n, 1e-4 / e, e) for n, e in ((50, 1e-3), (100, 1e-4))],
        _grid("pypde", 100, 1e-9, 1e-9),  # not priced against
    ]
    equal = pareto.equal_error(rows)
    assert list(equal) == ["fipy", "projection"]
    fipy, projection = equal["fipy"], equal["projection"]
    assert (fipy["a"], fipy["b"]) == (f"MPS ({best})", "FiPy")
    assert fipy["range_a"] == pytest.approx([1e-4, 1e-2]) and fipy["front_a"] == 3
    assert fipy["ratio"] == pytest.approx([10.0] * 3, rel=EXACT)
    assert projection["errors"] == pytest.approx([1e-4, math.sqrt(1e-7), 1e-3], rel=EXACT)
    assert projection["ratio"] == pytest.approx([100.0] * 3, rel=EXACT)
    line = pareto._equal_error_line(equal)
    assert f"MPS ({best}) / FiPy 10x at 1.00e-03, 10x at 3.16e-03, 10x at 1.00e-02" in line
    assert f"MPS ({best}) / projection 100x at 1.00e-04" in line
    assert line in pareto._answer_lines({"target": None}, equal)


@pytest.mark.parametrize("quick", [True, False])
def test_every_mps_series_of_the_convergence_study_is_in_the_answer(quick):
    p = conv.plan(quick)
    runs = conv.convergence_runs(p, study_scene(p.output_step))
    rows = [
        _mps(r.arrangement, r.variant, r.particles, 1.0, 1e-3, 1e-3)
        for r in runs
        if r.solver == "mps"
    ]
    # A target every run reaches: each series is then answered from a measured run.
    target = {**_grid("fipy", 200, 1.0, 1.0), "reference_error_rms": 0.0, "resolved": True}
    entries = pareto.answer(rows, {}, target)["arrangements"].values()
    assert sorted(e["name"] for e in entries) == sorted({conv.series_name(r) for r in rows})
    assert {e["kind"] for e in entries} == {"measured"}
    # The best preset runs as a series on every arrangement, (a) relaxed included.
    for arrangement in conv.SERIES_VARIANT_ARRANGEMENTS:
        name = conv.series_name(_mps(arrangement, conv.SERIES_VARIANT, 0, 0, 0, 0))
        assert name in {e["name"] for e in entries}
