"""Runs that did not finish: their failure records, and how each one ended.

The executor writes a failure record (`<run>.failed.json`) in place of a run file. A run the
MPS safety checks stopped (`mps.run.SimulationBlowup`) is "stopped by safety checks", with
the reason, step and time of the stop (`stop_fields`); any other error is "failed".
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

# The text of mps.run.SimulationBlowup: "... stopped: <reason> at step <step>, t = <time>; ..."
BLOWUP = re.compile(r"stopped: (?P<reason>.*) at step (?P<step>\d+), t = (?P<time>[-+0-9.eEinfa]+)")
# A reason that names a particle starts with it: "particle 7 has a non-finite u (nan)".
PARTICLE = re.compile(r"particle (?P<particle>\d+)\b")


def failure_record(path: str | Path) -> dict[str, Any]:
    """The failure record the executor wrote for a run that did not finish."""
    return json.loads(Path(path).read_text())


def stop_fields(record: dict[str, Any]) -> dict[str, Any] | None:
    """Reason, step, time and particle (None when the reason names none) of a run the MPS
    safety checks stopped, from its failure record; None for a run that failed otherwise.

    Read back from the text of the SimulationBlowup in the record's "error".
    """
    error = str(record.get("error", ""))
    match = BLOWUP.search(error)
    if not (error.startswith("SimulationBlowup") and match):
        return None
    particle = PARTICLE.match(match["reason"])
    return {
        "reason": match["reason"],
        "step": int(match["step"]),
        "time": float(match["time"]),
        "particle": int(particle["particle"]) if particle else None,
    }


def failure_details(record: dict[str, Any]) -> dict[str, Any]:
    """Outcome, reason, step and time of a failure record."""
    error = str(record.get("error", ""))
    stop = stop_fields(record)
    if stop is not None:
        return {
            "outcome": "stopped by safety checks",
            "reason": stop["reason"],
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


def failure_lines(failed: dict[str, Path]) -> list[str]:
    """One markdown item per failed run: its label, error text and record."""
    lines = []
    for label, path in failed.items():
        try:
            error = failure_record(path).get("error", "")
        except (OSError, ValueError):
            error = "(record unreadable)"
        lines.append(f"- {label}: {error} (record `{path}`)")
    return lines


def failed_records_block(failed: dict[str, Any]) -> list[str]:
    """A section's list of failed runs by their records (nothing when every run finished)."""
    if not failed:
        return []
    lines = ["", "Runs that failed (their records are in runs/):", ""]
    return lines + [f"- {k}: `{v}`" for k, v in failed.items()]
