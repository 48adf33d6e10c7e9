"""Study logic: order fits, the Pareto front, stability outcomes, failure records, file checks.

Fast: no real solver runs here, except one tiny MPS run that the safety checks stop
(the real blow-up path: failure record, reason/step/time, a clean last-good file).
"""

import json
import math

import numpy as np
import pytest

from comparisons import executor
from comparisons.executor import register_solver, run_specs
from comparisons.store import RunSpec, RunStore
from comparisons.studies import common, failures, measures, pareto, stability
from comparisons.studies import convergence as conv
from mps.io import KIND_FLUID, particle_dataset, read_run
from mps.scene import load_scene

SCENE = load_scene("hot_blob")


# --------------------------------------------------------------------------- order fits


def test_fit_order_recovers_an_exact_power_law():
    l0 = np.array([0.04, 0.02, 0.01, 0.005])
    fit = measures.fit_order(l0, 3.0 * l0**1.7)
    assert fit.slope == pytest.approx(1.7, rel=1e-12)
    assert fit.stderr == pytest.approx(0.0, abs=1e-12)
    assert fit.predict(0.0025) == pytest.approx(3.0 * 0.0025**1.7, rel=1e-10)
    assert fit.solve(3.0 * 0.001**1.7) == pytest.approx(0.001, rel=1e-10)


def test_fit_order_standard_error_matches_least_squares(rng):
    l0 = np.array([0.04, 0.02, 0.01, 0.005, 0.0025])
    noise = np.exp(rng.normal(0.0, 0.1, l0.size))
    fit = measures.fit_order(l0, 0.5 * l0**2 * noise)
    # The textbook slope variance: s^2 / sum((x - mean x)^2), s^2 = SSR / (n - 2).
    x, y = np.log(l0), np.log(0.5 * l0**2 * noise)
    slope, intercept = np.polyfit(x, y, 1)
    ssr = np.sum((y - (slope * x + intercept)) ** 2)
    se = math.sqrt(ssr / (x.size - 2) / np.sum((x - x.mean()) ** 2))
    assert fit.slope == pytest.approx(slope, rel=1e-10)
    assert fit.stderr == pytest.approx(se, rel=1e-10)
    assert fit.stderr > 0.0


def test_fit_order_two_points_has_no_standard_error():
    fit = measures.fit_order([0.02, 0.01], [4e-2, 1e-2])
    assert fit.slope == pytest.approx(2.0)
    assert math.isnan(fit.stderr)


@pytest.mark.parametrize(
    "x, e, match",
    [
        ([0.1], [1.0], "at least 2"),
        ([0.1, 0.1], [1.0, 2.0], "distinct"),
        ([0.1, 0.0], [1, 2], "> 0"),
    ],
)
def test_fit_order_rejects_bad_input(x, e, match):
    with pytest.raises(common.StudyError, match=match):
        measures.fit_order(x, e)


def test_orders_leave_out_unresolved_points():
    rows = []
    for n, err, resolved in (
        (625, 4e-2, True),
        (2500, 1e-2, True),
        (10000, 2.5e-3, True),
        (40000, 2.4e-3, False),
    ):
        rows.append(
            {
                "variant": "",
                "solver": "mps",
                "arrangement": "lattice",
                "time": 0.005,
                "run": f"N={n}",
                "particles": n,
                "l0": 1 / math.sqrt(n),
                "rms_T": err,
                "resolved": resolved,
            }
        )
    fits = conv.orders(rows)[("MPS (b) lattice", 0.005)]
    assert fits["left_out"] == ["N=40000"]
    assert fits["l0"].slope == pytest.approx(2.0)
    assert fits["N"].slope == pytest.approx(-1.0)


