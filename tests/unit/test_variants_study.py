"""The MPS-variants study (comparisons/studies/variants.py and its variant_* modules): tables
and answers from synthetic rows, and one tiny end-to-end run through the executor."""

import json
import math

import numpy as np
import pytest

from comparisons.store import RunStore
from comparisons.studies import common, measures, variant_answers, variant_rows
from comparisons.studies import method_variants as mv
from comparisons.studies import variants as va
from mps.io import grid_dataset, particle_dataset, write_run
from mps.scene import load_scene

TIMES = (0.0025, 0.005)


def _row(
    variant,
    role,
    n,
    t,
    rms,
    *,
    resolved=True,
    cpu=0.01,
    wall=0.02,
    completed=True,
    rms_at=None,
    at_floor=1e-5,
):
    rms_at = rms if rms_at is None else rms_at
    return {
        "variant": variant,
        "role": role,
        "particles": n,
        "l0": n**-0.5,
        "time": t,
        "rms_T": rms if completed else math.nan,
        "floor": 1e-3,
        "resolved": resolved and completed,
        "rms_T_at_particles": rms_at if completed else math.nan,
        "at_particles_floor": at_floor,
        "resolved_at_particles": completed and rms_at > measures.FLOOR_MARGIN * at_floor,
        "completed": completed,
        "outcome": "completed" if completed else "stopped: particle 1 left the box",
        "cpu_per_step": cpu if completed else math.nan,
        "wall_per_step": wall if completed else math.nan,
        "ppe_iterations_per_step": 12.0 if completed else math.nan,
    }


def _synthetic(variants_errors, at_orders=None):
    """Rows for each variant: {name: (err_a, err_b, order, cpu)} at both times; the
    at-particles error of the jitter runs follows at_orders[name] (default: the same order)."""
    rows = []
    for name, (err_a, err_b, order, cpu) in variants_errors.items():
        at_order = (at_orders or {}).get(name, order)
        for t in TIMES:
            rows.append(_row(name, "a", 2500, t, err_a, cpu=cpu))
            rows.append(_row(name, "b", 2500, t, err_b, cpu=cpu))
            for n in (625, 2500, 10000):
                rms = 0.3 * (n**-0.5) ** order
                rms_at = 0.2 * (n**-0.5) ** at_order
                rows.append(_row(name, "jitter", n, t, rms, cpu=cpu, rms_at=rms_at))
    return rows


VARIANTS = [
    mv.SEED,
    mv.MethodVariant("ppe hs", {"ppe_source": "hs"}),
    mv.MethodVariant("ppe mixed", {"ppe_source": "mixed"}),
    mv.MethodVariant("gradient corrected", {"gradient": "corrected"}),
    mv.MethodVariant("shifting fickian", {"shifting": "fickian"}),
]
ERRORS = {
    mv.DEFAULT_NAME: (2e-2, 5e-2, 0.5, 0.010),
    "ppe hs": (1.5e-2, 2e-2, 1.0, 0.012),  # best PPE source
    "ppe mixed": (1.8e-2, 3e-2, 0.8, 0.011),
    "gradient corrected": (1.6e-2, 2.4e-2, 1.6, 0.020),  # highest order
    "shifting fickian": (2.5e-2, 6e-2, 0.4, 0.015),  # worse than the seed: not combined
}


def _summary():
    rows = _synthetic(ERRORS)
    # (a)-(b) differences: the seed's 3e-2, hs 6e-3 (5x closer), the rest in between
    diffs = {name: {t: abs(e[1] - e[0]) for t in TIMES} for name, e in ERRORS.items()}
    orders = variant_rows.variant_orders(rows, TIMES)
    return rows, diffs, orders, variant_rows.summary_rows(VARIANTS, rows, diffs, orders, TIMES)


def test_orders_recover_the_synthetic_power_law_and_leave_out_unresolved_points():
    rows = _synthetic(ERRORS)
    rows = [
        {**r, "resolved": False, "rms_T": 1.0}
        if (r["variant"] == "ppe hs" and r["particles"] == 10000 and r["role"] == "jitter")
        else r
        for r in rows
    ]
    orders = variant_rows.variant_orders(rows, TIMES)
    for name, (_, _, order, _) in ERRORS.items():
        fit = orders[(name, 0.005)]["fit"]
        assert fit.slope == pytest.approx(order, rel=1e-10)
    hs = orders[("ppe hs", 0.005)]
    assert hs["used"] == [625, 2500] and hs["left_out"] == [10000]
    assert hs["fit"].points == 2 and math.isnan(hs["fit"].stderr)


