"""The grid-converged rayleigh_taylor reference (reference.converged_composition) on a small
ladder: 16 / 32 / 64 cells per unit to t = 250, made through the command line.

Measured 2026-12-17 (projection, sharp interface; deterministic): first vrms maximum
0.00202573 at t = 164.08 (16), 0.00328773 at 208.53 (32), 0.00312208 at 207.20 (64); the
published 0.0031 at t = 208.99 (van Keken et al. 1997, ../shared/REFERENCE_VALUES.md
section 4; the paper's codes agree to ~1-2 %) is met within 2 % at 64 only (+0.7 %, -0.9 %).
Growth rate 0.01762 / 0.01249 / 0.01205, p = 3.54. The three runs take ~2 s after the
solver's compilation.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from comparisons import cli
from reference.converged import ConvergedReferenceError, load_converged_reference
from reference.converged_composition import (
    STATUS_CONVERGING,
    STATUS_OSCILLATING,
    convergence_of,
    load_converged_rayleigh_taylor,
    make_converged_rayleigh_taylor,
    snapshot_scalar_name,
)

PUBLISHED_PEAK = 0.0031
PUBLISHED_TIME = 208.99
PUBLISHED_SPREAD = 0.02
LEVELS = (16, 32, 64)
END = 250.0


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    path = tmp_path_factory.mktemp("rt") / "converged_rt.nc"
    argv = ["reference", "converged", "rayleigh_taylor", "--levels", *map(str, LEVELS)]
    assert cli.main([*argv, "--end", str(END), "--out", str(path), "--quiet"]) == 0
    return load_converged_rayleigh_taylor(path)


def scalar(ds, name: str, variable: str = "scalar_levels"):
    return ds[variable].sel(scalar=name).values


def test_the_file_describes_its_ladder(reference):
    ds = reference
    assert [int(n) for n in ds.level] == list(LEVELS)
    assert ds.attrs["scene_name"] == "rayleigh_taylor" and ds.attrs["layout"] == "grid"
    # Snapshots: those of the default list up to the end time, on the coarsest level's cells.
    np.testing.assert_array_equal(ds.time.values, [100.0, 200.0])
    assert ds.C_levels.shape == (3, 2, 16, 15)
    assert ds.vrms_levels.shape == (3, ds.t_diag.size) and ds.t_diag.values[-1] == END
    np.testing.assert_array_equal(ds.vrms_levels.values[-1], ds.vrms.values)
    assert np.all(ds.wall_time.values > 0.0)
    # The coarsest level's initial C is exact on its own cell centres: its floor is 0.
    assert ds.C_initial_floor.values[0] == 0.0 and np.all(ds.C_initial_floor.values[1:] > 0)


def test_the_finest_level_meets_the_published_first_maximum(reference):
    values = scalar(reference, "first_max_vrms")
    times = scalar(reference, "first_max_time")
    assert values[-1] == pytest.approx(PUBLISHED_PEAK, rel=PUBLISHED_SPREAD)
    assert times[-1] == pytest.approx(PUBLISHED_TIME, rel=PUBLISHED_SPREAD)
    # 16 cells per unit do not resolve the overturn (0.00203 at t = 164).
    assert values[0] < 0.8 * PUBLISHED_PEAK


def test_orders_are_computed_and_labelled(reference):
    ds = reference
    # Growth rate: differences 5.1e-3 then 4.4e-4, one sign: p = 3.54 (measured).
    assert float(scalar(ds, "growth_rate", "scalar_observed_order")) == pytest.approx(
        math.log2(
            abs(np.diff(scalar(ds, "growth_rate"))[0] / np.diff(scalar(ds, "growth_rate"))[1])
        )
    )
    assert str(scalar(ds, "growth_rate", "scalar_status")) == STATUS_CONVERGING
    assert math.isfinite(float(scalar(ds, "growth_rate", "scalar_richardson")))
    # The first maximum's value rises then falls from 16 to 64 (p = 2.93): flagged.
    assert str(scalar(ds, "first_max_vrms", "scalar_status")) == STATUS_OSCILLATING
    assert math.isfinite(float(scalar(ds, "first_max_vrms", "scalar_richardson")))
    # No second maximum before t = 250.
    assert "missing" in str(scalar(ds, "second_max_vrms", "scalar_status"))
    # The L1 difference from the finest is 0 at the finest, and has no extrapolated value.
    name = snapshot_scalar_name("l1_from_finest", 200.0)
    assert scalar(ds, name)[-1] == 0.0 and scalar(ds, name)[0] > scalar(ds, name)[1] > 0.0
    assert math.isnan(float(scalar(ds, name, "scalar_richardson")))


@pytest.mark.parametrize(
    "levels, message",
    [((16, 32, 48), "each twice the last"), ((16, 32), "need three grids"), ((4, 8, 16), ">= 8")],
)
def test_bad_levels_are_refused_before_any_run(tmp_path, levels, message):
    with pytest.raises(ConvergedReferenceError, match=message):
        make_converged_rayleigh_taylor(tmp_path / "x.nc", levels=levels, end_time=END)
    assert not (tmp_path / "x.nc").exists()


def test_bad_end_time_and_smoothing_are_refused(tmp_path):
    with pytest.raises(ConvergedReferenceError, match=r"end_time = 15.0: must reach"):
        make_converged_rayleigh_taylor(tmp_path / "x.nc", levels=LEVELS, end_time=15.0)
    with pytest.raises(ConvergedReferenceError, match=r"end_time = 50.0: need at least one"):
        make_converged_rayleigh_taylor(tmp_path / "x.nc", levels=LEVELS, end_time=50.0)
    with pytest.raises(ConvergedReferenceError, match=r"smoothing = -0.01: must be >= 0"):
        make_converged_rayleigh_taylor(tmp_path / "x.nc", levels=LEVELS, smoothing=-0.01)


def test_the_two_references_do_not_load_as_each_other(reference, tmp_path):
    path = tmp_path / "rt.nc"
    reference.to_netcdf(path)
    with pytest.raises(ConvergedReferenceError, match="not a grid-converged reference"):
        load_converged_reference(path)


def test_the_command_line_refuses_bad_levels_and_options_in_one_line(capsys):
    argv = ["reference", "converged", "rayleigh_taylor", "--levels", "16", "32", "48"]
    assert cli.main(argv) == cli.EXIT_BAD_INPUT
    assert "each twice the last" in capsys.readouterr().err
    assert cli.main(["reference", "converged", "--end", "100"]) == cli.EXIT_BAD_INPUT
    assert "only for the rayleigh_taylor reference" in capsys.readouterr().err


def test_the_convergence_rule_on_known_sequences():
    # f = 1 + 0.16 h^2 at h = 1/2, 1/4, 1/8: p = 2 and the extrapolation is 1, to round-off.
    second_order = convergence_of([1.04, 1.01, 1.0025])
    assert second_order["order"] == pytest.approx(2.0, rel=1e-12)
    assert second_order["richardson"] == pytest.approx(1.0, rel=1e-12)
    assert second_order["error"] == pytest.approx(0.0025, rel=1e-12)
    assert second_order["status"] == STATUS_CONVERGING
    oscillating = convergence_of([0.96, 1.01, 0.9975])
    assert oscillating["order"] == pytest.approx(math.log2(0.05 / 0.0125), rel=1e-12)
    assert oscillating["status"] == STATUS_OSCILLATING
    growing = convergence_of([1.0, 1.01, 1.03])
    assert growing["status"].startswith("not converged") and math.isnan(growing["richardson"])
    assert convergence_of([1.0, math.nan, 1.0])["status"] == "not converged: missing at a level"
    # Without extrapolation (the L1 differences from the finest): order and error only.
    l1 = convergence_of([0.04, 0.01, 0.0], extrapolate=False)
    assert l1["order"] == pytest.approx(math.log2(3.0)) and math.isnan(l1["richardson"])