def test_orders_fit_the_series_variant_apart_and_skip_other_variants():
    """The best variant's rows form their own series; other option variants (Pareto rows)
    are in no fit. Errors ~ l0^2 and ~ l0^1 by construction."""
    rows = []
    for variant, order in ((conv.SERIES_VARIANT, 2.0), ("", 1.0), ("courant 0.5", 3.0)):
        for n in (625, 2500, 10000):
            rows.append(
                {
                    "variant": variant,
                    "solver": "mps",
                    "arrangement": "jitter",
                    "time": 0.005,
                    "run": f"N={n} {variant}",
                    "particles": n,
                    "l0": 1 / math.sqrt(n),
                    "rms_T": 0.5 * (1 / math.sqrt(n)) ** order,
                    "resolved": True,
                }
            )
    fits = conv.orders(rows)
    assert set(fits) == {
        ("MPS jitter 0.1", 0.005),
        (f"MPS jitter 0.1 {conv.SERIES_VARIANT}", 0.005),
    }
    assert fits[(f"MPS jitter 0.1 {conv.SERIES_VARIANT}", 0.005)]["l0"].slope == pytest.approx(2.0)
    assert fits[("MPS jitter 0.1", 0.005)]["l0"].slope == pytest.approx(1.0)


# --------------------------------------------------------------------------- Pareto


def test_pareto_front_keeps_only_undominated_points():
    times = [1.0, 2.0, 3.0, 4.0, 2.5, math.nan]
    errors = [5.0, 3.0, 3.5, 1.0, 3.0, 0.1]
    # 2.5 s / 3.0 is dominated by 2.0 s / 3.0 (same error, slower); 3 s by 2 s; nan never.
    assert pareto.pareto_front(times, errors) == [0, 1, 3]


def test_pareto_answer_extrapolates_from_the_fitted_order_when_not_reached():
    rows = _mps_lattice_rows(*_power_law_points())
    target = _fipy_target(0.1 / 64)
    result = pareto.answer(rows, conv.orders(rows), target)
    entry = result["arrangements"]["lattice"]
    assert entry["kind"] == "extrapolated"
    # error ~ N^-1/2 reaches 1/64 of the N=625 error at 625 * 64^2; time ~ N^1.5.
    assert entry["particles"] == pytest.approx(625 * 64**2, rel=1e-9)
    assert entry["wall_time"] == pytest.approx(2.0 * 64**3, rel=1e-9)


def test_pareto_answer_extrapolates_the_wall_time_from_the_two_largest_counts():
    # The smallest run's fixed costs (here 20 s at N = 625) must not flatten the slope the
    # wall time is extrapolated with: the two largest counts set it (N^1.5 here).
    rows = _mps_lattice_rows(*_power_law_points(fixed_cost_at_625=20.0))
    entry = pareto.answer(rows, conv.orders(rows), _fipy_target(0.1 / 64))["arrangements"][
        "lattice"
    ]
    assert entry["time_slope"] == pytest.approx(1.5, rel=1e-9)
    assert entry["time_fit_counts"] == [2500, 10000]
    assert entry["wall_time"] == pytest.approx(2.0 * 64**3, rel=1e-9)


def _fipy_target(rms_T: float) -> dict:
    """A resolved FiPy 200 x 200 target row of the Pareto answer (70 s)."""
    return {
        "solver": "fipy",
        "grid": 200,
        "rms_T": rms_T,
        "wall_time": 70.0,
        "resolved": True,
        "reference_error_rms": 1e-5,
    }


def _power_law_points(fixed_cost_at_625: float = 0.0) -> list[tuple[int, float, float]]:
    """(N, error, wall s) with error ~ N^-1/2 and wall time ~ N^1.5, plus a fixed cost at 625."""
    return [
        (
            n,
            0.1 * (n / 625) ** -0.5,
            2.0 * (n / 625) ** 1.5 + (fixed_cost_at_625 if n == 625 else 0.0),
        )
        for n in (625, 2500, 10000)
    ]


def _mps_lattice_rows(*points: tuple[int, float, float]) -> list[dict]:
    """Pareto rows of resolved MPS lattice runs at t = 0.005 from (N, RMS error, wall s)."""
    return [
        {
            "solver": "mps",
            "variant": "",
            "arrangement": "lattice",
            "particles": n,
            "rms_T": e,
            "wall_time": w,
            "l0": n**-0.5,
            "time": 0.005,
            "run": f"N={n}",
            "resolved": True,
        }
        for n, e, w in points
    ]


