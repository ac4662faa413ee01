"""The live participant of a study (docs/study.md): the study page's message checks, its websocket's
admission, the fallen-object failure, a task's camera videos and time limit, and a person's whole protocol
in a real headless browser, killed mid-task and resumed."""

import asyncio
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from types import SimpleNamespace

import aiohttp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from test_teleop_browser import require_chromium

from drake_baxter.console.keyboard import ConsoleKeys
from drake_baxter.console.live import LiveConsole
from drake_baxter.console.server import ConsoleServer
from drake_baxter.console.study_pages import (
    MAX_STRING_CHARS,
    MAX_STUDY_MESSAGE_BYTES,
    StudyChannel,
    StudyInputError,
    parse_study_message,
)
from drake_baxter.jobs.live_bench import CHROMIUM, CHROMIUM_ARGS, wait_for_line
from drake_baxter.jobs.study_live import HALVES, SIDES, LiveParticipant
from drake_baxter.jobs.study_protocol import DEFAULT_PROTOCOL, EXPERIENCE, load_protocol
from drake_baxter.jobs.study_records import check_record
from drake_baxter.jobs.task import task_scenario
from drake_baxter.systems.video_file import read_video
from drake_baxter.tasks.failure import FALLEN_DROP_M, fallen_objects
from drake_baxter.tasks.success import RELEASED_M, TaskState

#: A short protocol: one task in two conditions (within: participant 0 does "placed" first). In "placed"
#: the bottle already stands in the target circle (its detector holds from the start: the task ends by
#: the detector); in "usual" it stands where the thesis's does (the test gives up). One small camera.
CAMERA = "cameras: [{name: head_camera, width: 64, height: 40, rate_hz: 5}]"
LIVE_PROTOCOL = f"""
name: live_test
tasks: [grip-a-bottle]
conditions:
  - {{name: placed, configuration: recommended, scenario_text: "{{{CAMERA}, scene: {{objects: [{{file: bottle_white.sdf,
      name: white_bottle, X_WO: {{xyz: [0.65, 0.35, 0.0]}}, target: true}}]}}}}"}}
  - {{name: usual, configuration: recommended, scenario_text: "{{{CAMERA}}}"}}
design: within
training: {{experienced_above_hours: 4.0, inexperienced_minutes: 0.05}}
difficulty: {{name: difficulty, text: "How difficult was this test?", low: 1, high: 10}}
survey:
  - {{name: ease_of_use, text: "Is the system easy to use?", low: 1, high: 10}}
  - {{name: frustration, text: "How much frustration did you feel?", low: 1, high: 10}}
"""
PROTOCOL = load_protocol(data=LIVE_PROTOCOL)


def _parse(message) -> dict:
    return parse_study_message(message if isinstance(message, str) else json.dumps(message), PROTOCOL, EXPERIENCE)


@pytest.mark.parametrize(
    "message, reason",
    [
        ({"type": "form", "experience": "experienced", "hours": 5, "name": "Alice"}, "unknown field 'name' .no names"),
        ({"type": "form", "experience": "x" * (MAX_STRING_CHARS + 1), "hours": None}, "a string of 65 characters"),
        ({"type": "form", "experience": "expert", "hours": None}, "form experience 'expert'"),
        ({"type": "form", "experience": "experienced", "hours": -1}, "form hours -1"),
        ({"type": "form", "experience": "experienced", "hours": True}, "form hours True"),
        ({"type": "score", "index": 0, "value": 11}, "difficulty score '11': must be a whole number from 1 to 10"),
        ({"type": "score", "index": 0, "value": 0}, "difficulty score '0'"),
        ({"type": "score", "index": 0, "value": 5.5}, "difficulty score '5.5'"),
        ({"type": "score", "index": 0, "value": "7"}, "difficulty score '7'"),
        ({"type": "score", "value": 7}, "score index 'None'"),
        ({"type": "survey", "answers": {"ease_of_use": 5}}, "frustration not answered"),
        ({"type": "survey", "answers": {"ease_of_use": 5, "frustration": 5, "mood": 3}}, "unknown question 'mood'"),
        ({"type": "survey", "answers": {"ease_of_use": 5, "frustration": 12}}, "survey answer frustration '12'"),
        ({"type": "survey", "answers": {"ease_of_use": 5, "y" * 70: 1}}, "a string of 70 characters"),
        ({"type": "start", "when": "now"}, "start: unknown field 'when'"),
        ({"type": "launch"}, "message type 'launch'"),
        ("{oops", "not JSON"),
        ("[1]", "message type 'None'"),
        ("x" * (MAX_STUDY_MESSAGE_BYTES + 1), "at most 4096"),
    ],
)
def test_bad_study_messages_are_refused_by_name(message, reason):
    """Unknown fields (a name above all), over-long strings, off-scale scores, unknown or missing answers: one line
    each."""
    with pytest.raises(StudyInputError, match=reason) as error:
        _parse(message)
    assert "\n" not in str(error.value)


