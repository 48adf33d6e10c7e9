"""The command line: listing, showing, and bad input (exit code 2, one line, no traceback)."""

import subprocess
import sys

import pytest

from comparisons import cli


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "comparisons.cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_scenes_lists_the_built_in_ones(capsys):
    assert cli.main(["scenes"]) == 0
    names = [line.split()[0] for line in capsys.readouterr().out.splitlines()]
    assert names == ["benard", "cavity", "heavy_layer", "hot_blob", "rayleigh_taylor"]


def test_show_prints_resolved_toml_with_overrides(capsys):
    assert cli.main(["show", "cavity", "--set", "physics.Ra=1e5"]) == 0
    out = capsys.readouterr().out
    assert "Ra = 100000.0" in out and "Pr = 0.71" in out


@pytest.mark.parametrize(
    "args, message",
    [
        (["run", "/no/such/scene.toml", "--solver", "projection"], "no such file"),
        (["run", "hot_blob", "--set", "physics.Pr=-1"], "physics.Pr = -1.0: must be > 0"),
        (["run", "hot_blob", "--solver", "lbm"], "invalid choice: 'lbm'"),
        (["run", "hot_blob", "--solver", "projection", "--grid", "abc"], "--grid = 'abc'"),
        (
            ["run", "hot_blob", "--solver", "projection", "--particles", "100"],
            "--particles: MPS options do not apply",
        ),
        (["show", "hot_blob", "--set", "nonsense"], "--set = 'nonsense'"),
        (["run", "hot_blob", "--ppe-source", "hl"], "ppe_source = 'hl': allowed: density, hs"),
        (["run", "hot_blob", "--gradient", "cmps"], "gradient = 'cmps': allowed"),
        (["run", "hot_blob", "--laplacian", "hl"], "laplacian = 'hl': allowed"),
        (["run", "hot_blob", "--shifting", "xu"], "shifting = 'xu': allowed: none, fickian"),
        (["run", "hot_blob", "--shifting-coefficient", "-1"], "shifting_coefficient = -1.0"),
        (["run", "hot_blob", "--ppe-mixed-weight", "2"], "ppe_mixed_weight = 2.0"),
        (["run", "hot_blob", "--ppe-compressibility", "-1"], "ppe_compressibility = -1.0"),
        (
            ["run", "hot_blob", "--solver", "projection", "--gradient", "lsmps"],
            "--gradient: MPS options do not apply",
        ),
    ],
)
def test_bad_input_exits_2_with_one_line(args, message):
    result = run_cli(*args)
    assert result.returncode == 2, result.stderr
    assert message in result.stderr
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "command", ["run", "show", "scenes", "arrangement", "reference", "study", "compare", "bench"]
)
def test_help_works_for_every_command(command):
    result = run_cli(command, "--help")
    assert result.returncode == 0 and "usage:" in result.stdout


def test_variant_flags_reach_the_options():
    args = cli.build_parser().parse_args(
        [
            "run",
            "hot_blob",
            "--ppe-source",
            "mixed",
            "--ppe-mixed-weight",
            "0.1",
            "--ppe-compressibility",
            "0.02",
            "--gradient",
            "corrected",
            "--laplacian",
            "lsmps",
            "--shifting",
            "fickian",
            "--shifting-coefficient",
            "3",
        ]
    )
    options = cli._mps_options(args)
    assert (options.ppe_source, options.ppe_mixed_weight, options.ppe_compressibility) == (
        "mixed",
        0.1,
        0.02,
    )
    assert (options.gradient, options.laplacian, options.shifting) == (
        "corrected",
        "lsmps",
        "fickian",
    )
    assert options.shifting_coefficient == 3.0


def test_every_mps_option_has_a_flag_that_reaches_it():
    """A flag the parser accepts but MPS_FLAGS leaves out is silently dropped (found
    2026-12-18: --viscosity-preconditioner amg ran with jacobi)."""
    import dataclasses

    from mps.options import MPSOptions

    fields = {f.name for f in dataclasses.fields(MPSOptions)}
    assert set(cli.MPS_FLAGS.values()) - {"method"} == fields
    parser = cli.build_parser()
    flags = {a.dest for a in parser._subparsers._group_actions[0].choices["run"]._actions}
    assert set(cli.MPS_FLAGS) <= flags
    args = parser.parse_args(["run", "rayleigh_taylor", "--viscosity-preconditioner", "amg"])
    assert cli._mps_options(args).viscosity_preconditioner == "amg"


