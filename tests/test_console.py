"""The operator's console (docs/console.md): its message schema, its keyboard device, its server's
refusals, and in a real headless browser its camera tiles and keys."""

import asyncio
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from drake_baxter.console.keyboard import HEAD_PAN_STEP_RAD, ConsoleKeyboard, ConsoleKeys, HeadPan, known_codes
from drake_baxter.console.messages import (
    FRAME_HEADER,
    MAX_PAGE_MESSAGE_BYTES,
    ConsoleInputError,
    pack_frame,
    parse_page_message,
    status_message,
    unpack_frame_header,
)
from drake_baxter.console.server import ConsoleServer, encode_jpeg
from drake_baxter.devices.meshcat_input import KEY_MAPS
from drake_baxter.devices.stylus import OMNI_WORKSPACE_HALF_EXTENTS_M
from drake_baxter.robot.baxter_spec import HEAD_PAN_LIMITS

CODES = known_codes()


def _arm(distance=0.2, force=(0.5, -1.0, 0.0), min_distance=0.15):
    safety = {
        "held": True,
        "other_arm": True,
        "collision_objects": ("left_lower_forearm",),
        "min_distance_m": min_distance,
        "impact": False,
        "impacts": 0,
    }
    return {
        "distance_m": distance,
        "ir_fraction": 0.5,
        "force_W": list(force),
        "clutch": True,
        "gripper": False,
        "safety": safety,
    }


def test_status_message_has_the_documented_fields_and_no_nan():
    """The status JSON carries every documented field; an infinite distance is null, not Infinity."""
    text = status_message(
        1.5, 0.99, False, {"right": _arm(), "left": _arm(distance=math.inf, min_distance=None)}, 0.3, 2
    )
    status = json.loads(text)
    assert set(status) == {"type", "sim_t", "realtime_rate", "behind", "head_pan_rad", "rejected", "arms"}
    assert status["type"] == "status" and status["rejected"] == 2 and status["head_pan_rad"] == 0.3
    assert set(status["arms"]["right"]) == {"distance_m", "ir_fraction", "force_W", "clutch", "gripper", "safety"}
    assert status["arms"]["right"]["safety"] == {
        "held": True,
        "other_arm": True,
        "collision_objects": ["left_lower_forearm"],
        "min_distance_m": 0.15,
        "impact": False,
        "impacts": 0,
    }
    assert status["arms"]["left"]["safety"]["min_distance_m"] is None
    assert status["arms"]["right"]["force_W"] == [0.5, -1.0, 0.0]
    assert status["arms"]["left"]["distance_m"] is None
    assert "Infinity" not in text and "NaN" not in text


@given(
    st.integers(0, 255),
    st.integers(1, 65535),
    st.integers(1, 65535),
    st.floats(0, 1e6),
    st.floats(0, 1e15),
    st.binary(max_size=200),
)
def test_frame_header_round_trips(index, width, height, sim_t, epoch_ms, jpeg):
    """A packed frame's header reads back to what was packed, with the JPEG's length."""
    message = pack_frame(index, width, height, sim_t, epoch_ms, jpeg)
    header = unpack_frame_header(message)
    assert header == {
        "camera": index,
        "width": width,
        "height": height,
        "sim_t": sim_t,
        "render_epoch_ms": epoch_ms,
        "jpeg_bytes": len(jpeg),
    }
    assert message[FRAME_HEADER.size :] == jpeg


def test_frame_header_refuses_truncated_and_foreign_messages():
    """A frame shorter than its header, with another magic or a wrong length is refused."""
    good = pack_frame(0, 4, 4, 0.0, 0.0, b"abc")
    for bad in (good[:10], b"XXXX" + good[4:], good + b"extra"):
        with pytest.raises(ConsoleInputError):
            unpack_frame_header(bad)