@given(st.integers(-1000, 1000))
def test_a_difficulty_score_passes_exactly_on_the_protocols_scale(value):
    """A whole-number score is taken if and only if it is within the protocol's 1 to 10."""
    message = {"type": "score", "index": 0, "value": value}
    if 1 <= value <= 10:
        assert _parse(message)["value"] == value
    else:
        with pytest.raises(StudyInputError):
            _parse(message)


def test_good_study_messages_parse():
    """The form (hours optional), start, give_up, a score and a whole survey come through as sent."""
    for message in (
        {"type": "form", "experience": "inexperienced", "hours": None},
        {"type": "start"},
        {"type": "give_up"},
        {"type": "reset"},
        {"type": "score", "index": 3, "value": 10},
        {"type": "survey", "answers": {"ease_of_use": 1, "frustration": 10}},
    ):
        assert _parse(message) == message


def test_the_study_socket_admits_its_token_only_and_refuses_what_is_not_asked():
    """/study/ws refuses a missing or wrong token and a foreign origin; a page gets the screen, a bad score is
    refused by name, and a message of another kind than the one awaited is refused and counted."""
    channel = StudyChannel(PROTOCOL, EXPERIENCE)
    server = ConsoleServer(ConsoleKeys(["WASD"]), {"key_codes": []}, mounts=[channel.mount])
    server.start()
    try:
        ws_url = channel.url.replace("/study?t=", "/study/ws?t=")

        async def strangers():
            async with aiohttp.ClientSession() as http:
                async with http.get(channel.url) as page:
                    assert page.status == 200 and "study.js" in await page.text()
                for url, headers in (
                    (ws_url.split("?")[0], {}),
                    (ws_url[:-1] + ("y" if ws_url.endswith("x") else "x"), {}),  # a wrong token (never the right one)
                    (ws_url, {"Origin": "http://evil.example"}),
                ):
                    with pytest.raises(aiohttp.WSServerHandshakeError):
                        async with http.ws_connect(url, headers=headers):
                            pass

        asyncio.run(strangers())
        assert channel.rejected == 3

        async def page():
            async with aiohttp.ClientSession() as http, http.ws_connect(ws_url) as ws:
                assert json.loads((await asyncio.wait_for(ws.receive(), 30)).data)["screen"] == "wait"
                await ws.send_str(json.dumps({"type": "score", "index": 0, "value": 42}))
                refused = json.loads((await asyncio.wait_for(ws.receive(), 30)).data)
                await ws.send_str(json.dumps({"type": "start"}))
                await ws.send_str(json.dumps({"type": "form", "experience": "experienced", "hours": None}))
                answer = json.loads((await asyncio.wait_for(ws.receive(), 30)).data)
                return refused, answer

        channel_result = {}

        def runner():
            channel_result["form"] = channel.wait("form")

        thread = threading.Thread(target=runner, daemon=True)
        thread.start()
        refused, answer = asyncio.run(page())
        thread.join(10)
        assert refused["type"] == "refused" and "difficulty score '42'" in refused["reason"]
        assert channel_result["form"]["experience"] == "experienced"
        assert answer["type"] == "refused" and "start: not asked now (the page shows wait)" in answer["reason"]
        assert channel.rejected == 5
    finally:
        server.stop()


