"""The scene: validation messages, TOML round trip, needs() flags, the seed's eq. (4)."""

import math

import numpy as np
import pytest

from mps.scene import (
    InitialTemperature,
    Scene,
    SceneError,
    builtin_scene_names,
    builtin_scene_text,
    load_scene,
    loads_scene,
    save_scene,
)

HOT_BLOB_TEXT = builtin_scene_text("hot_blob")


def with_overrides(*overrides: str) -> Scene:
    return loads_scene(HOT_BLOB_TEXT, list(overrides))


BUILTIN = ["benard", "cavity", "heavy_layer", "hot_blob", "rayleigh_taylor"]


def test_builtin_scenes_are_those_of_the_design_and_the_composition_benchmark():
    assert builtin_scene_names() == BUILTIN


def test_rayleigh_taylor_is_van_keken_case_1a():
    rt = load_scene("rayleigh_taylor")
    assert (rt.Lx, rt.Ly, rt.Ra, rt.buoyancy_ratio) == (0.9142, 1.0, 1.0, -1.0)
    region = rt.composition[0]
    assert (region.y_max, region.amplitude, region.wavelength) == (0.2, 0.02, 2 * 0.9142)
    assert not rt.needs().temperature  # no energy equation
    assert rt.wall("bottom").velocity == "no-slip" and rt.wall("left").free_slip


@pytest.mark.parametrize("name", BUILTIN)
def test_toml_round_trip_is_exact(name, tmp_path):
    scene = load_scene(name)
    again = loads_scene(scene.to_toml())
    assert again == scene
    assert again.to_toml() == scene.to_toml()
    save_scene(scene, tmp_path / "s.toml")
    assert load_scene(tmp_path / "s.toml") == scene


def test_round_trip_keeps_every_float_bit():
    scene = with_overrides("physics.Ra=12345.678901234567", "time.end=0.1", "time.outputs=[0.1]")
    assert loads_scene(scene.to_toml()).Ra == 12345.678901234567


def test_seed_parameters_of_the_builtin_scenes():
    hot = load_scene("hot_blob")
    assert (hot.Ra, hot.Pr, hot.end_time, hot.output_times) == (5e4, 7.0, 0.005, (0, 0.0025, 0.005))
    assert all(w.velocity == "no-slip" and w.temperature == 0.0 for _, w in hot.walls)
    ben = load_scene("benard")
    assert (ben.Ra, ben.Pr) == (1e4, 7.0)
    assert ben.wall("bottom").temperature == 1.0 and ben.wall("top").temperature == 0.0
    assert not ben.wall("left").fixed_temperature and ben.wall("left").free_slip
    heavy = load_scene("heavy_layer")
    assert heavy.composition[0].y_max == 0.1 and heavy.buoyancy_ratio == 0.7
    cav = load_scene("cavity")
    assert (cav.Ra, cav.Pr) == (1e4, 0.71)
    assert cav.wall("left").temperature == 1.0 and cav.wall("right").temperature == 0.0


def test_needs_flags_of_each_builtin_scene():
    flags = {n: load_scene(n).needs() for n in builtin_scene_names()}
    assert flags["hot_blob"].temperature and not flags["hot_blob"].composition
    assert not flags["hot_blob"].free_slip_walls and not flags["hot_blob"].insulated_walls
    assert flags["benard"].free_slip_walls and flags["benard"].insulated_walls
    assert not flags["benard"].composition
    assert flags["heavy_layer"].composition and flags["heavy_layer"].temperature
    assert flags["cavity"].insulated_walls and not flags["cavity"].free_slip_walls
    rt = flags.pop("rayleigh_taylor")  # composition alone drives it: T cannot change
    assert rt.composition and not rt.temperature and not rt.thermal_buoyancy
    assert all(f.thermal_buoyancy for f in flags.values())


