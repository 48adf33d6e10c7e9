"""The at-particles error (comparisons.at_particles.error_at_particles): the grid reference sampled
at the fluid particles, its walls, its floor, and the study rows that carry it.

Measured values (2026-12-15, this machine, float64) are written beside every tolerance; the
bounds are about 2x the measured value."""

import math

import numpy as np
import pytest

from comparisons import at_particles, metrics
from comparisons.interpolate import jittered_positions
from comparisons.studies import common, measures
from comparisons.studies import convergence as conv
from mps.io import KIND_FLUID, KIND_WALL, grid_dataset, particle_dataset
from mps.scene import InitialTemperature, Scene, load_scene
from mps.scene_model import Perturbation, Wall

TIMES = (0.0, 0.0025, 0.005)


def _scene(walls, profile, params=(), perturbation=None):
    return Scene(
        name="manufactured",
        walls=tuple(walls),
        initial_temperature=InitialTemperature(profile, tuple(params)),
        perturbation=perturbation,
        end_time=TIMES[-1],
        output_times=TIMES,
    )


# sin(pi x) sin(2 pi y): T = 0 on every wall and, like a conducting wall's T, zero second
# normal derivative there (so the odd reflection about the wall is smooth).
FIXED = _scene(
    [(w, Wall("no-slip", 0.0)) for w in ("left", "right", "bottom", "top")],
    "sin_sin",
    [("amplitude", 1.0), ("modes", (1, 2))],
)
# cos(pi x) sin(pi y): insulated sides (zero normal gradient), T = 0 at the bottom and top.
INSULATED_SIDES = _scene(
    [
        ("left", Wall("no-slip", "insulated")),
        ("right", Wall("no-slip", "insulated")),
        ("bottom", Wall("no-slip", 0.0)),
        ("top", Wall("no-slip", 0.0)),
    ],
    "uniform",
    [("value", 0.0)],
    Perturbation(amplitude=1.0, mode=(1, 1)),
)
# Benard-like: T = 1 at the bottom, 0 at the top, insulated sides; 1 - y + 0.1 cos(pi x) sin(pi y).
CONDUCTIVE = _scene(
    [
        ("left", Wall("free-slip", "insulated")),
        ("right", Wall("free-slip", "insulated")),
        ("bottom", Wall("free-slip", 1.0)),
        ("top", Wall("free-slip", 0.0)),
    ],
    "conductive",
    [],
    Perturbation(amplitude=0.1, mode=(1, 1)),
)


def centres(n):
    return (np.arange(n) + 0.5) / n


def reference_run(scene, n=50, levels=None, error_rms=None):
    """A grid reference holding the scene's initial T at every time (optionally T_levels)."""
    c = centres(n)
    X, Y = np.meshgrid(c, c)
    T = np.stack([scene.initial_T(X, Y)] * len(TIMES))
    zero = np.zeros_like(T)
    ds = grid_dataset(
        scene=scene,
        solver="projection",
        options={},
        times=np.array(TIMES),
        x=c,
        y=c,
        fields={"T": T, "u": zero, "v": zero, "p": zero},
        t_diag=np.array(TIMES),
        diagnostics={},
        extra_attrs={"reference": "grid-converged"},
    )
    if levels is not None:
        ds["T_levels"] = (("level", "time", "y", "x"), np.stack([f(T) for f in levels]))
    if error_rms is not None:
        ds["T_error_rms"] = (("time",), np.full(len(TIMES), error_rms))
    return ds


