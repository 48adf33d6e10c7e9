"""Two report folders, table by table: does a `make compare` reproduce the committed report?

The studies write every number they report into CSV tables beside their pages, so two
reports agree when their tables do. What may differ between two honest runs is left out:
columns of wall or CPU time (their names contain "wall" or "cpu"), the columns derived
from them (TIMING_COLUMNS: whether a run is on the error-time front), and the checkout a
run file was made in (a path up to its run store's "runs/" folder). Everything else is
compared cell by cell: numbers within a relative tolerance (default 0, the same printed
number), NaN equal to NaN, text exactly.

`mpsbench report-diff A B` prints each difference and exits 1 if there is any.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

TIMING_MARKERS = ("wall", "cpu")
TIMING_COLUMNS = frozenset({"on_front"})
# A run file's path names the checkout that made it; the store below it is the same.
CHECKOUT_PATH = re.compile(r"\S*?/runs/")


@dataclass(frozen=True)
class Difference:
    """One way in which table `table` of report B differs from report A."""

    table: str
    where: str
    a: str
    b: str

    def __str__(self) -> str:
        return f"{self.table}: {self.where}: {self.a!r} -> {self.b!r}"


def is_timing_column(name: str) -> bool:
    low = name.lower()
    return name in TIMING_COLUMNS or any(marker in low for marker in TIMING_MARKERS)


def _read(path: Path) -> tuple[list[str], list[list[str]]]:
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    return (rows[0], rows[1:]) if rows else ([], [])


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def cells_agree(a: str, b: str, rtol: float) -> bool:
    """Numbers within rtol of the larger magnitude (NaN equals NaN), text after the checkout
    path is taken out."""
    x, y = _number(a), _number(b)
    if x is not None and y is not None:
        if math.isnan(x) or math.isnan(y):
            return math.isnan(x) and math.isnan(y)
        return abs(x - y) <= rtol * max(abs(x), abs(y))
    return CHECKOUT_PATH.sub("runs/", a) == CHECKOUT_PATH.sub("runs/", b)


def table_differences(a: Path, b: Path, rtol: float = 0.0) -> list[Difference]:
    """The differences of table b from table a, timing columns left out."""
    name = a.name
    head_a, rows_a = _read(a)
    head_b, rows_b = _read(b)
    if head_a != head_b:
        return [Difference(name, "columns", ",".join(head_a), ",".join(head_b))]
    if len(rows_a) != len(rows_b):
        return [Difference(name, "rows", str(len(rows_a)), str(len(rows_b)))]
    out = []
    compared = [(k, col) for k, col in enumerate(head_a) if not is_timing_column(col)]
    for i, (row_a, row_b) in enumerate(zip(rows_a, rows_b)):
        label = row_a[0] if row_a else ""
        for k, col in compared:
            x = row_a[k] if k < len(row_a) else ""
            y = row_b[k] if k < len(row_b) else ""
            if not cells_agree(x, y, rtol):
                out.append(Difference(name, f"row {i + 1} ({label}), {col}", x, y))
    return out


def report_differences(a: Path, b: Path, rtol: float = 0.0) -> list[Difference]:
    """Every table of report folder a against the same table of b (a table in only one of
    them is a difference too)."""
    a, b = Path(a), Path(b)
    for folder in (a, b):
        if not folder.is_dir():
            raise ReportDiffError(f"report folder = {str(folder)!r}: not a folder")
    if not rtol >= 0.0:
        raise ReportDiffError(f"rtol = {rtol!r}: must be a number >= 0")
    names_a = {p.name for p in a.glob("*.csv")}
    names_b = {p.name for p in b.glob("*.csv")}
    out = [Difference(n, "table", "present", "missing") for n in sorted(names_a - names_b)]
    out += [Difference(n, "table", "missing", "present") for n in sorted(names_b - names_a)]
    for n in sorted(names_a & names_b):
        out += table_differences(a / n, b / n, rtol)
    return out


class ReportDiffError(ValueError):
    """A report folder or tolerance that cannot be compared."""
