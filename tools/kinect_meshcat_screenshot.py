"""A picture of the Kinect's estimated boxes in Meshcat beside the bottles (docs/kinect.md).

    PYTHONPATH=$PWD python tools/kinect_meshcat_screenshot.py [--out PNG] [--at 2.0] [--wait 600]

Runs grip-a-bottle-obstacles (seed 0) with the Kinect's boxes feeding the feedback (the overlay of
docs/kinect.md) in Meshcat up to ``--at`` simulated seconds, prints which estimated boxes are drawn under
/kinect/boxes, opens the page (Debian's chromium, headless, through Playwright) and saves a PNG once the
page's three.js scene has the robot's, the table's and the Kinect boxes' objects and its meshes' vertex
count has stayed the same over three polls 2 s apart (the meshes arrive and load asynchronously; at a high
load a fixed wait showed the page before them). Exits 1 without a picture if that takes over ``--wait`` s.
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
#: Parts of the scene-tree names the page must have: the robot's, the table's and the estimated boxes'.
REQUIRED = ("baxter", "table", "kinect_0")
#: The names of the page's scene objects and its meshes' vertex count (Drake's meshcat.html: ``viewer``).
SCENE_PROBE = """() => {
  const names = new Set(); let vertices = 0;
  viewer.scene.traverse(o => {
    if (o.name) names.add(o.name);
    const p = o.isMesh && o.geometry && o.geometry.attributes && o.geometry.attributes.position;
    if (p) vertices += p.count;
  });
  return [Array.from(names), vertices];
}"""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out/kinect_meshcat_boxes.png")
    parser.add_argument("--wait", type=float, default=600.0, help="longest wait for the page to load [s]")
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
        deadline, counts, loaded = time.monotonic() + args.wait, [], None
        while time.monotonic() < deadline:
            time.sleep(2.0)
            names, vertices = page.evaluate(SCENE_PROBE)
            counts.append(vertices)
            have = {need: any(need in name.lower() for name in names) for need in REQUIRED}
            if all(have.values()) and len(counts) >= 3 and vertices > 0 and len(set(counts[-3:])) == 1:
                loaded = vertices
                break
        if loaded is None:
            browser.close()
            print(f"the page did not load within {args.wait} s: last vertex counts {counts[-3:]}, found {have}")
            print("its objects:", sorted(names)[:60])
            return 1
        page.evaluate("viewer.render()")
        page.screenshot(path=args.out)
        browser.close()
    print(f"the page had {loaded} mesh vertices, stable for 3 polls; wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
