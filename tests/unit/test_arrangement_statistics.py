"""The statistics of an initial MPS particle arrangement (comparisons.arrangement_statistics)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from comparisons.arrangement_statistics import (
    arrangement_system,
    arrangement_table,
    figure_arrangement_statistics,
    measure_arrangement,
    radial_distribution,
    rdf_edges,
    statistics_markdown,
)
from mps.arrangements import SQUARE, lattice_neighbourhood
from mps.options import MPSOptions
from mps.relaxed import relaxed_path

# Sums of ~12 (2.1 l0) and ~45 (4.0 l0) weights of size ~1 carry round-off of a few 1e-15:
# measured max |(n - n0)/n0| on the lattice 1.8e-15 (N = 625), 4.9e-15 (2500), 1.6e-14 (10000).
ROUND_OFF = 1e-13


@pytest.fixture(scope="module")
def lattice():
    return measure_arrangement("lattice", 400)


def test_square_lattice_has_no_density_deviation_and_square_order(lattice):
    n = lattice.numbers
    for radius in ("gradient", "laplacian"):
        for where in ("interior", "all"):  # the ghosts continue the lattice to the walls
            assert n[f"nd_dev_{radius}_{where}_max_abs"] < ROUND_OFF
    assert n["psi4"] == pytest.approx(1.0, abs=ROUND_OFF)
    assert n["psi4_local"] == pytest.approx(1.0, abs=ROUND_OFF)
    assert n["fabric_ratio"] == pytest.approx(1.0, abs=ROUND_OFF)
    assert n["nearest_min"] == pytest.approx(1.0, abs=ROUND_OFF)
    # 12 lattice points closer than 2.1 l0, 44 closer than 4.0 l0 (the 4 at exactly 4 l0
    # carry weight 0 and are not counted), the same for every particle.
    assert (n["neighbours_gradient_min"], n["neighbours_gradient_max"]) == (12.0, 12.0)
    assert (n["neighbours_laplacian_min"], n["neighbours_laplacian_max"]) == (44.0, 44.0)
    assert n["laplacian_moment_all_rms"] < ROUND_OFF
    assert n["gradient_moment_all_rms"] < ROUND_OFF
    assert n["rdf_peak_position"] == pytest.approx(1.0)


def test_hex_lattice_has_hexagonal_order():
    n = measure_arrangement("hex", 625).numbers
    # Measured 0.99938 at N = 625 (621 particles): whole rows make dy/dx only nearly
    # sqrt(3)/2, so the 6 nearest bonds are not exactly 60 degrees apart.
    assert n["psi6"] > 0.999
    assert n["nd_dev_gradient_all_max_abs"] < ROUND_OFF  # n0 is the hex lattice's own


def test_jitter_deviation_grows_with_the_amplitude():
    rms = {}
    for amplitude in (0.02, 0.05, 0.1):
        stats = measure_arrangement("jitter", 400, options=MPSOptions(jitter_amplitude=amplitude))
        rms[amplitude] = stats.numbers["nd_dev_gradient_interior_rms"]
    assert rms[0.02] > 100 * ROUND_OFF
    assert rms[0.02] < rms[0.05] < rms[0.1]
    # First order in the displacement at small amplitude: RMS / amplitude measured 0.4303
    # at 0.02 and 0.4326 at 0.05 (N = 400, seed 0), 0.5 % apart.
    assert rms[0.05] / 0.05 == pytest.approx(rms[0.02] / 0.02, rel=0.02)


def _count_from_rdf(r_edges, g, rho, outer):
    """Mean number of partners closer than `outer` (a bin edge) per centre, from g."""
    k = int(np.searchsorted(r_edges, outer))
    ideal = rho * np.pi * (r_edges[1 : k + 1] ** 2 - r_edges[:k] ** 2)
    return float((g[:k] * ideal).sum())


def test_rdf_integrates_to_the_pair_count():
    system = arrangement_system("lattice", 400)
    r, g, centres = radial_distribution(system)
    edges, centre_r = rdf_edges(4.0, 0.05)
    np.testing.assert_allclose(r, centre_r)
    rho = 1.0  # particles per l0^2 of a square lattice
    outer = edges[70]  # 3.475 l0: no lattice distance on it
    expected = len(
        lattice_neighbourhood(
            SQUARE, system.arrangement.dx, system.arrangement.dy, outer * system.l0
        )
    )
    assert _count_from_rdf(edges, g, rho, outer) == pytest.approx(expected, abs=1e-9)
    # A disordered arrangement: against a direct count of pairs for the same centres.
    jitter = arrangement_system("jitter", 400)
    r, g, centres = radial_distribution(jitter)
    nf, l0 = jitter.n_fluid, jitter.l0
    pts = np.column_stack((jitter.x0[:nf], jitter.y0[:nf]))
    box = jitter.scene.Lx * jitter.scene.Ly
    to_wall = np.minimum(np.minimum(pts[:, 0], 1 - pts[:, 0]), np.minimum(pts[:, 1], 1 - pts[:, 1]))
    inside = pts[to_wall > edges[-1] * l0]
    assert inside.shape[0] == centres
    direct = cKDTree(pts).query_ball_point(inside, outer * l0, return_length=True) - 1
    got = _count_from_rdf(edges, g, nf / box * l0 * l0, outer)
    assert got == pytest.approx(direct.mean(), rel=1e-12)


def test_fluid_only_run_file_gets_the_lattice_ghosts():
    path = relaxed_path(1.0, 1.0, 2500)
    if not path.exists():
        pytest.skip("the shipped relaxed arrangement is not in this build")
    by_file = arrangement_system(path)
    by_name = arrangement_system("relaxed", 2500)
    assert by_file.n_wall == by_name.n_wall > 0
    assert by_file.n_dummy == by_name.n_dummy > 0
    np.testing.assert_array_equal(by_file.x0, by_name.x0)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"arrangement": "no-such-arrangement"}, "arrangement"),
        ({"rdf_max": 0.0}, "rdf_max"),
        ({"rdf_max": -1.0}, "rdf_max"),
        ({"rdf_max": math.nan}, "rdf_max"),
        ({"rdf_bin": 0.0}, "rdf_bin"),
        ({"rdf_bin": 5.0}, "rdf_bin"),
        ({"rdf_max": 20.0}, "rdf_max"),  # no particle is 20 l0 from every wall
    ],
)
def test_bad_input_names_the_field(kwargs, field):
    args = {"arrangement": "lattice", "particles": 400} | kwargs
    with pytest.raises(ValueError, match=field):
        measure_arrangement(args.pop("arrangement"), args.pop("particles"), **args)


def test_radius_of_the_options_is_checked():
    with pytest.raises(ValueError, match="re_gradient"):
        measure_arrangement("lattice", 400, options=MPSOptions(re_gradient=0.0))


def test_table_markdown_and_figure(lattice, tmp_path):
    jitter = measure_arrangement("jitter", 400, label="jitter 0.1")
    rows = arrangement_table([lattice, jitter])
    assert [r["arrangement"] for r in rows] == ["lattice", "jitter 0.1"]
    assert all(isinstance(v, float) for r in rows for k, v in r.items() if k != "arrangement")
    lines = statistics_markdown(rows)
    assert lines[-2].startswith("| lattice | 400 |")
    assert lines[-1].startswith("| jitter 0.1 | 400 |")
    out = figure_arrangement_statistics(
        {"lattice": lattice, "jitter": jitter}, tmp_path / "fig.png", "make it"
    )
    assert out.stat().st_size > 0