def _state(X_WO, tip=(1.0, 1.0, 1.0), speed=0.0):
    return TaskState(
        objects={"bottle": X_WO},
        speeds={"bottle": speed},
        tips={"right": np.asarray(tip)},
        frames={},
        half_lengths={"bottle": 0.1},
    )


def _pose(tilt_rad=0.0, z=0.0):
    X = np.eye(4)
    X[:3, :3] = [[1, 0, 0], [0, np.cos(tilt_rad), -np.sin(tilt_rad)], [0, np.sin(tilt_rad), np.cos(tilt_rad)]]
    X[2, 3] = z
    return X


@given(st.floats(0.0, np.pi), st.floats(-1.0, 1.0), st.booleans(), st.floats(0.0, 0.1))
def test_an_object_has_fallen_exactly_when_tipped_or_dropped_let_go_and_still(tilt, dz, held, speed):
    """fallen_objects: tipped past 60 degrees or more than 0.15 m lower, and neither held nor moving."""
    start = _state(_pose())
    tip = (0.0, 0.0, dz) if held else (1.0, 1.0, 1.0)
    fallen = fallen_objects(_state(_pose(tilt, dz), tip=tip, speed=speed), start, ["bottle"]) == ["bottle"]
    lying = tilt > np.radians(60.0) or -dz > FALLEN_DROP_M
    assert fallen == (lying and not held and speed < 0.02)
    assert RELEASED_M < 1.0  # the far tip is far


def test_a_live_task_keeps_each_cameras_video_and_ends_at_the_protocols_timeout(tmp_path):
    """A person's task that nobody drives ends at the protocol's timeout_s of simulated time as not done (no
    failure, not given up), and its attempt folder keeps one readable MP4 per camera whose frames are the
    attempt's duration x the camera's rate, within one frame."""
    from pydrake.geometry import Meshcat, MeshcatParams

    protocol = load_protocol(data=LIVE_PROTOCOL + "timeout_s: 1.2\n")
    meshcat = Meshcat(MeshcatParams(host="127.0.0.1", port=0))
    channel = StudyChannel(protocol, EXPERIENCE)
    cameras = task_scenario("grip-a-bottle", None, protocol.conditions[1].scenario_text).cameras  # as run_live's
    console = LiveConsole(cameras, list(SIDES), list(HALVES), meshcat_url=meshcat.web_url(), mounts=[channel.mount])
    console.start()
    try:
        said = []
        person = LiveParticipant(
            SimpleNamespace(protocol=protocol), SimpleNamespace(record={"plan": [{}]}), channel, console, meshcat
        )
        person.say = said.append
        run = tmp_path / "task_1"
        result = person.do_task({"run": run, "index": 0, "task": "grip-a-bottle", "condition": "usual"})
    finally:
        console.stop()
    assert result == {
        "success": False,
        "collisions": result["collisions"],
        "failures": 0,
        "gave_up": False,
        "restarts": [],
    }
    summary = json.loads((run / "attempt_1" / "summary.json").read_text())
    assert summary["live"]["stopped_by"] == "timeout" and 1.2 <= summary["duration_s"] < 1.5
    frames, times, rate = read_video(run / "attempt_1" / "stylus.head_camera.mp4")
    assert rate == 5 and frames[0].shape == (40, 64, 3)
    assert abs(len(frames) - summary["duration_s"] * 5) <= 1.0
    assert times == pytest.approx([k / 5 for k in range(len(frames))])
    assert not said  # no video failed