def test_jpeg_of_a_frame_decodes_to_the_same_picture():
    """The server's JPEG decodes (Pillow) to the frame within JPEG's error on a smooth image."""
    from io import BytesIO

    from PIL import Image

    y, x = np.mgrid[0:48, 0:64]
    rgb = np.stack([4 * x, 5 * y, np.full_like(x, 128)], axis=-1).astype(np.uint8)
    decoded = np.asarray(Image.open(BytesIO(encode_jpeg(rgb))))
    assert decoded.shape == rgb.shape
    assert np.abs(decoded.astype(int) - rgb).mean() < 3.0


@pytest.mark.parametrize(
    "text, reason",
    [
        ("{not json", "not JSON"),
        ("[1, 2]", "not a key message"),
        ('{"type": "mouse"}', "not a key message"),
        ('{"type": "key", "code": "KeyZ", "t": 1}', "unknown key code"),
        ('{"type": "key", "code": 7, "t": 1}', "unknown key code"),
        ('{"type": "key", "code": "KeyA", "t": "soon"}', "key time"),
        ('{"type": "key", "code": "KeyA", "t": NaN}', "key time"),
        ('{"type": "key", "code": "KeyA", "t": true}', "key time"),
        ("x" * (MAX_PAGE_MESSAGE_BYTES + 1), "at most"),
        (b"\x00\x01", "binary"),
    ],
)
def test_page_messages_that_are_not_key_presses_are_refused(text, reason):
    """Garbage, unknown codes, bad times, binary and oversized messages are each a one-line refusal."""
    with pytest.raises(ConsoleInputError, match=reason) as error:
        parse_page_message(text, CODES)
    assert "\n" not in str(error.value)


def test_a_key_message_parses():
    """A well-formed key message gives its code and the page's time."""
    event = parse_page_message('{"type": "key", "code": "KeyA", "t": 12.5}', CODES)
    assert (event.code, event.page_ms) == ("KeyA", 12.5)


def _keyboard(half="WASD"):
    acks = []
    keys = ConsoleKeys([half], on_ack=lambda t, code: acks.append((t, code)))
    keys.connected = 1
    return keys, ConsoleKeyboard(keys, half), acks


def test_console_keyboard_steps_like_the_meshcat_keyboard_and_acks_each_press():
    """Ten presses of D move the tip +20 mm in x (2 mm a press, as Meshcat's slider); each press is acked."""
    keys, device, acks = _keyboard()
    keys.push("KeyF", 1.0)  # clutch
    for i in range(10):
        keys.push(KEY_MAPS["WASD"]["x"][1], 2.0 + i)
    reading = device.read(0.0)
    assert np.allclose(reading.p_DS_D, [0.020, 0.0, 0.0]) and reading.clutch
    assert [t for t, _ in acks] == [1.0] + [2.0 + i for i in range(10)]


def test_console_keyboard_stops_at_the_workspace_edge_and_reads_nothing_without_a_page():
    """The tip never leaves the Omni's workspace; with no page connected the device reads None."""
    keys, device, _ = _keyboard()
    for _ in range(200):
        keys.push("KeyA", 0.0)
    assert device.read(0.0).p_DS_D[0] == pytest.approx(-OMNI_WORKSPACE_HALF_EXTENTS_M[0])
    keys.connected = 0
    assert device.read(0.001) is None


@given(st.lists(st.sampled_from(["ArrowLeft", "ArrowRight", "KeyW"]), max_size=60), st.floats(0.0, 1.0))
def test_head_pan_target_stays_in_its_limits(codes, ratio):
    """The keys' head-pan target stays inside the joint limits, a step left (+) or right per arrow key
    and none for another key; the command is [target, speed ratio]."""
    head = HeadPan(ratio)
    presses = []
    for code in codes:
        before = head.target
        head.press(code)
        direction = {"ArrowLeft": 1, "ArrowRight": -1}.get(code, 0)
        assert head.target == pytest.approx(np.clip(before + direction * HEAD_PAN_STEP_RAD, *HEAD_PAN_LIMITS))
        assert HEAD_PAN_LIMITS[0] <= head.target <= HEAD_PAN_LIMITS[1]
        presses += [direction] if direction else []
    assert head.command().tolist() == [head.target, head.speed_ratio]
    if presses and all(p == presses[0] for p in presses):  # one way: n steps, stopped at the limit
        expected = np.clip(HEAD_PAN_STEP_RAD * sum(presses), *HEAD_PAN_LIMITS)
        assert head.target == pytest.approx(expected, abs=1e-9)