def particle_run(scene, points, T_of=None, walls=True):
    """Fluid particles at `points` (the same at every time) carrying T_of(x, y) (default the
    exact initial T), plus two wall particles with a T far off (they must be ignored)."""
    T_of = T_of or scene.initial_T
    n = points.shape[0]
    extra = np.array([[0.0, 0.0], [1.0, 1.0]]) if walls else np.zeros((0, 2))
    xy = np.vstack((points, extra))
    kind = np.r_[np.full(n, KIND_FLUID), np.full(extra.shape[0], KIND_WALL)]
    T = np.r_[T_of(points[:, 0], points[:, 1]), np.full(extra.shape[0], 50.0)]
    m, k = xy.shape[0], len(TIMES)
    return particle_dataset(
        scene=scene,
        solver="mps",
        options={},
        times=np.array(TIMES),
        fields={
            "x": np.tile(xy[:, 0], (k, 1)),
            "y": np.tile(xy[:, 1], (k, 1)),
            "u": np.zeros((k, m)),
            "v": np.zeros((k, m)),
            "T": np.tile(T, (k, 1)),
        },
        kind=kind,
        t_diag=np.array(TIMES),
        diagnostics={},
        extra_attrs={"l0": 1.0 / math.sqrt(n)},
    )


def near_wall_points(h, m=400, seed=1):
    """m points on each wall's side, at uniformly random distances in (0, h/2) from it."""
    rng = np.random.default_rng(seed)
    along = rng.uniform(0.0, 1.0, m)
    off = rng.uniform(0.0, 0.5 * h, m)
    return np.vstack(
        (
            np.column_stack((off, along)),
            np.column_stack((1.0 - off, along)),
            np.column_stack((along, off)),
            np.column_stack((along, 1.0 - off)),
        )
    )


def rms(d):
    return float(np.sqrt(np.mean(np.square(d))))


# --------------------------------------------------------------------------- (i) exact field


def test_an_exact_smooth_field_at_jittered_particles_is_at_the_spline_level():
    points = jittered_positions(2500)
    out = at_particles.error_at_particles(particle_run(FIXED, points), reference_run(FIXED))
    # The bicubic spline's own error on 50 cells: measured 2.08e-8 RMS, 8.47e-8 max (the
    # jittered lattice of 2,500 sits within 0.1 l0 of the cell centres; uniformly random
    # points see 2.15e-7, next test).
    assert np.all(out["rms_T"].values < 4e-8)
    assert np.all(out["max_T"].values < 1.7e-7)
    assert out.attrs["n_fluid"] == 2500  # the two wall particles (T = 50) are not counted
    # The field is the scene's initial T at every time, so the measurement is its own
    # sampling floor: the same number (measured relative difference 0).
    np.testing.assert_allclose(out["sampling_floor_rms"], out["rms_T"], rtol=1e-12)
    # No T_levels and no T_error_rms: the reference adds no uncertainty.
    np.testing.assert_array_equal(out["reference_uncertainty_rms"], 0.0)
    np.testing.assert_array_equal(out["at_particles_floor_rms"], out["sampling_floor_rms"])
    assert not out["rms_T_resolved"].values.any()


def test_finer_reference_cells_lower_the_spline_error_at_fourth_order():
    points = np.random.default_rng(3).uniform(0.0, 1.0, (4000, 2))
    errors = [
        float(
            at_particles.error_at_particles(particle_run(FIXED, points), reference_run(FIXED, n))[
                "rms_T"
            ][1]
        )
        for n in (25, 50, 100)
    ]
    # Measured 3.38e-6, 2.15e-7, 1.33e-8: orders 3.97 and 4.01 (a cubic spline: 4).
    assert errors[1] < 4.3e-7
    for coarse, fine in zip(errors, errors[1:]):
        assert 3.8 < math.log2(coarse / fine) < 4.2


# --------------------------------------------------------------------------- (ii) a known delta