def test_pareto_answer_measured_when_reached():
    rows = _mps_lattice_rows((625, 1e-1, 2.0), (2500, 1e-2, 15.0), (10000, 1e-3, 120.0))
    target = _fipy_target(2e-2)
    entry = pareto.answer(rows, conv.orders(rows), target)["arrangements"]["lattice"]
    assert (entry["kind"], entry["particles"], entry["wall_time"]) == ("measured", 2500, 15.0)


def test_pareto_answer_uses_the_at_particles_error_and_the_series_variant():
    """Rows with an at-particles error are judged and fitted on it (here ~ N^-1 while the
    cell-interpolated error is stuck at its floor), and the series variant is its own entry."""
    rows = []
    for variant in ("", conv.SERIES_VARIANT):
        for r in _mps_lattice_rows((625, 5e-2, 2.0), (2500, 5e-2, 16.0), (10000, 5e-2, 128.0)):
            n = r["particles"]
            at = 0.1 * (n / 625) ** -1.0 if variant else 0.1
            rows.append(
                {**r, "variant": variant, "rms_T_at_particles": at, "resolved_at_particles": True}
            )
    target = _fipy_target(0.1 / 64)
    result = pareto.answer(rows, conv.orders(rows), target)["arrangements"]
    assert result["lattice"]["kind"] == "none"  # flat at-particles error: no order
    entry = result[f"lattice {conv.SERIES_VARIANT}"]
    assert entry["name"] == f"MPS (b) lattice {conv.SERIES_VARIANT}"
    assert entry["kind"] == "extrapolated"
    # error ~ N^-1 reaches 1/64 of the N = 625 error at 625 * 64; time ~ N^1.5.
    assert entry["particles"] == pytest.approx(625 * 64, rel=1e-9)
    assert entry["wall_time"] == pytest.approx(2.0 * 64**1.5, rel=1e-9)


# --------------------------------------------------------------------------- stability


def _particle_run(x, y, T, kind, ddrms, ke):
    n_t = len(ddrms)
    t = np.linspace(0.0, 0.005, n_t)
    return particle_dataset(
        scene=SCENE,
        solver="mps",
        options={},
        times=np.array([0.0]),
        fields={"x": x[None], "y": y[None], "T": T[None], "u": 0 * x[None], "v": 0 * x[None]},
        kind=kind,
        t_diag=t,
        diagnostics={"density_deviation_rms": np.asarray(ddrms), "kinetic_energy": np.asarray(ke)},
    )


def test_file_problems_finds_nan_and_particles_outside_the_box():
    x = np.array([0.2, 0.5, 0.8, 1.02])
    y = np.array([0.2, 0.5, 0.8, 0.5])
    kind = np.array([KIND_FLUID, KIND_FLUID, KIND_FLUID, KIND_FLUID + 1])  # last: a wall particle
    flat = np.full(20, 1e-3)
    clean = _particle_run(x, y, np.zeros(4), kind, flat, flat)
    assert stability.file_problems(clean) == []  # a wall particle beyond x = 1 is allowed
    kind_fluid = np.full(4, KIND_FLUID)
    outside = stability.file_problems(_particle_run(x, y, np.zeros(4), kind_fluid, flat, flat))
    assert len(outside) == 1 and "particle 3" in outside[0] and "outside the box" in outside[0]
    nan_T = np.array([0.0, np.nan, 0.0, 0.0])
    problems = stability.file_problems(_particle_run(x, y, nan_T, kind, flat, flat))
    assert problems == ["T: 1 non-finite values"]


def test_drift_rules():
    x = y = np.array([0.2, 0.5, 0.8])
    kind = np.full(3, KIND_FLUID)
    steady = np.full(40, 1e-3)
    growing = np.linspace(1e-3, 1e-2, 40)  # last quarter ~ 2.8x the second quarter
    ds = _particle_run(x, y, np.zeros(3), kind, growing, steady)
    assert stability.density_drift(ds) > stability.DRIFT_FACTOR
    assert stability.energy_growth(ds) == pytest.approx(0.0, abs=1e-12)
    ds = _particle_run(x, y, np.zeros(3), kind, steady, growing)
    assert stability.density_drift(ds) == pytest.approx(1.0)
    assert stability.energy_growth(ds) > stability.ENERGY_GROWTH