def test_an_update_that_cannot_be_sent_is_counted_and_said_once_and_the_next_reaches_the_page(capfd):
    """An offer status_message cannot encode (an arm without its fields) is skipped, counted and named
    once on stderr; the page's updates go on (the sender once died there, and the page froze unseen)."""
    import aiohttp

    server = ConsoleServer(ConsoleKeys(["WASD"]), {"cameras": [], "key_codes": sorted(CODES)})
    server.start()

    async def talk():
        async with aiohttp.ClientSession() as http, http.ws_connect(server.ws_url) as ws:
            assert (await ws.receive_json())["type"] == "hello"
            await asyncio.sleep(0.2)
            for _ in range(2):
                server.offer(0.05, 1e3 * time.time(), [], {"right": {"clutch": True}})  # no force, no range
                await asyncio.sleep(0.2)
            server.offer(0.1, 1e3 * time.time(), [], {"right": _arm()})
            return await ws.receive_json(timeout=5)

    try:
        status = asyncio.run(talk())
    finally:
        server.stop()
    assert status["type"] == "status" and status["sim_t"] == 0.1
    assert server.updates_failed == 2
    err = capfd.readouterr().err
    assert err.count("console: an update could not be sent to the page (KeyError") == 1, err


def test_server_refuses_bad_messages_and_counts_them_takes_good_keys_and_sends_pushed_frames():
    """Garbage JSON, unknown codes, other origins and an over-size message are refused and counted;
    a good key reaches the device's queue; the page gets hello, then status and a frame with its header."""
    import aiohttp

    keys = ConsoleKeys(["WASD"])
    server = ConsoleServer(keys, {"cameras": [], "key_codes": sorted(CODES)})
    url = server.start()
    assert url.startswith("http://127.0.0.1:")

    async def session():
        async with aiohttp.ClientSession() as http:
            async with http.get(url) as page:
                assert page.status == 200 and "console.js" in await page.text()
            async with http.ws_connect(server.ws_url, headers={"Origin": "http://evil.example"}) as _:
                pass

    with pytest.raises(aiohttp.WSServerHandshakeError):
        asyncio.run(session())

    async def talk():
        async with aiohttp.ClientSession() as http:
            async with http.ws_connect(server.ws_url) as ws:
                hello = await ws.receive_json()
                assert hello["type"] == "hello"
                for bad in ("{garbage", '{"type": "key", "code": "F13", "t": 1}', "y" * 4000):
                    await ws.send_str(bad)
                    assert (await ws.receive_json())["type"] == "refused"
                await ws.send_str('{"type": "key", "code": "KeyD", "t": 5.0}')
                await asyncio.sleep(0.2)
                server.offer(0.05, 1e3 * time.time(), [(0, np.zeros((8, 16, 3), np.uint8))], {"right": _arm()})
                status = await ws.receive_json(timeout=5)
                frame = await ws.receive_bytes(timeout=5)
                assert status["type"] == "status" and status["rejected"] == 4
                header = unpack_frame_header(frame)
                assert (header["camera"], header["width"], header["height"], header["sim_t"]) == (0, 16, 8, 0.05)
                # A frame pushed as it came back (FrameGate: the RGB view of an RGBA render) goes out at
                # once, with no status, stamped with its own render.
                rgba = np.full((8, 16, 4), 200, np.uint8)
                server.offer_frames([(1, rgba[:, :, :3], (0.42, 1234.5))])
                header = unpack_frame_header(await ws.receive_bytes(timeout=5))
                assert (header["camera"], header["width"], header["height"]) == (1, 16, 8)
                assert (header["sim_t"], header["render_epoch_ms"]) == (0.42, 1234.5)
            async with http.ws_connect(server.ws_url) as ws:  # a huge message: aiohttp closes that socket
                await ws.receive_json()
                await ws.send_str("z" * 200_000)
                await ws.receive(timeout=5)

    try:
        asyncio.run(talk())
        time.sleep(0.2)
        assert keys.take("WASD") == [("KeyD", 5.0)]
        assert server.rejected == 5  # the origin, three refusals, the huge message

        async def stranger(ws_url):
            async with aiohttp.ClientSession() as http, http.ws_connect(ws_url) as _:
                pass

        wrong = server.ws_url[:-1] + ("y" if server.ws_url.endswith("x") else "x")  # never the right token
        for ws_url in (server.ws_url.split("?")[0], wrong):  # no token, a wrong one
            with pytest.raises(aiohttp.WSServerHandshakeError):
                asyncio.run(stranger(ws_url))
        assert server.rejected == 7 and server.refusals["token"] == 2

        async def page_again():  # the page's own socket is still served
            async with aiohttp.ClientSession() as http, http.ws_connect(server.ws_url) as ws:
                return (await ws.receive_json(timeout=5))["type"]

        assert asyncio.run(page_again()) == "hello"
    finally:
        server.stop()