def test_at_particles_orders_use_their_own_error_and_floor():
    # The linear error of the seed's jitter runs is at its floor (unresolved); at the
    # particles the seed converges at 0.9 and gradient corrected at 2.1, except that
    # gradient corrected's N = 10000 run is within 2x its at-particles floor.
    errors = {name: ERRORS[name] for name in (mv.DEFAULT_NAME, "gradient corrected")}
    rows = _synthetic(errors, at_orders={mv.DEFAULT_NAME: 0.9, "gradient corrected": 2.1})
    rows = [
        {**r, "resolved": False} if r["role"] == "jitter" and r["variant"] == mv.DEFAULT_NAME else r
        for r in rows
    ]
    rows = [
        {**r, "rms_T_at_particles": 1.5e-5, "resolved_at_particles": False}
        if r["variant"] == "gradient corrected"
        and r["role"] == "jitter"
        and r["particles"] == 10000
        else r
        for r in rows
    ]
    orders = variant_rows.variant_orders(rows, TIMES)
    seed, gc = orders[(mv.DEFAULT_NAME, 0.005)], orders[("gradient corrected", 0.005)]
    assert seed["fit"] is None and seed["left_out"] == [625, 2500, 10000]
    assert seed["fit_at_particles"].slope == pytest.approx(0.9, rel=1e-12)
    assert gc["used_at_particles"] == [625, 2500] and gc["left_out_at_particles"] == [10000]
    assert gc["fit_at_particles"].slope == pytest.approx(2.1, rel=1e-12)
    summary = variant_rows.summary_rows(VARIANTS[:1] + VARIANTS[3:4], rows, {}, orders, TIMES)
    by = {r["variant"]: r for r in summary}
    assert math.isnan(by[mv.DEFAULT_NAME]["order_t0.005"])
    assert by[mv.DEFAULT_NAME]["order_at_particles_t0.005"] == pytest.approx(0.9, rel=1e-12)
    assert by["gradient corrected"]["order_at_particles_t0.005"] == pytest.approx(2.1, rel=1e-12)
    assert by["gradient corrected"]["order_at_particles_counts_t0.005"] == "625 2500"
    assert by["gradient corrected"]["order_at_particles_left_out_t0.005"] == "10000"
    assert by["gradient corrected"]["at_particles_floor_max"] == 1e-5
    text = "\n".join(variant_answers.answer_lines(summary, orders, TIMES, two_point=False))
    assert (
        "against its own floor): highest gradient corrected, 2.10 in l0 at t = 0.005 (jittered "
        "lattice, N = 625, 2,500 above 2x the floor, two-point fit); the seed's method: 0.90 "
        "(N = 625, 2,500, 10,000)" in text
    )
    assert "higher than the seed's: gradient corrected 2.10" in text


def test_summary_rows_costs_are_ratios_to_the_seed():
    _, diffs, _, summary = _summary()
    by = {r["variant"]: r for r in summary}
    assert by[mv.DEFAULT_NAME]["cpu_per_step_ratio"] == 1.0
    assert by["gradient corrected"]["cpu_per_step_ratio"] == pytest.approx(2.0, rel=1e-12)
    assert by["ppe hs"]["error_b_t0.005"] == 2e-2
    assert by["ppe hs"]["difference_ab_t0.005"] == diffs["ppe hs"][0.005]
    assert by["gradient corrected"]["order_t0.005"] == pytest.approx(1.6, rel=1e-10)
    assert by["ppe hs"]["runs"] == 5 and by["ppe hs"]["completed"] == 5


def test_a_failed_run_has_no_cost_ratio_and_no_pair_error():
    rows = _synthetic({mv.DEFAULT_NAME: ERRORS[mv.DEFAULT_NAME]})
    rows += [
        _row("ppe hs", role, 2500, t, 0.0, completed=False) for t in TIMES for role in ("a", "b")
    ]
    summary = variant_rows.summary_rows(
        VARIANTS[:2], rows, {}, variant_rows.variant_orders(rows, TIMES), TIMES
    )
    hs = summary[1]
    assert hs["outcome_a"].startswith("stopped")
    assert math.isnan(hs["error_a_t0.005"]) and math.isnan(hs["cpu_per_step_ratio"])
    assert hs["completed"] == 0 and hs["runs"] == 2


def test_the_combination_takes_the_best_improving_variant_of_each_option():
    _, _, _, summary = _summary()
    combo, note = variant_rows.pick_combination(summary, VARIANTS, 0.005)
    # ppe: hs (max 2e-2) beats mixed (3e-2); gradient: corrected (2.4e-2); shifting is worse
    # than the seed (6e-2 > 5e-2) and is left out.
    assert combo.changes == {"gradient": "corrected", "ppe_source": "hs"}
    assert combo.name == "gradient corrected + ppe hs"
    assert "beat the seed" in note


