"""MPS options: validation before any work starts, TOML round trip, arrangement checks."""

from pathlib import Path

import pytest

from mps.arrangements import resolve
from mps.options import MPSOptions, OptionsError
from mps.scene import load_scene


def test_defaults_give_the_seed_lattice():
    scene = load_scene("hot_blob")
    arrangement = resolve(scene, MPSOptions())
    assert (arrangement.nx, arrangement.ny) == (50, 50)
    assert arrangement.l0 == pytest.approx(0.02, rel=1e-14)


@pytest.mark.parametrize(
    "changes, option",
    [
        ({"re_laplacian": 0.9}, "re_laplacian"),
        ({"re_gradient": 0.5}, "re_gradient"),
        ({"courant": 0.0}, "courant"),
        ({"courant": 1.5}, "courant"),
        ({"viscosity": "semi"}, "viscosity"),
        ({"linear_solver": "gmres"}, "linear_solver"),
        ({"particles": 2500, "spacing": 0.02}, "particles"),
        ({"jitter_amplitude": 0.5}, "jitter_amplitude"),
        ({"ppe_source": "hl"}, "ppe_source"),
        ({"checkpoint_every": -1}, "checkpoint_every"),
        ({"ppe_mixed_weight": 1.5}, "ppe_mixed_weight"),
        ({"ppe_mixed_weight": -0.1}, "ppe_mixed_weight"),
        ({"ppe_compressibility": -1e-3}, "ppe_compressibility"),
        ({"ppe_compressibility": float("inf")}, "ppe_compressibility"),
        ({"gradient": "cmps"}, "gradient"),
        ({"laplacian": "hl"}, "laplacian"),
        ({"heat_laplacian": "hl"}, "heat_laplacian"),
        ({"shifting": "xu"}, "shifting"),
        ({"shifting_coefficient": 0.0}, "shifting_coefficient"),
        ({"shifting_coefficient": "2"}, "shifting_coefficient"),
        ({"pressure_increment": -0.1}, "pressure_increment"),
        ({"pressure_increment": 1.01}, "pressure_increment"),
        ({"pressure_increment": "half"}, "pressure_increment"),
        ({"mean_velocity": "removed"}, "mean_velocity = 'removed': allowed: free, zero"),
        (
            {"position_update": "midpoint"},
            "position_update = 'midpoint': allowed: end-of-step, trapezoidal",
        ),
    ],
)
def test_bad_values_name_the_option(changes, option):
    with pytest.raises(OptionsError, match=option):
        MPSOptions(**changes)


def test_variant_error_says_what_is_allowed():
    with pytest.raises(OptionsError, match="gradient = 'cmps': allowed: min-reference, corrected"):
        MPSOptions(gradient="cmps")
    with pytest.raises(OptionsError, match=r"ppe_mixed_weight = 1.5: must be in \[0, 1\]"):
        MPSOptions(ppe_mixed_weight=1.5)


def test_defaults_are_the_seed_method():
    o = MPSOptions()
    assert (o.ppe_source, o.gradient, o.laplacian, o.shifting) == (
        "density",
        "min-reference",
        "standard",
        "none",
    )
    assert o.mean_velocity == "free"
    assert o.position_update == "end-of-step"


def test_variants_from_toml_and_recorded(tmp_path: Path):
    path = tmp_path / "variants.toml"
    path.write_text(
        '[mps]\nppe_source = "mixed"\nppe_mixed_weight = 0.1\nppe_compressibility = 0.01\n'
        'gradient = "lsmps"\nlaplacian = "lsmps"\nshifting = "fickian"\n'
        "shifting_coefficient = 3.0\n"
    )
    options = MPSOptions.from_toml(path)
    recorded = options.to_dict()  # what run files store (mps.io, attrs["options"])
    assert recorded["ppe_source"] == "mixed" and recorded["ppe_mixed_weight"] == 0.1
    assert recorded["ppe_compressibility"] == 0.01 and recorded["gradient"] == "lsmps"
    assert recorded["laplacian"] == "lsmps" and recorded["shifting"] == "fickian"
    assert recorded["shifting_coefficient"] == 3.0
    assert MPSOptions.from_dict(recorded) == options


def test_unknown_key_is_an_error():
    with pytest.raises(OptionsError, match="unknown option"):
        MPSOptions.from_dict({"particle": 2500})


def test_toml_round_trip(tmp_path: Path):
    path = tmp_path / "opts.toml"
    path.write_text('particles = 10000\narrangement = "hex"\ncourant = 0.1\n')
    options = MPSOptions.from_toml(path)
    assert options.particles == 10000 and options.arrangement == "hex"
    assert MPSOptions.from_dict(options.to_dict()) == options


def test_count_that_does_not_fill_the_box():
    scene = load_scene("hot_blob", ["domain.Lx=1.4"])
    # 1.4 x 1 is filled by l0 = 0.2/k only: 3500 particles (70 x 50) fit, 2500 cannot.
    assert resolve(scene, MPSOptions(particles=3500)).nx == 70
    with pytest.raises(OptionsError, match="particles"):
        resolve(scene, MPSOptions(particles=37))
    with pytest.raises(OptionsError, match="spacing"):
        resolve(scene, MPSOptions(spacing=0.03))


