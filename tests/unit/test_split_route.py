"""The split route to arrangement (a): N = 4 N_c particles from the stored arrangement of N_c,
split in four and relaxed by a short benard run (comparisons.relaxation)."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from comparisons import cli, relaxation
from mps import relaxed
from mps.arrangements import resolve
from mps.io import KIND_FLUID, read_run
from mps.options import MPSOptions
from mps.particles import build_system
from mps.scene import load_scene

SHIPPED = relaxed.PACKAGE_DATA / "relaxed_1x1_N2500.nc"


def shipped_split(seed: int = relaxation.SPLIT_SEED):
    ds = read_run(SHIPPED)
    l0c = float(ds.attrs["mps_dx"])
    return relaxation.split_positions(
        ds["x"].values[-1], ds["y"].values[-1], l0c, 1.0, 1.0, seed=seed
    )


def test_the_split_makes_four_per_particle_inside_the_box_and_apart():
    x, y, parent = shipped_split()
    l0 = 0.01  # half the shipped arrangement's 0.02
    assert x.size == y.size == 4 * 2500
    np.testing.assert_array_equal(np.bincount(parent), np.full(2500, 4))
    edge = relaxation.SPLIT_WALL_MARGIN * l0
    assert np.all((x >= edge) & (x <= 1.0 - edge) & (y >= edge) & (y <= 1.0 - edge))
    distance, _ = cKDTree(np.stack([x, y], axis=1)).query(np.stack([x, y], axis=1), k=2)
    # The separation stops once no pair is closer than (1 - 1e-3) of SPLIT_MIN_SEPARATION
    # (measured on this split: closest pair 0.6993 l0).
    closest = relaxation.SPLIT_MIN_SEPARATION * (1.0 - 1e-3)
    assert distance[:, 1].min() >= closest * l0 * (1.0 - 1e-9)
    # Each child stays near its coarse particle: l0/sqrt(2) away, plus the jitter and the
    # separation's pushes (measured on this split, seeds 0-3: at most 1.03-1.06 l0, 99.9 %
    # within 0.80-0.82 l0).
    ds = read_run(SHIPPED)
    away = np.hypot(x - ds["x"].values[-1][parent], y - ds["y"].values[-1][parent])
    assert away.max() < 1.1 * l0


def test_the_split_is_deterministic_for_a_seed():
    a, b = shipped_split(seed=3), shipped_split(seed=3)
    for first, second in zip(a, b, strict=True):
        np.testing.assert_array_equal(first, second)
    assert not np.array_equal(shipped_split(seed=4)[0], a[0])


def test_separation_pushes_close_pairs_apart_within_the_ranges():
    x = np.array([0.5, 0.5 + 1e-4, 0.2])
    y = np.array([0.5, 0.5, 0.05])
    sx, sy = relaxation.separate_pairs(x, y, 0.1, (0.05, 0.95), (0.05, 0.95))
    assert math.hypot(sx[1] - sx[0], sy[1] - sy[0]) >= 0.1 * (1.0 - 1e-3)
    assert (sx[2], sy[2]) == (0.2, 0.05)  # alone: untouched


@pytest.fixture(scope="module")
def coarse64(tmp_path_factory) -> Path:
    """A tiny 'relaxed' arrangement of 64 particles (benard from the lattice to t = 0.06:
    not steady, so the tolerance is lifted; the real ones are made the same way)."""
    out = tmp_path_factory.mktemp("coarse") / "relaxed_1x1_N64.nc"
    box = relaxation.benard_box(1.0, 1.0)
    return relaxation.make_relaxed_arrangement(
        box, 64, progress=False, out=out, end_time=0.06, tolerance=math.inf
    )


def test_the_split_start_loads_as_a_file_arrangement_with_the_lattice_ghosts(coarse64, tmp_path):
    box = relaxation.benard_box(1.0, 1.0)
    start = relaxation.write_split_start(box, 256, read_run(coarse64), tmp_path / "s.nc", 0)
    loaded = resolve(box, MPSOptions(particles=256, arrangement=str(start)))
    lattice = resolve(box, MPSOptions(particles=256))
    system = build_system(box, lattice, MPSOptions(particles=256))
    assert loaded.n_fluid == 256 and (loaded.dx, loaded.nx) == (lattice.dx, lattice.nx)
    np.testing.assert_array_equal(loaded.ghost_x, system.x0[256:])
    np.testing.assert_array_equal(loaded.ghost_y, system.y0[256:])
    np.testing.assert_array_equal(loaded.ghost_kind, system.kind[256:])
    # Each coarse particle's velocity and temperature go to its four.
    ds, coarse = read_run(start), read_run(coarse64)
    fluid = ds["kind"].values == KIND_FLUID
    np.testing.assert_array_equal(ds["T"].values[0][fluid], np.repeat(coarse["T"].values[-1], 4))


def test_split_and_relax_end_to_end(coarse64, tmp_path, monkeypatch):
    """64 -> 256 relaxed for 0.002 (about a second): stored where runs find it, with how it
    was made."""
    monkeypatch.setenv("MPSBENCH_CACHE", str(tmp_path))
    box = relaxation.benard_box(1.0, 1.0)
    path = relaxation.make_split_arrangement(
        box, 256, coarse=coarse64, progress=False, relax_time=0.002
    )
    assert path == tmp_path / "arrangements" / "relaxed_1x1_N256.nc"
    ds = read_run(path)
    x, y = ds["x"].values[-1], ds["y"].values[-1]
    assert x.size == 256 and np.all((x > 0) & (x < 1) & (y > 0) & (y < 1))
    assert ds.attrs["relaxed_route"] == "split" and ds.attrs["relaxed_end_time"] == 0.002
    assert ds.attrs["relaxed_coarse_sha256"] == hashlib.sha256(coarse64.read_bytes()).hexdigest()
    assert ds.attrs["relaxed_command"].endswith(f"--route split --coarse {coarse64} --force")
    assert ds.attrs["code_version"] and json.loads(ds.attrs["options"])["particles"] == 256
    settling = json.loads(ds.attrs["relaxed_settling"])
    assert settling["density_deviation_rms_final_mean"] < settling["density_deviation_rms_start"]
    arrangement = resolve(box, MPSOptions(particles=256, arrangement="relaxed"))
    np.testing.assert_array_equal(arrangement.x, x)


def test_a_split_whose_relaxing_run_stops_is_relaxed_again_after_a_soft_start(
    coarse64, tmp_path, monkeypatch
):
    """The relaxing run's first attempt stops (as 40,000 -> 160,000 does at step 3): the
    split takes SPLIT_SOFT_START_STEPS steps at the soft-start options, then the rest of the
    relax time, and the file says so; an attempt that does not stop is the plain one."""
    from mps.run import SimulationBlowup

    monkeypatch.setenv("MPSBENCH_CACHE", str(tmp_path))
    monkeypatch.setattr(relaxation, "SPLIT_SOFT_START_STEPS", 5)
    calls = []
    real = relaxation.simulate

    def first_stops(stepper, **kwargs):
        calls.append(
            (
                stepper.options.courant,
                stepper.options.ppe_relaxation_scaling,
                stepper.options.max_steps,
            )
        )
        if len(calls) == 1:
            raise SimulationBlowup("particle 7 left the box", reason="left_box", step=3)
        return real(stepper, **kwargs)

    monkeypatch.setattr(relaxation, "simulate", first_stops)
    box = relaxation.benard_box(1.0, 1.0)
    path = relaxation.make_split_arrangement(
        box, 256, coarse=coarse64, progress=False, relax_time=0.002
    )
    assert calls == [(0.2, "per-step", None), (0.05, "fixed-stiffness", 5), (0.2, "per-step", None)]
    ds = read_run(path)
    note = ds.attrs["relaxed_split_soft_start"]
    assert "particle 7 left the box" in note and "5 steps" in note and "fixed-stiffness" in note
    soft_time = float(ds.attrs["relaxed_split_soft_start_time"])
    assert 0.0 < soft_time < 0.002
    assert float(ds["time"].values[-1]) == pytest.approx(0.002 - soft_time)
    x, y = ds["x"].values[-1], ds["y"].values[-1]
    assert x.size == 256 and np.all((x > 0) & (x < 1) & (y > 0) & (y < 1))


def test_a_split_that_relaxes_records_no_soft_start(coarse64, tmp_path, monkeypatch):
    monkeypatch.setenv("MPSBENCH_CACHE", str(tmp_path))
    box = relaxation.benard_box(1.0, 1.0)
    path = relaxation.make_split_arrangement(
        box, 256, coarse=coarse64, progress=False, relax_time=0.002
    )
    ds = read_run(path)
    assert ds.attrs["relaxed_split_soft_start"] == "none"
    assert ds.attrs["relaxed_split_soft_start_time"] == 0.0


@pytest.mark.parametrize("n", ["2501", "2000", "8"])
def test_a_count_the_split_cannot_make_is_refused_by_name(n, capsys):
    argv = ["arrangement", "relaxed", "--particles", n, "--route", "split", "--quiet"]
    assert cli.main(argv) == cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert f"--particles = {n}: the split route makes N = 4 x N_c" in err
    assert "square lattice fills the 1 x 1 box exactly" in err


def test_a_missing_coarse_arrangement_is_refused_naming_its_command(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("MPSBENCH_CACHE", str(tmp_path))
    argv = ["arrangement", "relaxed", "--particles", "256", "--route", "split", "--quiet"]
    assert cli.main(argv) == cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "relaxed_1x1_N64.nc" in err
    assert "make it first with `mpsbench arrangement relaxed --particles 64`" in err
    assert not list(tmp_path.rglob("*.nc"))


def test_coarse_applies_to_the_split_route_only(capsys):
    argv = ["arrangement", "relaxed", "--particles", "256", "--coarse", "c.nc", "--quiet"]
    assert cli.main(argv) == cli.EXIT_BAD_INPUT
    assert "--coarse c.nc: applies to --route split only" in capsys.readouterr().err


def test_the_command_line_offers_the_routes_the_module_has():
    assert cli.ARRANGEMENT_ROUTES == relaxation.ROUTES
    assert cli.ARRANGEMENT_ROUTES[0] == relaxation.ROUTE_FULL  # the default


def test_a_missing_large_arrangement_is_made_by_the_split_route(monkeypatch):
    calls = []
    monkeypatch.setattr(
        relaxation, "make_relaxed_arrangement", lambda box, n, **kw: calls.append(("full", n))
    )
    monkeypatch.setattr(
        relaxation, "make_split_arrangement", lambda box, n, **kw: calls.append(("split", n))
    )
    scene = load_scene("hot_blob")
    largest = relaxation.FULL_ROUTE_LARGEST
    for n in (largest, 4 * largest):
        relaxation.ensure_relaxed_arrangement(
            scene, MPSOptions(particles=n, arrangement="relaxed"), progress=False
        )
    assert calls == [("full", largest), ("split", 4 * largest)]
