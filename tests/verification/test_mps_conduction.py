"""Heat conduction from sin(pi x) sin(pi y) with T = 0 walls (../shared/REFERENCE_VALUES.md 2.1).

The mode decays exactly as exp(-2 pi^2 t). Measured relative errors of the
decay rate over t in [0.01, 0.02] on the square lattice (2026-12-14), mirror
ghost temperature (T_g = 2 T_w - T(mirror point), the default):
    N       implicit (dt 1e-5)   explicit (dt 0.125 l0^2)
    400     -1.97e-2             -1.67e-2
    1600    -5.05e-3             -4.19e-3
    2500    -3.27e-3             -2.68e-3
    10000   -8.93e-4             -6.71e-4
observed order 2500 -> 10000: 1.87 (implicit), 2.0 (explicit). The rule T_g = T_w
on every ghost ("wall_value") is first order: -6.34e-2 (2500), -3.23e-2 (10000),
order 0.97; so mirror is the default.
"""

import numpy as np
import pytest

from mps.options import MPSOptions
from mps.run import run_mps
from mps.scene import loads_scene
from tests.analytic_scenes import scene_text

EXACT_RATE = 2.0 * np.pi**2
SCENE = scene_text(
    "conduction",
    "time.end=0.02",
    "time.outputs=[0.0, 0.01, 0.02]",
    "time.diagnostics_interval=1.0e-5",
)


def decay_rate(n: int, diffusion: str, rule: str = "mirror") -> float:
    ds = run_mps(
        loads_scene(SCENE),
        MPSOptions(particles=n, diffusion=diffusion),
        progress=False,
        temperature_rule=rule,
    )
    fluid = ds.kind.values == 0
    amplitude = []
    for k in range(ds.sizes["time"]):
        x, y = ds.x.values[k][fluid], ds.y.values[k][fluid]
        mode = np.sin(np.pi * x) * np.sin(np.pi * y)
        amplitude.append((ds["T"].values[k][fluid] * mode).sum() / (mode * mode).sum())
    t = ds.time.values
    return float(-np.log(amplitude[2] / amplitude[1]) / (t[2] - t[1]))


@pytest.mark.parametrize("diffusion, measured", [("implicit", 3.27e-3), ("explicit", 2.68e-3)])
def test_decay_rate_at_2500(diffusion, measured):
    error = abs(decay_rate(2500, diffusion) / EXACT_RATE - 1.0)
    print(f"{diffusion}: relative rate error {error:.3e} at N = 2500")
    assert error < 1.3 * measured


def test_mirror_beats_wall_value():
    mirror = abs(decay_rate(1600, "explicit", "mirror") / EXACT_RATE - 1.0)
    wall_value = abs(decay_rate(1600, "explicit", "wall_value") / EXACT_RATE - 1.0)
    assert mirror < 4.19e-3 * 1.3 and wall_value > 5 * mirror  # measured 4.2e-3 vs 7.8e-2


@pytest.mark.slow
@pytest.mark.parametrize("diffusion", ["implicit", "explicit"])
def test_decay_rate_converges(diffusion):
    coarse = abs(decay_rate(2500, diffusion) / EXACT_RATE - 1.0)
    fine = abs(decay_rate(10000, diffusion) / EXACT_RATE - 1.0)
    order = np.log2(coarse / fine)
    print(f"{diffusion}: errors {coarse:.3e}, {fine:.3e}; observed order {order:.2f}")
    assert fine < coarse
    assert fine < 1.3 * 8.93e-4
    assert order > 1.6  # measured 1.87 (implicit) and 2.0 (explicit)


# ----------------------------------------------------------------- order in time
# diffusion = "crank-nicolson" (mps.options DIFFUSION_METHODS). On fixed particles the space
# error is the same at every step size, so the differences of the decay rate between step
# sizes dt, dt/2, dt/4 are the time error's. Measured 2026-12-18 at N = 400, steps 2e-3, 1e-3,
# 5e-4, 2.5e-4 (the diagnostics interval sets the step here), solves to 1e-12: backward Euler's
# differences -0.180 / -0.092 / -0.046 (order 0.97 / 0.99), Crank-Nicolson's +1.81e-3 /
# +4.53e-4 / +1.13e-4 (order 2.000 / 2.000), 100 to 400 times smaller.
TIME_STEPS = (2e-3, 1e-3, 5e-4, 2.5e-4)


def _rate_at_step(diffusion: str, dt: float) -> float:
    scene = loads_scene(
        scene_text(
            "conduction",
            "time.end=0.02",
            "time.outputs=[0.0, 0.01, 0.02]",
            f"time.diagnostics_interval={dt}",
        )
    )
    ds = run_mps(
        scene, MPSOptions(particles=400, diffusion=diffusion, tolerance=1e-12), progress=False
    )
    fluid = ds.kind.values == 0
    x, y = ds.x.values[0][fluid], ds.y.values[0][fluid]
    mode = np.sin(np.pi * x) * np.sin(np.pi * y)
    a1, a2 = ((ds["T"].values[k][fluid] * mode).sum() / (mode * mode).sum() for k in (1, 2))
    return float(-np.log(a2 / a1) / 0.01)


@pytest.mark.parametrize("diffusion, order", [("implicit", 1.0), ("crank-nicolson", 2.0)])
def test_the_time_error_has_the_methods_order(diffusion: str, order: float):
    rates = [_rate_at_step(diffusion, dt) for dt in TIME_STEPS]
    diffs = np.diff(rates)
    observed = np.log2(diffs[:-1] / diffs[1:])
    assert np.all(np.abs(observed - order) < 0.1), (rates, observed)  # measured within 0.03


def test_crank_nicolson_keeps_the_steady_linear_profile():
    """T = y between walls at 0 and 1 (insulated sides) is steady: the fixed wall values enter
    both halves of the step, and a wrong share of them would move T."""
    scene = loads_scene(
        scene_text("hydrostatic", "physics.Ra=0.0", "time.end=0.01", "time.outputs=[0.0, 0.01]")
    )
    ds = run_mps(scene, MPSOptions(particles=400, diffusion="crank-nicolson"), progress=False)
    fluid = ds.kind.values == 0
    drift = np.abs(ds["T"].values[-1][fluid] - ds.y.values[-1][fluid])
    assert float(drift.max()) < 1e-6, float(drift.max())
