"""The report's layout: the verdict table on the index page, one page per study, the answers
on a page of their own. Fast: synthetic study results (numbers shaped like the studies'
own, see each study's run_study), no run."""

import copy
import math
import re
from dataclasses import replace

import pytest

from comparisons import report, verdict
from comparisons.store import CHECKOUT, DEFAULT_ROOT
from comparisons.studies import arrangement, heavy_layer, stability
from comparisons.studies.common import StudyResult, write_csv
from comparisons.studies.method_variants import DEFAULT_NAME

HEADINGS = {
    "arrangement": "Seed problem 3.1: does the initial arrangement matter?",
    "heavy_layer": "Seed problem 3.2: Benard convection with a heavy, non-diffusing layer (Fig. 3)",
    "composition": "Composition: the Rayleigh-Taylor benchmark (van Keken et al. 1997, case 1a)",
    "convergence": "Convergence over particle counts (hot_blob)",
    "pareto": "Run time against error (hot_blob)",
    "stability": "Stability stress tests",
    "variants": "MPS variants (hot_blob)",
    "interpolation": "The interpolation floor",
}
ANCHORS = {
    "arrangement": "seed-problem-31-does-the-initial-arrangement-matter",
    "heavy_layer": "seed-problem-32-benard-convection-with-a-heavy-non-diffusing-layer-fig-3",
    "composition": "composition-the-rayleigh-taylor-benchmark-van-keken-et-al-1997-case-1a",
    "convergence": "convergence-over-particle-counts-hot_blob",
    "pareto": "run-time-against-error-hot_blob",
    "stability": "stability-stress-tests",
    "variants": "mps-variants-hot_blob",
}
ROW_STUDIES = (
    ("arrangement", "convergence"),
    ("variants", "convergence"),
    ("pareto",),
    ("stability",),
    ("variants",),
    ("heavy_layer",),
    ("composition",),
)


def _arrangement_numbers():
    mismatch = {}
    for label, values in (("(a) relaxed", (1.1e-2, 1.67e-2)), ("(b) lattice", (2.0e-2, 4.69e-2))):
        for ref in ("converged", "fipy 200"):
            for t, v in zip((0.0025, 0.005), values):
                mismatch[(label, ref, t)] = v
    return {
        "mismatch": mismatch,
        "reference_pairs": [
            {"pair": "projection 200 - pypde 200", "time": 0.005, "rms_T": 2.9e-4, "max_T": 1e-3}
        ],
        "a_note": "arrangement (a) is the relaxed Benard arrangement",
        "failed": {},
        "floor": 9.2e-3,
        "plan": arrangement.plan(quick=False),
        "metric_rows": [],
        "wall_times": {"(a) relaxed": 9.4, "(b) lattice": 8.3},
    }


def _convergence_numbers():
    def fit(arrangement_name, variant, t, slope, stderr):
        series = f"MPS {arrangement_name}" + (f" {variant}" if variant else "")
        return {
            "series": series,
            "time": t,
            "arrangement": "jitter",
            "variant": variant,
            "slope": slope,
            "stderr": stderr,
            "particles": [625, 2500, 10000, 40000],
        }

    fits = [
        fit("jitter 0.1", "", 0.0025, 0.34, 0.15),
        fit("jitter 0.1", "", 0.005, -0.07, 0.01),
        fit("jitter 0.1", "corrected+fickian", 0.005, 1.86, 0.17),
    ]
    return {
        "orders": {"MPS jitter 0.1 t=0.005": (-0.06, 0.02), "projection t=0.005": (2.19, 0.04)},
        "orders_at_particles": {
            f"{f['series']} t={f['time']:g}": (f["slope"], f["stderr"]) for f in fits
        },
        "at_particles_fits": fits,
        "failed": {},
        "arrangement_answer": "At t = 0.005: seed's method: (a)-(b) RMS difference of T "
        "3.10e-02 at N = 625 (resolved at every N)",
        "total_wall_time": 1528.0,
    }


