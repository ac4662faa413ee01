"""Takes the README's screenshot of a live teleop session in a real browser (Debian's chromium).

    python tools/teleop_screenshot.py [--out docs/figures/teleop_live.png] [--at 6]

Runs ``drake-baxter teleop --input keyboard --arms both``, opens its Meshcat page headless with
Playwright, opens the control panel (the key map and the status lines), engages both clutches and
moves both tips with keys (the left arm down towards the table, the right one inwards), and saves a
PNG ``--at`` seconds after the session reports both clutches engaged.
"""

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from playwright.sync_api import sync_playwright

from drake_baxter.jobs.live_bench import CHROMIUM, CHROMIUM_ARGS, free_port, keyboard_session_command, wait_for_line


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="docs/figures/teleop_live.png")
    parser.add_argument("--at", type=float, default=4.0, help="seconds after both clutches are engaged")
    args = parser.parse_args()
    port = free_port()
    with tempfile.TemporaryDirectory() as folder:
        lines = Path(folder) / "teleop.out"
        with open(lines, "w") as stdout:
            teleop = subprocess.Popen(
                keyboard_session_command("both", 600, port, Path(folder) / "session"),
                stdout=stdout,
            )
        try:
            wait_for_line(lines, "Meshcat is serving", teleop, 60)
            with sync_playwright() as playwright:
                browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
                page = browser.new_page(viewport={"width": 1100, "height": 950})
                page.goto(f"http://localhost:{port}")
                page.get_by_text("WASD clutch F").wait_for(timeout=60_000)
                page.mouse.click(500, 900)
                time.sleep(0.5)
                for key in ["KeyF", "Semicolon"]:  # the clutches, each its own moment
                    page.keyboard.press(key)
                    time.sleep(1.0)
                for key in ["KeyQ"] * 4 + ["KeyJ"] * 5:
                    page.keyboard.press(key)
                    time.sleep(0.1)
                page.get_by_text("Open Controls").click()
                # The page works through its first frames (the meshes) before the keys reach the session.
                wait_for_line(lines, "right: clutch ON, gripper open, IR 20 cm; left: clutch ON", teleop, 120)
                time.sleep(args.at)
                page.screenshot(path=args.out)
                browser.close()
        finally:
            teleop.terminate()
            teleop.wait()
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
