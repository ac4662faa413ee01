"""Issue 15, family 5: SIGINT (Ctrl-C) and SIGTERM stop a command within seconds, keep every finished
run on disk, end the workers and exit with one line; a killed sweep resumes where it stopped."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.slow

#: Five 0.5 s cells on one worker: the first finishes while the others are still to run.
SWEEP = "sweep --haptic-hz 100,200,250,500,1000 --robot-hz 100 --delay-ms 0 --fix own_command --duration 0.5".split()
SWEEP += ["--workers", "1"]


def _start(argv):
    # A session of its own, so that a signal to its process group is what Ctrl-C in a terminal sends.
    return subprocess.Popen(
        [sys.executable, "-m", "drake_baxter.cli", *map(str, argv)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def _lines(path):
    return path.read_text().count("\n") if path.exists() else 0


def _wait_for(condition, process, timeout=120.0):
    deadline = time.monotonic() + timeout
    while not condition():
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.05)


def _children(pid):
    found = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()
    return [int(child) for child in found]


def _stop(process, signum, group):
    started = time.monotonic()
    if group:
        os.killpg(process.pid, signum)
    else:
        process.send_signal(signum)
    _, err = process.communicate(timeout=30)
    return time.monotonic() - started, err


def _gone(pids, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(os.path.exists(f"/proc/{pid}") for pid in pids):
        time.sleep(0.1)
    return not any(os.path.exists(f"/proc/{pid}") for pid in pids)


def test_sigterm_stops_a_sweep_keeps_its_runs_ends_its_workers_and_resume_finishes_it(tmp_path):
    out = tmp_path / "sweep"
    journal = out / "runs.jsonl"
    process = _start(SWEEP + ["--out", out])
    _wait_for(lambda: _lines(journal) >= 1, process)
    workers = _children(process.pid)
    assert workers  # the pool (and multiprocessing's resource tracker)
    took, err = _stop(process, signal.SIGTERM, group=False)  # `kill PID`: the workers get nothing
    assert process.returncode == 128 + signal.SIGTERM and took < 10.0
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("drake-baxter sweep: stopped by SIGTERM; kept ")
    assert _gone(workers), "a worker outlived the sweep"
    kept = [json.loads(line) for line in journal.read_text().splitlines()]
    assert 1 <= len(kept) < 5 and all(row["error"] == "" for row in kept)
    assert json.loads((out / "run.json").read_text())["status"] == "interrupted"
    assert not (out / "sweep.json").exists()  # no summary that looks complete

    resumed = subprocess.run(
        [sys.executable, "-m", "drake_baxter.cli", *map(str, SWEEP + ["--out", out, "--resume"])],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert resumed.returncode == 0, resumed.stderr
    assert f"{len(kept)} kept from before" in resumed.stdout
    rows = [json.loads(line) for line in journal.read_text().splitlines()]
    assert len(rows) == 5 and rows[: len(kept)] == kept  # the finished cells were not run again
    result = json.loads((out / "sweep.json").read_text())
    assert len(result["runs"]) == 5 and result["resumed_runs"] == len(kept)
    assert json.loads((out / "run.json").read_text())["status"] == "complete"


def test_ctrl_c_to_the_process_group_stops_a_sweep_at_once(tmp_path):
    out = tmp_path / "sweep"
    process = _start(SWEEP + ["--out", out])
    _wait_for(lambda: _lines(out / "runs.jsonl") >= 1, process)
    workers = _children(process.pid)
    took, err = _stop(process, signal.SIGINT, group=True)  # what Ctrl-C in a terminal sends
    assert process.returncode == 128 + signal.SIGINT and took < 10.0
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert "stopped by SIGINT" in err.strip().splitlines()[-1]
    assert _gone(workers)


def test_ctrl_c_stops_simulate_with_one_line_and_keeps_what_was_simulated(tmp_path):
    """Ctrl-C mid-run: within seconds, one line saying what was kept, and the simulated part on disk
    (a whole log.npz and a summary marked incomplete, no plots)."""
    import numpy as np

    out = tmp_path / "run"
    process = _start(["simulate", "--duration", "600", "--out", out])
    _wait_for(lambda: (out / "run.json").exists(), process)  # checked, locked: the simulation runs now
    time.sleep(3.0)
    took, err = _stop(process, signal.SIGINT, group=True)
    assert process.returncode == 128 + signal.SIGINT and took < 10.0
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("drake-baxter simulate: stopped by SIGINT; kept the ") and "log.npz" in last
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and 0.0 < summary["interrupted_at_s"] < 600.0
    with np.load(out / "log.npz") as log:
        assert log["t"][-1] <= summary["interrupted_at_s"] + 1e-9 and len(log["t"]) > 1
    assert json.loads((out / "run.json").read_text())["status"] == "interrupted"
    assert not list(out.glob("*.png"))


def test_ctrl_c_stops_a_task_and_keeps_the_run_so_far(tmp_path):
    """A task stopped mid-run writes task.json (interrupted, not a success), the log, the summary and the
    plots of what it simulated, and says so in one line."""
    out = tmp_path / "task"
    process = _start(["task", "grip-a-bottle", "--out", out])
    _wait_for(lambda: (out / "log.parts").exists() and any((out / "log.parts").iterdir()), process)
    took, err = _stop(process, signal.SIGINT, group=True)
    assert process.returncode == 130, err
    assert "stopped by SIGINT; kept the" in err and "Traceback" not in err
    report = json.loads((out / "task.json").read_text())
    assert report["interrupted"] == "SIGINT" and report["success"] is False and report["simulated_s"] > 0
    assert (out / "log.npz").exists() and (out / "task.png").exists()


def test_three_quick_ctrl_c_on_a_task_still_write_every_file_whole(tmp_path):
    """Ctrl-C three times in quick succession (issue 25): the first stops the run, the others wait for
    its files, so task.json, summary.json and log.npz are all written, and the exit is still 130."""
    out = tmp_path / "task"
    process = _start(["task", "grip-a-bottle", "--out", out])
    _wait_for(lambda: (out / "log.parts").exists() and any((out / "log.parts").iterdir()), process)
    for _ in range(3):
        os.killpg(process.pid, signal.SIGINT)
        time.sleep(0.05)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130, err
    assert "Traceback" not in err
    for name in ("task.json", "summary.json", "log.npz", "task.png"):
        assert (out / name).exists(), (name, err)
    assert json.loads((out / "task.json").read_text())["interrupted"] == "SIGINT"
    assert json.loads((out / "run.json").read_text())["status"] == "interrupted"