def test_missing_or_unfitting_arrangement_file(tmp_path: Path):
    scene = load_scene("hot_blob")
    with pytest.raises(OptionsError, match="arrangement"):
        resolve(scene, MPSOptions(arrangement=str(tmp_path / "nope.nc")))
    junk = tmp_path / "junk.nc"
    junk.write_text("not netcdf")
    with pytest.raises(OptionsError, match="arrangement"):
        resolve(scene, MPSOptions(arrangement=str(junk)))


def test_presets_resolve_to_their_documented_options():
    from mps.presets import PRESETS

    assert PRESETS["seed"] == {}
    assert MPSOptions.from_dict({"method": "seed"}) == MPSOptions()
    best = MPSOptions.from_dict({"method": "best"})
    assert (best.gradient, best.shifting, best.buoyancy, best.ppe_relaxation_scaling) == (
        "corrected",
        "fickian",
        "horizontal-anomaly",
        "fixed-stiffness",
    )
    assert (best.laplacian, best.position_update, best.viscosity) == (
        "corrected-normalised",
        "trapezoidal",
        "crank-nicolson",
    )
    assert best.courant == 0.1
    assert [best.solve_tolerance(s) for s in ("ppe", "viscosity", "diffusion")] == [
        1e-5,
        1e-7,
        1e-7,
    ]
    # Every other option stays at the seed's value.
    changed = {k for k, v in best.to_dict().items() if v != MPSOptions().to_dict()[k]}
    assert changed == set(PRESETS["best"])
    assert best.method == "best" and MPSOptions().method == "seed"
    # stokes: the best preset's operators and tolerances, the mixed source and the pressure
    # increment in place of the density source's relaxation scaling (which does not act on
    # it), and the seed's standard Laplacian, backward-Euler viscosity and end-of-step
    # positions (its reused AMG needs the first; the Stokes limit's stiff modes the second).
    stokes = MPSOptions.from_dict({"method": "stokes"})
    assert (stokes.ppe_source, stokes.pressure_increment) == ("mixed", 0.99)
    assert stokes.ppe_relaxation_scaling == MPSOptions().ppe_relaxation_scaling
    seeds = ("laplacian", "position_update", "viscosity")
    assert [getattr(stokes, k) for k in seeds] == [getattr(MPSOptions(), k) for k in seeds]
    same = set(PRESETS["best"]) - {"ppe_relaxation_scaling", *seeds}
    assert {k: getattr(stokes, k) for k in same} == {k: PRESETS["best"][k] for k in same}
    assert stokes.method == "stokes"


def test_a_flag_beside_a_preset_overrides_that_option_only():
    best = MPSOptions.from_dict({"method": "best"}).to_dict()
    changed = MPSOptions.from_dict({"method": "best", "shifting": "none", "particles": 900})
    assert changed.shifting == "none" and changed.particles == 900
    differs = {k for k, v in changed.to_dict().items() if v != best[k]}
    assert differs == {"shifting", "particles"}
    # Where a run starts is not part of its method's name.
    assert changed.method == "best with shifting=none"


def test_an_unknown_preset_is_named():
    with pytest.raises(OptionsError, match="method = 'fastest': allowed: seed, best"):
        MPSOptions.from_dict({"method": "fastest"})


def test_a_preset_in_an_options_file(tmp_path: Path):
    path = tmp_path / "o.toml"
    path.write_text('method = "best"\ncourant = 0.3\n')
    options = MPSOptions.from_toml(path)
    assert options.gradient == "corrected" and options.courant == 0.3
    assert options.method == "best with courant=0.3"


def test_a_file_of_fluid_particles_only_gets_the_walls_of_its_lattice():
    """A stored relaxed arrangement holds fluid particles only: started from its file, the
    run has the same wall and dummy particles as arrangement "relaxed" (not an open box)."""
    from mps.particles import build_system
    from mps.relaxed import relaxed_path

    scene = load_scene("hot_blob")
    by_name = MPSOptions(particles=2500, arrangement="relaxed")
    by_file = MPSOptions(arrangement=str(relaxed_path(1.0, 1.0, 2500)))
    systems = [build_system(scene, resolve(scene, o), o) for o in (by_name, by_file)]
    assert systems[0].n_wall > 0 and systems[0].n_dummy > 0
    assert (systems[1].n_wall, systems[1].n_dummy) == (systems[0].n_wall, systems[0].n_dummy)


def test_the_heat_laplacian_follows_the_viscous_one_unless_set():
    from mps.scene import load_scene
    from mps.scheme import scheme_for

    scene = load_scene("hot_blob")
    assert MPSOptions().resolved_heat_laplacian == "standard"
    assert MPSOptions(laplacian="lsmps").resolved_heat_laplacian == "lsmps"
    mixed = MPSOptions(heat_laplacian="lsmps")
    assert (mixed.laplacian, mixed.resolved_heat_laplacian) == ("standard", "lsmps")
    assert scheme_for(scene, mixed).active_terms == (
        "viscosity:implicit",
        "buoyancy:thermal",
        "pressure:density",
        "diffusion:implicit@lsmps",
    )
    assert (
        scheme_for(scene, MPSOptions(laplacian="lsmps", heat_laplacian="standard")).active_terms[-1]
        == "diffusion:implicit"
    )