def _tile_pixels(page, index):
    """The camera tile's canvas as an (h, w, 3) array, read from the canvas itself (getImageData): the
    pixels the page drew, with no screenshot (which waits for a layout a busy page may not settle)."""
    width, height, data = page.evaluate(
        """(i) => {
        const c = document.querySelectorAll('#cameras canvas')[i];
        return [c.width, c.height, Array.from(c.getContext('2d').getImageData(0, 0, c.width, c.height).data)];
    }""",
        index,
    )
    return np.asarray(data, dtype=int).reshape(height, width, 4)[:, :, :3]


def _console_url(stdout, stderr, process) -> str:
    """The console's URL, once the session has printed it (180 s at most)."""
    from drake_baxter.jobs.live_bench import wait_for_line

    assert wait_for_line(stdout, "the operator's console is at", process, 180), stderr.read_text()[-2000:]
    lines = stdout.read_text().splitlines()
    return next(line.split(" at ")[-1].strip() for line in lines if "console is at" in line)


def _wait(page, script, timeout_s):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if page.evaluate(script):
            return True
        time.sleep(0.5)
    return False


def test_console_in_a_real_browser_shows_three_live_cameras_and_its_keys_move_the_arm_and_pan_the_head(tmp_path):
    """In headless chromium: three camera tiles show frames; the left arm's keys change the left hand's
    tile and the arrow keys pan the head (its tile changes, the status reads the new angle); a still
    robot's tiles do not change; garbage sent by the page is refused and counted."""
    from test_teleop_browser import require_chromium

    require_chromium()
    from playwright.sync_api import sync_playwright

    from drake_baxter.jobs.live_bench import CHROMIUM, CHROMIUM_ARGS, console_session_command

    stdout, stderr = tmp_path / "teleop.out", tmp_path / "teleop.err"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    with open(stdout, "w") as so, open(stderr, "w") as se:
        teleop = subprocess.Popen(
            console_session_command(300, tmp_path / "live"),
            stdout=so,
            stderr=se,
            start_new_session=True,
            env=env,
        )
    try:
        url = _console_url(stdout, stderr, teleop)
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            try:
                page = browser.new_page(viewport={"width": 1280, "height": 800})
                page.goto(url)
                assert page.locator("#cameras canvas").count() == 3 or _wait(
                    page, "document.querySelectorAll('#cameras canvas').length === 3", 30
                )
                # A frame goes to the page as it comes back from the render (FrameGate), only when it changed:
                # a still robot's tile gets one.
                assert _wait(page, "consoleStats.frames.every((n) => n >= 1)", 240), "no frames on some tile"
                # Meshcat's page (software WebGL) is another site, so a renderer process of its own (a CDP
                # iframe target): on the console's main thread it held acks and frames for seconds.
                meshcat_src = page.evaluate("document.getElementById('model').src")
                targets = page.context.new_cdp_session(page).send("Target.getTargets")["targetInfos"]
                assert any(t["type"] == "iframe" and t["url"] == meshcat_src for t in targets), (meshcat_src, targets)
                time.sleep(2.0)
                still = [_tile_pixels(page, i) for i in range(3)]
                time.sleep(1.5)
                assert all(np.abs(_tile_pixels(page, i) - still[i]).mean() < 1.0 for i in range(3)), (
                    "a still robot's tiles changed"
                )
                assert all(tile.std() > 5.0 for tile in still), "a tile is blank"
                page.mouse.click(1100, 700)  # the panel, not the 3D view: the page takes the keys
                page.keyboard.press("KeyF")  # WASD's clutch: the left arm
                for _ in range(10):
                    page.keyboard.press("Digit4")  # pitch +3 degrees a press
                    page.keyboard.press("KeyS")  # z +2 mm a press
                for _ in range(6):
                    page.keyboard.press("ArrowLeft")  # head target +0.087 rad a press
                assert _wait(page, "consoleStats.keyLatencies.length >= 27", 120), "key presses not acknowledged"
                assert _wait(page, "consoleStats.lastStatus && consoleStats.lastStatus.head_pan_rad > 0.5", 240), (
                    "the head did not pan"
                )
                assert _wait(page, "consoleStats.lastStatus.arms.left.clutch", 60)
                time.sleep(8.0)  # the arm and the head move in simulated time, slower on a busy machine
                moved = [np.abs(_tile_pixels(page, i) - still[i]).mean() for i in range(3)]
                assert moved[1] > 3.0, f"the left hand's tile did not change ({moved})"
                assert moved[2] > 3.0, f"the head's tile did not change ({moved})"
                page.screenshot(path=str(tmp_path / "console.png"))
                page.evaluate(
                    "consoleSocket.send('{garbage'); consoleSocket.send(JSON.stringify("
                    "{type: 'key', code: 'F13', t: 1}))"
                )
                assert _wait(page, "consoleStats.refused >= 2", 120)  # behind the frames on a busy page
                stats = page.evaluate("consoleStats")
                print(
                    "key latencies [ms]",
                    sorted(stats["keyLatencies"]),
                    "frame ages median [ms]",
                    sorted(stats["frameAges"])[len(stats["frameAges"]) // 2],
                )
                page.keyboard.press("Escape")
            finally:
                browser.close()
        teleop.wait(120)
        assert "Stop" in json.loads((tmp_path / "live" / "summary.json").read_text())["live"]["stopped_by"]
    finally:
        if teleop.poll() is None:
            teleop.kill()


TELEOP_CONSOLE = ["teleop", "--console", "--port", "0", "--duration", "1"]
TASK_CONSOLE = ["task", "grip-a-bottle", "--console"]


@pytest.mark.parametrize(
    "job, argv, message",
    [
        (TELEOP_CONSOLE, ["--console-port", "99999"], "--console-port 99999: must be in [0, 65535] (0: any free port)"),
        (TELEOP_CONSOLE, ["--input", "gamepad"], "--console reads the keyboard: use --input keyboard (the default)"),
        (TASK_CONSOLE, ["--console-port", "70000"], "--console-port 70000: must be in [0, 65535] (0: any free port)"),
        (
            TASK_CONSOLE,
            ["--scenario-text", "head_pan_commands: [[0, 0.2, 1]]"],
            "--console pans the head from its keys",
        ),
    ],
)
def test_bad_console_arguments_are_one_line_errors(job, argv, message, tmp_path):
    """teleop or task --console with a port out of range, a non-keyboard input or a scripted head pan: a
    one-line error, no traceback, before Meshcat starts."""
    result = subprocess.run(
        [sys.executable, "-m", "drake_baxter.cli", *job, "--out", str(tmp_path / "out"), *argv],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])},
    )
    assert result.returncode == 2 and message in result.stderr and "Traceback" not in result.stderr
    assert "Meshcat" not in result.stdout