def test_a_known_perturbation_at_the_particles_is_measured_exactly():
    points = jittered_positions(2500)
    delta = 1e-3 * np.random.default_rng(7).standard_normal(points.shape[0])
    exact = FIXED.initial_T(points[:, 0], points[:, 1])
    values = dict(zip(map(tuple, points), exact + delta))
    run = particle_run(FIXED, points, lambda x, y: np.array([values[p] for p in zip(x, y)]))
    reference = reference_run(FIXED)
    out = at_particles.error_at_particles(run, reference)
    c = centres(50)
    X, Y = np.meshgrid(c, c)
    sampled = at_particles.wall_aware_sampler(FIXED.initial_T(X, Y), c, c, FIXED)(
        points[:, 0], points[:, 1]
    )
    sampling_error = sampled - exact  # measured 2.08e-8 RMS
    # rms == RMS(delta - sampling error) to round-off (measured relative difference 4.4e-16).
    np.testing.assert_allclose(out["rms_T"], rms(delta - sampling_error), rtol=1e-12)
    np.testing.assert_allclose(out["max_T"], np.max(np.abs(delta - sampling_error)), rtol=1e-12)
    # and within the sampling error of RMS(delta) = 1.0e-3 (triangle inequality).
    assert np.all(np.abs(out["rms_T"].values - rms(delta)) <= rms(sampling_error) * (1 + 1e-12))
    assert rms(sampling_error) < 4e-8
    assert out["rms_T_resolved"].values.all()  # 1e-3 against a floor of 2.1e-8


def test_the_floor_is_the_level_difference_at_the_particles():
    points = jittered_positions(2500)
    eps = 1e-3
    # levels (coarser, finest): the coarser one is off by eps * T.
    reference = reference_run(FIXED, levels=[lambda T: (1.0 + eps) * T, lambda T: T])
    out = at_particles.error_at_particles(particle_run(FIXED, points), reference)
    exact = FIXED.initial_T(points[:, 0], points[:, 1])
    # The spline is linear in its data, so the sampled difference is eps * the sampled T;
    # against eps * RMS(exact T): measured relative difference 3.2e-8 (the spline's error).
    np.testing.assert_allclose(out["reference_uncertainty_rms"], eps * rms(exact), rtol=1e-7)
    np.testing.assert_allclose(
        out["at_particles_floor_rms"],
        np.hypot(out["reference_uncertainty_rms"], out["sampling_floor_rms"]),
        rtol=1e-14,
    )
    # Without levels, the reference's T_error_rms is its uncertainty.
    stored = reference_run(FIXED, error_rms=2e-4)
    out = at_particles.error_at_particles(particle_run(FIXED, points), stored, floor_field=None)
    np.testing.assert_array_equal(out["reference_uncertainty_rms"], 2e-4)
    np.testing.assert_array_equal(out["at_particles_floor_rms"], 2e-4)


# --------------------------------------------------------------------------- (iii) walls


@pytest.mark.parametrize(
    "scene, measured_rms, measured_clipped",
    [
        (FIXED, 2.6e-8, 2.0e-2),  # T = 0 walls: odd reflection
        (INSULATED_SIDES, 1.6e-8, 8.6e-3),  # insulated sides: even reflection
        (CONDUCTIVE, 1.6e-9, 4.1e-3),  # T = 1 below, T = 0 above, insulated sides
    ],
)
def test_particles_within_half_a_cell_of_the_walls_are_not_clipped(
    scene, measured_rms, measured_clipped
):
    n = 50
    h = 1.0 / n
    points = near_wall_points(h)
    out = at_particles.error_at_particles(
        particle_run(scene, points, walls=False), reference_run(scene, n), floor_field=None
    )
    # Against the exact field at the particles (they carry it): at the spline's level,
    # like the interior (2.1e-8 for FIXED on jittered particles), measured as in the
    # parametrisation (RMS over the 1,600 points).
    assert np.all(out["rms_T"].values < 2.0 * measured_rms)
    # What clipping the points to the last cell centre would cost (measured as in the
    # parametrisation, about |grad T| h / 4 on average): the sampler's error is a millionth
    # of it (measured ratios 1.3e-6, 1.8e-6, 3.8e-7).
    from scipy.interpolate import RectBivariateSpline

    c = centres(n)
    X, Y = np.meshgrid(c, c)
    clipped = RectBivariateSpline(c, c, scene.initial_T(X, Y), kx=3, ky=3, s=0).ev(
        np.clip(points[:, 1], c[0], c[-1]), np.clip(points[:, 0], c[0], c[-1])
    )
    clipping_error = rms(clipped - scene.initial_T(points[:, 0], points[:, 1]))
    assert clipping_error == pytest.approx(measured_clipped, rel=0.05)
    assert np.all(out["rms_T"].values < 4e-6 * clipping_error)


