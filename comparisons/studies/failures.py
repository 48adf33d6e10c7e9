"""Runs that did not finish: their failure records, and how each one ended.

The executor writes a failure record (`<run>.failed.json`) in place of a run file. A run a
solver's safety checks stopped (`mps.driver.RunStopped`, e.g. `mps.run.SimulationBlowup`)
is "stopped by safety checks", with the fields of the stop the record carries under "stop"
(`stop_fields`); any other error is "failed".
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from comparisons.store import FAILURE_SUFFIX
from mps.driver import lastgood_path


def failure_record(path: str | Path) -> dict[str, Any]:
    """The failure record the executor wrote for a run that did not finish."""
    return json.loads(Path(path).read_text())


def last_good_state(record_path: str | Path) -> Path:
    """Where a failed run's last good state is, if it wrote one: beside the run file the
    record at `record_path` stands for (mps.run.lastgood_path), which is where the run
    wrote it. The record also names that path, but as it was when the run was made, so a
    store that was moved since has it only here."""
    return lastgood_path(str(record_path).removesuffix(FAILURE_SUFFIX))


def error_text(record: dict[str, Any], record_path: str | Path | None = None) -> str:
    """The record's error text; given the record's own path, the last good state it names
    is restated where it is now (`last_good_state`), so that a report made from a moved
    store (a fresh clone's copied in) names no other machine's folders."""
    error = str(record.get("error", ""))
    stated = record.get("last_good_state")
    if record_path is not None and stated:
        error = error.replace(str(stated), str(last_good_state(record_path)))
    return error


def stop_fields(record: dict[str, Any]) -> dict[str, Any] | None:
    """Reason (the stop's description), cause (its short name, e.g. "left_box"), step,
    time, particle and position (None when no particle is to blame) of a run a solver's
    safety checks stopped, read from the fields in its failure record; None for a run that
    failed otherwise."""
    stop = record.get("stop")
    if not isinstance(stop, dict):
        return None
    return {
        "reason": stop.get("detail") or stop.get("reason"),
        "cause": stop.get("reason"),
        "step": stop.get("step"),
        "time": stop.get("time"),
        "particle": stop.get("particle"),
        "position": stop.get("position"),
    }


def failure_details(
    record: dict[str, Any], record_path: str | Path | None = None
) -> dict[str, Any]:
    """Outcome, reason, step and time of a failure record (its error text by `error_text`)."""
    error = error_text(record, record_path)
    stop = stop_fields(record)
    if stop is not None:
        return {
            "outcome": "stopped by safety checks",
            "reason": stop["reason"],
            "cause": stop["cause"],
            "step": stop["step"],
            "stop_time": stop["time"],
            "error_text": error,
        }
    return {
        "outcome": "failed",
        "reason": error,
        "step": record.get("step"),
        "stop_time": record.get("time"),
        "error_text": error,
    }


def failure_lines(failed: dict[str, str | Path]) -> list[str]:
    """One markdown item per failed run: its label, error text and record."""
    lines = []
    for label, path in failed.items():
        try:
            error = error_text(failure_record(path), path)
        except (OSError, ValueError):
            error = "(record unreadable)"
        lines.append(f"- {label}: {error} (record `{path}`)")
    return lines


def failed_runs_block(
    failed: dict[str, str | Path], heading: str = "Runs that failed:"
) -> list[str]:
    """A section's list of failed runs with their error texts under `heading` (nothing when
    every run finished)."""
    if not failed:
        return []
    return ["", heading, "", *failure_lines(failed)]