@pytest.mark.parametrize(
    "error, drift, growth, settles, outcome",
    [
        (1e-2, 1.0, 0.0, False, "within tolerance"),
        (1e-1, 1.0, 0.0, False, "completed, outside tolerance"),
        (1e-2, 3.0, 0.0, False, "drifting"),
        (1e-2, 1.0, 0.5, False, "within tolerance"),  # energy rule only for settling runs
        (1e-2, 1.0, 0.5, True, "drifting"),
        (math.nan, None, None, False, "completed, outside tolerance"),
    ],
)
def test_classify(error, drift, growth, settles, outcome):
    assert stability.classify(error, 2e-2, drift, growth, settles) == outcome


def test_failure_details_other_errors_are_failed():
    details = failures.failure_details({"error": "OptionsError: MPS option courant = 2: bad"})
    assert details["outcome"] == "failed" and "courant" in details["reason"]


def _raises_blowup(scene, options, path):
    from mps.run import SimulationBlowup

    raise SimulationBlowup(
        reason="non_finite",
        step=12,
        time=0.000125,
        particle=7,
        position=(0.25, 0.5),
        detail="particle 7 has a non-finite u (nan)",
        solver="MPS",
        scene="hot_blob",
    )


@pytest.fixture
def fake_blowup():
    register_solver("fake-blowup", _raises_blowup)
    yield
    executor.SOLVERS.pop("fake-blowup", None)


def test_a_blowup_through_the_executor_is_classified_with_reason_step_and_time(
    tmp_path, fake_blowup
):
    store = RunStore(tmp_path, code_hash=lambda s: "v1")
    (path,) = run_specs(
        [RunSpec("fake-blowup", SCENE, {"a": 1})], store=store, workers=1, progress=False
    )
    assert executor.is_failure(path)
    details = failures.failure_details(json.loads(path.read_text()))
    assert details["outcome"] == "stopped by safety checks"
    assert details["reason"] == "particle 7 has a non-finite u (nan)"
    assert (details["step"], details["stop_time"]) == (12, 0.000125)
    # Read from the stop's fields, not its text: the particle and where it was come along.
    stop = failures.stop_fields(json.loads(path.read_text()))
    assert (stop["cause"], stop["particle"], stop["position"]) == ("non_finite", 7, [0.25, 0.5])


def test_a_real_mps_blowup_leaves_a_clean_last_good_file(tmp_path):
    """A run the safety checks stop: no run file, a record, a last-good file with no NaN.

    ppe_relaxation = 1 blows up within 40 steps at N = 2500 (mps/options.py's note); at
    N = 100 on hot_blob it is stopped within the first few dozen steps (measured 2026-12-14).
    """
    from mps.options import MPSOptions

    options = MPSOptions.from_dict({"particles": 100, "ppe_relaxation": 1.0, "max_steps": 400})
    spec = RunSpec("mps", SCENE, options.to_dict(), label="blows up")
    store = RunStore(tmp_path)
    (path,) = run_specs([spec], store=store, workers=1, progress=False)
    assert executor.is_failure(path), "expected the safety checks to stop this run"
    assert not store.path_for(spec).exists()
    record = json.loads(path.read_text())
    details = failures.failure_details(record)
    assert details["outcome"] == "stopped by safety checks"
    assert details["step"] >= 1 and details["stop_time"] > 0.0
    last_good = read_run(record["last_good_state"])
    assert stability.file_problems(last_good) == []


def test_file_problems_ignores_only_the_step_quantities_of_the_initial_sample():
    x = y = np.array([0.2, 0.5, 0.8])
    kind = np.full(3, KIND_FLUID)
    flat = np.full(10, 1e-3)
    ds = _particle_run(x, y, np.zeros(3), kind, flat, flat)
    dt = np.full(10, 1e-4)
    dt[0] = np.nan  # the t = 0 sample precedes the first step: undefined, as in every MPS file
    ds["dt"] = ("t_diag", dt)
    assert stability.file_problems(ds) == []
    dt[4] = np.nan
    ds["dt"] = ("t_diag", dt)
    assert stability.file_problems(ds) == ["dt: 1 non-finite values"]


