"""End to end in a real browser: Debian's headless chromium, driven by Playwright, opens the Meshcat
page of ``drake-baxter teleop``, presses keys, and the arm moves the way they say; the session's
recording then replays through ``simulate`` bit for bit.

Chromium is a Debian package (``bash tools/run test`` installs it as root); Playwright drives it by
its executable path (no browser download). Outside CI the test skips when chromium is missing."""

import json
import os
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from test_teleop_live import replay_session

from drake_baxter.jobs.live_bench import CHROMIUM, CHROMIUM_ARGS, free_port, keyboard_session_command, wait_for_line


def require_chromium():
    if not Path(CHROMIUM).exists():
        message = "chromium not found: `bash tools/run test` installs it as root (apt-get install chromium)"
        if os.environ.get("CI"):
            pytest.fail(message)  # nothing is skipped in CI
        pytest.skip(message)


def test_keys_in_a_real_browser_drive_the_arm_and_the_recording_replays(tmp_path):
    require_chromium()
    from playwright.sync_api import sync_playwright

    port, out, record = free_port(), tmp_path / "live", tmp_path / "session.rec"
    stdout, stderr = tmp_path / "teleop.out", tmp_path / "teleop.err"
    with open(stdout, "w") as so, open(stderr, "w") as se:
        teleop = subprocess.Popen(
            keyboard_session_command("right", 120, port, out, "--record", str(record)),
            stdout=so,
            stderr=se,
            start_new_session=True,
        )
    try:
        assert wait_for_line(stdout, "Meshcat is serving the scene", teleop, 60), stderr.read_text()
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            try:
                page = browser.new_page(viewport={"width": 1280, "height": 800})
                page.goto(f"http://localhost:{port}")
                # The key map is in the panel once the page has the whole scene: 31 s on a busy day here.
                page.get_by_text("WASD clutch F").wait_for(timeout=90_000)
                page.mouse.click(640, 500)  # focus the scene, not a control
                time.sleep(0.5)
                page.keyboard.press("KeyF")  # clutch on
                time.sleep(0.3)
                for _ in range(10):  # tip 20 mm to the operator's left: the right arm goes inwards, +y
                    page.keyboard.press("KeyA")
                    time.sleep(0.02)
                time.sleep(1.5)
                page.keyboard.press("KeyF")  # clutch off: the arm holds
                time.sleep(0.5)
                page.keyboard.press("Escape")  # the Stop key
            finally:
                browser.close()
        teleop.wait(timeout=120)
    finally:
        if teleop.poll() is None:
            teleop.kill()
            teleop.wait()
    assert teleop.returncode == 0, stderr.read_text()
    log = np.load(out / "log.npz")
    ee = log["right/ee_pose"][:, :3]
    moved = ee[-1] - ee[0]
    assert moved[1] > 0.02, moved  # 20 mm of tip at 5 /s for ~1.5 s, capped at 0.25 m/s: tens of cm
    assert abs(moved[1]) > 3 * max(abs(moved[0]), abs(moved[2])), moved
    summary = json.loads((out / "summary.json").read_text())
    # Escape ended it (not --duration; how soon depends on how fast the page loads on a busy machine).
    assert summary["live"]["stopped_by"] == "Stop" and summary["live"]["input"] == "keyboard"

    replayed = replay_session(out, tmp_path / "replay")
    np.testing.assert_array_equal(replayed["t"], log["t"])
    for name in ("state", "desired_state", "q_command", "target_pose", "ee_pose"):
        np.testing.assert_array_equal(replayed[f"right/{name}"], log[f"right/{name}"], err_msg=name)
