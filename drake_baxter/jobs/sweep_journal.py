"""A sweep's journal (``runs.jsonl``): each finished row appended as it completes, read back by ``--resume``."""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_dump_typed

from drake_baxter.jobs.journal_checks import checked_journal_rows
from drake_baxter.jobs.sweep_grid import ROW_FIELDS
from drake_baxter.scenario import Scenario

__all__ = [
    "JOURNAL_NAME",
    "NON_NUMERIC_FIELDS",
    "cell_key",
    "journal_append",
    "journal_rows",
    "json_value",
    "sweep_fingerprint",
]

#: The journal of finished rows, one JSON object a line, appended as each run completes.
JOURNAL_NAME = "runs.jsonl"


def json_value(value):
    """``value`` as JSON has it: a non-finite float as null, a NumPy scalar as a Python one."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, np.generic):
        return value.item()
    return value


#: Row fields that are text or flags; every other field is a number (NaN when missing).
NON_NUMERIC_FIELDS = ("fix", "error", "vibrating", "diverged", "analytic_stable", "servo2_stable", "diagram_stable")


def cell_key(row: dict) -> tuple:
    """The grid cell of a row or job: (haptic, robot, delay, servo, fix)."""
    return (
        float(row["haptic_hz"]),
        float(row["robot_hz"]),
        float(row["delay_ms"]),
        float(row["servo_rad_s"]),
        row["fix"],
    )


def journal_append(path: Path, row: dict) -> None:
    """Appends one finished row, flushed to disk (a kill loses at most the line being written)."""
    line = json.dumps({key: json_value(row[key]) for key in ROW_FIELDS}) + "\n"
    with open(path, "a") as stream:
        stream.write(line)
        stream.flush()
        os.fsync(stream.fileno())


def journal_rows(path: Path) -> dict[tuple, dict]:
    """The finished rows of a journal by cell, the last valid line of a cell winning; lines that are not
    rows a run could have written (cut short, binary, a bad value) are dropped and counted
    (journal_checks.checked_journal_rows)."""
    return checked_journal_rows(path, ROW_FIELDS, NON_NUMERIC_FIELDS, cell_key)


def sweep_fingerprint(base_scenario: Scenario, duration: float | None) -> str:
    """What a resumed sweep must share with the one it continues: the base scenario and the duration."""
    return hashlib.sha256(f"{yaml_dump_typed(base_scenario)}\nduration: {duration!r}".encode()).hexdigest()[:16]
