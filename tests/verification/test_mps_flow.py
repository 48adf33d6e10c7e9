"""Flow checks: hydrostatic rest, wall conditions, heat and heavy-fluid conservation, skipping."""

import json

import numpy as np
import pytest

from mps.options import MPSOptions
from mps.run import prepare, run_mps
from mps.scene import load_scene, loads_scene
from tests.analytic_scenes import scene_text

HYDROSTATIC = scene_text(
    "hydrostatic",
    "physics.Ra=1.0e4",
    "physics.Pr=7.0",
    "time.end=0.005",
    "time.outputs=[0.0, 0.005]",
    "time.diagnostics_interval=1.0e-4",
)


def _hydrostatic(n: int) -> tuple[float, float]:
    ds = run_mps(loads_scene(HYDROSTATIC), MPSOptions(particles=n), progress=False)
    in_ppe = ds.kind.values <= 1
    y, p = ds.y.values[-1][in_ppe], ds.p.values[-1][in_ppe]
    exact = 7.0 * 1.0e4 * y**2 / 2.0
    residual = p - exact
    p_error = float(np.abs(residual - residual.mean()).max() / exact.max())
    return float(ds.max_speed.values.max()), p_error


def test_hydrostatic_rest():
    """Stable stratification T = y (REFERENCE_VALUES.md 2.2): u = 0, p = Pr Ra y^2/2 + c.

    Measured to t = 0.005 (2026-12-17, equal steps to each output), lattice: max spurious
    speed 18.8 (N = 400), 16.1 (N = 1600); max pressure error / max p 0.201, 0.169. At
    N = 1600 the pressure error after each step is 0.16-0.19 from step 9 on (p = q / dt^2
    of the number-density source depends on dt: a landing step cut to 0.8 of the stable
    one had shown 0.084). To t = 0.02 the speeds were 19.7, 17.5, 16.3 for N = 400, 900,
    1600 (2026-12-14) and did not grow after t = 0.005: the number-density source
    converges slowly here. Bounds 1.3 x measured.
    """
    speed_coarse, p_coarse = _hydrostatic(400)
    speed_fine, p_fine = _hydrostatic(1600)
    print(
        f"max speed {speed_coarse:.3g} -> {speed_fine:.3g}; p error {p_coarse:.3g} -> {p_fine:.3g}"
    )
    assert speed_fine < speed_coarse
    assert p_fine < p_coarse
    assert speed_fine < 1.3 * 16.1
    assert p_fine < 1.3 * 0.169


def _tangential_speed_near_bottom(bottom: str, method: str) -> float:
    sides = [f"walls.{w}.velocity=free-slip" for w in ("left", "right", "top")]
    scene = load_scene("hot_blob", sides + [f"walls.bottom.velocity={bottom}"])
    stepper = prepare(scene, MPSOptions(particles=900))
    s = stepper.system
    state = stepper.initial_state()
    hood = stepper.find_neighbours(state)
    u = np.ones(s.n_fluid)
    implicit = method == "implicit"
    dt = (1.0 if implicit else 0.125) * s.l0**2 / scene.Pr
    for _ in range(5 if implicit else 40):
        u = stepper.diffuse(
            hood,
            u,
            s.ghosts.sign_u,
            np.zeros(s.n_ghost),
            scene.Pr,
            dt,
            method,
            None,
            "viscosity_solve",
            stepper.scheme.laplacian,
            tolerance=stepper.options.solve_tolerance("viscosity"),
        )
    x, y = state.x[: s.n_fluid], state.y[: s.n_fluid]
    near = (y < 2 * s.l0) & (np.abs(x - 0.5) < 0.2)
    return float(u[near].mean())


@pytest.mark.parametrize("method", ["implicit", "explicit"])
def test_free_slip_keeps_tangential_flow_no_slip_slows_it(method):
    """u = 1 along the bottom: measured mean u within 2 l0 of it after 5 l0^2/Pr of viscous
    time: free-slip 0.9972 (implicit) / 0.9986 (explicit), the deficit coming from the
    normal-flow side walls 9 l0 away; no-slip 0.291 / 0.260."""
    assert _tangential_speed_near_bottom("free-slip", method) > 0.99
    assert _tangential_speed_near_bottom("no-slip", method) < 0.4


INSULATED = """
name = "insulated"
[physics]
Ra = 0.0
Pr = 1.0
[walls.left]
temperature = "insulated"
[walls.right]
temperature = "insulated"
[walls.bottom]
temperature = "insulated"
[walls.top]
temperature = "insulated"
[initial.temperature]
profile = "hot_blob"
[time]
end = 0.01
outputs = [0.0, 0.01]
diagnostics_interval = 1.0e-4
"""