def _pareto_numbers():
    target = {
        "run": "fipy 200",
        "solver": "fipy",
        "grid": 200,
        "time": 0.005,
        "rms_T": 1.29e-4,
        "wall_time": 18.0,
        "reference_error_rms": 9.0e-6,
        "resolved": True,
    }
    arrangements = {
        "jitter": {"name": "MPS jitter 0.1", "kind": "none", "best_error": 3.28e-2, "reason": "r"},
        "jitter corrected+fickian": {
            "name": "MPS jitter 0.1 corrected+fickian",
            "kind": "extrapolated",
            "particles": 3.19e5,
            "wall_time": 9660.0,
            "error_slope": -0.93,
            "time_slope": 1.46,
            "largest_n": 40000,
            "best_error": 1.10e-3,
        },
    }
    grid_runs = [
        {"run": f"{solver} {n}", "solver": solver, "grid": n, "wall_time": w, "rms_T": e}
        for solver, n, w, e in (
            ("projection", 100, 0.5, 5.98e-4),
            ("projection", 200, 1.5, 1.25e-4),
            ("projection", 400, 20.4, 2.63e-5),
            ("fipy", 100, 3.0, 6.07e-4),
            ("fipy", 200, 18.0, 1.29e-4),
            ("pypde", 200, 27.4, 3.26e-4),
        )
    ]
    return {
        "front": ["projection 100", "projection 200", "projection 400"],
        "answer": {
            "target": target,
            "arrangements": arrangements,
            "target_error": 1.29e-4,
            "target_resolved": True,
        },
        "grid_runs": grid_runs,
        "equal_error": {
            "fipy": {
                "a": "MPS (best)",
                "b": "FiPy",
                "kind": "measured",
                "errors": [6.07e-4, 1.07e-3, 1.9e-3],
                "ratio": [41.2, 23.5, 12.8],
            },
            "projection": {
                "a": "MPS (best)",
                "b": "projection",
                "kind": "no overlap",
                "range_a": [6.07e-4, 3.1e-2],
                "range_b": [2.63e-5, 5.98e-4],
            },
        },
    }


def _stability_numbers():
    outcomes = {
        "MPS hot_blob N=625 ppe hs": "stopped: left_box",
        "MPS hot_blob N=625 courant 0.4": "stopped: left_box",
        "MPS hot_blob N=625 gradient corrected": "stopped: dt_collapse",
        "MPS hot_blob N=625 courant 0.05": stability.OUTSIDE,
        "MPS hot_blob N=2500 courant 0.2": stability.WITHIN,
        "MPS hot_blob N=2500 jitter 0.1": stability.WITHIN,
        "MPS hot_blob N=2500 Pr 0.71": stability.DRIFTING,
    }
    return {
        "tolerance": 2.5e-3,
        "tolerance_run": "fipy 50",
        "outcomes": outcomes,
        "file_problems": {},
        "answer": "at N = 625, 3 of 4 runs did not finish and 0 of the 1 that did are within "
        "tolerance; at N = 2,500, 0 of 3 runs did not finish and 2 of the 3 that did are within "
        "tolerance; no run file holds a NaN or a particle outside the box",
    }


def _summary_row(variant, difference, order, stderr, cpu):
    t = 0.005
    return {
        "variant": variant,
        "changes": "{}",
        f"error_a_t{t:g}": 1.6e-2,
        f"error_b_t{t:g}": 4.6e-2,
        f"difference_ab_t{t:g}": difference,
        f"order_t{t:g}": math.nan,
        f"order_stderr_t{t:g}": math.nan,
        f"order_at_particles_t{t:g}": order,
        f"order_at_particles_stderr_t{t:g}": stderr,
        f"order_at_particles_counts_t{t:g}": "625 2500 10000",
        f"order_at_particles_left_out_t{t:g}": "",
        "floor": 9.2e-3,
        "at_particles_floor_max": 7.8e-5,
        "cpu_per_step_ratio": cpu,
        "runs": 5,
        "completed": 5,
    }


def _variants_numbers():
    summary = [
        _summary_row(DEFAULT_NAME, 3.46e-2, -0.09, 0.01, 1.0),
        _summary_row("shifting fickian", 1.53e-2, 0.54, 0.1, 1.27),
        _summary_row("gradient corrected + shifting fickian", 6.52e-3, 2.16, 0.06, 1.30),
        _summary_row("gradient corrected", math.nan, math.nan, math.nan, math.nan),
    ]
    return {
        "summary": summary,
        "rows": [],
        "unavailable": {},
        "combination": "c",
        "failed": {},
        "elapsed": 1.0,
        "run_seconds": 1.0,
        "answers": ["- **Which variant brings (a) and (b) closest?** a line."],
    }


