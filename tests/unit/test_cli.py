"""The command line: listing, showing, and bad input (exit code 2, one line, no traceback)."""

import subprocess
import sys

import pytest

from mps import cli


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mps.cli", *args], capture_output=True, text=True, timeout=120
    )


def test_scenes_lists_the_four(capsys):
    assert cli.main(["scenes"]) == 0
    names = [line.split()[0] for line in capsys.readouterr().out.splitlines()]
    assert names == ["benard", "cavity", "heavy_layer", "hot_blob"]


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
    ],
)
def test_bad_input_exits_2_with_one_line(args, message):
    result = run_cli(*args)
    assert result.returncode == 2, result.stderr
    assert message in result.stderr
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("command", ["run", "show", "scenes", "study", "compare", "bench"])
def test_help_works_for_every_command(command):
    result = run_cli(command, "--help")
    assert result.returncode == 0 and "usage:" in result.stdout