def _start(folder, protocol, log):
    out, err = open(log.with_suffix(".out"), "w"), open(log.with_suffix(".err"), "w")
    with out, err:
        process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "drake_baxter.cli",
                "study",
                "run",
                "--study",
                str(folder),
                "--participant",
                "L01",
                "--protocol",
                str(protocol),
            ],
            stdout=out,
            stderr=err,
            start_new_session=True,
        )
    assert wait_for_line(log.with_suffix(".out"), "the participant's page is at", process, 180), log.with_suffix(
        ".err"
    ).read_text()
    url = re.search(r"page is at (\S+)", log.with_suffix(".out").read_text()).group(1)
    return process, url


def _record(folder):
    return check_record(json.loads((folder / "participants" / "L01.json").read_text()))


@pytest.mark.slow
def test_a_person_does_the_whole_protocol_in_a_real_browser_and_a_killed_run_resumes(tmp_path):
    """Playwright fills the form, trains, starts each task with Enter, lets the detector end one, is killed
    mid-task, resumes at that task, gives up with Escape, scores each task and answers the survey; bad
    input through the page's socket is refused by name; the record holds it all."""
    require_chromium()
    from playwright.sync_api import sync_playwright

    protocol, folder = tmp_path / "live.yaml", tmp_path / "study"
    protocol.write_text(LIVE_PROTOCOL)
    process, url = _start(folder, protocol, tmp_path / "first")
    timeout = 300_000  # ms: a busy machine builds and runs each task's diagram at a fraction of real time
    try:
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            try:
                page = browser.new_page(viewport={"width": 1280, "height": 900})
                page.goto(url)
                page.get_by_text("Before we start").wait_for(timeout=timeout)
                # Past the page's own checks, straight into its socket: the server refuses each by name.
                page.evaluate("""() => {
                  const send = (m) => window.studySocket.send(JSON.stringify(m));
                  send({type: "form", experience: "inexperienced", hours: 1, name: "Alice"});
                  send({type: "form", experience: "i".repeat(100), hours: 1});
                  send({type: "form", experience: "inexperienced", hours: 9});
                  send({type: "score", index: 0, value: 11});
                }""")
                page.wait_for_function("window.studyStats.refused >= 4", timeout=timeout)
                reasons = page.evaluate("window.studyStats.reasons")
                assert "unknown field 'name' (no names are stored)" in reasons[0]
                assert "a string of 100 characters" in reasons[1]
                assert "more than 4 h as experienced" in " ".join(reasons)  # hours that contradict the form
                assert "difficulty score '11'" in " ".join(reasons)
                page.check("input[value=inexperienced]")
                page.fill("#hours", "1")
                page.click("#submit")
                page.get_by_text("Training: 0.05 minutes").wait_for(timeout=timeout)
                page.keyboard.press("Enter")
                page.get_by_text("time left").wait_for(timeout=timeout)
                page.get_by_text("Task 1 of 2").wait_for(timeout=timeout)  # the countdown ran out
                page.keyboard.press("Enter")
                page.get_by_text("grip-a-bottle: done").wait_for(timeout=timeout)  # the detector ended it
                page.fill("#value", "11")
                page.click("#submit")  # the page's own check: nothing sent
                assert page.text_content("#notice") == "a whole number from 1 to 10"
                page.fill("#value", "3")
                page.click("#submit")
                page.get_by_text("Task 2 of 2").wait_for(timeout=timeout)
                page.keyboard.press("Enter")
                page.get_by_text("attempt 1").wait_for(timeout=timeout)
                assert _record(folder)["current"] == {"index": 1, "started": _record(folder)["current"]["started"]}
            finally:
                browser.close()
        os.killpg(process.pid, signal.SIGKILL)  # mid-task: nothing more is written
        process.wait(30)
        record = _record(folder)
        assert len(record["tasks"]) == 1 and record["tasks"][0]["difficulty"] == 3 and not record["complete"]

        process, url = _start(folder, protocol, tmp_path / "second")
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            try:
                page = browser.new_page(viewport={"width": 1280, "height": 900})
                page.goto(url)
                page.get_by_text("Task 2 of 2").wait_for(timeout=timeout)  # no form, no training again
                page.frame_locator("#console").locator("#keymap").get_by_text("WASD").wait_for(timeout=timeout)
                page.keyboard.press("Enter")
                page.get_by_text("attempt 1").wait_for(timeout=timeout)
                time.sleep(1.0)  # the person looks at it
                page.keyboard.press("Escape")  # in the console's frame: its Stop key, the study's give-up
                page.get_by_text("grip-a-bottle: not done").wait_for(timeout=timeout)
                page.fill("#value", "8")
                page.click("#submit")
                page.get_by_text("the survey").wait_for(timeout=timeout)
                page.fill("input[data-name=ease_of_use]", "6")
                page.fill("input[data-name=frustration]", "4")
                page.click("#submit")
                page.get_by_text("Thank you").wait_for(timeout=timeout)
            finally:
                browser.close()
        assert process.wait(60) == 0, (tmp_path / "second.err").read_text()
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    record = _record(folder)
    assert record["complete"] and not record["simulated"] and record["experience"] == "inexperienced"
    assert record["hours"] == 1 and record["training"]["done_min"] >= 0.05  # the countdown, and any startup lag
    assert "Alice" not in (folder / "participants" / "L01.json").read_text()  # the refused form left nothing
    first, second = record["tasks"]
    assert (first["condition"], first["success"], first["difficulty"], first["failures"]) == ("placed", True, 3, 0)
    assert 0.0 <= first["completion_time_s"] < 0.5  # the detector held from its first checks
    assert (second["condition"], second["success"], second["gave_up"], second["failures"], second["difficulty"]) == (
        "usual",
        False,
        True,
        1,
        8,
    )
    assert record["survey"] == {"ease_of_use": 6, "frustration": 4}
    attempt = folder / second["run"] / "attempt_1"
    summary = json.loads((attempt / "summary.json").read_text())
    assert summary["task"]["task"] == "grip-a-bottle" and summary["live"]["stopped_by"] == "gave up"
    assert (attempt / "stylus.rec").is_file() and (attempt / "replay.yaml").is_file()
    assert len(read_video(attempt / "stylus.head_camera.mp4")[0]) >= 1  # the person's camera, recorded


