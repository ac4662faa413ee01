"""``drake-baxter bench --console S``: the operator's console in a real browser, measured (docs/console.md).

Runs ``drake-baxter teleop --console --arms both`` (three cameras at their defaults) for ``S``
simulated seconds in its own process, opens the console in Debian's headless chromium (software
rendering, no GPU, Playwright; at nice 10 and, as root, without CAP_SYS_NICE: ``niced_chromium``) on the
same machine, waits for the three camera tiles, then presses a
key every ``key_period_s`` wall seconds (the left arm's clutch, then the arm's moves and the head's
arrows in turn) until the session ends. Reported:

- key press to command, from the page's own clock: ``performance.now()`` at the keydown to the
  page's receipt of the ``ack`` the server sends when the diagram's device has read the press (so
  it includes the way back: an upper bound), median and p90, arm keys and head keys apart;
- the frame age shown in the page: the page's ``Date.now()`` when a frame is drawn on its canvas
  minus the wall time the tap took it (same machine, same clock), median and p99;
- frames drawn per tile, the session's real-time rate and its slowest second, its loop thread's CPU
  seconds per simulated second (summary.json: over 1.0 it cannot keep real time on any core), the
  1-minute load averages during the run (the machine may be shared), and a fixed Python loop's time
  before and after (jobs/host_speed.py: the virtual machine's speed varies).

``tools/measure_console.py`` runs the same measurement and can also take the page's screenshot.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from drake_baxter.errors import ConfigurationError
from drake_baxter.jobs.host_speed import python_loop_s
from drake_baxter.jobs.live_bench import CHROMIUM_ARGS, console_session_command, niced_chromium, wait_for_line
from drake_baxter.jobs.process_cpu import CpuSampler

__all__ = ["KEYS", "bench_console", "cores_at_real_time", "format_console_table", "press_keys_while", "screenshot_once"]

#: The keys pressed in turn after the left arm's clutch (KeyF): its moves and pitch, the head's arrows.
KEYS = ["KeyS", "KeyW", "ArrowLeft", "KeyD", "KeyA", "ArrowRight", "Digit4", "Digit3"]


def bench_console(
    seconds: float = 60.0,
    key_period_s: float = 0.25,
    screenshot=None,
    screenshot_at_s: float = 90.0,
    *,
    every_frame: bool = False,
    browser_nice: int = 10,
) -> dict:
    """Runs and measures one console session of ``seconds`` simulated seconds (at least 10); with
    ``screenshot`` (a PNG path) the page's screenshot ``screenshot_at_s`` wall seconds after the tiles show;
    ``every_frame``: ``teleop --console-every-frame`` (every camera frame rendered, the gate off);
    ``browser_nice``: chromium's niceness."""
    from playwright.sync_api import sync_playwright

    if not seconds >= 10.0:
        raise ConfigurationError(f"bench --console {seconds:g}: give at least 10 seconds")
    loop_before_s = python_loop_s()
    with tempfile.TemporaryDirectory(prefix="drake-baxter-console-bench.") as folder:
        work = Path(folder)
        stdout, stderr = work / "teleop.out", work / "teleop.err"
        with open(stdout, "w") as so, open(stderr, "w") as se:
            teleop = subprocess.Popen(
                console_session_command(seconds, work / "live", every_frame=every_frame),
                stdout=so,
                stderr=se,
                start_new_session=True,
            )
        loads, presses = [], 0
        try:
            if not wait_for_line(stdout, "the operator's console is at", teleop, 300):
                raise ConfigurationError(f"bench --console: the session did not start: {stderr.read_text()[-2000:]}")
            url = next(
                line.split(" at ")[-1].strip() for line in stdout.read_text().splitlines() if "console is at" in line
            )
            with sync_playwright() as playwright:
                browser = playwright.chromium.launch(executable_path=niced_chromium(browser_nice), args=CHROMIUM_ARGS)
                page = browser.new_page(viewport={"width": 1280, "height": 800})
                page.goto(url)
                page.wait_for_function(
                    "consoleStats.frames.length === 3 && consoleStats.frames.every((n) => n >= 1)", timeout=300_000
                )
                page.mouse.click(1100, 700)  # the panel, not the 3D view: the page takes the keys
                page.keyboard.press("KeyF")
                # The session and its camera process, then the rest under this process: the browser.
                cpu = CpuSampler({"session": teleop.pid, "here": os.getpid()})
                cpu.sample()
                shoot = screenshot_once(page, screenshot, screenshot_at_s)
                presses = press_keys_while(page, teleop, key_period_s, cpu, loads, shoot)
                stats = page.evaluate("consoleStats")
                browser.close()
        finally:
            if teleop.poll() is None:
                teleop.kill()
                teleop.wait()
        if teleop.returncode != 0:
            raise ConfigurationError(f"bench --console: teleop failed: {stderr.read_text()[-2000:]}")
        live = json.loads((work / "live" / "summary.json").read_text())["live"]
    loop_after_s = python_loop_s()
    # The window ends with the session's loop: its outputs and plots after it are not the session.
    used = cpu.per_wall_s(until_epoch_s=live["started_epoch_s"] + live["wall_s"])
    session_process = used.get(f"pid:{teleop.pid}", 0.0)
    cpu_per_wall_s = {
        "loop_thread": live["thread_cpu_s"] / live["wall_s"],
        "session_process": session_process,
        "camera_process": used["session"] - session_process,
        "browser": used["here"] - used.get(f"pid:{os.getpid()}", 0.0),
        "benchmark": used.get(f"pid:{os.getpid()}", 0.0),
    }
    keys, ages = np.array(stats["keyLatencies"], dtype=float), np.array(stats["frameAges"], dtype=float)
    if len(keys) == 0 or len(ages) == 0:
        raise ConfigurationError("bench --console: no key was acknowledged or no frame drawn")
    head = np.array([code.startswith("Arrow") for code in stats["keyCodes"]])

    def median(values):
        return float(np.median(values)) if len(values) else float("nan")

    return {
        "seconds": seconds,
        "key_period_s": key_period_s,
        "presses": presses + 1,
        "acked": len(keys),
        "key_ms_median": median(keys),
        "key_ms_p90": float(np.percentile(keys, 90)),
        "arm_key_ms_median": median(keys[~head]),
        "head_key_ms_median": median(keys[head]),
        "frames_drawn": stats["frames"],
        "frames_expected": int(round(20.0 * seconds)),
        "frame_age_ms_median": median(ages),
        "frame_age_ms_p99": float(np.percentile(ages, 99)),
        "realtime_rate": live["realtime_rate"],
        "thread_cpu_s_per_simulated_s": live["thread_cpu_s_per_simulated_s"],
        "slowest_second_rate": live["slowest_second_rate"],
        "kept_up": live["kept_up"],
        "wall_s": live["wall_s"],
        "load_average_1min": loads,
        "python_loop_s": [loop_before_s, loop_after_s],
        "cpu_per_wall_s": cpu_per_wall_s,
        "cores": os.cpu_count(),
        "refused": stats["refused"],
    }