def _heavy_numbers():
    maxima = {
        "mps benard": [(0.081, 1189.0, 900.0)],
        "mps heavy_layer": [(0.088, 787.6, 500.0)],
        heavy_layer.VARIANT_LABEL: [(0.089, 967.5, 500.0), (0.219, 654.6, 400.0)] * 2,
        "fipy heavy_layer": [(0.118, 1156.0, 800.0), (0.241, 635.5, 400.0), (0.419, 1115, 500)],
    }
    final = {
        label: {"mean_height": h, "fraction_above": 0.8, "fraction_above_max": 0.9}
        for label, h in (
            ("mps heavy_layer", 0.3142),
            (heavy_layer.VARIANT_LABEL, 0.4379),
            ("fipy heavy_layer", 0.4495),
        )
    }
    return {
        "plan": heavy_layer.plan(quick=False),
        "maxima": maxima,
        "steady": [],
        "failed": {},
        "wall_times": {},
        "composition_check": None,
        "variant_composition_check": None,
        "fipy_spread": None,
        "heavy_final": final,
        "converged": {
            "rows": [
                {
                    "run": run,
                    "first_max_time": t,
                    "first_max_kinetic_energy": ke,
                    "fraction_above@0.2": f,
                    "maxima_after_first": m,
                }
                for run, t, ke, f, m in (
                    ("fipy 64 x 64", 0.118, 1156.0, 0.21, 5.0),
                    ("fipy 128 x 128", 0.119, 1150.0, 0.22, 2.0),
                    ("mps heavy_layer N=2500", 0.088, 787.6, 0.30, 0.0),
                )
            ],
            "labels": {
                "first_max_kinetic_energy": "converged (0.5% between the two finest)",
                "maxima_after_first": "not converged (5 / 2 by level)",
            },
            "mps_labels": {
                "mps": {"first_max_kinetic_energy": "not converged (9.0% between the two finest)"}
            },
            "benard_rows": [],
            "benard_labels": {},
        },
    }


def _composition_numbers():
    rows = [
        {
            "label": label,
            "series": label.split(" N=")[0] if "N=" in label else label.rsplit(" ", 1)[0],
            "resolution": res,
            "wall_time": w,
            "first_peak": v,
            "first_peak_time": t,
            "error first_peak": abs(v / 0.0031247 - 1),
            "C_floor": 1e-3,
        }
        for label, res, w, v, t in (
            ("MPS seed's method N=2500", 50.0, 281.0, 0.00669, 148.5),
            ("projection 64", 64.0, 4.0, 0.003122, 207.2),
        )
    ]
    return {
        "plan": None,
        "rows": rows,
        "reference": {
            "levels": [64, 128, 256],
            "first_peak": 0.0031247,
            "first_peak_time": 207.9,
            "first_peak_is": "Richardson estimate",
            "scalars": {"first_max_vrms": {"status": "converging"}},
        },
        "answer": {"C_l1@300": "best MPS run ...", "first_peak": "best MPS run ..."},
        "after_overturn_answer": "from the smoothed interface, mean vrms over t = 500-1000: ...",
        "failed": {},
    }


NUMBERS = {
    "arrangement": _arrangement_numbers,
    "heavy_layer": _heavy_numbers,
    "composition": _composition_numbers,
    "convergence": _convergence_numbers,
    "pareto": _pareto_numbers,
    "stability": _stability_numbers,
    "variants": _variants_numbers,
}


def _sections(leave_out=()):
    sections = [
        StudyResult(
            name,
            f"## {HEADINGS[name]}\n\nText.\n\n![Figure](fig_{name}.png)\n",
            numbers=make(),
        )
        for name, make in NUMBERS.items()
        if name not in leave_out
    ]
    sections.append(StudyResult("interpolation", f"## {HEADINGS['interpolation']}\n\nTable.\n"))
    return sections


