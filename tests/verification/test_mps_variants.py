"""The MPS method variants (mps.options) against the analytic scenes, hot_blob and onset.

Every variant is an option of the stepper (mps/options.py): ppe_source (density | hs |
hs-ecs | mixed), gradient (min-reference | corrected | lsmps), laplacian (standard |
corrected | lsmps), shifting (none | fickian). Fast tests: conduction decay for each Laplacian
(the only option a flow-free scene uses), hydrostatic rest for each flow option, and the
options that do not apply leaving a result unchanged. Slow tests: hot_blob N = 2500 to
t = 0.005 per variant, and the onset of convection.

Measured on 2026-12-14 (this file's numbers; the machine was shared, CPU times):

- The velocity sources (hs, hs-ecs, mixed) took the ghosts' velocities from the viscous
  step's mirror rule (no-slip: u_g = -u(m)), but the ghosts never move, so the number
  density changes as if they were at rest. The projection "K A^+" (K = the applied
  (1/n0) Dn/Dt of the pressure correction, A the PPE matrix; the source left after a
  correction is (I - K A^+) b) then had eigenvalues up to 2.36 on the wall rows of
  hot_blob N = 400 (HS; 1.85 for the divergence of "mixed"): beyond 2 the correction
  over-shoots and the step-to-step pressure oscillation grows. With the ghosts at rest in
  the sources (the stepper now does this) the largest eigenvalue is the bulk's, 1.42 (HS)
  and 1.06 (divergence). Since then hs and hs-ecs hold hydrostatic rest better than the
  seed (below) and run hot_blob with Fickian shifting.
- With the ghosts at rest but the standard matrix, hs and hs-ecs still blew up on
  hot_blob N = 2500 (step 30 and 27): in the converging flow under the blob (x = 0.5,
  y = 0.1) pairs close up (min r = 0.78 l0 at step 10, 0.61 at step 24), and the applied
  D.G coupling of a pair grows like w r_e / r^3 ~ r^-4 against w ~ r^-1 for the 4.0 l0
  Laplacian of the matrix: the largest eigenvalue of K A^+ rose to 2.15, 3.08 and 3.75 at
  steps 10, 20 and 24. The velocity sources now use a matched matrix (pair weight w / r^3
  at r_e(gradient), scaled to -Laplacian on long waves; mps.stepper.MATCHED_POWER): on the
  same states 1.40, 1.54, 1.59, 1.60, and hs, hs-ecs and mixed (also with the published
  gamma 0.03, alpha 0) run hot_blob N = 2500 to the end without shifting.
- The density source is the same projection (gamma K A^+ on positions whose velocity keeps
  the correction, stable per mode for gamma lambda < 4/3): ppe_relaxation 0.5 blows up at
  the same place (step ~31), which is why the seed needs 0.2, and the seed's loss of a
  particle at N = 625 is the same: lambda_max 3.85, 5.31, 6.10 at steps 30, 45, 50 (min
  pair distance 0.60, 0.57, 0.53 l0 on the plume axis), gamma lambda reached 1.22, and at
  step 53 a pair was 0.02 l0 apart. The matched matrix under the density source (measured,
  not adopted): ppe_relaxation 0.5 then runs (0.0475); the default 0.2 gives RMS T error
  0.0519 (lattice; standard 0.0475) and 0.0162 (relaxed; 0.0165), hydrostatic max speed
  21.6 / 16.2 (21.1 / 16.3), and still loses a particle at N = 625 (step 54): no clear gain,
  so the seed's default keeps the standard matrix.
- gradient = corrected or lsmps (p_j - p_i, no p-hat) without shifting: a particle
  crosses a wall at t = 0.0022-0.0031. With Fickian shifting both run to the end.
- The short-step defect of the density source: from the state after 15 steps of hot_blob
  N = 2500, one step of 0.01 x the stable dt takes the max speed from 119 to 570 (density),
  117 to 1106 (mixed, density-dominated with gamma = 0.9) and 121 to 515 (corrected +
  fickian, density source), but 118 to 118 (hs) and 119 to 117 (hs-ecs): the velocity
  sources scale q with dt, the density source does not. (hot_blob's own output steps are
  not short: the loop splits the last step before an output in two.)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mps.options import MPSOptions
from mps.run import SimulationBlowup, prepare, run_mps
from mps.scene import load_scene, loads_scene
from tests.analytic_scenes import scene_text

# The hydrostatic scene of the seed's method's rest test (its bound: 16.3 at N = 1600).
from tests.verification.test_mps_flow import HYDROSTATIC

CONDUCTION_END = 0.02
CONDUCTION = scene_text(
    "conduction",
    f"time.end={CONDUCTION_END}",
    f"time.outputs=[0.0, {CONDUCTION_END}]",
    "time.diagnostics_interval=1.0e-4",
)


def _cloud(n_side: int = 12, seed: int = 0):
    """A jittered lattice (spacing 1) with its 4.0-radius neighbour lists."""
    from mps.kernels import neighbours as nbr

    rng = np.random.default_rng(seed)
    i, j = np.meshgrid(np.arange(n_side), np.arange(n_side))
    x = np.ascontiguousarray(i.ravel() + rng.uniform(-0.2, 0.2, i.size), dtype=np.float64)
    y = np.ascontiguousarray(j.ravel() + rng.uniform(-0.2, 0.2, j.size), dtype=np.float64)
    grid = nbr.CellGrid.covering(-1.0, -1.0, n_side + 1.0, n_side + 1.0, 4.0)
    offsets, indices, distances = nbr.neighbour_lists(x, y, 4.0, grid, nbr.bin_into(grid, x, y))
    return x, y, offsets, indices, distances, rng


def test_number_density_rate_is_the_time_derivative():
    """The HS kernel against a central difference of n(r + s u) in s (2.1 radius)."""
    from mps.kernels import operators as ops

    x, y, offsets, indices, _, rng = _cloud()
    u, v = rng.normal(size=x.size), rng.normal(size=x.size)
    n_rows = x.size
    rate = ops.number_density_rate(
        u,
        v,
        x,
        y,
        offsets,
        indices,
        ops.pair_distances(x, y, offsets, indices, n_rows),
        2.1,
        n_rows,
    )
    s = 1e-6

    def density(step: float) -> np.ndarray:
        xs, ys = x + step * u, y + step * v
        return ops.number_density(
            offsets, indices, ops.pair_distances(xs, ys, offsets, indices, n_rows), 2.1, n_rows
        )

    finite = (density(s) - density(-s)) / (2 * s)
    # Pairs crossing r = 2.1 within +-1e-6 would differ; none do for this seed.
    assert np.allclose(rate, finite, rtol=1e-6, atol=1e-6 * np.abs(finite).max())


def test_pair_matrix_applies_the_pair_operator():
    """Fluid block + ghost block of a per-pair operator = pair_operator (the implicit path)."""
    from mps.kernels import consistent as cons
    from mps.kernels import operators as ops

    x, y, offsets, indices, distances, rng = _cloud()
    n_fluid = 100  # the rest stand for ghosts
    coef = np.where(distances[: offsets[n_fluid]] < 3.0, rng.normal(size=offsets[n_fluid]), 0.0)
    phi = rng.normal(size=x.size)
    indptr, cols, data, _ = ops.pair_matrix(coef, offsets, indices, n_fluid, x.size)
    g_ptr, g_cols, g_data = ops.pair_ghost_block(coef, offsets, indices, n_fluid, n_fluid)
    import scipy.sparse as sp

    fluid = sp.csr_matrix((data, cols, indptr), shape=(n_fluid, n_fluid))
    ghost = sp.csr_matrix((g_data, g_cols, g_ptr), shape=(n_fluid, x.size - n_fluid))
    applied = fluid @ phi[:n_fluid] + ghost @ phi[n_fluid:]
    expected = cons.pair_operator(phi, coef, offsets, indices, n_fluid)
    assert np.allclose(applied, expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())


def mode_amplitude_error(ds) -> float:
    """Relative error of the sin(pi x) sin(pi y) amplitude at the end against exp(-2 pi^2 t)."""
    fluid = ds.kind.values == 0
    amplitudes = []
    for k in (0, -1):
        x, y = ds.x.values[k][fluid], ds.y.values[k][fluid]
        mode = np.sin(np.pi * x) * np.sin(np.pi * y)
        amplitudes.append((ds["T"].values[k][fluid] * mode).sum() / (mode * mode).sum())
    t = float(ds.time.values[-1])
    return float(amplitudes[1] / amplitudes[0] / np.exp(-2.0 * np.pi**2 * t) - 1.0)


def conduction_error(n: int, laplacian: str, diffusion: str, arrangement: str) -> float:
    options = MPSOptions(
        particles=n, laplacian=laplacian, diffusion=diffusion, arrangement=arrangement
    )
    return mode_amplitude_error(run_mps(loads_scene(CONDUCTION), options, progress=False))


# Relative amplitude error at t = 0.02, N = 2500, measured 2026-12-14 (implicit steps of
# 1e-4, the diagnostics interval; explicit 0.125 l0^2). The standard Laplacian for
# comparison: lattice 1.64e-3 / 1.06e-3, jitter 1.31e-3 / 7.28e-4 (implicit / explicit):
# the LSMPS Laplacian (quadratic fit at 4.0 l0) is not more accurate here, on either cloud;
# the linear-corrected one is, on the jittered cloud.
@pytest.mark.parametrize(
    "laplacian, arrangement, diffusion, measured",
    [
        ("lsmps", "lattice", "implicit", 2.059e-3),
        ("lsmps", "lattice", "explicit", 1.479e-3),
        ("lsmps", "jitter", "implicit", 2.063e-3),
        ("lsmps", "jitter", "explicit", 1.483e-3),
        # Measured 2026-12-18: on the lattice it is the standard Laplacian (b_i = 0).
        ("corrected", "jitter", "implicit", 8.799e-4),
        ("corrected", "jitter", "explicit", 2.970e-4),
    ],
)
def test_conduction_decay(laplacian, arrangement, diffusion, measured):
    error = conduction_error(2500, laplacian, diffusion, arrangement)
    print(f"{laplacian} {arrangement} {diffusion}: amplitude error {error:.3e} at t = 0.02")
    assert 0.0 < error < 1.3 * measured  # bound 1.3 x measured


def test_lsmps_conduction_converges():
    """jitter 0.1 l0, implicit: 5.04e-3 (N = 900), 2.06e-3 (2500), 8.07e-4 (10,000)."""
    coarse = conduction_error(900, "lsmps", "implicit", "jitter")
    fine = conduction_error(2500, "lsmps", "implicit", "jitter")
    assert fine < 0.5 * coarse  # measured ratio 0.41
    assert coarse < 1.3 * 5.04e-3


def test_flow_options_do_not_touch_conduction():
    """With no flow the pressure, gradient and shifting options never run: same T exactly."""
    seed = run_mps(loads_scene(CONDUCTION), MPSOptions(particles=400), progress=False)
    variant = MPSOptions(particles=400, ppe_source="hs", gradient="corrected", shifting="fickian")
    other = run_mps(loads_scene(CONDUCTION), variant, progress=False)
    assert np.array_equal(seed["T"].values, other["T"].values)
    assert other.attrs["mps_active_terms"] == "diffusion:implicit"


def max_hydrostatic_speed(n: int, **options) -> float:
    ds = run_mps(loads_scene(HYDROSTATIC), MPSOptions(particles=n, **options), progress=False)
    return float(ds.max_speed.values.max())


# Max spurious speed to t = 0.005, lattice, N = 400 and 1600 (2026-12-14). The seed's
# method: 21.1 and 16.3. Bounds 1.3 x measured.
@pytest.mark.parametrize(
    "options, measured_coarse, measured_fine",
    [
        ({"gradient": "corrected"}, 24.6, 15.3),
        ({"gradient": "lsmps"}, 23.9, 15.3),
        ({"laplacian": "lsmps"}, 19.7, 16.6),
        ({"gradient": "corrected", "shifting": "fickian"}, 24.2, 15.3),
    ],
)
def test_hydrostatic_rest(options, measured_coarse, measured_fine):
    coarse = max_hydrostatic_speed(400, **options)
    fine = max_hydrostatic_speed(1600, **options)
    print(f"{options}: max speed {coarse:.3g} (N = 400), {fine:.3g} (N = 1600)")
    assert fine < coarse
    assert coarse < 1.3 * measured_coarse and fine < 1.3 * measured_fine


MIXED_DENSITY_DOMINATED_BLOWS_UP = pytest.mark.xfail(
    raises=SimulationBlowup,
    strict=True,
    reason="measured 2026-12-14 (ghosts at rest, matched matrix): with gamma 0.9, alpha 1.0 "
    "(density-dominated; the default before the fixes) a particle crosses the left wall at "
    "the top-left corner at step 14 (N = 400) and 25 (N = 1600); gamma 0.03, alpha 0 runs (below)",
)


# Max spurious speed to t = 0.005, lattice, N = 400 and 1600, with the ghosts at rest in the
# velocity sources and their matched PPE matrix (2026-12-14; with mirror ghost velocities hs
# and hs-ecs left the box at step 12 and 4 at N = 400; ghosts at rest with the standard
# matrix: hs 15.32 / 12.81, hs-ecs 15.32 / 12.90, mixed-published 12.67 / 11.86). The seed's
# method: 21.1 and 16.3. Bounds 1.3 x measured.
@pytest.mark.parametrize(
    "options, measured_coarse, measured_fine",
    [
        pytest.param({"ppe_source": "hs"}, 13.45, 12.41, id="hs"),
        pytest.param({"ppe_source": "hs-ecs"}, 13.41, 12.42, id="hs-ecs"),
        pytest.param({"ppe_source": "mixed"}, 12.48, 11.76, id="mixed"),
        pytest.param(
            {"ppe_source": "mixed", "ppe_mixed_weight": 0.9, "ppe_compressibility": 1.0},
            None,
            None,
            marks=MIXED_DENSITY_DOMINATED_BLOWS_UP,
            id="mixed-0.9-1.0",
        ),
    ],
)
def test_hydrostatic_rest_velocity_sources(options, measured_coarse, measured_fine):
    coarse = max_hydrostatic_speed(400, **options)
    fine = max_hydrostatic_speed(1600, **options)
    print(f"{options}: max speed {coarse:.4g} (N = 400), {fine:.4g} (N = 1600)")
    assert fine < coarse
    assert coarse < 1.3 * measured_coarse and fine < 1.3 * measured_fine


def projection_eigenvalues(stepper, state) -> np.ndarray:
    """Eigenvalues of K A^+ P at state: the source left after one pressure correction is
    (I - K A^+) b, K = (1/n0) Dn/Dt of the correction as the stepper applies it (gradient,
    ghosts, dummy pressures), A the stepper's PPE matrix, P the solver's zero-mean projection.
    They must lie in (0, 2) for the correction not to over-shoot."""
    import scipy.sparse as sp

    from mps.kernels import operators as ops

    s, c = stepper.system, stepper.system.constants
    n_ppe = s.n_ppe
    hood = stepper.find_neighbours(state)
    x, y = state.x, state.y
    dist, _, indptr, cols, data = ops.pressure_system(
        x,
        y,
        hood.offsets,
        hood.indices,
        stepper.matrix_radius,
        c.re_gradient,
        -stepper.matrix_coef,
        n_ppe,
        stepper.matrix_power,
    )
    A = sp.csr_matrix((data, cols, indptr), shape=(n_ppe, n_ppe)).toarray()
    K = np.empty((n_ppe, n_ppe))
    for k in range(n_ppe):
        p = np.zeros(s.n_total)
        p[k] = 1.0
        p[n_ppe:] = p[s.ghosts.dummy_owner]
        gx, gy = stepper.pressure_gradient(p, x, y, hood, dist)
        K[:, k] = stepper._hs_rate(hood, x, y, dist, gx, gy) / c.n0_gradient
    zero_mean = np.eye(n_ppe) - 1.0 / n_ppe
    return np.linalg.eigvals(K @ np.linalg.pinv(A) @ zero_mean)


# Largest |eigenvalue| on the hot_blob lattice, N = 144, every wall row included, and with
# two interior neighbours squeezed to 0.6 l0 apart (as pairs close up in the converging flow
# under the blob). Measured 2026-12-14 for the stepper's HS (ghosts at rest, matched matrix):
# 1.267 (lattice), 2.714 (squeezed); with the standard 4.0 l0 matrix 1.412 and 3.612. (With
# the mirror ghost velocities of the viscous step: 2.36 on the wall rows, N = 400, standard
# matrix, and HS blew up.) An isolated squeezed pair still exceeds 2: the matched matrix
# follows the pair's direct coupling, not the one-sided terms of the two displaced
# particles; on the states of the hs run (smoother clustering, min r 0.61 l0) it stayed at
# 1.60. Bounds 1.1 x measured; the standard matrix must stay the worse.
@pytest.mark.parametrize("squeezed, measured", [(False, 1.267), (True, 2.714)])
def test_velocity_source_projection(squeezed, measured):
    stepper = prepare(load_scene("hot_blob"), MPSOptions(particles=144, ppe_source="hs"))
    state = stepper.initial_state()
    if squeezed:
        s = stepper.system
        nf = s.n_fluid
        centre = np.argmin(np.hypot(state.x[:nf] - 0.5, state.y[:nf] - 0.5))
        right = np.argmin(
            np.hypot(state.x[:nf] - state.x[centre] - s.l0, state.y[:nf] - state.y[centre])
        )
        gap = 0.2 * s.l0  # 1.0 l0 -> 0.6 l0
        state.x[centre] += gap
        state.x[right] -= gap
    matched = projection_eigenvalues(stepper, state)
    c = stepper.system.constants
    stepper.matrix_radius, stepper.matrix_coef, stepper.matrix_power = (
        c.re_laplacian,
        c.laplacian_coef,
        0,
    )
    standard = projection_eigenvalues(stepper, state)
    top, top_standard = np.abs(matched).max(), np.abs(standard).max()
    print(f"squeezed {squeezed}: largest |eigenvalue| {top:.4f} (standard {top_standard:.4f})")
    assert top < 1.1 * measured
    assert top < top_standard
    assert matched.real.min() > -0.01  # measured -0.002: the null mode's round-off


def test_implicit_solve_of_a_round_off_component():
    """A velocity component that is round-off (1e-13 beside a speed of 100) must not stop the
    run: without the absolute floor BiCGSTAB broke down on it (info -10 after 3 iterations,
    hot_blob N = 400, dt 1e-4, 2026-12-14). With the floor it returns the right-hand side
    (0 iterations), within the floor of the exact solution."""
    stepper = prepare(load_scene("hot_blob"), MPSOptions(particles=400))
    s = stepper.system
    hood = stepper.find_neighbours(stepper.initial_state())
    phi = 1e-13 * np.random.default_rng(0).normal(size=s.n_fluid)
    args = (
        hood,
        phi,
        s.ghosts.sign_u,
        np.zeros(s.n_ghost),
        7.0,
        1e-4,
        "implicit",
        None,
        "viscosity_solve",
        stepper.scheme.laplacian,
    )
    out = stepper.diffuse(
        *args, tolerance=stepper.options.solve_tolerance("viscosity"), scale=100.0
    )
    assert np.all(np.isfinite(out))
    assert np.abs(out).max() < 10 * np.abs(phi).max()  # measured 3.8e-13 for max |phi| 3.8e-13


def test_variant_terms_are_named():
    stepper = prepare(
        load_scene("hot_blob"),
        MPSOptions(particles=400, ppe_source="hs", gradient="lsmps", laplacian="lsmps"),
    )
    assert stepper.scheme.active_terms == (
        "viscosity:implicit@lsmps",
        "buoyancy:thermal",
        "pressure:hs@lsmps",
        "diffusion:implicit@lsmps",
    )
    shifted = prepare(load_scene("hot_blob"), MPSOptions(particles=400, shifting="fickian"))
    assert shifted.scheme.active_terms[-1] == "shifting:fickian"


def test_quasi_compressible_solve_is_not_projected():
    """With alpha > 0 the pressure matrix is not singular: the solve must return the one
    solution, whose mean is not zero (PressureSolver's zero-mean projection would be wrong)."""
    import scipy.sparse as sp

    stepper = prepare(
        load_scene("hot_blob"),
        MPSOptions(particles=400, ppe_source="mixed", ppe_compressibility=1.0),
    )
    state = stepper.initial_state()
    new = stepper.step(state, stepper.stable_dt(state))
    A = stepper.last_pressure_matrix + stepper.pressure_shift * sp.identity(
        stepper.system.n_ppe, format="csr"
    )
    b = A @ new.q
    assert abs(new.q.mean()) > 1e-3 * np.abs(new.q).max()
    assert new.ppe_residual < 1e-8
    reference = sp.linalg.spsolve(A.tocsc(), b)
    assert np.allclose(new.q, reference, rtol=1e-6, atol=1e-12 * np.abs(reference).max())


# --------------------------------------------------------------------------- slow

# hot_blob N = 2500 from the lattice to t = 0.005 (2026-12-14). RMS error of T against the
# grid-converged reference (runs/converged/hot_blob-50-100-200-*.nc, linear interpolation,
# as comparisons.studies.measures.particle_errors) at t = 0.005. Bounds 1.3 x measured.
HOT_BLOB_BLOWS_UP = pytest.mark.xfail(
    raises=SimulationBlowup,
    strict=True,
    reason="measured 2026-12-14: a particle leaves the box before t = 0.005 (module doc)",
)
HOT_BLOB_VARIANTS = [
    pytest.param({}, 0.0475, id="seed"),
    pytest.param({"shifting": "fickian"}, 0.0219, id="fickian"),
    pytest.param({"laplacian": "lsmps"}, 0.0492, id="lsmps-laplacian"),
    pytest.param({"gradient": "corrected", "shifting": "fickian"}, 0.0127, id="corrected+fickian"),
    pytest.param({"gradient": "lsmps", "shifting": "fickian"}, 0.0140, id="lsmps+fickian"),
    # The velocity sources with the ghosts at rest and the matched matrix (2026-12-14). With
    # the standard matrix: hs and hs-ecs blew up (step 30, 27), mixed 0.0501 (0.0531 with
    # mirror ghosts); with shifting hs 0.0118, hs-ecs 0.0359 (through a transient: max speed
    # 2529, dt 1.6e-6 at t = 0.00136), mixed 0.0155, hs + corrected 0.0127. Relaxed start,
    # no shifting: hs 0.0162, hs-ecs 0.0155, mixed 0.0120 (seed 0.0165).
    pytest.param({"ppe_source": "mixed"}, 0.0456, id="mixed"),
    pytest.param(
        {"ppe_source": "mixed", "ppe_mixed_weight": 0.9, "ppe_compressibility": 1.0},
        0.0402,
        id="mixed-0.9-1.0",
    ),
    pytest.param({"ppe_source": "hs"}, 0.0530, id="hs"),
    pytest.param({"ppe_source": "hs-ecs"}, 0.0493, id="hs-ecs"),
    pytest.param({"ppe_source": "hs", "shifting": "fickian"}, 0.0149, id="hs+fickian"),
    pytest.param({"ppe_source": "hs-ecs", "shifting": "fickian"}, 0.0149, id="hs-ecs+fickian"),
    pytest.param(
        {
            "ppe_source": "mixed",
            "ppe_mixed_weight": 0.9,
            "ppe_compressibility": 1.0,
            "shifting": "fickian",
        },
        0.0159,
        id="mixed-0.9-1.0+fickian",
    ),
    pytest.param(
        {"ppe_source": "hs", "gradient": "corrected", "shifting": "fickian"},
        0.0138,
        id="hs+corrected+fickian",
    ),
    pytest.param({"gradient": "corrected"}, None, id="corrected", marks=HOT_BLOB_BLOWS_UP),
    pytest.param({"gradient": "lsmps"}, None, id="lsmps-gradient", marks=HOT_BLOB_BLOWS_UP),
]


@pytest.mark.slow
@pytest.mark.parametrize("options, measured", HOT_BLOB_VARIANTS)
def test_hot_blob_variant(options, measured):
    from comparisons.studies.measures import particle_errors
    from mps.io import read_run

    ds = run_mps(load_scene("hot_blob"), MPSOptions(particles=2500, **options), progress=False)
    assert ds.attrs["stop_reason"] == "end_time"
    if measured is None:
        return  # the variant is checked for completing only (it blew up before)
    paths = sorted(Path("runs/converged").glob("hot_blob-50-100-200-*.nc"))
    if not paths:
        pytest.skip("no grid-converged hot_blob reference in runs/converged (make compare)")
    error = float(particle_errors(ds, read_run(paths[-1]))["rms_T"].values[-1])
    print(f"{options}: RMS T error {error:.4f} at t = 0.005")
    assert error < 1.3 * measured


# The seed's method loses a particle through the top wall near t = 0.0033 at N = 625 and
# 10,000 (measured 2026-12-14, lattice). Fickian shifting runs to t = 0.005 at both; the
# corrected gradient with shifting at 10,000 (at 625 it ends in NaN after 2083 steps with
# dt collapsing, t = 0.0044, as lsmps + fickian does; mixed (gamma 0.9, alpha 1.0) loses a
# particle at t = 0.0033).
SEED_LOSES_A_PARTICLE = pytest.mark.xfail(
    raises=SimulationBlowup,
    strict=True,
    reason="measured 2026-12-14: a particle crosses the top wall at t = 0.0034 (N = 625) "
    "and t = 0.0032 (N = 10,000)",
)


@pytest.mark.slow
@pytest.mark.parametrize(
    "n, options",
    [
        pytest.param(625, {}, marks=SEED_LOSES_A_PARTICLE, id="seed-625"),
        pytest.param(10000, {}, marks=SEED_LOSES_A_PARTICLE, id="seed-10000"),
        pytest.param(625, {"shifting": "fickian"}, id="fickian-625"),
        pytest.param(10000, {"shifting": "fickian"}, id="fickian-10000"),
        pytest.param(
            10000, {"gradient": "corrected", "shifting": "fickian"}, id="corrected+fickian-10000"
        ),
        # hs (ghosts at rest, matched matrix) + fickian, 2026-12-14: RMS T error 0.0423 at
        # 625 (0.0149 at 2500); mixed (gamma 0.9, alpha 1.0) + fickian 0.0204 at 625. Without
        # shifting hs crosses the top wall at 625 (step 55, t = 0.0035, where the seed loses
        # its particle); at 10,000 it runs (RMS T error 0.0668, max density deviation 0.61:
        # no restoring term).
        pytest.param(625, {"ppe_source": "hs", "shifting": "fickian"}, id="hs+fickian-625"),
        pytest.param(10000, {"ppe_source": "hs", "shifting": "fickian"}, id="hs+fickian-10000"),
    ],
)
def test_hot_blob_other_counts(n, options):
    ds = run_mps(load_scene("hot_blob"), MPSOptions(particles=n, **options), progress=False)
    assert ds.attrs["stop_reason"] == "end_time"


# Onset (tests/verification/test_onset.py: the seed's method decays the mode at 1.25 Ra_c).
# Measured 2026-12-14, N = 900, amplitude 0.1, fit over 0.05 <= t <= 0.2: sigma at 1.25 Ra_c
# (theory +4.21) and 0.8 Ra_c (theory -3.53): seed -0.79 / -3.58; fickian -1.98 / -5.75;
# laplacian lsmps -2.33 / -4.40; gradient corrected + fickian +2.68 / -3.33; hs and mixed
# blew up within 7 and 19 steps; with the ghosts at rest and the matched matrix they still do,
# later: hs at step 37 / 41, mixed (gamma 0.9, alpha 1.0) at step 272 / 23 (a particle
# crosses the bottom or top wall).
@pytest.mark.slow
@pytest.mark.parametrize("ra_factor, measured", [(1.25, 2.68), (0.8, -3.33)])
def test_onset_with_corrected_gradient_and_shifting(ra_factor, measured):
    """The corrected gradient with Fickian shifting grows the mode above Ra_c and decays it
    below: the first MPS configuration of this code to get the sign of onset right."""
    from mps.relaxed import regular_samples
    from tests.verification.test_onset import (
        MPS_AMPLITUDE,
        MPS_PARTICLES,
        linear_growth_rate,
        measured_growth_rate,
        onset_scene,
    )

    scene = onset_scene(ra_factor, end_time=0.2, amplitude=MPS_AMPLITUDE)
    options = MPSOptions(particles=MPS_PARTICLES, gradient="corrected", shifting="fickian")
    ds = run_mps(scene, options, progress=False)
    keep = regular_samples(ds)
    sigma = measured_growth_rate(ds.t_diag.values[keep], ds.kinetic_energy.values[keep], 0.05)
    theory = linear_growth_rate(ra_factor)
    print(f"Ra = {ra_factor} Ra_c: sigma {sigma:.3g}, theory {theory:.3g}")
    assert np.sign(sigma) == np.sign(theory)
    # Relative error of the rate: measured 0.36 above and 0.057 below; bound 1.3 x measured.
    assert abs(sigma - theory) / abs(theory) < 1.3 * abs(measured - theory) / abs(theory)