def test_method_flag_with_a_file_and_flags_over_it(tmp_path):
    from mps.options import MPSOptions

    path = tmp_path / "o.toml"
    path.write_text('courant = 0.1\nshifting = "none"\n')
    args = cli.build_parser().parse_args(
        ["run", "hot_blob", "--method", "best", "--options", str(path), "--courant", "0.3"]
    )
    options = cli._mps_options(args)
    # The preset under the file's keys, the flags over both.
    expected = MPSOptions.from_dict({"method": "best", "shifting": "none", "courant": 0.3})
    assert options == expected
    assert options.method == "best with courant=0.3, shifting=none"


def test_variant_run_is_recorded(tmp_path):
    """A two-step run through the CLI records the variant in the run file's options."""
    import json

    from mps.io import options_of, read_run

    out = tmp_path / "run.nc"
    argv = ["run", "hot_blob", "--particles", "400", "--max-steps", "2", "--quiet"]
    argv += ["--gradient", "corrected", "--laplacian", "lsmps", "--out", str(out)]
    assert cli.main(argv) == 0
    ds = read_run(out)
    recorded = options_of(ds)
    assert recorded["gradient"] == "corrected" and recorded["laplacian"] == "lsmps"
    assert "viscosity:implicit@lsmps" in ds.attrs["mps_active_terms"].split(",")
    assert json.loads(ds.attrs["phase_calls"])["ppe_solve"] == 2


def test_the_command_line_offers_the_registered_solvers():
    from comparisons import solvers

    parser = cli.build_parser()
    for name in solvers.solver_names():
        assert parser.parse_args(["run", "hot_blob", "--solver", name]).solver == name
    assert solvers.solver_names() == ("mps", "projection", "fipy", "pypde")
    assert solvers.grid_solver_names() == ("projection", "fipy", "pypde")


def test_every_registered_solver_has_its_run_function_and_input_errors():
    import importlib

    from comparisons import solvers

    for name, solver in solvers.SOLVERS.items():
        run = solvers.run_function(name)
        (module,) = solvers.code_entry_modules(name)
        assert run is getattr(importlib.import_module(module), run.__name__), name
        for reference in solver.input_errors:
            module_name, _, error_name = reference.partition(":")
            error = getattr(importlib.import_module(module_name), error_name)
            assert issubclass(error, ValueError), reference
            assert error in solvers.loaded_input_errors([name])
    with pytest.raises(solvers.UnknownSolverError, match="'lbm': not a solver; allowed: mps"):
        solvers.code_entry_modules("lbm")


def test_an_unavailable_solver_is_bad_input(tmp_path, monkeypatch, capsys):
    import dataclasses

    from comparisons import solvers

    missing = dataclasses.replace(solvers.SOLVERS["pypde"], entry="reference.no_such_module:run")
    monkeypatch.setitem(solvers.SOLVERS, "pypde", missing)
    argv = ["run", "hot_blob", "--solver", "pypde", "--grid", "8", "--out", str(tmp_path / "r.nc")]
    assert cli.main(argv) == 2
    error = capsys.readouterr().err
    assert "--solver pypde: not available in this installation (ModuleNotFoundError" in error


def test_a_bad_interface_exits_2_and_writes_nothing(tmp_path):
    from mps.scene import builtin_scene_text

    scene = tmp_path / "bad_interface.toml"
    scene.write_text(
        builtin_scene_text("heavy_layer").replace(
            "region = { y_max = 0.1 }",
            "region = { y_max = 0.1, amplitude = 0.1, wavelength = 2.0 }",
        )
    )
    out = tmp_path / "run.nc"
    result = run_cli("run", str(scene), "--solver", "projection", "--grid", "8", "--out", str(out))
    assert result.returncode == 2, result.stderr
    assert "composition[0].region.amplitude = 0.1: |amplitude| must be < the layer" in (
        result.stderr
    )
    assert len(result.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad_interface.toml"]