def _rows(table):
    """The verdict table's rows (question, number, floor, answer, evidence)."""
    lines = [line for line in table.splitlines() if line.startswith("| (")]
    return [[c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]] for line in lines]


def test_the_verdict_table_has_the_seven_questions_in_order_with_their_links():
    rows = _rows(verdict.verdict_table(_sections()))
    assert [r[0][:3] for r in rows] == ["(1)", "(2)", "(3)", "(4)", "(5)", "(6)", "(7)"]
    for row, studies in zip(rows, ROW_STUDIES):
        assert len(row) == 5
        links = re.findall(r"\[(\w+)\]\(([\w.]+)#([\w-]+)\)", row[4])
        assert links == [(s, f"{s}.md", ANCHORS[s]) for s in studies]
        assert verdict.NOT_RUN not in " ".join(row)
    arrangement_row, order_row, cost_row, break_row, variant_row, heavy_row, mixing_row = rows
    assert "(a) relaxed 1.67e-02, (b) lattice 4.69e-02 (ratio 2.81)" in arrangement_row[1]
    assert "interpolation floor 9.2e-03" in arrangement_row[2]
    assert arrangement_row[3].startswith("Yes: (a) relaxed is 2.81x closer")
    assert "As N grows: At t = 0.005: seed's method" in arrangement_row[3]
    assert "seed's method -0.09 ± 0.01 (N = 625, 2,500, 10,000)" in order_row[1]
    assert "gradient corrected + shifting fickian 2.16 ± 0.06" in order_row[1]
    assert "corrected+fickian 1.86 ± 0.17 (N = 625, 2,500, 10,000, 40,000)" in order_row[1]
    assert "seed's method: does not converge" in order_row[3]
    assert "gradient corrected + shifting fickian: converges, order 2.16" in order_row[3]
    assert "MPS jitter 0.1 corrected+fickian: 9.66e+03 s (extrapolated" in cost_row[1]
    assert "fipy 200 18.0 s (MPS 537x)" in cost_row[1]
    assert "projection 200 1.5 s (MPS 6.44e+03x)" in cost_row[1]
    assert "pypde: no run reaches it (best 3.26e-04)" in cost_row[1]
    assert "target: 1.29e-04, the RMS error of T of fipy 200 at t = 0.005" in cost_row[2]
    assert cost_row[3].startswith("At equal error MPS needs 6.44e+03x projection's, 537x fipy's")
    assert cost_row[3].endswith(
        "; along the fronts (interpolated, never extrapolated) MPS (best) needs 12.8x-41.2x "
        "FiPy's (errors 6.1e-04-1.9e-03), projection: no common error"
    )
    assert (
        "7 stress runs: within tolerance 2, completed, outside tolerance 1, drifting 1"
        in (break_row[1])
    )
    assert "stopped: dt_collapse 1, stopped: left_box 2, failed 0" in break_row[1]
    assert "tolerance 2.50e-03: the RMS error of T of fipy 50" in break_row[2]
    assert break_row[3].startswith("at N = 625, 3 of 4 runs did not finish")
    assert (
        "gradient corrected + shifting fickian: closest (a)-(b) and the highest" in (variant_row[3])
    )
    assert "5.31x closer), within 2x the floor: not resolved" in variant_row[1]
    assert "costs 1.30x the seed's CPU per step" in variant_row[1]
    # The heavy layer leads with the converged measures; the maxima count comes second,
    # labelled by whether FiPy's levels agree on it.
    assert "first kinetic-energy maximum: fipy 128 x 128 t = 0.119, KE 1150" in heavy_row[1]
    assert "mps heavy_layer N=2500 t = 0.088, KE 787.6" in heavy_row[1]
    assert "first maximum's value converged (0.5% between the two finest)" in heavy_row[2]
    assert "maxima after the first not converged (5 / 2 by level)" in heavy_row[2]
    assert "mps counts: first maximum's value not converged (9.0% between" in heavy_row[2]
    assert "off FiPy's finest level by: mps heavy_layer N=2500 32%" in heavy_row[3]
    assert "counts mps heavy_layer N=2500 0, fipy 128 x 128 2" in heavy_row[3]
    assert "reference 0.003125 at t = 207.9 (Richardson estimate)" in mixing_row[1]
    # Each series says whether its two finest runs agree (the sample has one run each).
    assert (
        "MPS seed's method N=2500 0.00669 at t = 148 (+114%, one resolution only)"
        in (mixing_row[1])
    )
    assert "reference levels 64, 128, 256: first maximum converging" in mixing_row[2]
    assert mixing_row[3].startswith("C L1 at t = 300: best MPS run")