def test_three_ghost_layers_keep_the_near_wall_error_at_the_interior_level():
    n = 50
    c = centres(n)
    X, Y = np.meshgrid(c, c)
    points = near_wall_points(1.0 / n)
    exact = FIXED.initial_T(points[:, 0], points[:, 1])
    error = {
        layers: rms(
            at_particles.wall_aware_sampler(FIXED.initial_T(X, Y), c, c, FIXED, layers)(
                points[:, 0], points[:, 1]
            )
            - exact
        )
        for layers in (1, at_particles.GHOST_LAYERS)
    }
    # Measured: one layer 1.41e-7, three layers 2.65e-8 (interior, jittered: 2.08e-8).
    assert error[at_particles.GHOST_LAYERS] < 5.3e-8
    assert error[1] > 3.0 * error[at_particles.GHOST_LAYERS]


def test_bad_inputs_are_named():
    points = jittered_positions(625)
    run = particle_run(FIXED, points)
    with pytest.raises(metrics.MetricError, match="must be a particle run"):
        at_particles.error_at_particles(reference_run(FIXED), reference_run(FIXED))
    with pytest.raises(metrics.MetricError, match="floor_field"):
        at_particles.error_at_particles(run, reference_run(FIXED), floor_field="hot_blob")
    shifted = reference_run(FIXED).assign_coords(x=centres(50) + 0.01)
    with pytest.raises(metrics.MetricError, match="tile the box"):
        at_particles.error_at_particles(run, shifted)


# --------------------------------------------------------------------------- (iv) study rows


def test_convergence_rows_carry_the_at_particles_error_and_fit_it(tmp_path):
    scene = load_scene("hot_blob")
    reference = reference_run(
        scene, 40, levels=[lambda T: 1.01 * T, lambda T: T], error_rms=1e-4
    ).assign_attrs(layout="grid")
    points = jittered_positions(625)
    # The particles carry the exact initial T plus 0.02: an error far above both floors.
    run = particle_run(scene, points, lambda x, y: scene.initial_T(x, y) + 0.02)
    mps = common.mps_run(scene, 625, "jitter")
    grid = common.grid_run(scene, "projection", 40)
    rows = measures.error_rows([mps, grid], {mps.label: run, grid.label: reference}, reference)
    assert len(rows) == 2 * len(measures.ERROR_TIMES)
    direct = at_particles.error_at_particles(run, reference, measures.ERROR_TIMES)
    for row in rows:
        for key in (
            "rms_T_at_particles",
            "max_T_at_particles",
            "at_particles_floor_rms",
            "resolved_at_particles",
            "rms_T",  # the linear columns stay
            "interpolation_floor_rms",
        ):
            assert key in row, key
        if row["solver"] == "mps":
            at = direct.sel(time=row["time"])
            assert row["rms_T_at_particles"] == float(at["rms_T"])
            assert row["at_particles_floor_rms"] == float(at["at_particles_floor_rms"])
            # 0.02 up to the spline's error on 40 cells of hot_blob: measured 1.990e-2; above
            # 2x its floor, measured 4.38e-3 (level difference 0.01 T at the particles 3.41e-3,
            # spline's own error 2.75e-3).
            assert row["rms_T_at_particles"] == pytest.approx(0.0199, rel=0.01)
            assert row["at_particles_floor_rms"] == pytest.approx(4.38e-3, rel=0.01)
            assert row["resolved_at_particles"]
        else:
            assert math.isnan(row["rms_T_at_particles"]) and not row["resolved_at_particles"]
    figure = conv.figure_error_vs_n(rows, tmp_path / "n.png", "test")
    assert figure.stat().st_size > 0
    figure = conv.figure_error_vs_spacing(
        rows, {0.0025: 1e-4, 0.005: 1e-4}, tmp_path / "h.png", "t"
    )
    assert figure.stat().st_size > 0
    data = conv.ConvergenceData(
        conv.plan(True), [mps, grid], {}, {}, {}, tmp_path, reference, rows, conv.orders(rows)
    )
    markdown = conv._markdown(data, "test")
    assert "| RMS (at-particles) | its floor | resolved |" in markdown
    assert (
        f"| {rows[0]['rms_T_at_particles']:.2e} | {rows[0]['at_particles_floor_rms']:.1e} | yes |"
        in (markdown)
    )


