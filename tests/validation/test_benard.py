"""Seed problem 3.2: Benard convection and the heavy, non-diffusing layer.

- heavy particles are exactly conserved and C on MPS particles is only ever 0 or 1
  (the seed's case for particles: the heavy component cannot diffuse);
- benard at steady state: Nu and vrms from MPS against the free-slip references
  (projection, fipy, pypde), and MPS moving toward them from N = 2,500 to 10,000 (slow),
  for the seed's method and for the corrected gradient with Fickian shifting.
"""

from __future__ import annotations

import numpy as np
import pytest

from mps.io import KIND_FLUID
from mps.options import MPSOptions
from mps.run import run_mps
from mps.scene import load_scene


def test_heavy_particles_conserved_and_C_only_0_or_1():
    """A short heavy_layer run (400 particles, lattice, to t = 0.04: ~80 steps, ~7 s; by then
    particles have moved up to half a spacing, measured 0.026 on 2026-12-14)."""
    scene = load_scene("heavy_layer").replace(
        end_time=0.04, output_times=(0.0, 0.02, 0.04), diagnostics_interval=0.01
    )
    ds = run_mps(scene, MPSOptions(particles=400), progress=False)
    fluid = ds["kind"].values == KIND_FLUID
    C = ds["C"].values[:, fluid]
    assert set(np.unique(C)) <= {0.0, 1.0}
    y0 = ds["y"].values[0, fluid]
    np.testing.assert_array_equal(C[0], (y0 < 0.1).astype(float))  # the initial layer
    counts = np.count_nonzero(C == 1.0, axis=1)
    assert counts[0] == np.count_nonzero(y0 < 0.1) > 0
    assert np.all(counts == counts[0])
    # each particle keeps its own C: the heavy set is the same set of particles
    np.testing.assert_array_equal(C, np.broadcast_to(C[0], C.shape))
    moved = np.max(np.hypot(*(ds[k].values[-1, fluid] - ds[k].values[0, fluid] for k in "xy")))
    assert moved > 0.01  # the fluid did move, so conservation was tested under flow


# --------------------------------------------------------------------------- steady state (slow)

STEADY_END = 0.5  # comparisons.relaxation.RELAXED_END_TIME: FiPy/py-pde settle by t ~ 0.4
# MPS Nu comes from snapshots (mps.wall_flux.wall_nusselt_fit, via steady_values):
# one every SNAPSHOT_STEP over the last STEADY_WINDOW, 11 in all.
SNAPSHOT_STEP = 0.01
REFERENCE_GRID = 64
# (max - min) / mean of the three references at 64 x 64, benard to t = 0.6, means over the
# last 0.1 (measured 2026-12-14): Nu bottom 4.8843 (projection), 4.8849 (fipy), 4.9064
# (pypde); vrms 42.784, 42.812, 42.810.
MEASURED_REFERENCE_SPREAD = {"nusselt_bottom": 0.0045, "vrms": 0.00065}
# The MPS methods of the N-trend test: the seed's, and the variant that converges on hot_blob
# (order 1.86 at the particles in the 2026-12-15 full report; see reports/full/convergence.md).
# Measured 2026-12-15 (this test, from a lattice, means over t = 0.4-0.5; references' mean
# Nu bottom 4.8968, vrms 42.7994):
# - corrected+fickian: Nu bottom 4.9363 (+0.81 %) at N = 2,500 and 4.9137 (+0.35 %) at
#   10,000; vrms 42.21 (-1.37 %) and 42.51 (-0.67 %); Nu top -5.034 and -4.906. Passes:
#   both errors halve (62 min for the test, the 10,000 run on one core).
# - seed: Nu bottom 4.8859 (-0.22 %) and 4.6893 (-4.24 %); vrms 39.15 (-8.52 %) and 39.79
#   (-7.03 %); Nu top -4.732 and -4.596. Nu moves away: the seed's method does not
#   converge here, as on hot_blob (order -0.07). 50 min.
# At N = 4,900 (same scene, outside the test): corrected+fickian Nu bottom 4.9131 (+0.33 %),
# vrms 42.42 (-0.90 %); seed 4.7412 (-3.18 %), 39.52 (-7.67 %). corrected+fickian's Nu is
# flat from 4,900 to 10,000 at the floor of this comparison: the 64 x 64 references' mean
# is 0.55 % above their 128 x 128 value (4.870).
METHODS = {
    "seed": {},
    "corrected+fickian": {"gradient": "corrected", "shifting": "fickian"},
}
SEED_FAILS = pytest.mark.xfail(
    raises=AssertionError,
    strict=True,
    reason="measured 2026-12-15: Nu bottom moves away from the references (-0.22 % at "
    "N = 2,500, -4.24 % at 10,000) while vrms moves toward them (-8.5 %, -7.0 %); see METHODS",
)


