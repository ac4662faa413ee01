"""A picture of the Kinect's estimated boxes in Meshcat beside the bottles (docs/kinect.md).

    PYTHONPATH=$PWD python tools/kinect_meshcat_screenshot.py [--out PNG] [--at 2.0] [--wait 25]

Runs grip-a-bottle-obstacles (seed 0) with the Kinect's boxes feeding the feedback (the overlay of
docs/kinect.md) in Meshcat up to ``--at`` simulated seconds, prints which estimated boxes are drawn under
/kinect/boxes, and saves a PNG of the page (Debian's chromium, headless, through Playwright) after
``--wait`` seconds (on a loaded machine the software-rendered page may not have loaded every mesh by then).
"""

import argparse
import sys
import time

import numpy as np
from playwright.sync_api import sync_playwright
from pydrake.geometry import StartMeshcat

from drake_baxter.jobs.live_bench import CHROMIUM, CHROMIUM_ARGS
from drake_baxter.jobs.task import run_task, task_scenario

KINECT_BOXES = "{kinect: {enabled: true}, collision: {estimator: sphere_box, obstacles_from: kinect}}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out/kinect_meshcat_boxes.png")
    parser.add_argument("--wait", type=float, default=25.0, help="seconds for the page to load [s]")
    parser.add_argument("--at", type=float, default=2.0, help="simulated time of the picture [s]")
    args = parser.parse_args()
    meshcat = StartMeshcat()
    run_task(
        "grip-a-bottle-obstacles",
        task_scenario("grip-a-bottle-obstacles", overlay=KINECT_BOXES, timeout_s=args.at),
        meshcat=meshcat,
    )
    drawn = [
        name
        for name in ("kinect_plane", "kinect_0", "kinect_1", "kinect_2", "kinect_3")
        if meshcat.HasPath(f"/kinect/boxes/{name}")
    ]
    print("drawn under /kinect/boxes:", drawn)
    meshcat.SetCameraPose(np.array([1.6, -1.1, 0.6]), np.array([0.7, -0.3, -0.1]))
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1100, "height": 800})
        page.goto(meshcat.web_url())
        time.sleep(args.wait)  # the meshes load slowly in a software-rendered page
        page.screenshot(path=args.out)
        browser.close()
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