def test_task_console_in_a_real_browser_shows_the_simulated_operator_at_work_and_pans_the_head(tmp_path):
    """task grip-a-bottle --console in headless chromium: three tiles show frames, the right hand's changes
    as the simulated operator reaches, the arrow keys pan the head (its tile changes, the status reads the
    angle), arm keys are not this console's (the operator drives), Escape ends the run with task.json written."""
    from test_teleop_browser import require_chromium

    require_chromium()
    from playwright.sync_api import sync_playwright

    from drake_baxter.jobs.live_bench import CHROMIUM, CHROMIUM_ARGS

    stdout, stderr = tmp_path / "task.out", tmp_path / "task.err"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    with open(stdout, "w") as so, open(stderr, "w") as se:
        task = subprocess.Popen(
            [sys.executable, "-m", "drake_baxter.cli", *TASK_CONSOLE, "--timeout", "300"]
            + ["--out", str(tmp_path / "task")],
            stdout=so,
            stderr=se,
            start_new_session=True,
            env=env,
        )
    try:
        url = _console_url(stdout, stderr, task)
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            try:
                page = browser.new_page(viewport={"width": 1280, "height": 800})
                page.goto(url)
                assert _wait(page, "document.querySelectorAll('#cameras canvas').length === 3", 30)
                assert _wait(page, "consoleStats.frames.every((n) => n >= 1)", 240), "no frames on some tile"
                first = [_tile_pixels(page, i) for i in range(3)]
                assert all(tile.std() > 5.0 for tile in first), "a tile is blank"
                page.mouse.click(1100, 700)  # the panel, not the 3D view
                page.keyboard.press("KeyW")  # an arm key: not this console's (the page does not send it)
                for _ in range(6):
                    page.keyboard.press("ArrowLeft")  # head target +0.087 rad a press
                assert _wait(page, "consoleStats.keyLatencies.length >= 6", 120), "head keys not acknowledged"
                assert page.evaluate("hello.key_codes").count("KeyW") == 0
                assert _wait(page, "consoleStats.lastStatus && consoleStats.lastStatus.head_pan_rad > 0.4", 240), (
                    "the head did not pan"
                )
                # The right hand's view changes as the operator reaches, lifts and hands over; while the bottle
                # fills it (held in the gripper) it barely does, so the tile is sampled until it has changed.
                moved = [0.0, 0.0, 0.0]
                deadline = time.monotonic() + 120.0
                while time.monotonic() < deadline and not (moved[0] > 3.0 and moved[2] > 3.0):
                    time.sleep(1.0)
                    moved = [max(m, np.abs(_tile_pixels(page, i) - first[i]).mean()) for i, m in enumerate(moved)]
                assert moved[0] > 3.0, f"the right hand's tile did not change as the operator reached ({moved})"
                assert moved[2] > 3.0, f"the head's tile did not change ({moved})"
                page.keyboard.press("Escape")
            finally:
                browser.close()
        task.wait(180)
        assert task.returncode == 0, stderr.read_text()[-2000:]
        report = json.loads((tmp_path / "task" / "task.json").read_text())
        assert report["simulated_s"] < 300 and not report["success"]
    finally:
        if task.poll() is None:
            task.kill()


