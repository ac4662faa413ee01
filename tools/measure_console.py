"""Measures the operator's console in headless chromium (docs/console.md, 'Measured').

Runs ``drake-baxter teleop --console --arms both`` (three cameras at their defaults) for
``--duration`` simulated seconds, opens the console in Debian's chromium, waits for the three tiles,
then presses keys at ``--key-period`` (the left arm's clutch, then alternating moves, head pans) and
reports: the press-to-command latency from the page's clock (performance.now() at the keydown, to
the ack the server sends when the diagram's device has read the press), the frame age shown in the
page (the frame's render wall time to its drawing), the session's real-time rate (summary.json) and
the load average. Writes a screenshot of the console with ``--screenshot``.

    PYTHONPATH=$PWD python tools/measure_console.py --duration 60 --screenshot docs/figures/console.png
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drake_baxter.jobs.live_bench import CHROMIUM, CHROMIUM_ARGS, wait_for_line

KEYS = ["KeyS", "KeyW", "ArrowLeft", "KeyD", "KeyA", "ArrowRight", "Digit4", "Digit3"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0, help="simulated seconds of the session")
    parser.add_argument("--key-period", type=float, default=0.25, help="wall seconds between key presses")
    parser.add_argument("--screenshot", help="write the console's screenshot here (PNG)")
    parser.add_argument("--screenshot-at", type=float, default=90.0,
                        help="wall seconds after the tiles show (the Meshcat view loads slowly in software)")
    parser.add_argument("--every-frame", action="store_true",
                        help="teleop --console-every-frame: render every camera frame (the gate off)")
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    work = Path(tempfile.mkdtemp(prefix="console_measure_"))
    stdout, stderr = work / "teleop.out", work / "teleop.err"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    with open(stdout, "w") as so, open(stderr, "w") as se:
        teleop = subprocess.Popen([sys.executable, "-m", "drake_baxter.cli", "teleop", "--console", "--arms", "both",
                                   "--duration", str(args.duration), "--port", "0", "--out", str(work / "live")]
                                  + (["--console-every-frame"] if args.every_frame else []),
                                  stdout=so, stderr=se, start_new_session=True, env=env)
    loads = []
    try:
        if not wait_for_line(stdout, "the operator's console is at", teleop, 300):
            print(stderr.read_text()[-2000:])
            return 1
        url = next(line.split(" at ")[-1].strip() for line in stdout.read_text().splitlines() if "console is at" in line)
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(url)
            page.wait_for_function("consoleStats.frames.length === 3 && consoleStats.frames.every((n) => n >= 1)",
                                   timeout=300_000)
            page.mouse.click(1100, 700)
            page.keyboard.press("KeyF")
            presses, opened, shot = 0, time.monotonic(), False
            while teleop.poll() is None:
                page.keyboard.press(KEYS[presses % len(KEYS)])
                presses += 1
                if presses % 20 == 0:
                    loads.append(os.getloadavg()[0])
                if args.screenshot and not shot and time.monotonic() - opened > args.screenshot_at:
                    shot = True
                    try:  # the page's compositor may be too busy on a loaded machine: the numbers matter more
                        page.screenshot(path=args.screenshot, timeout=120_000)
                    except Exception as error:  # noqa: BLE001 - Playwright's TimeoutError
                        print(f"no screenshot: {str(error).splitlines()[0]}", file=sys.stderr)
                time.sleep(args.key_period)
            stats = page.evaluate("consoleStats")
            browser.close()
    finally:
        if teleop.poll() is None:
            teleop.kill()
    live = json.loads((work / "live" / "summary.json").read_text())["live"]
    keys, ages = np.array(stats["keyLatencies"]), np.array(stats["frameAges"])
    head = np.array([code.startswith("Arrow") for code in stats["keyCodes"]])
    result = {"presses": presses, "acked": len(keys), "key_ms_median": float(np.median(keys)),
              "arm_key_ms_median": float(np.median(keys[~head])), "head_key_ms_median": float(np.median(keys[head])),
              "key_ms_p90": float(np.percentile(keys, 90)), "frames_drawn": stats["frames"],
              "frame_age_ms_median": float(np.median(ages)), "frame_age_ms_p99": float(np.percentile(ages, 99)),
              "realtime_rate": live["realtime_rate"], "slowest_second_rate": live["slowest_second_rate"],
              "kept_up": live["kept_up"], "wall_s": live["wall_s"], "load_average_1min": loads,
              "refused": stats["refused"]}
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