@pytest.mark.parametrize("study", sorted(NUMBERS))
def test_a_study_that_did_not_run_gives_rows_that_say_so(study):
    rows = _rows(verdict.verdict_table(_sections(leave_out=(study,))))
    assert len(rows) == 7
    for row, studies in zip(rows, ROW_STUDIES):
        if studies == (study,):
            assert row[1] == verdict.NOT_RUN and row[4] == "-"
        elif study in studies:  # the order row: the other study still answers
            assert verdict.NOT_RUN not in row[1]
        else:
            assert verdict.NOT_RUN not in " ".join(row)


def test_no_study_at_all_gives_seven_not_run_rows():
    rows = _rows(verdict.verdict_table([]))
    assert len(rows) == 7 and all(r[1] == verdict.NOT_RUN for r in rows)


def test_a_missing_number_gives_a_not_run_row_not_an_error():
    sections = _sections()
    for s in sections:
        if s.name == "stability":
            del s.numbers["tolerance"]
        if s.name == "pareto":
            del s.numbers["grid_runs"]
    rows = _rows(verdict.verdict_table(sections))
    assert rows[3][1] == verdict.NOT_RUN and "tolerance" in rows[3][3]
    assert rows[2][1] == verdict.NOT_RUN and "grid_runs" in rows[2][3]
    assert verdict.NOT_RUN not in rows[0][1]


def test_every_cell_follows_the_numbers_it_is_built_from():
    base = verdict.verdict_table(_sections())
    changes = {
        "stability": lambda n: n.update(tolerance=7.25e-3),
        "pareto": lambda n: n["answer"]["arrangements"]["jitter corrected+fickian"].update(
            wall_time=1234.5
        ),
        "arrangement": lambda n: n["mismatch"].update(
            {("(b) lattice", "converged", 0.005): 0.0731}
        ),
        "heavy_layer": lambda n: n["converged"]["rows"][1].update({"fraction_above@0.2": 0.6123}),
        "composition": lambda n: n["rows"][0].update(first_peak=0.004321),
        "variants": lambda n: n["summary"][2].update({"order_at_particles_t0.005": 1.23}),
    }
    shown = {
        "stability": "tolerance 7.25e-03",
        "pareto": "1.23e+03 s",
        "arrangement": "(b) lattice 7.31e-02",
        "heavy_layer": "fipy 128 x 128 0.612",
        "composition": "MPS seed's method N=2500 0.00432",
        "variants": "gradient corrected + shifting fickian 1.23",
    }
    for name, change in changes.items():
        sections = copy.deepcopy(_sections())
        change(next(s for s in sections if s.name == name).numbers)
        table = verdict.verdict_table(sections)
        assert shown[name] in table and shown[name] not in base, name


def test_the_report_writes_one_page_per_study_and_links_each(tmp_path):
    sections = _sections()
    index = report.write_report(sections, tmp_path, quick=False, full=False, elapsed=3.0)
    text = index.read_text()
    assert index == tmp_path / "README.md"
    # Title, one paragraph, then the verdict table.
    blocks = text.split("\n\n")
    assert blocks[0] == "# mpsbench report" and blocks[2] == "## Verdict"
    assert blocks[3].startswith("| question | number | uncertainty or floor | answer | evidence |")
    for s in sections:
        page = tmp_path / f"{s.name}.md"
        assert page.read_text() == f"# {s.name} study\n\n{s.markdown}\n"
        assert f"]({s.name}.md)" in text  # in the list of pages
        assert s.markdown not in text  # the long sections are on their pages only
    # Figures stay referenced relative to the page, in the same folder.
    assert "![Figure](fig_pareto.png)" in (tmp_path / "pareto.md").read_text()
    answers = (tmp_path / "answers.md").read_text()
    assert "](answers.md)" in text
    assert "**Does MPS match the references?**" in answers
    assert "**Where does it break?** at N = 625, 3 of 4 runs did not finish" in answers
    assert "## Provenance" in text and "## Answers" not in text
    assert report.write_study_page(sections[0], tmp_path) == tmp_path / "arrangement.md"