def _mirror_sweep_statuses():
    """The console's tap on the robot station alone while the mirror sweep (tests/test_self_collision.py's:
    right s0 to 1.5 rad, the left arm its mirror image, 4 s) drives the forearms into each other, the
    avoidance and contact safety on as in live teleop: each status's (sim_t, arms) as the tap hands them on."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    from drake_baxter.console.tap import ConsoleTap
    from drake_baxter.devices.arm_modes import mirrored_joint_angles
    from drake_baxter.robot.model import READY_POSE
    from drake_baxter.stations.robot import make_robot_station
    from drake_baxter.stations.teleop import set_initial_state
    from drake_baxter.stations.timing import plan_timing

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from safety_harness import station_scenario

    T = 4.0
    scenario = station_scenario(T, contact_safety=True)
    builder = DiagramBuilder()
    station, plant, instances = make_robot_station(scenario, plan_timing(scenario))
    builder.AddSystem(station)
    statuses = []
    tap = builder.AddSystem(
        ConsoleTap({}, ["right", "left"], 20.0, lambda t, ms, frames, arms: statuses.append((t, arms)))
    )
    right = READY_POSE["right"].copy()
    right[0] = 1.5
    for side, target in (("right", right), ("left", mirrored_joint_angles(right))):
        q0 = READY_POSE[side]
        source = builder.AddSystem(
            TrajectorySource(PiecewisePolynomial.FirstOrderHold([0.0, 0.2, T], np.stack([q0, q0, target], axis=1)))
        )
        builder.Connect(source.get_output_port(), station.GetInputPort(f"{side}.q_command"))
        for name in ("ir_range", "force_W", "avoidance_state", "collision_detection_state", "collision_objects"):
            builder.Connect(station.GetOutputPort(f"{side}.{name}"), tap.GetInputPort(f"{side}.{name}"))
        for name in ("clutch", "gripper"):
            builder.Connect(
                builder.AddSystem(ConstantVectorSource([1.0])).get_output_port(), tap.GetInputPort(f"{side}.{name}")
            )
    simulator = Simulator(builder.Build())
    set_initial_state({}, plant, instances, scenario, simulator.get_mutable_context())
    simulator.AdvanceTo(T)
    return scenario, statuses


@pytest.fixture(scope="module")
def mirror_sweep():
    return _mirror_sweep_statuses()


def test_the_status_shows_the_arms_held_short_of_each_other_in_the_mirror_sweep(mirror_sweep):
    """The mirror sweep through the console's tap: at the start neither arm is held and the distance is
    not shown (beyond the watched band); once the forearms close, each arm's status says held, by the
    other arm, naming the other arm's links, with the closest checked distance at the margin (within the
    servo's 2 mm); no impact (nothing was struck). The statuses serialize (status_message)."""
    scenario, statuses = mirror_sweep
    margin = scenario.safety.margin_m
    for t, arms in statuses:
        json.loads(status_message(t, 1.0, False, arms, 0.0, 0))
    first = statuses[1][1]
    assert not first["right"]["safety"]["held"] and not first["left"]["safety"]["held"]
    assert first["right"]["safety"]["min_distance_m"] > margin + scenario.safety.influence_m
    held = [(t, arms) for t, arms in statuses if arms["right"]["safety"]["held"] and arms["left"]["safety"]["held"]]
    assert held, "the status never showed both arms held"
    for side, other in (("right", "left"), ("left", "right")):
        safety = held[-1][1][side]["safety"]
        assert safety["other_arm"] and safety["collision_objects"]
        assert all(name.startswith((f"{other}_", f"{other[0]}_gripper")) for name in safety["collision_objects"])
        assert margin - 0.002 <= safety["min_distance_m"] < margin + 0.005
        assert not safety["impact"] and safety["impacts"] == 0