def press_keys_while(page, process, key_period_s: float, cpu, loads: list, after_press=None) -> int:
    """Presses :data:`KEYS` in turn on ``page`` every ``key_period_s`` wall seconds while ``process`` runs,
    sampling ``cpu`` (a CpuSampler) every 4th press and appending the 1-minute load to ``loads`` every
    20th; ``after_press()`` after each. Returns the number of presses."""
    presses = 0
    while process.poll() is None:
        page.keyboard.press(KEYS[presses % len(KEYS)])
        presses += 1
        if presses % 4 == 0:
            cpu.sample()
        if presses % 20 == 0:
            loads.append(os.getloadavg()[0])
        if after_press is not None:
            after_press()
        time.sleep(key_period_s)
    return presses


def screenshot_once(page, path, after_s: float):
    """A callable that, once ``after_s`` wall seconds have passed since this call, writes ``page``'s
    screenshot to ``path`` (a PNG; None: never) the first time it is called; a page that will not settle
    is said on stderr, not raised (the numbers matter more)."""
    since, done = time.monotonic(), []

    def shoot():
        if path and not done and time.monotonic() - since > after_s:
            done.append(True)
            try:
                page.screenshot(path=str(path), timeout=120_000)
            except Exception as error:  # noqa: BLE001 - Playwright's TimeoutError
                print(f"no screenshot: {str(error).splitlines()[0]}", file=sys.stderr)

    return shoot


def format_console_table(result: dict) -> str:
    loads = result["load_average_1min"]
    load = f"{min(loads):.1f} to {max(loads):.1f}" if loads else "not sampled"
    return "\n".join(
        [
            "| operator's console, dual-arm teleop, three cameras (real browser) | result |",
            "| --- | --- |",
            f"| key press to command (page clock, to the ack) | median {result['key_ms_median']:.1f} ms, p90 "
            f"{result['key_ms_p90']:.1f} ms ({result['acked']} of {result['presses']} presses acked) |",
            f"| arm keys / head keys, median | {result['arm_key_ms_median']:.1f} / "
            f"{result['head_key_ms_median']:.1f} ms |",
            f"| frame age in the page (render to drawn) | median {result['frame_age_ms_median']:.1f} ms, p99 "
            f"{result['frame_age_ms_p99']:.1f} ms |",
            f"| frames drawn per tile | {min(result['frames_drawn'])} to {max(result['frames_drawn'])} of "
            f"{result['frames_expected']} |",
            f"| session real-time rate (slowest second) | {result['realtime_rate']:.3f} "
            f"({result['slowest_second_rate']:.3f}), {'kept up' if result['kept_up'] else 'did NOT keep up'} |",
            f"| the session's loop thread: CPU seconds per simulated second | "
            f"{result['thread_cpu_s_per_simulated_s']:.3f} |",
            *_cpu_rows(result),
            f"| 1-minute load average during the run | {load} |",
            "| the machine's speed: 10^7 pure-Python steps before / after | "
            + " / ".join(f"{s:.2f} s" for s in result["python_loop_s"])
            + " |",
        ]
    )


def cores_at_real_time(cpu: dict, realtime_rate: float) -> float:
    """The cores the session and its page would need to keep real time: the session's processes scaled
    from the measured rate to 1 (their work is per simulated second), the browser's and the
    benchmark's as measured (ours: they draw and press per wall second, whatever the session's rate)."""
    session = cpu["session_process"] + cpu["camera_process"]
    return session / realtime_rate + cpu["browser"] + cpu["benchmark"]


def _cpu_rows(result: dict) -> list[str]:
    cpu = result["cpu_per_wall_s"]
    return [
        "| CPU seconds per wall second: loop thread / the session's process (all its threads) / its "
        f"camera process / the browser / this benchmark | {cpu['loop_thread']:.2f} / {cpu['session_process']:.2f} / "
        f"{cpu['camera_process']:.2f} / {cpu['browser']:.2f} / {cpu['benchmark']:.2f} |",
        f"| cores they would need at real time (of {result['cores']}) | "
        f"{cores_at_real_time(cpu, result['realtime_rate']):.2f} |",
    ]
