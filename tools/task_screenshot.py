"""Takes the README's screenshot of the simulated operator passing the bottle (Debian's chromium).

    python tools/task_screenshot.py [--out docs/figures/task_grip_a_bottle.png] [--at 33.2]

Runs ``grip-a-bottle`` (seed 0, the recommended wiring) in Meshcat up to ``--at`` simulated seconds
(by default the hand-over: both grippers on the bottle), then opens the page headless with
Playwright and saves a PNG of the scene as the run left it.
"""

import argparse
import sys
import time

import numpy as np
from playwright.sync_api import sync_playwright
from pydrake.geometry import StartMeshcat

from drake_baxter.jobs.live_bench import CHROMIUM, CHROMIUM_ARGS
from drake_baxter.jobs.task import run_task, task_scenario


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="docs/figures/task_grip_a_bottle.png")
    parser.add_argument("--at", type=float, default=33.2, help="simulated time of the picture [s]")
    args = parser.parse_args()
    meshcat = StartMeshcat()
    run_task("grip-a-bottle", task_scenario("grip-a-bottle", timeout_s=args.at), meshcat=meshcat)
    meshcat.SetCameraPose(np.array([1.9, -0.9, 0.75]), np.array([0.6, 0.0, 0.0]))  # from the front right
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1100, "height": 800})
        page.goto(meshcat.web_url())
        time.sleep(25.0)  # the meshes load slowly in a software-rendered page
        page.screenshot(path=args.out)
        browser.close()
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
