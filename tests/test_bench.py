"""`drake-baxter bench --quick`: exit code and JSON shape only (timing belongs in the benchmark itself)."""

import json
import os

import pytest

from drake_baxter.cli import main
from drake_baxter.tasks.catalog import TASKS


@pytest.mark.slow
def test_bench_quick_json_shape(tmp_path, capsys):
    """The quick benchmark runs and writes every documented field."""
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    for key in ("planner_step_us", "planner_tick_us", "planner_step_numpy_us", "drake_qp_step_us"):
        assert {"median", "p95"} <= result[key].keys()
        assert result[key]["median"] > 0
    assert {"ours", "plant_only", "plant_replay", "drake_qp"} <= result["diagram_rtf"].keys()
    assert result["diagram"]["plant_replay_deviation_rad"] < 1e-9  # the replay is the same physics
    assert result["diagram"]["skeleton"] > 0
    assert {"runs_per_min_1", "runs_per_min_all", "scaling"} <= result["sweep"].keys()
    assert result["peak_rss_mb"] > 0
    assert set(result["tasks"]["rtf"]) == set(TASKS)
    assert all(rate > 0 for rate in result["tasks"]["rtf"].values())
    cameras = result["cameras"]
    assert [(x["width"], x["height"]) for x in cameras["rgb"]] == [(320, 200), (640, 480)]
    assert all(x["median"] > 0 and x["cpu_median"] > 0 for x in [*cameras["rgb"], cameras["depth"]])
    assert cameras["diagram_rtf"] > 0 and cameras["diagram_rtf_without"] > 0
    assert {"render", "depth_model", "point_cloud", "estimator"} <= result["kinect"]["ms"].keys()
    assert result["kinect"]["boxes_found"] == 2 and result["kinect"]["estimator_rate_hz"] > 0
    assert result["kinect"]["held_rtf_with"] > 0 and result["kinect"]["held_rtf_without"] > 0
    out = capsys.readouterr().out
    assert "| planner step" in out and "| object pose estimator" in out


def test_bench_cameras_is_one_measurement_alone(capsys):
    """--cameras with another single measurement is one named error (exit 2) before anything runs."""
    assert main(["bench", "--cameras", "--memory-minutes", "1"]) == 2
    assert "--memory-minutes and --cameras: give one measurement at a time" in capsys.readouterr().err


def test_bench_console_refuses_a_short_run_and_a_second_measurement(capsys):
    """--console under 10 s, or with --live, is one named error (exit 2) before any session starts."""
    assert main(["bench", "--console", "5"]) == 2
    assert "bench --console 5: give at least 10 seconds" in capsys.readouterr().err
    assert main(["bench", "--console", "30", "--live", "30"]) == 2
    assert "--live and --console: give one measurement at a time" in capsys.readouterr().err


def test_the_benchs_browser_runs_niced_and_as_root_cannot_raise_its_priority(monkeypatch):
    """niced_chromium's wrapper starts the browser at the niceness asked and, as root (CI), without
    CAP_SYS_NICE: chromium as root gives its display threads nice -8 otherwise. A shell in the
    browser's place reads its niceness and tries what chromium does."""
    import os
    import subprocess

    from drake_baxter.jobs import live_bench

    monkeypatch.setattr(live_bench, "CHROMIUM", "/bin/sh")
    wrapper = live_bench.niced_chromium(7)
    script = "cut -d' ' -f19 /proc/$$/stat; renice -n -8 -p $$ >/dev/null 2>&1 && echo raised || echo refused"
    out = subprocess.run([wrapper, "-c", script], capture_output=True, text=True, timeout=30, check=True).stdout
    niceness, raised = out.split()
    assert int(niceness) == os.nice(0) + 7
    assert raised == "refused"


