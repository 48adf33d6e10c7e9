"""The composition study scores a run from its run file by the same measures the converged
reference applies to its own levels: scoring one of the reference's levels as a study run
must give the reference's numbers for that level, to round-off.

Small ladder (16 / 32 / 64 cells per unit to t = 250, about 2 s of projection runs).
"""

from __future__ import annotations

import pytest

from comparisons.studies.composition_numbers import run_errors, run_measures
from mps.scene import load_scene
from reference.converged_composition import (
    load_converged_rayleigh_taylor,
    make_converged_rayleigh_taylor,
)
from reference.projection import run_projection

LEVELS = (16, 32, 64)
END = 250.0


@pytest.fixture(scope="module")
def scored(tmp_path_factory):
    path = tmp_path_factory.mktemp("rt") / "ref.nc"
    make_converged_rayleigh_taylor(path, levels=LEVELS, end_time=END)
    ref = load_converged_rayleigh_taylor(path)
    scene = load_scene(
        "rayleigh_taylor", [f"time.end={END!r}", "time.outputs=[0.0, 100.0, 200.0, 250.0]"]
    )
    run = run_projection(scene, LEVELS[1], progress=False)
    return ref, run_measures(run, ref, scene)


def level_value(ref, name: str, level: int) -> float:
    return float(ref["scalar_levels"].sel(scalar=name, level=level))


def test_scoring_a_level_reproduces_the_reference_s_numbers_for_it(scored):
    ref, m = scored
    level = LEVELS[1]
    assert m["first_peak"] == pytest.approx(level_value(ref, "first_max_vrms", level), rel=1e-12)
    assert m["first_peak_time"] == pytest.approx(
        level_value(ref, "first_max_time", level), rel=1e-12
    )
    assert m["growth_rate"] == pytest.approx(level_value(ref, "growth_rate", level), rel=1e-12)
    for t in (100, 200):
        # The same bilinear transfer onto the same points, against the same finest level.
        assert m[f"C_l1@{t}"] == pytest.approx(
            level_value(ref, f"l1_from_finest_t{t}", level), rel=1e-12
        )
        # Light volume drift of a conservative grid scheme is round-off.
        assert abs(m[f"light_volume_drift@{t}"]) < 1e-12
    # The floor: the level's own initial C on the points against the exact initial C.
    assert m["C_floor"] == pytest.approx(float(ref["C_initial_floor"].sel(level=level)), rel=1e-12)


def test_errors_are_relative_to_the_reference_value(scored):
    ref, m = scored
    errors = run_errors(m, ref)
    assert set(errors) >= {"first_peak", "first_peak_time", "growth_rate", "C_l1@100"}
    assert errors["C_l1@100"] == m["C_l1@100"]
    # 32 cells against this small ladder's Richardson estimate 0.003097: measured 6.2 %.
    assert errors["first_peak"] == pytest.approx(0.0616, abs=1e-3)