def test_no_combination_when_fewer_than_two_options_improve():
    _, _, _, summary = _summary()
    only = [r for r in summary if r["variant"] in (mv.DEFAULT_NAME, "ppe hs", "shifting fickian")]
    combo, note = variant_rows.pick_combination(only, VARIANTS, 0.005)
    assert combo is None and "improving: ppe hs" in note


def test_answers_are_computed_from_the_rows():
    _, _, orders, summary = _summary()
    text = "\n".join(variant_answers.answer_lines(summary, orders, TIMES, two_point=False))
    # closest (a)-(b): ppe hs, |2e-2 - 1.5e-2| = 5e-3 against the seed's 3e-2: 6.00x
    assert "**Which variant brings (a) and (b) closest?** ppe hs" in text
    assert "5.00e-03" in text and "3.00e-02" in text and "6.00x closer" in text
    # highest order: gradient corrected 1.60 (three points, least squares), seed 0.50, on
    # the linear error and (same synthetic orders) at the particles
    assert "On the linear error onto the reference's cells: highest gradient corrected, " in text
    assert "1.60 ± 0.00 in l0 at t = 0.005 (jittered lattice, N = 625, 2,500, 10,000" in text
    assert "the seed's method: 0.50 (N = 625, 2,500, 10,000)" in text
    assert "higher than the seed's: gradient corrected 1.60, ppe hs 1.00, ppe mixed 0.80" in text
    assert "On the at-particles error (the reference sampled at the fluid particles" in text
    assert text.count("highest gradient corrected, 1.60") == 2
    assert "gradient corrected 2.00x" in text and "ppe hs 1.20x" in text
    assert "25 of 25 runs completed." in text


def test_answers_say_when_the_seed_is_closest_and_when_no_order_is_resolved():
    rows = _synthetic({mv.DEFAULT_NAME: ERRORS[mv.DEFAULT_NAME], "ppe hs": ERRORS["ppe hs"]})
    rows = [{**r, "resolved": False} if r["role"] == "jitter" else r for r in rows]
    diffs = {mv.DEFAULT_NAME: {t: 1e-2 for t in TIMES}, "ppe hs": {t: 4e-2 for t in TIMES}}
    orders = variant_rows.variant_orders(rows, TIMES)
    summary = variant_rows.summary_rows(VARIANTS[:2], rows, diffs, orders, TIMES)
    text = "\n".join(variant_answers.answer_lines(summary, orders, TIMES, two_point=True))
    assert "None beats the seed's method" in text and "4.00x the seed's" in text
    assert "On the linear error onto the reference's cells: no variant has two resolved" in text
    # At the particles the same runs are resolved (their own floor is 1e-5): ppe hs 1.00.
    assert "against its own floor): highest ppe hs, 1.00" in text


def test_unavailable_variants_are_reported_with_the_options_error():
    bogus = mv.MethodVariant("ppe bogus", {"ppe_source": "bogus"})
    ok, missing = mv.available_variants((bogus, *mv.SINGLE_VARIANTS[:1]))
    assert "ppe bogus" in missing and "ppe_source = 'bogus'" in missing["ppe bogus"]
    assert [v.name for v in ok] == ([] if mv.SINGLE_VARIANTS[0].name in missing else ["ppe hs"])


def test_cost_of_a_run_file_and_of_a_failure_record():
    scene = load_scene("hot_blob")
    x = y = np.array([0.2, 0.5, 0.8])
    ds = particle_dataset(
        scene=scene,
        solver="mps",
        options={},
        times=np.array([0.0]),
        fields={k: np.zeros((1, 3)) for k in ("x", "y", "u", "v", "p", "T")},
        kind=np.zeros(3, dtype=np.int8),
        t_diag=np.array([0.0]),
        diagnostics={},
        timings={"ppe_solve": 2.0, "neighbours": 1.0},
        extra_attrs={
            "steps": 100,
            "ppe_iterations_mean": 14.5,
            "phase_cpu_seconds": json.dumps({"ppe_solve": 1.5, "neighbours": 0.5}),
        },
    ).assign_attrs(run_wall_time=5.0)
    ds["x"].values[0], ds["y"].values[0] = x, y
    cost = variant_rows.cost_of(ds)
    assert cost["wall_per_step"] == pytest.approx(0.05)
    assert cost["cpu_per_step"] == pytest.approx(0.02)
    assert cost["wall_per_step_ppe_solve"] == pytest.approx(0.02)
    assert cost["ppe_iterations_per_step"] == 14.5
    record = {
        "error": "SimulationBlowup: MPS run of hot_blob stopped: particle 3 left the box: it "
        "crossed the top wall (x = 0.5, y = 1.1) at step 58, t = 0.00342262; last good state",
        "stop": {
            "reason": "left_box",
            "detail": "particle 3 left the box: it crossed the top wall (x = 0.5, y = 1.1)",
            "step": 58,
            "time": 0.00342262,
            "particle": 3,
            "position": [0.5, 1.1],
        },
        "wall_time": 2.9,
    }
    failed = variant_rows.failure_of(record)
    assert failed["outcome"].startswith("stopped: particle 3 left the box")
    assert "at step 58, t = 0.003423" in failed["outcome"]
    assert failed["wall_per_step"] == pytest.approx(0.05) and not failed["completed"]


