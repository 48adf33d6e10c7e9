"""Run files: round trips and atomic writes."""

import json
import os

import numpy as np
import pytest
import xarray as xr

from mps import io
from mps.scene import load_scene


def small_particle_run(scene, rng, n=40, nt=3):
    fields = {k: rng.standard_normal((nt, n)) for k in ("x", "y", "u", "v", "p", "T")}
    kind = np.r_[np.zeros(n - 10), np.ones(5), 2 * np.ones(5)]
    t_diag = np.linspace(0.0, 0.005, 6)
    return io.particle_dataset(
        scene=scene,
        solver="mps",
        options={"particles": 30, "arrangement": "lattice"},
        times=np.array(scene.output_times),
        fields=fields,
        kind=kind,
        t_diag=t_diag,
        diagnostics={"kinetic_energy": rng.random(6), "ppe_iterations": np.arange(6)},
        timings={"neighbours": 1.5, "ppe_solve": 2.0},
    )


def small_grid_run(scene, rng, nx=8, ny=6):
    t = np.array(scene.output_times)
    fields = {k: rng.standard_normal((len(t), ny, nx)) for k in ("u", "v", "p", "T")}
    return io.grid_dataset(
        scene=scene,
        solver="projection",
        options={"grid": [nx, ny]},
        times=t,
        x=(np.arange(nx) + 0.5) / nx,
        y=(np.arange(ny) + 0.5) / ny,
        fields=fields,
        t_diag=np.array([0.0, 0.001]),
        diagnostics={"nusselt_left": np.array([1.0, 2.0])},
        timings={"build": 0.1, "solve": 0.2},
    )


def test_particle_run_round_trip(tmp_path, rng):
    scene = load_scene("hot_blob")
    ds = small_particle_run(scene, rng)
    path = io.write_run(ds, tmp_path / "p.nc")
    back = io.read_run(path)
    xr.testing.assert_identical(back.drop_attrs(), ds.drop_attrs())
    assert back["kind"].attrs["flag_meanings"] == "fluid wall dummy"
    assert io.scene_of(back) == scene
    assert io.options_of(back) == {"particles": 30, "arrangement": "lattice"}
    assert back.attrs["wall_time_ppe_solve"] == 2.0
    for lib in ("numpy", "scipy", "numba", "fipy", "py_pde"):
        assert back.attrs[f"version_{lib}"]
    assert back.attrs["code_version"] and back.attrs["solver_code_hash"]
    assert back["T"].attrs["units"] == "nondimensional"
    # The BLAS kernel sets the round-off of the run (the Makefile pins it): recorded, and
    # the pinned one when OPENBLAS_CORETYPE is set.
    assert "BLAS openblas" in back.attrs["machine"]
    pinned = os.environ.get("OPENBLAS_CORETYPE")
    if pinned:
        blas = back.attrs["machine"].split("BLAS ", 1)[1]
        assert all(lib.split()[-1].lower() == pinned.lower() for lib in blas.split("; ")), blas


def test_grid_run_round_trip(tmp_path, rng):
    scene = load_scene("cavity")
    ds = small_grid_run(scene, rng)
    back = io.read_run(io.write_run(ds, tmp_path / "g.nc"))
    xr.testing.assert_identical(back.drop_attrs(), ds.drop_attrs())
    assert back["T"].dims == ("time", "y", "x")
    assert io.scene_of(back) == scene
    assert json.loads(back.attrs["options"]) == {"grid": [8, 6]}


def test_interrupted_write_keeps_earlier_file_and_leaves_no_partial(tmp_path, rng, monkeypatch):
    scene = load_scene("hot_blob")
    path = tmp_path / "run.nc"
    first = small_particle_run(scene, rng)
    io.write_run(first, path)
    before = path.read_bytes()

    def broken_to_netcdf(self, target, *args, **kwargs):
        with open(target, "wb") as f:
            f.write(b"partial")
        raise KeyboardInterrupt("simulated interruption inside the writer")

    monkeypatch.setattr(xr.Dataset, "to_netcdf", broken_to_netcdf)
    with pytest.raises(KeyboardInterrupt):
        io.write_run(small_particle_run(scene, rng), path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.nc"]

    fresh = tmp_path / "never.nc"
    with pytest.raises(KeyboardInterrupt):
        io.write_run(first, fresh)
    assert not fresh.exists()


def test_diagnostic_shape_is_checked(rng):
    scene = load_scene("hot_blob")
    with pytest.raises(ValueError, match="diagnostic dt: shape"):
        io.grid_dataset(
            scene=scene,
            solver="projection",
            options={},
            times=np.array([0.0]),
            x=np.arange(2.0),
            y=np.arange(2.0),
            fields={},
            t_diag=np.arange(3.0),
            diagnostics={"dt": np.arange(2.0)},
        )


def test_reading_a_missing_or_foreign_file(tmp_path):
    with pytest.raises(io.RunFileError, match="does not exist"):
        io.read_run(tmp_path / "none.nc")
    xr.Dataset({"a": ("x", np.arange(3.0))}).to_netcdf(tmp_path / "foreign.nc")
    with pytest.raises(io.RunFileError, match="not an mpsbench run"):
        io.read_run(tmp_path / "foreign.nc")