def _benard(end_time: float = STEADY_END):
    from comparisons.studies.heavy_layer_numbers import STEADY_WINDOW

    scene = load_scene("benard")
    first = round((end_time - STEADY_WINDOW) / SNAPSHOT_STEP)
    last = round(end_time / SNAPSHOT_STEP)
    window = tuple(round(k * SNAPSHOT_STEP, 12) for k in range(first, last + 1))
    return scene.replace(end_time=end_time, output_times=(0.0, *window))


def _steady(ds) -> dict[str, float]:
    from comparisons.studies.heavy_layer_numbers import steady_values

    return steady_values(ds)


@pytest.fixture(scope="module")
def reference_steady() -> dict[str, dict[str, float]]:
    from reference.fipy_solver import run_fipy
    from reference.projection import run_projection
    from reference.pypde_solver import run_pypde

    runs = {"projection": run_projection, "fipy": run_fipy, "pypde": run_pypde}
    return {
        name: _steady(run(_benard(), REFERENCE_GRID, progress=False)) for name, run in runs.items()
    }


@pytest.mark.slow
def test_references_agree_on_steady_benard(reference_steady):
    """The three free-slip references at 64 x 64 agree on Nu and vrms (measured on
    2026-12-14: see MEASURED_REFERENCE_SPREAD)."""
    for quantity in ("nusselt_bottom", "vrms"):
        values = np.array([r[quantity] for r in reference_steady.values()])
        spread = (values.max() - values.min()) / values.mean()
        assert spread < 1.5 * MEASURED_REFERENCE_SPREAD[quantity], (quantity, values)


@pytest.mark.slow
@pytest.mark.parametrize(
    "method", [pytest.param("seed", marks=SEED_FAILS), pytest.param("corrected+fickian")]
)
def test_mps_steady_benard_moves_toward_the_references_with_N(reference_steady, method):
    """MPS from a lattice at N = 2,500 and 10,000 against the references' mean: at 10,000
    both Nu bottom and vrms are closer than at 2,500: a method that converges gets closer with N."""
    ref = {
        q: np.mean([r[q] for r in reference_steady.values()]) for q in ("nusselt_bottom", "vrms")
    }
    errors = {}
    for n in (2500, 10000):
        ds = run_mps(_benard(), MPSOptions(particles=n, **METHODS[method]), progress=False)
        steady = _steady(ds)
        errors[n] = {q: abs(steady[q] - ref[q]) / ref[q] for q in ref}
        print(
            f"{method} N = {n}: "
            + ", ".join(f"{q} {steady[q]:.4f} ({errors[n][q]:+.4f})" for q in ref)
            + f", nusselt_top {steady['nusselt_top']:.4f}"
            + f", one-fit diagnostic Nu bottom {steady['nusselt_bottom_diagnostic']:.4f}"
        )
    print("references' mean: " + ", ".join(f"{q} {ref[q]:.4f}" for q in ref))
    for q in ref:
        assert errors[10000][q] < errors[2500][q], (q, errors)
