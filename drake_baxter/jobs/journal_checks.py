"""The rows ``sweep --resume`` takes from a journal, each checked before it counts as measured (issue 25).

A journal (``runs.jsonl``) is one JSON object a line, appended as each run ends. A resumed sweep
keeps the rows it holds and runs only the other cells, so a row is taken only if it is one a run
could have written: a JSON object of every row field, the grid values finite (rates > 0, the delay
and the servo bandwidth >= 0), the fix a name, the flags booleans, and, for a run that succeeded
(``error`` empty), every measured value in its range (errors, speeds, reversal rates, wall time and
the vibration index >= 0) and finite unless the run diverged. A failed run's row (``error`` set) is
taken as it is: --resume runs its cell again anyway. Anything else is dropped and counted by reason: a line that
is not text (binary content), not JSON, cut short, or with a bad value; the command says how many,
and their cells run again. Nothing here raises for a bad journal.
"""

from __future__ import annotations

import collections
import json
import math
import sys
from pathlib import Path

__all__ = ["MAX_JOURNAL_BYTES", "checked_journal_rows"]

#: A journal larger than this is not one a sweep wrote (600 runs take about 300 kB) [bytes].
MAX_JOURNAL_BYTES = 1 << 30
_GRID_POSITIVE = ("haptic_hz", "robot_hz")
_GRID_NONNEGATIVE = ("delay_ms", "servo_rad_s")
_BOOLEANS = ("vibrating", "diverged")
#: Measured values of a successful run that are never negative.
_NONNEGATIVE = (
    "oscillation_index",
    "rms_tracking_error_m",
    "max_tracking_error_m",
    "wall_s",
    "sign_reversals_per_s",
    "max_joint_speed_ratio",
    "planner_hz",
)
_FINITE = ("lag_s",)


def _number(value) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value)


def _row_problem(row: dict, row_fields, non_numeric) -> str | None:
    """Why ``row`` (a parsed JSON object) cannot be a row a run wrote, or None."""
    missing = [key for key in row_fields if key not in row]
    if missing:
        return "missing fields"
    if not isinstance(row["fix"], str) or not row["fix"] or not isinstance(row["error"], str):
        return "a bad fix or error"
    if row["error"]:
        return None  # a failed run: its measures are NaN (null), and --resume runs it again anyway
    for key in _GRID_POSITIVE + _GRID_NONNEGATIVE:
        value = _number(row[key])
        if value is None or not math.isfinite(value) or value < 0.0 or (key in _GRID_POSITIVE and value == 0.0):
            return "a bad grid value"
    for key in _BOOLEANS:
        if not isinstance(row[key], bool):
            return "a flag that is not true or false"
    for key in _NONNEGATIVE + _FINITE:
        if key not in row_fields:
            continue
        value = math.nan if row[key] is None else _number(row[key])
        if value is None or (key in _NONNEGATIVE and value < 0.0):
            return "a measured value that is not a number, or negative"
        if not math.isfinite(value) and not row["diverged"]:  # a diverged run's measures may be NaN or infinite
            return "a measured value that is not finite in a run that did not diverge"
    return None


def checked_journal_rows(path, row_fields, non_numeric, cell, command: str = "sweep") -> dict[tuple, dict]:
    """The rows of the journal ``path`` by cell (``cell(row)``), the last valid line of a cell
    winning, each as sweep's rows are (``row_fields``; null -> NaN except ``non_numeric``); lines
    that are not rows a run could have written are dropped, and their count is printed by reason."""
    path = Path(path)
    rows: dict[tuple, dict] = {}
    if not path.is_file():
        return rows
    dropped: collections.Counter = collections.Counter()
    if path.stat().st_size > MAX_JOURNAL_BYTES:
        print(
            f"drake-baxter {command}: --resume: {path} is larger than {MAX_JOURNAL_BYTES} bytes, not a journal; "
            "every cell runs again",
            file=sys.stderr,
            flush=True,
        )
        return rows
    lines = path.read_bytes().split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    for raw in lines:
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            dropped["not text"] += 1
            continue
        try:
            row = json.loads(text)
        except ValueError:
            dropped["not JSON (or cut short)"] += 1
            continue
        if not isinstance(row, dict):
            dropped["not a JSON object"] += 1
            continue
        problem = _row_problem(row, row_fields, non_numeric)
        if problem is not None:
            dropped[problem] += 1
            continue
        row = {key: (float("nan") if row[key] is None and key not in non_numeric else row[key]) for key in row_fields}
        rows[cell(row)] = row
    if dropped:
        reasons = ", ".join(f"{n} {reason}" for reason, n in dropped.most_common())
        print(
            f"drake-baxter {command}: --resume: dropped {sum(dropped.values())} of {len(lines)} lines of {path} "
            f"({reasons}); their cells run again",
            file=sys.stderr,
            flush=True,
        )
    return rows
