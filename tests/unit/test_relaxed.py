"""The relaxed arrangement (the seed's arrangement (a)): shipped file, cache, resolution,
and who makes a missing one (never MPS itself)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from comparisons import relaxation
from mps import relaxed
from mps.arrangements import resolve
from mps.io import KIND_FLUID, read_run, scene_of
from mps.options import MPSOptions, OptionsError
from mps.scene import load_scene

SHIPPED = relaxed.PACKAGE_DATA / "relaxed_1x1_N2500.nc"


def test_shipped_arrangement_loads_and_records_how_it_was_made():
    assert SHIPPED.exists(), "regenerate: " + relaxed.__doc__.split("\n\n")[2].strip()
    ds = read_run(SHIPPED)
    x, y = ds["x"].values[-1], ds["y"].values[-1]
    assert x.size == 2500 and np.all(ds["kind"].values == KIND_FLUID)
    assert np.all((x > 0.0) & (x < 1.0) & (y > 0.0) & (y < 1.0))
    scene = scene_of(ds)
    assert scene.name == "benard" and (scene.Lx, scene.Ly) == (1.0, 1.0)
    assert scene.end_time == pytest.approx(relaxation.RELAXED_END_TIME)
    options = json.loads(ds.attrs["options"])
    assert options["particles"] == 2500 and options["arrangement"] == "lattice"
    assert ds.attrs["code_version"] and "relaxed_command" in ds.attrs
    steady = json.loads(ds.attrs["relaxed_steadiness"])
    assert set(steady) == {"kinetic_energy", "nusselt_bottom"}
    assert max(steady.values()) <= ds.attrs["relaxed_steady_tolerance"]
    assert ds.attrs["relaxed_steady_tolerance"] == relaxation.STEADY_TOLERANCE


def test_arrangement_relaxed_resolves_to_the_shipped_file():
    ds = read_run(SHIPPED)
    arrangement = resolve(load_scene("hot_blob"), MPSOptions(particles=2500, arrangement="relaxed"))
    np.testing.assert_array_equal(arrangement.x, ds["x"].values[-1])
    np.testing.assert_array_equal(arrangement.y, ds["y"].values[-1])
    assert relaxed.relaxed_available(2500) and not relaxed.relaxed_available(2500, 2.0, 1.0)


def test_steadiness_compares_window_means_and_skips_landing_steps():
    t = np.linspace(0.0, 0.4, 401)
    ke = np.where(t > 0.35, 102.0, 100.0)
    ke[-1] = 1.0e4  # a spike on the shortened step that lands on the end time
    dt = np.full(t.size, 1.0e-3)
    dt[-1] = 1.0e-5
    nu = 4.0 + 0.4 * np.where(np.arange(t.size) % 2 == 0, 1.0, -1.0)  # noise, mean 4
    ds = xr.Dataset(
        {
            "kinetic_energy": ("t_diag", ke),
            "nusselt_bottom": ("t_diag", nu),
            "dt": ("t_diag", dt),
        },
        coords={"t_diag": t},
    )
    assert not relaxed.regular_samples(ds)[-1] and relaxed.regular_samples(ds)[:-1].all()
    steady = relaxation.steadiness(ds, window=0.05)
    # (one sample either side of the window edge moves it by 1/50 of the step)
    assert steady["kinetic_energy"] == pytest.approx(2.0 / 102.0, rel=0.05)
    assert steady["nusselt_bottom"] < 0.01  # +-10 % sample noise averages out


def test_bad_end_time_is_refused_by_name():
    with pytest.raises(ValueError, match="end_time"):
        relaxation.benard_box(1.0, 1.0, end_time=0.01)


def test_missing_arrangement_is_made_then_cached(tmp_path: Path, monkeypatch):
    """A tiny run (256 particles, t = 0.06: not steady, so the tolerance is lifted) exercises
    making, storing and re-using a missing arrangement; the real one is made the same way."""
    monkeypatch.setenv("MPSBENCH_CACHE", str(tmp_path))
    box = relaxation.benard_box(1.0, 1.0)
    path = relaxation.make_relaxed_arrangement(
        box, 256, progress=False, end_time=0.06, tolerance=math.inf
    )
    assert path == tmp_path / "arrangements" / "relaxed_1x1_N256.nc"
    ds = read_run(path)
    assert ds["x"].shape == (1, 256) and ds.attrs["relaxed_end_time"] == 0.06
    stamp = path.stat().st_mtime_ns
    assert relaxation.make_relaxed_arrangement(box, 256, progress=False) == path  # cached
    assert path.stat().st_mtime_ns == stamp
    x, y = relaxed.relaxed_positions(load_scene("hot_blob"), 256)
    np.testing.assert_array_equal(x, ds["x"].values[-1])


def test_cli_returns_the_shipped_arrangement_without_rerunning(capsys):
    from comparisons import cli

    stamp = SHIPPED.stat().st_mtime_ns
    assert cli.main(["arrangement", "relaxed", "--particles", "2500", "--quiet"]) == 0
    assert capsys.readouterr().out.strip() == str(SHIPPED)
    assert SHIPPED.stat().st_mtime_ns == stamp


def test_a_missing_arrangement_is_refused_naming_the_command_that_makes_it(tmp_path, monkeypatch):
    monkeypatch.setenv("MPSBENCH_CACHE", str(tmp_path))
    options = MPSOptions(particles=256, arrangement="relaxed")
    with pytest.raises(relaxed.MissingArrangementError) as caught:
        resolve(load_scene("hot_blob"), options)
    assert isinstance(caught.value, OptionsError)  # bad input, reported as such by the CLI
    message = str(caught.value)
    assert "arrangement = 'relaxed'" in message and "relaxed_1x1_N256.nc" in message
    assert message.endswith("`mpsbench arrangement relaxed --particles 256`")
    wide = load_scene("hot_blob", ["domain.Lx=2.0"])
    with pytest.raises(relaxed.MissingArrangementError, match="--particles 512 --Lx 2 --Ly 1`"):
        resolve(wide, MPSOptions(particles=512, arrangement="relaxed"))
    assert not list(tmp_path.rglob("*.nc"))  # nothing was made


def tiny_making(calls, progress=None):
    """make_relaxed_arrangement as a tiny run (see the made-then-cached test), counting calls
    (and recording the `progress` each asked for in `progress`, if given)."""
    make = relaxation.make_relaxed_arrangement

    def making(box, n, **kwargs):
        calls.append((box.Lx, box.Ly, n))
        if progress is not None:
            progress.append(kwargs.get("progress", True))
        return make(box, n, **{**kwargs, "end_time": 0.06, "tolerance": math.inf})

    return making


def test_the_run_command_makes_a_missing_arrangement_first(tmp_path, monkeypatch, capsys):
    from comparisons import cli

    monkeypatch.setenv("MPSBENCH_CACHE", str(tmp_path))
    calls, progress = [], []
    monkeypatch.setattr(relaxation, "make_relaxed_arrangement", tiny_making(calls, progress))
    out = tmp_path / "run.nc"
    argv = ["run", "hot_blob", "--particles", "256", "--arrangement", "relaxed"]
    argv += ["--max-steps", "1", "--quiet", "--out", str(out)]
    assert cli.main(argv) == 0
    assert calls == [(1.0, 1.0, 256)]
    # --quiet: neither the Benard run that makes the arrangement nor the run shows a bar.
    assert progress == [False] and capsys.readouterr().err == ""
    made = read_run(tmp_path / "arrangements" / "relaxed_1x1_N256.nc")
    ds = read_run(out)
    fluid = ds["kind"].values == KIND_FLUID
    np.testing.assert_array_equal(ds["x"].values[0][fluid], made["x"].values[-1])
