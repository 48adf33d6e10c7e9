"""Where the MPS velocity field's nonzero mean in a closed box comes from (issue 18 must 6).

The mean velocity over the fluid of a closed box is zero for the exact flow. In MPS it is not
(mean_v_over_vrms in every run file), and the question is whether that is a bias of the
velocity field or a real motion of the particles. It is a motion: <v> is, step by step, the
velocity of the fluid particles' centroid, d<y>/dt, and the centroid oscillates vertically
about its start, so the time mean of <v> is an order of magnitude below its RMS.

Measured 2026-12-17 on benard, best preset, from the lattice, every step over t = 0.3-0.4
(script in the issue's note):
- N = 625: RMS <v>/vrms 1.06 %, median |<v>|/vrms 0.71 %, max 3.6 %; time mean 0.03 %; the
  correlation of <v> with d<y>/dt 0.9985; centroid amplitude 8.9e-4 (0.022 l0); the
  strongest period 0.0042 (73 steps).
- N = 2,500: RMS 0.58 %, median 0.39 %, max 1.9 %; time mean -0.003 %; correlation 0.9995;
  amplitude 4.2e-4 (0.021 l0); period 0.0043 (153 steps).
The amplitude follows l0 (first order); the period stays with neither N nor dt. The mixed
source (0.0050) and ppe_relaxation 0.05 (0.0026, RMS 1.7 %) change the period but not the
picture. A flux such as 1 + <v T> takes the bias <v><T> at each snapshot, which is why the
volume Nusselt number centres T (mps.diagnostics.volume_nusselt).
"""

import numpy as np

from mps.options import MPSOptions
from mps.run import prepare
from mps.scene import load_scene

END = 0.15
WINDOW_START = 0.1  # after the convective onset (vrms ~ 38 at t = 0.1)


def test_mean_velocity_is_the_particle_centroids_oscillation():
    scene = load_scene("benard")
    stepper = prepare(scene, MPSOptions.from_dict({"method": "best", "particles": 625}))
    nf = stepper.system.n_fluid
    state = stepper.initial_state()
    mean_v, centroid_v, vrms = [], [], []
    while state.t < END:
        new = stepper.step(state, stepper.stable_dt(state))
        if new.t >= WINDOW_START:
            mean_v.append(new.v.mean())
            centroid_v.append((new.y[:nf].mean() - state.y[:nf].mean()) / new.dt)
            vrms.append(np.sqrt(np.mean(new.u**2 + new.v**2)))
        state = new
    mean_v, centroid_v = np.array(mean_v), np.array(centroid_v)
    scale = float(np.mean(vrms))
    rms = float(np.sqrt(np.mean(mean_v**2))) / scale
    # Measured on this window (905 steps): correlation 0.9983, RMS <v>/vrms 1.11 %, time
    # mean 0.073 % (0.066 of the RMS).
    assert np.corrcoef(mean_v, centroid_v)[0, 1] > 0.99
    assert rms > 0.002  # the oscillation this test is about is there
    assert abs(float(mean_v.mean())) / scale < 0.2 * rms


def test_mean_velocity_zero_removes_the_mean_and_keeps_the_flow():
    """Option mean_velocity = "zero" (mps.options MEAN_VELOCITIES): every step ends with the
    fluid's mean velocity at round-off, and the convecting flow is the same one.

    Measured 2026-12-18 on this window (N = 625, best preset, lattice, t = 0.1-0.15): max
    |<v>|/vrms 9e-17 against 4.9e-2 with "free"; vrms mean 39.47 against 39.72 (-0.6 %, the
    onset's phase; over the steady t = 0.3-0.6 the two read vrms 41.53 / 41.54 and bottom
    Nu 5.714 / 5.727; scratch script in the issue's note).
    The bound on vrms is 2 %: three times the measured difference.
    """
    scene = load_scene("benard")
    runs = {}
    for mean_velocity in ("free", "zero"):
        options = {"method": "best", "particles": 625, "mean_velocity": mean_velocity}
        stepper = prepare(scene, MPSOptions.from_dict(options))
        state = stepper.initial_state()
        mean_v, vrms = [], []
        while state.t < END:
            state = stepper.step(state, stepper.stable_dt(state))
            if state.t >= WINDOW_START:
                mean_v.append(abs(state.v.mean()))
                vrms.append(np.sqrt(np.mean(state.u**2 + state.v**2)))
        runs[mean_velocity] = (max(mean_v) / np.mean(vrms), float(np.mean(vrms)))
    assert runs["zero"][0] < 1e-12
    assert runs["free"][0] > 1e-2  # the oscillation the option removes is there without it
    assert abs(runs["zero"][1] / runs["free"][1] - 1.0) < 0.02