def test_needs_skips_the_energy_equation_when_temperature_cannot_change():
    static = with_overrides("initial.temperature={profile='uniform', value=0.0}")
    assert not static.needs().temperature and not static.needs().thermal_buoyancy
    conduction = with_overrides("physics.Ra=0")
    assert conduction.needs().temperature and not conduction.needs().thermal_buoyancy


def test_hot_blob_profile_matches_seed_eq_4():
    """Seed eq. (4): T = 1 (r < 0.17), 0.5 [cos((r - 0.17) pi / 0.06) + 1], T = 0 (r >= 0.23)."""
    scene = load_scene("hot_blob")
    r = np.array([0.0, 0.17, 0.2, 0.23, 0.3])
    T = scene.initial_T(0.5 + r, np.full_like(r, 0.3))
    expected = [1.0, 1.0, 0.5 * (math.cos(0.03 * math.pi / 0.06) + 1.0), 0.0, 0.0]
    # 1e-14: (0.5 + r) - 0.5 is r only to rounding, amplified by the ramp's slope pi/0.12.
    np.testing.assert_allclose(T, expected, rtol=0, atol=1e-14)
    assert T[2] == pytest.approx(0.5, abs=1e-14)


def test_other_profiles():
    x = np.array([0.25, 0.5])
    y = np.array([0.5, 0.75])
    lin = with_overrides("initial.temperature={profile='linear', value=1.0, gradient=[2.0, -1.0]}")
    np.testing.assert_allclose(lin.initial_T(x, y), 1.0 + 2.0 * x - y)
    ss = with_overrides("initial.temperature={profile='sin_sin', amplitude=2.0, modes=[1, 2]}")
    np.testing.assert_allclose(ss.initial_T(x, y), 2 * np.sin(np.pi * x) * np.sin(2 * np.pi * y))
    cond = load_scene("cavity")
    np.testing.assert_allclose(cond.initial_T(x, y), 1.0 - x)
    ben = load_scene(
        "benard", ["initial.temperature={profile='conductive'}", "initial.perturbation.amplitude=0"]
    )
    np.testing.assert_allclose(ben.initial_T(x, y), 1.0 - y)


def test_perturbation_is_seeded_bounded_and_zero_on_walls():
    a = load_scene("benard")
    b = load_scene("benard", ["initial.perturbation.seed=1"])
    x = np.linspace(0, 1, 41)
    X, Y = np.meshgrid(x, x)
    Ta, Tb = a.initial_T(X, Y), b.initial_T(X, Y)
    np.testing.assert_array_equal(Ta, load_scene("benard").initial_T(X, Y))
    assert not np.allclose(Ta, Tb)
    assert np.abs(Ta).max() <= 1e-3
    np.testing.assert_allclose(Ta[0], 0.0, atol=1e-18)
    mode = load_scene("benard", ["initial.perturbation.mode=[1, 1]"])
    np.testing.assert_allclose(mode.initial_T(X, Y), 1e-3 * np.cos(np.pi * X) * np.sin(np.pi * Y))


def test_callable_profile_through_the_api_and_not_to_toml():
    scene = load_scene("hot_blob").replace(
        initial_temperature=InitialTemperature(profile="callable", function=lambda x, y: x * y)
    )
    np.testing.assert_allclose(scene.initial_T(np.array([0.5]), np.array([0.5])), [0.25])
    with pytest.raises(SceneError, match="callable"):
        scene.to_toml()


def test_composition_region_marks_heavy_fluid():
    scene = load_scene("heavy_layer")
    np.testing.assert_array_equal(scene.initial_C([0.5, 0.5, 0.5], [0.05, 0.1, 0.11]), [1, 1, 0])


