"""The reference benchmark writes its table, skips unavailable solvers and reports errors."""

from __future__ import annotations

import csv
import dataclasses

import pytest

import comparisons.bench_reference as bench
from comparisons import solvers
from reference.converged import make_converged_reference


def test_bench_table_on_small_grids(tmp_path, monkeypatch):
    reference = make_converged_reference(tmp_path / "ref.nc", levels=(16, 32, 64), progress=False)
    missing = dataclasses.replace(solvers.SOLVERS["fipy"], entry="reference.no_such_module:run")
    monkeypatch.setitem(solvers.SOLVERS, "fipy", missing)
    md = bench.run_reference_bench(
        tmp_path / "bench",
        solvers=("projection", "fipy"),
        reference_path=reference,
        grids=(16, 32),
        progress=False,
    )
    text = md.read_text()
    assert "| projection | 16x16 |" in text and "not available" in text
    rows = list(csv.DictReader((tmp_path / "bench" / "references.csv").open()))
    projection = [r for r in rows if r["solver"] == "projection"]
    assert [int(r["nx"]) for r in projection] == [16, 32]
    assert all(float(r["cpu_s"]) > 0.0 for r in projection)
    assert all(r["cpu_s"] == "" for r in rows if r["solver"] == "fipy")  # skipped: not run
    # The 32 run is a level of the reference ladder: its error is the 32-64 difference,
    # and the 16 -> 32 order is about 2 (measured 2.0 on the 16 grid; bound 1.5).
    assert float(projection[1]["T_rms_error"]) < float(projection[0]["T_rms_error"])
    assert float(projection[1]["observed_order"]) > 1.5


def test_bench_refuses_unknown_solver(tmp_path):
    with pytest.raises(bench.BenchError, match="nosuch"):
        bench.run_reference_bench(tmp_path, solvers=("nosuch",))