def test_the_benchs_browser_group_is_niced_when_it_leads_a_session_and_the_callers_is_not(monkeypatch):
    """With the kernel's autogroup scheduler (these machines have it) a process's niceness only counts
    inside its session's group: Playwright starts the browser in a session of its own, so the wrapper
    sets that group's niceness too; run inside the caller's session it leaves the caller's group alone.
    The kernel prints /proc/PID/autogroup empty for a process in its root group (CI's runner is there:
    a CI run, 2026-12-25, found the caller's empty and a new session's set) or with the scheduler off;
    where no group is printed for the new session there is none to set, and the process's own niceness
    is what counts."""
    import subprocess
    from pathlib import Path

    from drake_baxter.jobs import live_bench

    monkeypatch.setattr(live_bench, "CHROMIUM", "/bin/sh")
    wrapper = live_bench.niced_chromium(7)
    show = "echo \"$(cat /proc/$$/autogroup)|$(cut -d' ' -f19 /proc/$$/stat)\""  # group | nice field

    def run(**session):
        out = subprocess.run([wrapper, "-c", show], capture_output=True, text=True, timeout=30, check=True,
                             **session).stdout  # fmt: skip
        group, nice = out.strip().split("|")
        return group.strip(), int(nice)

    mine = Path("/proc/self/autogroup").read_text().strip() if Path("/proc/self/autogroup").exists() else ""
    own, own_nice = run(start_new_session=True)
    inside, inside_nice = run()
    assert own_nice == inside_nice == os.nice(0) + 7  # the browser's own niceness, either way
    mine_group = mine.split()[0] if mine else ""  # "": the caller is in the kernel's root group
    if own:  # the kernel gave the new session a group of its own
        assert own.split()[-2:] == ["nice", "7"] and own.split()[0] != mine_group
        assert inside == mine == Path("/proc/self/autogroup").read_text().strip()
    else:
        assert inside == mine == ""  # no groups here: nothing to set, and nothing was


def test_the_console_table_shows_the_loop_threads_cost_and_the_machines_speed():
    """format_console_table writes the session's loop-thread CPU per simulated second and the fixed
    loop's times beside the rates, from the fields bench_console returns; the loop's time grows with
    its steps (a hundred times the steps takes longer)."""
    from drake_baxter.jobs.console_bench import format_console_table
    from drake_baxter.jobs.host_speed import python_loop_s

    result = {
        "key_ms_median": 15.2, "key_ms_p90": 62.7, "acked": 318, "presses": 337, "arm_key_ms_median": 11.2,
        "head_key_ms_median": 51.2, "frame_age_ms_median": 82.0, "frame_age_ms_p99": 180.0,
        "frames_drawn": [400, 475, 420], "frames_expected": 600, "realtime_rate": 0.5, "slowest_second_rate": 0.3,
        "kept_up": False, "thread_cpu_s_per_simulated_s": 1.937, "load_average_1min": [1.5, 2.5],
        "python_loop_s": [0.61, 1.23], "cores": 2,
        "cpu_per_wall_s": {"loop_thread": 0.97, "session_process": 1.1, "camera_process": 0.3, "browser": 0.5,
                           "benchmark": 0.05},
    }  # fmt: skip
    table = format_console_table(result)
    assert "CPU seconds per simulated second | 1.937 |" in table
    assert "| 0.97 / 1.10 / 0.30 / 0.50 / 0.05 |" in table
    # (1.1 + 0.3) / 0.5 for the session, which would run twice as fast, + 0.5 + 0.05 as measured.
    assert "at real time (of 2) | 3.35 |" in table
    assert "before / after | 0.61 s / 1.23 s |" in table and "0.500 (0.300), did NOT keep up" in table
    assert python_loop_s(10**6) > python_loop_s(10**4) > 0.0


def test_the_consoles_keys_are_pressed_in_turn_while_the_session_runs():
    """console_bench.press_keys_while, against stand-ins: KEYS in order, the CPU sampled every 4th press,
    the load every 20th, the callback after each, until the process ends."""
    from drake_baxter.jobs.console_bench import KEYS, press_keys_while

    class Page:
        pressed = []
        keyboard = type("Keyboard", (), {"press": lambda self, code: Page.pressed.append(code)})()

    class Process:
        polls = 0

        def poll(self):
            Process.polls += 1
            return None if Process.polls <= 41 else 0

    class Cpu:
        samples = 0

        def sample(self):
            Cpu.samples += 1

    loads, after = [], []
    presses = press_keys_while(Page(), Process(), 0.0, Cpu(), loads, lambda: after.append(1))
    assert presses == 41 and Page.pressed == [KEYS[i % len(KEYS)] for i in range(41)]
    assert Cpu.samples == 10 and len(loads) == 2 and len(after) == 41