def test_a_render_from_the_store_that_lacked_runs_says_so_before_the_verdict(tmp_path):
    index = report.write_report(
        _sections(), tmp_path, quick=False, full=True, elapsed=3.0, not_made=2
    )
    blocks = index.read_text().split("\n\n")
    assert blocks[2].startswith("**Incomplete: rendered from the run store alone")
    assert "lacked 2 run(s)" in blocks[2] and "`make compare FULL=1` makes them" in blocks[2]
    assert blocks[3] == "## Verdict"


def test_heading_anchors_follow_github():
    for name, anchor in ANCHORS.items():
        assert verdict.heading_anchor(HEADINGS[name]) == anchor


def test_a_variant_is_named_only_where_it_beats_the_seed():
    sections = _sections()
    summary = next(s for s in sections if s.name == "variants").numbers["summary"]
    seed = summary[0]
    seed.update({"difference_ab_t0.005": 1e-3, "order_at_particles_t0.005": 3.0})
    row = _rows(verdict.verdict_table(sections))[4]
    assert "no variant brings (a) and (b) closer than the seed's method" in row[3]
    assert "no variant raises the order above the seed's method's" in row[3]
    assert "CPU per step" not in row[1]


def test_the_report_names_the_default_stores_run_files_relative_to_the_checkout(tmp_path):
    # A failure's text and record name files of the default store by absolute path; the
    # report writes them as runs/..., so that a clone in another folder (same code, so the
    # same run keys) writes the same pages and tables.
    run_file = DEFAULT_ROOT / "mps" / "hot_blob-0123abcd.lastgood.nc"
    elsewhere = "/elsewhere/runs/mps/hot_blob-0123abcd.nc"  # a store outside the checkout
    sections = _sections()
    first = sections[0]
    sections[0] = replace(first, markdown=f"{first.markdown}\n- written to {run_file}; {elsewhere}")
    report.write_report(sections, tmp_path, quick=False, full=False, elapsed=3.0)
    page = (tmp_path / f"{first.name}.md").read_text()
    assert "written to runs/mps/hot_blob-0123abcd.lastgood.nc;" in page
    assert str(CHECKOUT) not in page and elsewhere in page
    table = write_csv(tmp_path / "t.csv", [{"record": run_file, "error_text": f"at {run_file}"}])
    assert table.read_text().splitlines()[1] == (
        "runs/mps/hot_blob-0123abcd.lastgood.nc,at runs/mps/hot_blob-0123abcd.lastgood.nc"
    )


def test_the_benard_answer_gives_each_count_beside_the_references_finest_level():
    from comparisons.report import benard_ladder_text

    def row(solver, resolution, nu, nu_volume, vrms, mean_v_max=float("nan")):
        return {
            "solver": solver,
            "resolution": resolution,
            "nusselt_bottom": nu,
            "nusselt_volume": nu_volume,
            "vrms": vrms,
            "mean_v_max": mean_v_max,
        }

    rows = [
        row("mps best", "N = 625", 5.741, 4.752, 41.72, 0.0359),
        row("mps best", "N = 2500", 5.057, 4.840, 42.41, 0.0186),
        row("projection", "64 x 64", 4.884, 4.855, 42.78),
        row("projection", "128 x 128", 4.870, 4.861, 42.82),
        row("fipy", "128 x 128", 4.870, 4.863, 42.84),
    ]
    text = benard_ladder_text(rows)
    assert "mps best at 625 / 2500: Nu wall 5.741 / 5.057, Nu volume 4.752 / 4.840" in text
    assert "max |<v>|/vrms 3.59 % / 1.86 %" in text
    # The references' finest levels only, averaged: (4.870 + 4.870) / 2, (42.82 + 42.84) / 2.
    assert (
        "projection 128 x 128, fipy 128 x 128): Nu wall 4.870, Nu volume 4.862, vrms 42.83" in text
    )
    assert benard_ladder_text(rows[2:]) == ""