# --------------------------------------------------------------------------- end to end


def _initial_field_reference(path, scene, n=16):
    """A stand-in for the converged reference: the initial T at every output time (the
    end-to-end test checks the plumbing; the errors' correctness is tested in test_studies)."""
    x = y = (np.arange(n) + 0.5) / n
    X, Y = np.meshgrid(x, y)
    times = np.asarray(scene.output_times)
    T = np.stack([scene.initial_T(X, Y)] * times.size)
    zero = np.zeros_like(T)
    ds = grid_dataset(
        scene=scene,
        solver="projection",
        options={},
        times=times,
        x=x,
        y=y,
        fields={"T": T, "u": zero, "v": zero, "p": zero},
        t_diag=times,
        diagnostics={},
        extra_attrs={"reference": "grid-converged"},
    )
    ds["T_richardson"] = (("time", "y", "x"), T)
    ds["T_error_rms"] = (("time",), np.zeros(times.size))
    write_run(ds, path)
    return path


def test_a_tiny_study_runs_end_to_end(tmp_path):
    """N = 64 on hot_blob to t = 0.0005: the seed's method and one variant, (a) (a jittered
    lattice stands in: no relaxed arrangement at N = 64, and it is the jitter run too) and (b).
    Measured 2026-12-14: 21 s on the loaded 2-core machine with N = 100 / 64 (six runs), so the
    runs are cut to four here."""
    scene = load_scene("hot_blob").replace(end_time=0.0005, output_times=(0.0, 0.00025, 0.0005))
    reference = _initial_field_reference(tmp_path / "reference.nc", scene)
    singles, _ = mv.available_variants()
    # Shifting exercises the most code of the study's inputs (Taylor-corrected T); any other
    # available variant will do when it is not built.
    singles = [v for v in singles if v.name == "shifting fickian"] or singles
    p = va.VariantsPlan(
        64,
        (64,),
        common.QUICK_LEVELS,
        error_times=(0.00025, 0.0005),
        scene=scene,
        reference_path=reference,
        variants=tuple(singles[:1]),
        combine=False,
    )
    settings = common.StudySettings(
        progress=False, out_dir=tmp_path / "out", store=RunStore(tmp_path)
    )
    result = va.run_study(settings, plan_override=p)
    assert result.markdown.startswith("## MPS variants")
    summary = result.numbers["summary"]
    assert len(summary) == 1 + len(singles[:1])
    seed = summary[0]
    assert seed["cpu_per_step_ratio"] == 1.0 and seed["completed"] == seed["runs"] == 3
    assert seed["difference_ab_t0.0005"] > 0.0  # a jittered (a) against the lattice (b)
    assert seed["cpu_per_step_pair_mean"] > 0.0
    # A variant's run may be stopped by the MPS core's safety checks: then it is reported so.
    rows = result.numbers["rows"]
    assert len(rows) == 3 * len(summary) * 2
    for row in rows:
        assert row["completed"] == (row["outcome"] == "completed"), row
        assert row["completed"] or row["outcome"].startswith(("stopped", "failed")), row
        assert math.isfinite(row["rms_T"]) == row["completed"], row
        # Every row carries the at-particles error and its floor (NaN for a stopped run).
        assert math.isfinite(row["rms_T_at_particles"]) == row["completed"], row
        assert math.isfinite(row["at_particles_floor"]) == row["completed"], row
        if row["completed"]:
            # The stand-in reference has no T_levels and T_error_rms = 0: the floor is the
            # spline's own error on the initial hot_blob (16 cells) at the particles' positions
            # of each time, measured 0.041 to 0.060 (N = 64).
            assert 0.0 < row["at_particles_floor"] < 0.12, row
    for key in ("order_at_particles_t0.0005", "order_at_particles_counts_t0.0005"):
        assert key in seed, key
    assert "at-particles" in result.markdown
    runs_csv, summary_csv = result.tables
    assert "rms_T_at_particles" in runs_csv.read_text().splitlines()[0]
    assert "order_at_particles_t0.0005" in summary_csv.read_text().splitlines()[0]
    assert len(runs_csv.read_text().splitlines()) == 1 + 3 * len(summary) * 2
    assert len(summary_csv.read_text().splitlines()) == 1 + len(summary)
    assert result.figures[0].stat().st_size > 0