@pytest.mark.parametrize("quick", [True, False])
def test_stress_run_labels_name_one_run_each(quick):
    runs = stability.stress_runs(stability.plan(quick))
    by_label = {}
    for s in runs:
        for r in (s.run, s.reference):
            if r is not None:
                assert by_label.setdefault(r.label, r.spec) == r.spec, r.label
    sweeps = {s.sweep for s in runs}
    assert {"courant", "Ra", "Pr", "jitter"} <= sweeps
    assert ("long" in sweeps) is (not quick)
    courant = [s.value for s in runs if s.sweep == "courant"]
    assert min(courant) == 0.05 and max(courant) == 1.0


def test_pareto_target_is_never_below_the_reference_error():
    rows = _mps_lattice_rows((625, 1e-1, 2.0), (2500, 1e-2, 15.0))
    target = {
        "solver": "fipy",
        "grid": 200,
        "rms_T": 1e-5,
        "wall_time": 70.0,
        "resolved": False,
        "reference_error_rms": 1e-2,
    }
    result = pareto.answer(rows, conv.orders(rows), target)
    assert result["target_error"] == 1e-2 and not result["target_resolved"]
    assert result["arrangements"]["lattice"]["particles"] == 2500


@pytest.mark.parametrize("quick", [True, False])
def test_convergence_and_pareto_plans_build_valid_specs(quick):
    p = conv.plan(quick)
    scene = common.study_scene(p.output_step)
    runs = conv.convergence_runs(p, scene)
    runs += [
        common.mps_run(scene, n, "lattice", v.name, **v.changes)
        for n in pareto.variant_counts(quick)
        for v in pareto.variants(quick)
    ]
    labels = [r.label for r in runs]
    assert len(labels) == len(set(labels))
    counts = {r.particles for r in runs if r.solver == "mps"}
    assert counts == ({625, 2500, 10000} if quick else {625, 2500, 10000, 40000, 160000})
    # (a) relaxed at every count, for both methods: never replaced by another arrangement.
    seed = {(r.arrangement, r.particles) for r in runs if r.solver == "mps" and not r.variant}
    assert {(a, n) for a in ("relaxed", "lattice", "jitter") for n in p.counts} <= seed
    series = {(r.arrangement, r.particles) for r in runs if r.variant == conv.SERIES_VARIANT}
    assert series == {
        (a, n) for a in ("relaxed", "lattice", "jitter") for n in p.series_variant_counts
    }


def test_steady_benard_rows_differ_from_the_references_mean():
    from comparisons.studies import heavy_layer

    def row(solver, nu, vrms):
        return {
            "solver": solver,
            "nusselt_bottom": nu,
            "nusselt_top": -nu,
            "nusselt_volume": 0.96 * nu,
            "vrms": vrms,
            "nusselt_bottom_spread": 0.0,
            "vrms_spread": 0.0,
            "wall_time": 1.0,
        }

    # references' mean: Nu 4.5, vrms 40; MPS +10 % and -5 %
    rows = [row("mps", 4.95, 38.0), row("projection", 4.0, 39.0), row("fipy", 5.0, 41.0)]
    rows.append(row("pypde", 4.5, 40.0))
    rows[0]["nusselt_bottom_diagnostic"] = 5.25
    lines = heavy_layer.steady_table_rows(rows)
    assert lines[0].split("|")[8:10] == [" +10.0% ", " -5.0% "]
    assert lines[1].split("|")[8:10] == [" -11.1% ", " -2.5% "]
    assert lines[0].split("|")[11] == " 5.25 " and lines[1].split("|")[11] == "  "
    # the volume Nusselt number and its difference from the wall value
    assert lines[0].split("|")[4:6] == [" 4.752 ", " -4.0% "]


