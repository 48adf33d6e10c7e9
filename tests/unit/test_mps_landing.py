"""Landing on output times: equal steps, so a snapshot is the flow's state, not a spike."""

import math

import numpy as np
import pytest

from mps.options import MPSOptions
from mps.run import landing_step, run_mps
from mps.scene import load_scene


@pytest.mark.parametrize("ratio", [0.3, 1.0, 1.2, 1.5, 1.9, 2.0, 2.5, 7.3, 40.0])
def test_landing_steps_are_equal_and_never_shorter_than_half_the_stable_step(ratio):
    stable, remaining, steps = 1.0e-4, ratio * 1.0e-4, []
    while remaining > 0.0:
        dt, landing = landing_step(stable, remaining)
        steps.append(dt)
        remaining = 0.0 if landing else remaining - dt
    assert len(steps) == max(1, math.ceil(ratio - 1e-9))
    assert max(steps) <= stable * (1.0 + 1e-9)
    assert np.allclose(steps, steps[0], rtol=1e-12, atol=0.0)
    if ratio >= 1.0:
        assert min(steps) > 0.5 * stable


def test_snapshot_vrms_agrees_with_the_diagnostics_around_it():
    """The vrms of each snapshot (fluid u, v) against the regular diagnostics interpolated
    from the samples just before and after it.

    Tolerance 10 %: here (benard, N = 900, t = 0.03-0.05, the flow starting from rest)
    vrms grows by about 10 % per diagnostics interval and the samples next to an output
    scatter by up to 50 % from step to step, so the interpolation itself errs by a few
    per cent; measured -1.6 %, -5.8 %, +0.4 % at t = 0.03, 0.04, 0.05 (the last extrapolated
    from the two samples before the end). With the earlier
    rule (full steps, then the last two split evenly, dt cut by up to half in one step)
    the same snapshots were +357 %, +6 %, +584 %.
    """
    outputs = [0.0, 0.01, 0.02, 0.03, 0.04, 0.05]
    scene = load_scene("benard", ["time.end=0.05", f"time.outputs={outputs}"])
    ds = run_mps(scene, MPSOptions(particles=900, arrangement="lattice"), progress=False)
    fluid = ds.kind.values == 0
    t_diag, vrms = ds.t_diag.values, ds.vrms.values
    for t in (0.03, 0.04, 0.05):
        k = outputs.index(t)
        u, v = ds.u.values[k][fluid], ds.v.values[k][fluid]
        snapshot = float(np.sqrt(np.mean(u * u + v * v)))
        j = int(np.flatnonzero(t_diag == t)[0])  # sampled on the landing step itself
        assert vrms[j] == pytest.approx(snapshot, rel=1e-12)
        before, after = j - 1, min(j + 1, t_diag.size - 1)
        if after == j:  # the end: extrapolate from the two samples before
            before, after = j - 2, j - 1
        around = np.interp(t, t_diag[[before, after]], vrms[[before, after]], right=np.nan)
        if not np.isfinite(around):
            slope = (vrms[after] - vrms[before]) / (t_diag[after] - t_diag[before])
            around = vrms[after] + slope * (t - t_diag[after])
        assert snapshot == pytest.approx(around, rel=0.10), t