@pytest.mark.parametrize(
    "override, message",
    [
        ("physics.Ra=-1.0", r"physics.Ra = -1.0: must be >= 0"),
        ("physics.Pr=0.0", r"physics.Pr = 0.0: must be > 0"),
        ("physics.Pr='seven'", r"physics.Pr = 'seven': must be a number"),
        ("physics.Nu=1.0", r"physics.Nu = 1.0: unknown key; allowed here: Pr, Ra"),
        ("colour='red'", r"colour = 'red': unknown key"),
        ("domain.Lx=0.0", r"domain.Lx = 0.0: must be > 0 \(an empty domain\)"),
        ("domain.Ly=-2.0", r"domain.Ly = -2.0: must be > 0"),
        ("walls.left.velocity='slippery'", r"walls.left.velocity = 'slippery': allowed: no-slip"),
        ("walls.top.temperature='hot'", r"walls.top.temperature = 'hot'"),
        ("walls.middle={velocity='no-slip'}", r"walls.middle = .*unknown key"),
        ("time.outputs=[0.0, 0.01]", r"time.outputs = 0.01: every output time must lie in"),
        ("time.outputs=[0.002, 0.001]", r"time.outputs = .*strictly increasing"),
        ("time.end=0.0", r"time.end = 0.0: must be > 0"),
        ("time.diagnostics_interval=0.0", r"time.diagnostics_interval = 0.0: must be > 0"),
        ("initial.temperature.profile='gaussian'", r"profile = 'gaussian': allowed: uniform"),
        ("initial.temperature.width=0.1", r"initial.temperature.width = 0.1: unknown key"),
        ("initial.temperature.r_inner=0.3", r"r_inner = 0.3: must satisfy 0 <= r_inner < r_outer"),
        ("initial.temperature.center=[0.5]", r"center = \[0.5\]: must be a list of two numbers"),
        ("initial.perturbation={amplitude=1e-3, seed=-1}", r"seed = -1: must be an integer >= 0"),
    ],
)
def test_validation_names_key_value_and_allowed(override, message):
    with pytest.raises(SceneError, match=message):
        with_overrides(override)


def test_conduction_at_ra_zero_is_valid():
    assert with_overrides("physics.Ra=0").Ra == 0.0


def test_composition_region_outside_domain_is_refused():
    text = HOT_BLOB_TEXT + "\n[[composition]]\nregion = { y_min = 1.5 }\nbuoyancy_ratio = 0.7\n"
    with pytest.raises(SceneError, match=r"composition\[0\].region = .*must cover part of"):
        loads_scene(text)
    text = HOT_BLOB_TEXT + "\n[[composition]]\nregion = { y_max = 0.1 }\n"
    with pytest.raises(SceneError, match=r"composition\[0\].buoyancy_ratio = None: is required"):
        loads_scene(text)


def test_conductive_profile_needs_a_pair_of_fixed_walls():
    with pytest.raises(SceneError, match="conductive.*opposite fixed-temperature walls"):
        with_overrides("initial.temperature={profile='conductive'}")  # all four walls fixed


def test_invalid_toml_and_missing_file():
    with pytest.raises(SceneError, match="not valid TOML"):
        loads_scene("name = ")
    with pytest.raises(SceneError, match="no such file, and not a built-in scene"):
        load_scene("/nonexistent/scene.toml")


def test_set_override_never_evaluates_code():
    with pytest.raises(SceneError, match="must be a number"):
        with_overrides("physics.Ra=__import__('os').getcwd()")


def test_scene_is_frozen():
    scene = load_scene("hot_blob")
    with pytest.raises(AttributeError):
        scene.Ra = 1.0  # type: ignore[misc]


# A light layer under a cosine interface: van Keken et al. (1997) case 1a's geometry.
COSINE_LAYER = (
    HOT_BLOB_TEXT.replace("Lx = 1.0", "Lx = 0.9142")
    + "\n[[composition]]\n"
    + "region = { y_max = 0.2, amplitude = 0.02, wavelength = 1.8284 }\n"
    + "buoyancy_ratio = -1.0\n"
)


def cosine_layer(**region: float) -> Scene:
    text = COSINE_LAYER
    if region:
        items = ", ".join(f"{k} = {v}" for k, v in region.items())
        text = text.replace("y_max = 0.2, amplitude = 0.02, wavelength = 1.8284", items)
    return loads_scene(text)