def test_heavy_layer_study_runs_both_scenes_at_two_particle_counts_for_both_methods():
    from comparisons.studies import heavy_layer

    for quick in (True, False):
        p = heavy_layer.plan(quick=quick)
        specs = heavy_layer.study_specs(p)
        # Three Benard counts: the mean velocity's order in l0 needs more than two.
        assert len(p.benard_counts) >= 3 and p.particles in p.benard_counts
        assert len(p.heavy_counts) >= 2 and p.particles in p.heavy_counts
        counts = [(n, "benard") for n in p.benard_counts]
        for n, scene in counts + [(n, "heavy_layer") for n in p.heavy_counts]:
            for solver in ("mps", heavy_layer.VARIANT_SOLVER):
                spec = specs[heavy_layer.particle_ladder_label(solver, n, p, scene)]
                assert spec.scene_name == scene and spec.options["particles"] == n
                assert spec.options["arrangement"] == heavy_layer.ARRANGEMENT
                gradient = "corrected" if solver != "mps" else "min-reference"
                assert spec.options["gradient"] == gradient
        # The best preset's heavy layer from the jittered lattice too, at two counts.
        assert len(p.check_counts) >= 2
        for n in p.check_counts:
            spec = specs[heavy_layer.check_label(n)]
            assert spec.scene_name == "heavy_layer" and spec.options["particles"] == n
            assert spec.options["arrangement"] == heavy_layer.ARRANGEMENT_CHECK == "jitter"
            assert spec.options["gradient"] == "corrected"


def test_heavy_layer_study_runs_the_variant_on_both_scenes():
    from comparisons.studies import heavy_layer

    specs = heavy_layer.study_specs(heavy_layer.plan(quick=True))
    for label in (heavy_layer.VARIANT_LABEL, heavy_layer.VARIANT_BENARD_LABEL):
        assert specs[label].options["gradient"] == "corrected"
        assert specs[label].options["shifting"] == "fickian"
    assert specs[heavy_layer.VARIANT_BENARD_LABEL].scene_name == "benard"
    assert specs["mps benard"].options["gradient"] == "min-reference"


def test_the_report_answers_the_steady_benard_differences():
    from comparisons.report import study_answers
    from comparisons.studies import heavy_layer
    from comparisons.studies.common import StudyResult

    def row(solver, nu, vrms):
        return {"solver": solver, "nusselt_bottom": nu, "vrms": vrms}

    steady = [row("mps", 4.4, 36.0), row("projection", 4.0, 40.0), row("fipy", 4.0, 40.0)]
    numbers = {"plan": heavy_layer.plan(quick=True), "steady": steady}
    text = study_answers([StudyResult("heavy_layer", "", numbers=numbers)])
    assert "(their mean; N = 2500, arrangement (a))?** mps: Nu +10.0%, vrms -10.0%." in text


def test_within_tolerance_follows_the_stated_absolute_tolerance():
    # The label is decided by the error against the one tolerance, nothing relative: at the
    # tolerance is within it, the next float above is outside, whatever other runs did.
    tolerance = 2.5e-3
    assert stability.classify(tolerance, tolerance, 1.0, 0.0, False) == stability.WITHIN
    above = math.nextafter(tolerance, 1.0)
    assert stability.classify(above, tolerance, 1.0, 0.0, False) == stability.OUTSIDE
    # No tolerance measured (its reference run failed): nothing is within tolerance.
    assert stability.classify(1e-9, math.nan, 1.0, 0.0, False) == stability.OUTSIDE


def test_stopped_outcomes_name_their_cause():
    stopped = {"outcome": "stopped by safety checks", "cause": "left_box"}
    assert stability.failed_outcome(stopped) == "stopped: left_box"
    assert stability.outcome_category("stopped: left_box") == stability.STOPPED
    assert stability.failed_outcome({"outcome": "failed"}) == stability.FAILED
    assert set(stability.OUTCOME_COLOURS) == set(stability.OUTCOMES)