def test_the_page_shows_the_held_state_in_a_real_browser(mirror_sweep, tmp_path):
    """The last held status of the mirror sweep, sent by a LiveConsole's server to headless chromium: each
    arm's box reads HELD by the other arm and its links, the closest distance in mm, contact safety ok, and
    is outlined; a status with the right arm stopped by an impact reads IMPACT; a free one clears both."""
    from test_teleop_browser import require_chromium

    require_chromium()
    from playwright.sync_api import sync_playwright

    from drake_baxter.console.live import LiveConsole
    from drake_baxter.jobs.live_bench import CHROMIUM, CHROMIUM_ARGS

    scenario, statuses = mirror_sweep
    t, held = next((t, arms) for t, arms in reversed(statuses) if arms["right"]["safety"]["held"])
    console = LiveConsole([], ["right", "left"], ["IJKL", "WASD"], meshcat_url="about:blank", safety=scenario.safety)
    url = console.start()
    text = "document.querySelector('#arm-{}').innerText"
    try:
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            try:
                page = browser.new_page()
                page.goto(url)
                assert _wait(page, "document.querySelectorAll('.arm').length === 2", 60)

                def shown(arms, script):
                    deadline = time.monotonic() + 30.0
                    while time.monotonic() < deadline:  # re-offered: the page may connect after the first
                        console.server.offer(t, 1e3 * time.time(), [], arms)
                        if page.evaluate(script):
                            return True
                        time.sleep(0.3)
                    return False

                assert shown(held, f"{text.format('right')}.includes('HELD')")
                for side in ("right", "left"):
                    safety, box = held[side]["safety"], page.evaluate(text.format(side))
                    assert "HELD by the other arm" in box and all(name in box for name in safety["collision_objects"])
                    assert f"closest {1000 * safety['min_distance_m']:.0f} mm" in box and "contact safety ok" in box
                    assert page.evaluate(f"document.querySelector('#arm-{side}').classList.contains('held')")
                page.screenshot(path=str(tmp_path / "held.png"))
                impact = json.loads(json.dumps(held))
                impact["right"]["safety"].update(impact=True, impacts=1)
                assert shown(impact, f"{text.format('right')}.includes('IMPACT: stopped, 1 impact')")
                free = json.loads(json.dumps(statuses[1][1]))
                assert shown(free, f"{text.format('right')}.includes('avoidance free')")
                assert "closest over 120 mm" in page.evaluate(text.format("right"))
                assert not page.evaluate("document.querySelector('#arm-right').classList.contains('held')")
            finally:
                browser.close()
    finally:
        console.stop()