def test_cosine_interface_region_round_trips_and_marks_the_layer():
    scene = cosine_layer()
    region = scene.composition[0]
    assert (region.y_max, region.amplitude, region.wavelength) == (0.2, 0.02, 1.8284)
    assert scene.buoyancy_ratio == -1.0  # light material: Ra B < 0 is allowed
    assert loads_scene(scene.to_toml()) == scene
    # y_top(x) = 0.2 + 0.02 cos(2 pi x / 1.8284): 0.22 at x = 0, 0.18 at x = 0.9142.
    x = np.array([0.0, 0.0, 0.9142, 0.9142, 0.4571, 0.4571])
    y = np.array([0.219, 0.221, 0.179, 0.181, 0.199, 0.201])
    np.testing.assert_array_equal(scene.initial_C(x, y), [1, 0, 1, 0, 1, 0])


def test_a_flat_sharp_region_keeps_its_toml_text():
    # The interface keys are left out at their defaults, so scenes that do not use them
    # (and the run keys made from their text) are unchanged.
    text = load_scene("heavy_layer").to_toml()
    block = text[text.index("[[composition]]") : text.index("[time]")]
    assert block == "[[composition]]\nregion = { y_max = 0.1 }\nbuoyancy_ratio = 0.7\n\n"


def test_smoothed_interface_is_bounded_and_exact_outside_its_band():
    scene = cosine_layer(y_max=0.2, amplitude=0.02, wavelength=1.8284, smoothing=0.01)
    x = np.linspace(0.0, 0.9142, 41)[:, None] * np.ones((1, 201))
    y = np.linspace(0.0, 1.0, 201)[None, :] * np.ones((41, 1))
    C = scene.initial_C(x, y)
    assert C.min() == 0.0 and C.max() == 1.0
    top = 0.2 + 0.02 * np.cos(2 * np.pi * x / 1.8284)
    np.testing.assert_array_equal(C[y <= top - 0.01], 1.0)
    np.testing.assert_array_equal(C[y >= top + 0.01], 0.0)
    band = np.abs(y - top) < 0.0099  # inside the band (its edges are C = 0 or 1 exactly)
    assert np.all((C[band] > 0.0) & (C[band] < 1.0))
    np.testing.assert_allclose(scene.initial_C([0.0], [0.22]), [0.5], rtol=0, atol=1e-15)


@pytest.mark.parametrize(
    "region, message",
    [
        (
            {"y_max": 0.99, "amplitude": 0.02, "wavelength": 1.8284},
            r"composition\[0\].region.y_max = 0.99: the interface y_max \+ \|amplitude\| = "
            r"1.01 must lie below the top of the box",
        ),
        (
            {"y_max": 0.2, "amplitude": 0.2, "wavelength": 1.8284},
            r"composition\[0\].region.amplitude = 0.2: \|amplitude\| must be < the layer "
            r"thickness y_max - y_min = 0.2",
        ),
        (
            {"y_max": 0.2, "amplitude": 0.02, "wavelength": 0.0},
            r"composition\[0\].region.wavelength = 0.0: must be > 0",
        ),
        (
            {"y_max": 0.2, "amplitude": 0.02, "wavelength": -1.0},
            r"composition\[0\].region.wavelength = -1.0: must be > 0",
        ),
        (
            {"y_max": 0.2, "smoothing": -0.01},
            r"composition\[0\].region.smoothing = -0.01: must be >= 0 \(0: sharp\)",
        ),
        (
            {"y_max": 0.2, "amplitude": 0.02},
            r"composition\[0\].region.wavelength = None: is required with an amplitude",
        ),
        (
            {"y_min": 0.5, "amplitude": 0.02, "wavelength": 1.0},
            r"composition\[0\].region.y_max = None: is required with an amplitude",
        ),
        ({"y_max": 0.2, "bumpiness": 1.0}, r"composition\[0\].region.bumpiness = 1.0: unknown"),
    ],
)
def test_bad_interface_is_a_named_error(region, message):
    with pytest.raises(SceneError, match=message):
        cosine_layer(**region)