def test_each_report_mode_has_its_own_folder_and_names_its_command(tmp_path):
    from comparisons.report import report_command, report_dir
    from comparisons.studies.common import StudySettings, study_start

    # The default and the full report are both committed: neither may overwrite the other.
    folders = {(q, f): report_dir(q, f, tmp_path) for q, f in ((False, False), (False, True))}
    assert folders == {(False, False): tmp_path, (False, True): tmp_path / "full"}
    assert report_dir(True, False, tmp_path) == tmp_path / "quick"
    assert report_command(False, False) == "make compare"
    assert report_command(False, True) == "make compare FULL=1"
    # A study run by the report names the report's command, not its own.
    settings = StudySettings(out_dir=tmp_path, quick=True, command="make compare FULL=1")
    assert study_start("mpsbench study stability", settings).command == "make compare FULL=1"
    alone = StudySettings(out_dir=tmp_path, quick=True)
    assert study_start("mpsbench study stability", alone).command == (
        "mpsbench study stability --quick"
    )


def test_the_arrangement_effect_is_judged_against_the_two_runs_floors(monkeypatch):
    from comparisons.studies import arrangement_effect as effect
    from comparisons.studies.common import StudyRun

    # (a)-(b) differences by count: resolved at 625 (0.05 > 2 x 0.0141), not at 2500.
    differences = {625: 0.05, 2500: 0.01}
    monkeypatch.setattr(
        effect,
        "ab_difference",
        lambda a, b, ref, times: {t: differences[a] for t in times},
    )
    runs, rows, datasets = [], [], {}
    for n in (625, 2500):
        for arrangement, error in (("relaxed", 0.02), ("lattice", 0.04), ("jitter", 0.03)):
            label = f"{arrangement} {n}"
            runs.append(StudyRun(label, None, "mps", arrangement, n))
            datasets[label] = n  # stands in for the run file: the monkeypatched pair reads it
            for t in effect.ERROR_TIMES:
                rows.append(
                    {
                        "variant": "",
                        "arrangement": arrangement,
                        "particles": n,
                        "time": t,
                        "rms_T_at_particles": error,
                        "at_particles_floor_rms": 1e-3,
                        "interpolation_floor_rms": 0.01,
                    }
                )
    out = effect.effect_rows(runs, rows, datasets, None, ("",))
    last = {r["particles"]: r for r in out if r["time"] == effect.ERROR_TIMES[-1]}
    assert last[625]["difference_floor"] == pytest.approx(math.sqrt(2) * 0.01)
    assert last[625]["resolved"] and not last[2500]["resolved"]
    assert last[625]["error_ratio_ab"] == pytest.approx(0.5)
    line = effect.answer_line(out)
    assert "seed's method" in line and "resolved at N = 625" in line
    # A count whose (b) run stopped has no pair, and the answer says so.
    runs.append(StudyRun("relaxed 10000", None, "mps", "relaxed", 10000))
    out = effect.effect_rows(runs, rows, datasets, None, ("",))
    assert "no (a)/(b) pair at N = 10,000 (a run stopped or was not made" in effect.answer_line(out)


def test_the_route_check_judges_the_split_route_by_two_full_builds():
    from comparisons.studies import arrangement_routes as routes

    t = f"error_t{routes.ERROR_TIMES[-1]:g}"

    def row(method, arrangement, error):
        return {"method": method, "arrangement": arrangement, t: error}

    rows = []
    for method in routes.METHODS:
        rows += [
            row(method, "full route N=2500", 0.010),
            row(method, "full route, previous build N=2500", 0.012),  # spread 0.002
            row(method, "split route N=2500", 0.011),  # gap 0.001: within
            row(method, "full route N=10000", 0.004),
            row(method, "split route N=10000", 0.007),  # gap 0.003: outside
        ]
    line = routes.route_answer(rows)
    assert line.count("within the two full-route builds' spread") == len(routes.METHODS)
    assert line.count("outside the two full-route builds' spread") == len(routes.METHODS)
    specs = routes.route_specs(common.study_scene(common.OUTPUT_STEP))
    # Both methods from every arrangement of the check, each at its own count.
    assert len(specs) == 2 * len(routes.route_sources())