def _synthetic_rows():
    """MPS (b) lattice rows: linear error at its floor (unresolved), at-particles ~ l0^1.5."""
    rows = []
    for n in (625, 2500, 10000):
        l0 = n**-0.5
        rows.append(
            {
                "variant": "",
                "solver": "mps",
                "arrangement": "lattice",
                "time": 0.005,
                "run": f"N={n}",
                "particles": n,
                "l0": l0,
                "rms_T": 1e-2,
                "resolved": False,
                "rms_T_at_particles": 0.5 * l0**1.5,
                "at_particles_floor_rms": 1e-5,
                "resolved_at_particles": measures.resolved_at_particles(0.5 * l0**1.5, 1e-5),
            }
        )
    return rows


def test_orders_fit_the_at_particles_error_against_its_own_floor():
    rows = _synthetic_rows()
    rows[-1]["resolved_at_particles"] = measures.resolved_at_particles(1.5e-5, 1e-5)  # 1.5x: out
    rows[-1]["rms_T_at_particles"] = 1.5e-5
    fits = conv.orders(rows)[("MPS (b) lattice", 0.005)]
    assert "l0" not in fits and len(fits["left_out"]) == 3  # the linear error: no fit
    assert fits["used_at_particles"] == ["N=625", "N=2500"]
    assert fits["left_out_at_particles"] == ["N=10000"]
    assert fits["l0_at_particles"].slope == pytest.approx(1.5, rel=1e-12)
    assert fits["N_at_particles"].slope == pytest.approx(-0.75, rel=1e-12)
    (table,) = conv.order_rows({("MPS (b) lattice", 0.005): fits})
    assert math.isnan(table["order_in_l0"]) and table["points"] == 0
    assert table["order_in_l0_at_particles"] == pytest.approx(1.5, rel=1e-12)
    assert table["points_at_particles"] == 2 and table["left_out_at_particles"] == "N=10000"


def test_the_report_line_takes_the_orders_from_the_studies():
    from comparisons.report import at_particles_orders_line, study_answers
    from comparisons.studies.common import StudyResult

    summary = [
        {
            "variant": "seed default",
            "order_at_particles_t0.005": 0.95,
            "order_at_particles_stderr_t0.005": math.nan,
            "order_at_particles_counts_t0.005": "625 2500",
            "order_at_particles_left_out_t0.005": "",
        },
        {
            "variant": "gradient corrected + shifting fickian",
            "order_at_particles_t0.005": 2.26,
            "order_at_particles_stderr_t0.005": 0.1,
            "order_at_particles_counts_t0.005": "625 2500 10000",
            "order_at_particles_left_out_t0.005": "",
        },
        {
            "variant": "ppe hs",
            "order_at_particles_t0.005": math.nan,
            "order_at_particles_stderr_t0.005": math.nan,
            "order_at_particles_counts_t0.005": "2500",
            "order_at_particles_left_out_t0.005": "625",
        },
    ]
    conv_numbers = {"orders_at_particles": {"MPS (b) lattice t=0.005": (1.2, 0.3)}}
    line = at_particles_orders_line(conv_numbers, {"summary": summary})
    assert line.startswith("- **Observed order at the particles**")
    assert "t = 0.005: the seed's method 0.95 (N = 625, 2500)" in line
    assert "highest: gradient corrected + shifting fickian 2.26 +- 0.10 (N = 625, 2500, 10000)" in (
        line
    )
    assert "convergence study (default options): MPS (b) lattice t=0.005: 1.20 +- 0.30" in line
    assert at_particles_orders_line({}, {}) == ""
    sections = [
        StudyResult("convergence", "", numbers=conv_numbers),
        StudyResult("variants", "", numbers={"summary": summary, "answers": []}),
    ]
    assert line in study_answers(sections)
