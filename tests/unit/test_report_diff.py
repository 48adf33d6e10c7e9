"""comparisons.report_diff: two report folders compared table by table."""

import csv

import pytest

from comparisons.cli import main
from comparisons.report_diff import ReportDiffError, is_timing_column, report_differences


def _table(folder, name, header, rows):
    folder.mkdir(exist_ok=True)
    with (folder / name).open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)


HEADER = ["run", "rms_T", "wall_time", "on_front", "last_good_state"]


def _pair(tmp_path, rows_b):
    a, b = tmp_path / "a", tmp_path / "b"
    rows_a = [["MPS N=625", "0.0403", "4.1", "True", "/work/main/runs/mps/x.lastgood.nc"]]
    _table(a, "runs.csv", HEADER, rows_a)
    _table(b, "runs.csv", HEADER, rows_b)
    return a, b


def test_timing_columns_and_checkout_paths_are_left_out(tmp_path):
    a, b = _pair(
        tmp_path, [["MPS N=625", "0.0403", "9.7", "False", "/tmp/clone/runs/mps/x.lastgood.nc"]]
    )
    assert report_differences(a, b) == []
    assert is_timing_column("wall_per_step_ppe_solve") and is_timing_column("cpu_per_step")
    assert not is_timing_column("rms_T")


def test_a_changed_number_is_named_with_its_table_row_and_column(tmp_path):
    a, b = _pair(
        tmp_path, [["MPS N=625", "0.0404", "4.1", "True", "/work/main/runs/mps/x.lastgood.nc"]]
    )
    (d,) = report_differences(a, b)
    assert (d.table, d.where, d.a, d.b) == (
        "runs.csv",
        "row 1 (MPS N=625), rms_T",
        "0.0403",
        "0.0404",
    )
    assert report_differences(a, b, rtol=3e-3) == []  # |0.0404 - 0.0403| / 0.0404 = 2.5e-3


def test_missing_tables_rows_and_columns_are_differences(tmp_path):
    a, b = _pair(tmp_path, [])
    assert [d.where for d in report_differences(a, b)] == ["rows"]
    _table(a, "only_in_a.csv", ["x"], [["1"]])
    assert ("only_in_a.csv", "table") in {(d.table, d.where) for d in report_differences(a, b)}
    _table(b, "runs.csv", ["run", "rms_T"], [])
    assert "columns" in {d.where for d in report_differences(a, b)}


def test_nan_equals_nan_only(tmp_path):
    a, b = _pair(tmp_path, [["MPS N=625", "nan", "4.1", "True", ""]])
    _table(a, "runs.csv", HEADER, [["MPS N=625", "nan", "4.1", "True", ""]])
    assert report_differences(a, b) == []
    _table(b, "runs.csv", HEADER, [["MPS N=625", "0.1", "4.1", "True", ""]])
    assert len(report_differences(a, b)) == 1


def test_the_command_exits_1_on_a_difference_and_2_on_bad_input(tmp_path, capsys):
    a, b = _pair(tmp_path, [["MPS N=625", "0.05", "4.1", "True", ""]])
    assert main(["report-diff", str(a), str(b)]) == 1
    assert "rms_T" in capsys.readouterr().out
    assert main(["report-diff", str(a), str(a)]) == 0
    assert main(["report-diff", str(a), str(tmp_path / "nowhere")]) == 2
    assert "report folder" in capsys.readouterr().err
    with pytest.raises(ReportDiffError, match="rtol"):
        report_differences(a, a, rtol=-1.0)