def test_head_keys_go_to_their_own_queue_and_their_tick_applies_them_within_the_limits():
    """ConsoleKeys routes the arrows to "head" (not a half, not "console"); ConsoleHeadKeys applies them at
    its tick only (between ticks the output holds), acks each once, stops at the joint's limit, keeps a
    change only when the command changes, and refuses an absurd rate by name."""
    from pydrake.systems.analysis import Simulator

    from drake_baxter.console.head_keys import ConsoleHeadKeys
    from drake_baxter.errors import ConfigurationError

    acks = []
    keys = ConsoleKeys(["IJKL"], on_ack=lambda page_ms, code: acks.append(code))
    keys.push("ArrowLeft", 1.0)
    keys.push("KeyI", 2.0)
    keys.push("Escape", 3.0)
    assert keys.take("head") == [("ArrowLeft", 1.0)] and keys.take("IJKL") == [("KeyI", 2.0)]
    assert keys.take("console") == [("Escape", 3.0)]
    head = ConsoleHeadKeys(keys, 100.0)
    simulator = Simulator(head)
    context = simulator.get_context()
    simulator.AdvanceTo(0.015)
    keys.push("ArrowLeft", 4.0)
    assert head.get_output_port().Eval(context)[0] == 0.0  # not before its tick
    simulator.AdvanceTo(0.025)
    assert head.get_output_port().Eval(context)[0] == pytest.approx(HEAD_PAN_STEP_RAD)
    assert acks == ["ArrowLeft"] and head.commands[-1][0] == math.nextafter(0.02, math.inf)
    for k in range(60):  # far past the limit: held there, one change per step until it
        keys.push("ArrowLeft", 5.0 + k)
    simulator.AdvanceTo(0.035)
    assert head.get_output_port().Eval(context)[0] == pytest.approx(HEAD_PAN_LIMITS[1])
    assert len(acks) == 61 and len(head.commands) == 3
    keys.push("ArrowLeft", 99.0)  # at the limit: acked, no new command kept
    simulator.AdvanceTo(0.045)
    assert len(acks) == 62 and len(head.commands) == 3
    for rate in (0.0, float("nan"), -5.0):
        with pytest.raises(ConfigurationError, match="head keys rate_hz"):
            ConsoleHeadKeys(keys, rate)