def _short_thesis_protocol() -> str:
    """The thesis's protocol (diagrams/studies/thesis.yaml: its four tests in order, its difficulty question and
    table 6.1's eight questions) with a 3 s time limit, 0.05 min of training and one small camera: short enough
    for a test, otherwise the thesis's."""
    text = DEFAULT_PROTOCOL.read_text()
    for old, new in (
        ("timeout_s: 240.0", "timeout_s: 3.0"),
        ("inexperienced_minutes: 40.0", "inexperienced_minutes: 0.05"),
        ("configuration: recommended}", f'configuration: recommended, scenario_text: "{{{CAMERA}}}"}}'),
    ):
        assert text.count(old) == 1, old  # the thesis's protocol still says this
        text = text.replace(old, new)
    return text


@pytest.mark.slow
def test_a_participant_does_the_thesis_protocol_in_a_real_browser_with_a_reset_and_the_time_left(tmp_path):
    """Playwright is the participant through the thesis's whole protocol (four tests, its survey): it fills the
    form, trains, starts each test with Enter, drives the left arm with keys and gives up with Escape in the
    console (test 1), gives up with the button (test 2), asks for the reset with Backspace and then gives up
    from the study's panel (test 3), lets test 4 run out of time while the page counts the time left down,
    scores each test and answers the survey. The record holds each ending, the reset as a failure and a
    restart, the scores and the answers."""
    require_chromium()
    from playwright.sync_api import sync_playwright

    text = _short_thesis_protocol()
    protocol, folder = tmp_path / "thesis_short.yaml", tmp_path / "study"
    protocol.write_text(text)
    thesis = load_protocol(data=text)
    process, url = _start(folder, protocol, tmp_path / "run")
    timeout = 300_000  # ms: a busy machine builds and runs each task's diagram at a fraction of real time
    scores, answers = [4, 6, 9, 7], {q.name: 1 + i for i, q in enumerate(thesis.survey)}
    try:
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            try:
                page = browser.new_page(viewport={"width": 1280, "height": 900})
                console = page.frame_locator("#console")
                page.goto(url)
                page.get_by_text("Before we start").wait_for(timeout=timeout)
                page.check("input[value=inexperienced]")
                page.click("#submit")
                page.get_by_text("Training: 0.05 minutes").wait_for(timeout=timeout)
                page.keyboard.press("Enter")
                for index, task in enumerate(thesis.tasks):
                    page.get_by_text(f"Task {index + 1} of 4: {task}").wait_for(timeout=timeout)
                    assert "Time limit 0:03 (simulated)" in page.text_content("#screen")
                    page.keyboard.press("Enter")
                    page.get_by_text("attempt 1").wait_for(timeout=timeout)
                    if index == 0:  # the console's keys: the left arm forward, then Escape (its Stop key)
                        console.locator("#keymap").get_by_text("WASD").wait_for(timeout=timeout)
                        for _ in range(5):
                            page.keyboard.press("KeyW")
                        page.keyboard.press("Escape")
                    elif index == 1:
                        page.click("#giveup")
                    elif index == 2:  # the reset, then giving up from the study's panel (outside the console)
                        page.keyboard.press("Backspace")
                        page.get_by_text("attempt 2").wait_for(timeout=timeout)
                        assert "1 failure(s) so far (reset asked: the scene restarted)" in page.text_content("#screen")
                        page.click("#screen h2")  # the focus leaves the console's frame
                        page.keyboard.press("Escape")
                    else:  # nobody drives: the page counts down the limit until the timeout ends the task
                        page.wait_for_function(
                            "(window.studyStats.clock || {elapsed_s: 0}).elapsed_s >= 1.0", timeout=timeout
                        )
                        clock = page.evaluate("window.studyStats.clock")
                        assert clock["elapsed_s"] + clock["left_s"] == pytest.approx(3.0)
                        left = page.text_content("#left")
                        assert left in ("0:01", "0:02"), left
                    page.get_by_text(f"{task}: not done").wait_for(timeout=timeout)
                    page.fill("#value", str(scores[index]))
                    page.click("#submit")
                page.get_by_text("the survey").wait_for(timeout=timeout)
                for name, value in answers.items():
                    page.fill(f"input[data-name={name}]", str(value))
                page.click("#submit")
                page.get_by_text("Thank you").wait_for(timeout=timeout)
                refused = page.evaluate("window.studyStats.reasons")
            finally:
                browser.close()
        assert process.wait(60) == 0, (tmp_path / "run.err").read_text()
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    assert refused == []
    record = _record(folder)
    assert record["complete"] and record["experience"] == "inexperienced" and record["training"]["done_min"] >= 0.05
    assert [entry["task"] for entry in record["tasks"]] == thesis.tasks
    assert [entry["difficulty"] for entry in record["tasks"]] == scores
    assert record["survey"] == answers
    endings = [(e["success"], e["gave_up"], e["failures"], len(e["restarts"])) for e in record["tasks"]]
    assert endings == [(False, True, 1, 0), (False, True, 1, 0), (False, True, 2, 1), (False, False, 0, 0)]
    reset = record["tasks"][2]["restarts"][0]
    assert reset["attempt"] == 1 and reset["why"] == "reset asked" and 0.0 <= reset["at_s"] < 3.0
    run = folder / record["tasks"][2]["run"]
    stopped = [json.loads((run / f"attempt_{k}" / "summary.json").read_text())["live"]["stopped_by"] for k in (1, 2)]
    assert stopped == ["reset asked", "gave up"]
    last = json.loads((folder / record["tasks"][3]["run"] / "attempt_1" / "summary.json").read_text())
    assert last["live"]["stopped_by"] == "timeout" and 2.999 < last["duration_s"] < 3.3
