"""Issue 25, family 7: the rows sweep --resume takes from a journal are checked (jobs/sweep_journal.py):
binary content, a NaN index, a negative error, a line cut short are dropped and counted, never a traceback."""

import json
import math
import shutil
import subprocess
import sys

from drake_baxter.jobs.journal_checks import checked_journal_rows
from drake_baxter.jobs.sweep_grid import ROW_FIELDS
from drake_baxter.jobs.sweep_journal import NON_NUMERIC_FIELDS as _NON_NUMERIC_FIELDS
from drake_baxter.jobs.sweep_journal import cell_key as _cell

GOOD = {
    "haptic_hz": 100.0,
    "robot_hz": 100.0,
    "delay_ms": 0.0,
    "fix": "own_command",
    "oscillation_index": 0.07,
    "vibrating": False,
    "diverged": False,
    "rms_tracking_error_m": 0.0006,
    "lag_s": 0.055,
    "wall_s": 0.72,
    "error": "",
    "planner_hz": 100.0,
    "max_tracking_error_m": 0.0012,
    "sign_reversals_per_s": 0.0,
    "max_joint_speed_ratio": 0.09,
    "analytic_stable": True,
    "servo2_stable": True,
    "diagram_stable": True,
    "servo_rad_s": 25.0,
}


def _line(**changes) -> bytes:
    return (json.dumps({**GOOD, **changes}) + "\n").encode()


def test_only_rows_a_run_could_have_written_are_taken_and_the_rest_counted(tmp_path, capsys):
    """Binary, non-JSON, a NaN index, a negative error, a bad grid value are dropped; valid rows kept."""
    journal = tmp_path / "runs.jsonl"
    journal.write_bytes(
        _line()
        + b"\xff\xfe\x00binary\n"
        + b'{"haptic_hz": 1\n'
        + _line(haptic_hz=200.0, oscillation_index=None)
        + _line(haptic_hz=300.0, rms_tracking_error_m=-0.5)
        + _line(haptic_hz=-1.0)
        + _line(haptic_hz=400.0, vibrating="yes")
        + _line(haptic_hz=500.0, diverged=True, max_tracking_error_m=None)  # a diverged run: kept
        + _line(haptic_hz=600.0, error="RuntimeError: x", servo_rad_s=None)
    )  # failed: kept as is
    rows = checked_journal_rows(journal, ROW_FIELDS, _NON_NUMERIC_FIELDS, _cell)
    assert sorted(cell[0] for cell in rows) == [100.0, 500.0, 600.0]
    assert math.isnan(rows[(500.0, 100.0, 0.0, 25.0, "own_command")]["max_tracking_error_m"])
    err = capsys.readouterr().err
    assert "dropped 6 of 9 lines" in err and "1 not text" in err and "their cells run again" in err


def test_resume_on_a_journal_with_binary_content_is_no_traceback(tmp_path):
    """sweep --resume after binary garbage was appended: says what it dropped, runs the cell again."""
    out = tmp_path / "sweep"
    cell = "--haptic-hz 100 --robot-hz 100 --delay-ms 0 --fix own_command --duration 0.5 --workers 1".split()
    argv = [sys.executable, "-m", "drake_baxter.cli", "sweep", *cell, "--out", str(out)]
    first = subprocess.run(argv, capture_output=True, text=True, timeout=300, check=False)
    assert first.returncode == 0, first.stderr
    journal = out / "runs.jsonl"
    good = journal.read_bytes()
    journal.write_bytes(
        b"\x00\xff" * 50 + b"\n" + good.replace(b'"rms_tracking_error_m": 0', b'"rms_tracking_error_m": -1')
    )
    second = subprocess.run(argv + ["--resume"], capture_output=True, text=True, timeout=300, check=False)
    assert second.returncode == 0 and "Traceback" not in second.stderr, second.stderr
    assert "dropped 2 of 2 lines" in second.stderr
    shutil.rmtree(out)