@pytest.mark.parametrize("diffusion", ["implicit", "explicit"])
def test_insulated_box_conserves_heat(diffusion):
    """On a lattice every ghost reflects one fluid particle, so the mirrored Laplacian
    sums to zero and heat is conserved to the solver tolerance (1e-8 per step,
    100 steps) or to rounding (explicit). Measured relative drift 1.1e-15 over 100
    implicit steps and 2.2e-16 over 72 explicit ones (N = 900, 2026-12-14)."""
    ds = run_mps(
        loads_scene(INSULATED), MPSOptions(particles=900, diffusion=diffusion), progress=False
    )
    heat = ds.heat_content.values
    drift = float(np.abs(heat - heat[0]).max() / heat[0])
    print(f"{diffusion}: relative heat drift {drift:.2e} over {ds.attrs['steps']} steps")
    assert drift < (1e-8 * ds.attrs["steps"] if diffusion == "implicit" else 1e-12)
    assert heat[-1] == pytest.approx(heat[0], rel=1e-6)
    # The blob did spread: the peak fell.
    assert ds["T"].values[-1][ds.kind.values == 0].max() < 0.9


def test_heavy_particles_are_conserved():
    scene = load_scene("heavy_layer")
    ds = run_mps(scene, MPSOptions(particles=400, max_steps=15), progress=False)
    C = ds["C"].values[:, ds.kind.values == 0]
    assert set(np.unique(C)) <= {0.0, 1.0}
    assert np.array_equal(C[0], C[-1])  # carried by each particle, never changed
    assert int(C[-1].sum()) == int(C[0].sum()) == 40  # y < 0.1: 2 rows of 20


def test_skipped_parts_do_not_run():
    hot = prepare(load_scene("hot_blob"), MPSOptions(particles=400))
    assert hot.scheme.active_terms == (
        "viscosity:implicit",
        "buoyancy:thermal",
        "pressure:density",
        "diffusion:implicit",
    )
    assert hot.initial_state().C is None
    heavy = prepare(load_scene("heavy_layer"), MPSOptions(particles=400))
    assert "buoyancy:compositional" in heavy.scheme.active_terms
    # Conduction only: no momentum, no pressure; the phase counters prove it.
    conduction = loads_scene(INSULATED)
    ds = run_mps(conduction, MPSOptions(particles=400, max_steps=3), progress=False)
    calls = json.loads(ds.attrs["phase_calls"])
    assert "ppe_solve" not in calls and "viscosity_solve" not in calls
    assert calls["diffusion_solve"] == 3
    assert calls["neighbours"] == 1  # nothing moves, so the lists are built once
    assert "C" not in ds and "ppe_iterations" not in ds
    # Static temperature (uniform, equal to the walls): no energy equation either.
    static = loads_scene(
        INSULATED.replace('profile = "hot_blob"', 'profile = "uniform"').replace(
            "Ra = 0.0", "Ra = 1.0e4"
        )
    )
    ds = run_mps(static, MPSOptions(particles=400, max_steps=2), progress=False)
    calls = json.loads(ds.attrs["phase_calls"])
    assert "diffusion_solve" not in calls and "ppe_solve" not in calls


@pytest.mark.parametrize("changes", [{}, {"gradient": "corrected", "shifting": "fickian"}])
def test_light_particles_of_rayleigh_taylor_are_conserved_and_keep_their_c(changes):
    # The composition study's two MPS methods on the benchmark's box (hexagonal lattice: a
    # square one cannot fill 0.9142 x 1); shifting moves particles but never changes C.
    scene = load_scene("rayleigh_taylor")
    options = MPSOptions.from_dict(
        {"particles": 400, "arrangement": "hex", "max_steps": 15, **changes}
    )
    ds = run_mps(scene, options, progress=False)
    fluid = ds.kind.values == 0
    C = ds["C"].values[:, fluid]
    assert set(np.unique(C)) <= {0.0, 1.0}
    assert np.array_equal(C[0], C[-1])
    y0 = ds["y"].values[0, fluid]
    x0 = ds["x"].values[0, fluid]
    light = y0 < 0.2 + 0.02 * np.cos(np.pi * x0 / 0.9142)
    assert int(C[-1].sum()) == int(light.sum()) > 0
    # Uniform T and insulated walls: no energy equation runs.
    assert "diffusion_solve" not in json.loads(ds.attrs["phase_calls"])