def test_a_moved_stores_failed_run_keeps_its_last_good_state(tmp_path):
    """The stability table finds a failed run's last good state beside its record, not at
    the path the record names (the store's place when the run was made): a store moved
    since (a fresh clone's, here from a/ to b/) gives the same cells. Same run as above."""
    from mps.options import MPSOptions

    options = MPSOptions.from_dict({"particles": 100, "ppe_relaxation": 1.0, "max_steps": 400})
    spec = RunSpec("mps", SCENE, options.to_dict(), label="blows up")
    (made,) = run_specs([spec], store=RunStore(tmp_path / "a"), workers=1, progress=False)
    before = stability.failed_run_cells(made)
    (tmp_path / "a").rename(tmp_path / "b")
    moved = tmp_path / "b" / made.relative_to(tmp_path / "a")
    assert json.loads(moved.read_text())["last_good_state"].startswith(str(tmp_path / "a"))
    after = stability.failed_run_cells(moved)
    assert before["file_problems"] == after["file_problems"] == "none"
    assert after["last_good_state"] == failures.last_good_state(moved)
    assert after["last_good_state"].is_file()
    moved_keys = ("last_good_state", "error_text")
    assert {k: v for k, v in before.items() if k not in moved_keys} == {
        k: v for k, v in after.items() if k not in moved_keys
    }
    # The error text names the last good state where it is now, not where it was made.
    assert str(tmp_path / "a") not in after["error_text"]
    assert str(failures.last_good_state(moved)) in after["error_text"]
    (line,) = failures.failure_lines({"blows up": moved})
    assert str(tmp_path / "a") not in line and str(failures.last_good_state(moved)) in line


def test_mean_motion_reads_the_fluids_mean_velocity_at_the_samples_given():
    import xarray as xr

    from comparisons.studies.heavy_layer_numbers import mean_motion

    v = np.array([0.5, -0.02, 0.01, -0.004, 0.003])
    u = np.array([0.3, 0.001, -0.006, 0.002, 0.0])
    ds = xr.Dataset(
        {"mean_v_over_vrms": ("t_diag", v), "mean_u_over_vrms": ("t_diag", u)},
        coords={"t_diag": np.linspace(0.0, 0.4, 5)},
    )
    window = np.array([False, True, True, True, True])  # the first sample is not steady
    m = mean_motion(ds, window)
    assert m["mean_v_max"] == pytest.approx(0.02)
    assert m["mean_v_mean"] == pytest.approx((0.02 + 0.01 + 0.004 + 0.003) / 4)
    assert m["mean_u_max"] == pytest.approx(0.006)
    # A grid run has no such diagnostic: nan, not zero.
    grid = mean_motion(xr.Dataset(coords={"t_diag": np.linspace(0.0, 0.4, 5)}), window)
    assert all(math.isnan(value) for value in grid.values())


def test_mean_motion_ladder_fits_the_order_in_l0():
    from comparisons.studies.heavy_layer import mean_motion_ladder
    from comparisons.studies.heavy_layer_numbers import MEAN_MOTION_MEASURES

    # max ~ l0^1 and mean ~ l0^2 with l0 ~ N^-1/2; u not measured at the finest count.
    ladder = [
        (
            n,
            {
                "mean_v_max": 0.04 * (625 / n) ** 0.5,
                "mean_v_mean": 0.01 * 625 / n,
                "mean_u_max": math.nan if n == 10000 else 0.03,
            },
        )
        for n in (625, 2500, 10000)
    ]
    m = mean_motion_ladder(ladder)
    assert m["counts"] == [625, 2500, 10000]
    assert set(m["values"]) == set(MEAN_MOTION_MEASURES)
    assert m["orders"]["mean_v_max"][0] == pytest.approx(1.0)
    assert m["orders"]["mean_v_mean"][0] == pytest.approx(2.0)
    assert m["orders"]["mean_u_max"][0] == pytest.approx(0.0, abs=1e-12)  # two finite points
    assert math.isnan(m["orders"]["mean_u_max"][1])
    assert math.isnan(mean_motion_ladder(ladder[:1])["orders"]["mean_v_max"][0])
