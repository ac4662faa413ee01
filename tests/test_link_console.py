"""The console over the two-process link (docs/console.md, "The two-process operator"): the camera view
and head pan frame kinds (round trips, every malformed family refused with its reason, over TCP and
UDP), the robot's head pan clamp, and a robot-server with --cameras and an operator with --console on
127.0.0.1 whose console's websocket gets the robot's views, changing as the arm and the head move, while
its keys drive the arm and pan the robot's head."""

import asyncio
import hashlib
import json
import math
import re
import struct
import time
import zlib

import numpy as np
import pytest

from drake_baxter.console.keyboard import HEAD_KEYS
from drake_baxter.console.link_views import OperatorViews, RobotViews, clamp_head_target
from drake_baxter.console.messages import FRAME_HEADER, unpack_frame_header
from drake_baxter.console.server import encode_jpeg
from drake_baxter.console.tap import arm_safety
from drake_baxter.network.protocol import (
    CAMERA,
    HEAD,
    HEADER,
    MAGIC,
    MAX_HELD_BY,
    MAX_NAME_BYTES,
    MAX_VIEW_PAYLOAD_BYTES,
    RANGE,
    SAFETY,
    VERSION,
    VIEW_HEADER,
    ArmCommand,
    ArmSafety,
    CameraView,
    CommandMessage,
    FrameReader,
    HeadCommand,
    ProtocolError,
    RangeMessage,
    SafetyMessage,
    decode,
    encode,
)
from drake_baxter.network.session import SEAL_BYTES
from drake_baxter.network.transport import TcpClient, TcpServer, UdpEndpoint
from drake_baxter.robot.baxter_spec import HEAD_PAN_LIMITS

HOST = "127.0.0.1"
JPEG = encode_jpeg(np.full((20, 30, 3), 120, dtype=np.uint8))


def view(sequence=1, camera=2, pan=0.25, jpeg=JPEG, **fields):
    return CameraView(sequence, 1.5, camera, 30, 20, pan, 1.7e12, jpeg, **fields)


def raw(kind, payload: bytes, flags=0, stamp=0.5):
    body = HEADER.pack(MAGIC, VERSION, kind, flags, len(payload), 3, 1, stamp) + payload
    return body + struct.pack("<I", zlib.crc32(body))


def raw_view(camera=0, width=30, height=20, pan=0.0, epoch_ms=1.0, jpeg=JPEG, flags=1, **kw):
    return raw(CAMERA, VIEW_HEADER.pack(camera, width, height, pan, epoch_ms) + jpeg, flags, **kw)


def reason_of(frame) -> str:
    with pytest.raises(ProtocolError) as info:
        decode(frame)
    return info.value.reason


@pytest.mark.parametrize(
    "message",
    [
        view(),
        view(pan=None),
        view(camera=15, session=2**32 - 1),
        view(jpeg=b"\xff\xd8" + bytes(MAX_VIEW_PAYLOAD_BYTES - VIEW_HEADER.size - 4) + b"\xff\xd9"),
        HeadCommand(7, 0.25, -1.2, 0.5),
        HeadCommand(2**64 - 1, 1e6, 2 * math.pi, 1.0),
        RangeMessage(4, 2.5, {"right": 0.213, "left": math.inf}),
        RangeMessage(5, 2.5, {"left": -math.inf}),
        SafetyMessage(6, 2.5, {"right": ArmSafety(True, True, 0.0123, False, 0), "left": ArmSafety(0, 0, None, 1, 7)}),
        SafetyMessage(2**64 - 1, 1e6, {"left": ArmSafety(False, False, -1e-3, True, 2**53)}),
        SafetyMessage(
            7,
            3.0,
            {
                "right": ArmSafety(True, True, 0.004, False, 0, ("left_lower_forearm", "left_wrist", "torso")),
                "left": ArmSafety(True, False, 0.01, False, 1, ("é" * 24, *(f"b{k}" for k in range(MAX_HELD_BY - 1)))),
            },
        ),
    ],
    ids=[
        "view",
        "pan-unknown",
        "last-camera",
        "largest-view",
        "head",
        "head-extremes",
        "range",
        "range-too-close",
        "safety",
        "safety-extremes",
        "safety-names",
    ],
)
def test_view_and_head_frames_round_trip_exactly(message):
    frame = encode(message)
    assert decode(frame) == message
    assert FrameReader().feed(b"junk" + frame + frame[:10]) == [message]


def test_malformed_views_and_head_commands_are_refused_with_their_reason():
    assert decode(raw_view()).head_pan_rad == 0.0
    assert reason_of(raw_view(flags=0x2)) == "bad_flags"
    assert reason_of(raw_view(flags=0x0, pan=0.1)) == "out_of_range"  # a pan with its flag clear
    assert reason_of(raw_view(camera=16)) == "out_of_range"
    assert reason_of(raw_view(width=0)) == "out_of_range"
    assert reason_of(raw_view(height=4097)) == "out_of_range"
    assert reason_of(raw_view(pan=float("nan"))) == "non_finite"
    assert reason_of(raw_view(epoch_ms=float("inf"))) == "non_finite"
    assert reason_of(raw_view(pan=3.2)) == "out_of_range"
    assert reason_of(raw_view(stamp=-1.0)) == "out_of_range"
    assert reason_of(raw_view(jpeg=b"GIF89a" + JPEG)) == "out_of_range"  # not a JPEG
    assert reason_of(raw_view(jpeg=JPEG[:-2])) == "out_of_range"  # cut short
    assert reason_of(raw(CAMERA, b"\0" * 10)) == "wrong_length"  # shorter than a view header
    big = raw_view(jpeg=b"\xff\xd8" + bytes(MAX_VIEW_PAYLOAD_BYTES) + b"\xff\xd9")
    assert reason_of(big) == "absurd_length"
    # The views' larger limit is theirs only: a command frame of 5000 bytes is still absurd.
    command = raw(1, bytes(5000), flags=1)
    assert reason_of(command) == "absurd_length"
    assert reason_of(raw(HEAD, struct.pack("<2d", 0.1, 0.5), flags=1)) == "bad_flags"
    assert reason_of(raw(HEAD, struct.pack("<3d", 0.1, 0.5, 0))) == "wrong_length"
    assert reason_of(raw(HEAD, struct.pack("<2d", float("nan"), 0.5))) == "non_finite"
    assert reason_of(raw(HEAD, struct.pack("<2d", 7.0, 0.5))) == "out_of_range"
    assert reason_of(raw(HEAD, struct.pack("<2d", 0.1, 1.5))) == "out_of_range"
    good = raw(HEAD, struct.pack("<2d", 0.1, 0.5))
    assert reason_of(good[:-1] + bytes([good[-1] ^ 1])) == "bad_crc"
    # The constructors refuse what the decoder refuses: a sender never makes a refused frame.
    for make, reason in (
        (lambda: view(camera=16), "out_of_range"),
        (lambda: view(pan=float("nan")), "non_finite"),
        (lambda: view(jpeg=b"not a jpeg"), "out_of_range"),
        (lambda: view(jpeg=b"\xff\xd8" + bytes(MAX_VIEW_PAYLOAD_BYTES) + b"\xff\xd9"), "absurd_length"),
        (lambda: HeadCommand(1, 0.0, 7.0, 0.5), "out_of_range"),
        (lambda: HeadCommand(1, 0.0, 0.0, -0.1), "out_of_range"),
    ):
        with pytest.raises(ProtocolError) as info:
            make()
        assert info.value.reason == reason


def test_malformed_range_frames_are_refused_with_their_reason():
    """A range frame carries per arm one reading [m]: >= 0, or +inf (no return), -inf (too close)."""
    assert decode(raw(RANGE, struct.pack("<2d", 0.0, math.inf), flags=0x3)).arms == {"right": 0.0, "left": math.inf}
    assert reason_of(raw(RANGE, struct.pack("<d", math.nan), flags=0x1)) == "non_finite"
    assert reason_of(raw(RANGE, struct.pack("<d", -0.01), flags=0x2)) == "out_of_range"
    assert reason_of(raw(RANGE, struct.pack("<d", 0.1), flags=0x1, stamp=math.inf)) == "non_finite"
    assert reason_of(raw(RANGE, struct.pack("<d", 0.1), flags=0x1, stamp=-1.0)) == "out_of_range"
    assert reason_of(raw(RANGE, struct.pack("<d", 0.1), flags=0x0)) == "bad_flags"  # no arm
    assert reason_of(raw(RANGE, struct.pack("<d", 0.1), flags=0x5)) == "bad_flags"  # a gripper bit
    assert reason_of(raw(RANGE, struct.pack("<d", 0.1), flags=0x3)) == "wrong_length"  # two arms, one value
    assert reason_of(raw(7, struct.pack("<d", 0.1), flags=0x1)) == "bad_type"
    for make, reason in (
        (lambda: RangeMessage(1, 0.0, {"right": math.nan}), "non_finite"),
        (lambda: RangeMessage(1, 0.0, {"right": -1.0}), "out_of_range"),
        (lambda: RangeMessage(1, 0.0, {"right": "far"}), "bad_type"),
        (lambda: RangeMessage(1, 0.0, {"middle": 0.1}), "bad_flags"),
        (lambda: RangeMessage(1, 0.0, {}), "bad_flags"),
    ):
        with pytest.raises(ProtocolError) as info:
            make()
        assert info.value.reason == reason


def _safety_entry(held=0.0, other=0.0, distance=0.05, impact=0.0, impacts=0.0, names=b"\x00") -> bytes:
    """One arm's entry (5 float64) then its names block (default: none; a frame of one arm only)."""
    return struct.pack("<5d", held, other, distance, impact, impacts) + names


def _names(*names: bytes) -> bytes:
    return bytes([len(names)]) + b"".join(bytes([len(name)]) + name for name in names)


def test_malformed_safety_frames_are_refused_with_their_reason():
    """A safety frame carries per arm held, other_arm, min distance (+inf: nothing checked), impact and the
    impacts so far: flags 0 or 1, the distance a number (negative: in penetration) or +inf, a whole count;
    then per arm the names of what holds it: at most MAX_HELD_BY, each 1 to MAX_NAME_BYTES bytes of
    printable UTF-8, exactly filling the payload."""
    entries = struct.pack("<5d", 1.0, 1.0, -0.002, 0.0, 3.0) + struct.pack("<5d", 0.0, 0.0, math.inf, 0.0, 0.0)
    both = decode(raw(SAFETY, entries + _names(b"left_wrist", b"torso") + _names(), flags=0x3))
    assert both.arms == {
        "right": ArmSafety(True, True, -0.002, False, 3, ("left_wrist", "torso")),
        "left": ArmSafety(False, False, None, False, 0),
    }
    assert reason_of(raw(SAFETY, entries + _names(b"torso"), flags=0x3)) == "wrong_length"  # no left count
    assert reason_of(raw(SAFETY, entries + _names() + _names() + b"\x00", flags=0x3)) == "wrong_length"
    assert reason_of(raw(SAFETY, _safety_entry(names=_names(b"torso")[:-2]), flags=0x1)) == "wrong_length"
    assert reason_of(raw(SAFETY, _safety_entry(names=bytes([MAX_HELD_BY + 1])), flags=0x1)) == "out_of_range"
    assert reason_of(raw(SAFETY, _safety_entry(names=_names(b"")), flags=0x1)) == "out_of_range"
    assert reason_of(raw(SAFETY, _safety_entry(names=_names(b"x" * (MAX_NAME_BYTES + 1))), flags=0x1)) == "out_of_range"
    assert reason_of(raw(SAFETY, _safety_entry(names=_names(b"\xff\xfe")), flags=0x1)) == "bad_text"
    assert reason_of(raw(SAFETY, _safety_entry(names=_names(b"bell\x07")), flags=0x1)) == "bad_text"
    assert reason_of(raw(SAFETY, _safety_entry(distance=math.nan), flags=0x1)) == "non_finite"
    assert reason_of(raw(SAFETY, _safety_entry(distance=-math.inf), flags=0x1)) == "non_finite"
    assert reason_of(raw(SAFETY, _safety_entry(held=0.5), flags=0x1)) == "out_of_range"
    assert reason_of(raw(SAFETY, _safety_entry(impact=math.inf), flags=0x2)) == "non_finite"
    assert reason_of(raw(SAFETY, _safety_entry(impacts=-1.0), flags=0x1)) == "out_of_range"
    assert reason_of(raw(SAFETY, _safety_entry(impacts=1.5), flags=0x1)) == "out_of_range"
    assert reason_of(raw(SAFETY, _safety_entry(impacts=math.nan), flags=0x1)) == "non_finite"
    assert reason_of(raw(SAFETY, _safety_entry(impacts=2.0**60), flags=0x1)) == "out_of_range"
    assert reason_of(raw(SAFETY, _safety_entry(), flags=0x1, stamp=math.nan)) == "non_finite"
    assert reason_of(raw(SAFETY, _safety_entry(), flags=0x0)) == "bad_flags"
    assert reason_of(raw(SAFETY, _safety_entry(), flags=0x9)) == "bad_flags"
    assert reason_of(raw(SAFETY, _safety_entry(), flags=0x3)) == "wrong_length"
    assert reason_of(raw(SAFETY, _safety_entry()[:-9], flags=0x1)) == "wrong_length"
    for make, reason in (
        (lambda: ArmSafety(2, False, None, False, 0), "out_of_range"),
        (lambda: ArmSafety(False, False, math.nan, False, 0), "non_finite"),
        (lambda: ArmSafety(False, False, None, False, -3), "out_of_range"),
        (lambda: ArmSafety(False, False, None, False, "two"), "out_of_range"),
        (lambda: ArmSafety(True, False, None, False, 0, "torso"), "bad_type"),
        (lambda: ArmSafety(True, False, None, False, 0, ("torso", 3)), "bad_type"),
        (lambda: ArmSafety(True, False, None, False, 0, ("b",) * (MAX_HELD_BY + 1)), "out_of_range"),
        (lambda: ArmSafety(True, False, None, False, 0, ("é" * 25,)), "out_of_range"),  # 50 bytes
        (lambda: ArmSafety(True, False, None, False, 0, ("tab\there",)), "bad_text"),
        (lambda: ArmSafety(True, False, None, False, 0, ("\ud800",)), "bad_text"),
        (lambda: SafetyMessage(1, 0.0, {"right": 0.1}), "bad_type"),
        (lambda: SafetyMessage(1, 0.0, {"middle": ArmSafety(False, False, None, False, 0)}), "bad_flags"),
    ):
        with pytest.raises(ProtocolError) as info:
            make()
        assert info.value.reason == reason


def _command(sequence):
    return CommandMessage(sequence=sequence, stamp=0.01 * sequence, arms={"right": ArmCommand(np.zeros(7))})


def _pair(transport):
    if transport == "tcp":
        robot = TcpServer(HOST, 0)
        return robot, TcpClient(*robot.address)
    robot = UdpEndpoint(HOST, 0)
    return robot, UdpEndpoint(HOST, 0, remote=robot.address)


@pytest.mark.parametrize("transport", ["tcp", "udp"])
def test_views_and_head_commands_cross_a_sealed_link_beside_the_commands(transport):
    """A view of the largest size in one sealed frame (over UDP one datagram), a head command and
    commands on one session; each kind polled on its own; a forged datagram is refused."""
    robot, operator = _pair(transport)
    try:
        deadline = time.monotonic() + 5.0
        while not (robot.connected and operator.connected) and time.monotonic() < deadline:
            robot.poll(kind="command")
            operator.poll(kind="feedback")
            time.sleep(0.001)
        largest = view(jpeg=b"\xff\xd8" + bytes(MAX_VIEW_PAYLOAD_BYTES - VIEW_HEADER.size - 4) + b"\xff\xd9")
        assert operator.send(encode(HeadCommand(1, 0.1, 0.3, 0.5)))
        assert operator.send(encode(_command(1)))
        assert robot.send(encode(largest)) and robot.send(encode(view(sequence=2)))
        assert robot.send_backlog_bytes >= 0
        views, commands, heads = [], [], []
        while (len(views) < 2 or not commands or not heads) and time.monotonic() < deadline:
            views += operator.poll(kind="camera")
            heads += robot.poll(kind="head")
            commands += robot.poll(kind="command")
            time.sleep(0.001)
        assert views == [largest, view(sequence=2)]
        assert heads == [HeadCommand(1, 0.1, 0.3, 0.5)] and commands == [_command(1)]
        assert len(encode(largest)) + SEAL_BYTES <= 65507  # one UDP datagram
        if transport == "udp":
            import socket

            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as forger:
                forger.bind((HOST, 0))
                forger.sendto(encode(view(sequence=9)) + bytes(SEAL_BYTES), robot.address)
                while not robot.stats.refusals["stranger"] and time.monotonic() < deadline:
                    assert robot.poll(kind="camera") == []
                    time.sleep(0.001)
            assert robot.stats.refusals["stranger"] == 1
        assert robot.stats.rejected == 0 and operator.stats.rejected == 0
    finally:
        operator.close()
        robot.close()


class _Inbox:
    """An endpoint stand-in: ``poll(kind="head")`` hands out the queued commands."""

    connected = True
    send_backlog_bytes = 0

    def __init__(self, commands):
        self.commands = list(commands)

    def poll(self, kind=None, side=None):
        taken, self.commands = self.commands, []
        return taken

    def send(self, frame):
        return True


def test_the_robot_clamps_a_head_target_past_the_joint_limit_and_counts_it():
    from pydrake.systems.analysis import Simulator

    assert clamp_head_target(0.3) == (0.3, False)
    assert clamp_head_target(3.0) == (HEAD_PAN_LIMITS[1], True)
    assert clamp_head_target(-6.0) == (HEAD_PAN_LIMITS[0], True)
    views = RobotViews({}, _Inbox([HeadCommand(1, 0.0, 0.2, 0.5), HeadCommand(2, 0.0, 3.0, 0.7)]), 20.0, 100.0)
    simulator = Simulator(views)
    context = simulator.get_context()
    assert list(views.GetOutputPort("head.pan_command").Eval(context)) == [0.0, 0.0]  # holds before any
    simulator.AdvanceTo(0.02)
    assert list(views.GetOutputPort("head.pan_command").Eval(context)) == [HEAD_PAN_LIMITS[1], 0.7]
    assert views.summary()["head_clamped"] == 1 and views.summary()["head_commands"] == 2
    assert views.operator_wants_views
    views.close()


# -- two processes -------------------------------------------------------------------------------


async def _drive_console(url: str, presses, settle_s: float, budget_s: float) -> dict:
    """Connects to the console at ``url`` as its page does, waits for a view of every camera, sends
    ``presses`` (key codes, 60 ms apart), then reads ``settle_s`` more; returns what came."""
    import aiohttp

    ws_url = url.replace("/?t=", "/ws?t=")
    got = {"first": {}, "last": {}, "frames": 0, "acks": [], "status": None, "frame_bytes": [], "ages": []}
    got["model"] = {}  # the 3D model's Meshcat: path -> [first, last] 4 x 4 pose of the wrists

    async def press(ws):
        for code in presses:
            await ws.send_str(json.dumps({"type": "key", "code": code, "t": 1e3 * time.monotonic()}))
            await asyncio.sleep(0.06)

    async def watch_model(http, meshcat_url):
        """Meshcat's own websocket, as its page reads it: the wrists' set_transform messages."""
        import msgpack

        async with http.ws_connect(meshcat_url.replace("http://", "ws://")) as model:
            async for message in model:
                if message.type != aiohttp.WSMsgType.BINARY:
                    continue
                data = msgpack.unpackb(message.data, raw=False)
                if data.get("type") == "set_transform" and data["path"].endswith("_wrist"):
                    pose = np.array(data["matrix"], dtype=float).reshape(4, 4, order="F")
                    got["model"].setdefault(data["path"], [pose, pose])[1] = pose

    pressing = None
    async with aiohttp.ClientSession() as http, http.ws_connect(ws_url) as ws:
        hello = json.loads((await ws.receive()).data)
        assert hello["type"] == "hello" and hello["not_on_link"] == [] and hello["model_note"]
        async with http.get(hello["meshcat_url"]) as page:  # the operator's Meshcat serves its page
            got["model_page"] = page.status
        watching = asyncio.ensure_future(watch_model(http, hello["meshcat_url"]))
        cameras = len(hello["cameras"])
        sent, started = False, time.monotonic()
        end = started + budget_s
        while time.monotonic() < end:
            try:
                message = await ws.receive(timeout=max(0.01, end - time.monotonic()))
            except asyncio.TimeoutError:
                break
            if message.type == aiohttp.WSMsgType.BINARY:
                header = unpack_frame_header(message.data)
                digest = hashlib.sha256(message.data[FRAME_HEADER.size :]).hexdigest()
                got["first"].setdefault(header["camera"], digest)
                got["last"][header["camera"]] = digest
                got["frames"] += 1
                got["frame_bytes"].append(header["jpeg_bytes"])
                got["ages"].append(1e3 * time.time() - header["render_epoch_ms"])
            elif message.type == aiohttp.WSMsgType.TEXT:
                data = json.loads(message.data)
                if data["type"] == "status":
                    got["status"] = data
                elif data["type"] == "ack":
                    got["acks"].append((data["code"], 1e3 * time.monotonic() - data["t"]))
            else:
                break
            if not sent and len(got["first"]) == cameras:
                sent = True
                pressing = asyncio.ensure_future(press(ws))  # beside the receiving: acks are read as they come
                end = min(end, time.monotonic() + 0.06 * len(presses) + settle_s)
        got["sent"] = sent
        if pressing is not None:
            await pressing
        watching.cancel()
    return got


def _wrist_poses(q_log, side: str):
    """Drake's kinematics (a plant of its own, positions set per model instance) of each logged angle vector:
    the ``{side}_wrist`` body's pose in the world."""
    from pydrake.multibody.plant import MultibodyPlant

    from drake_baxter.robot.model import add_baxter

    plant = MultibodyPlant(time_step=0.001)
    instances = add_baxter(plant)
    plant.Finalize()
    context, body = plant.CreateDefaultContext(), plant.GetBodyByName(f"{side}_wrist")
    poses = []
    for q in q_log:
        plant.SetPositions(context, instances.arms[side], q)
        poses.append(plant.EvalBodyPoseInWorld(context, body).GetAsMatrix4())
    return poses


def _listening_port(robot, tmp_path, deadline: float) -> str:
    """The port the robot-server (started by ``_cli`` as "robot") says it listens on, once it says so."""
    while "listening on 127.0.0.1:" not in (tmp_path / "robot.out").read_text():
        assert robot.poll() is None and time.monotonic() < deadline, (tmp_path / "robot.err").read_text()
        time.sleep(0.05)
    return re.search(r"listening on 127\.0\.0\.1:(\d+)", (tmp_path / "robot.out").read_text()).group(1)


@pytest.mark.slow
def test_the_operators_console_shows_the_robots_views_and_its_keys_move_the_arm_and_pan_the_head(tmp_path):
    """Nothing here needs real time: with CPU hogs beside it the robot fell 0.56 and 3.15 s behind
    and every check held (2026-12-25), and a robot behind an operator that ran to its end exits 0."""
    from tests.test_two_processes import DEADLINE_S, _cli

    scenario = ["--scenario-text", "{duration_s: 12}"]
    robot = _cli(
        ["robot-server", "--listen", "127.0.0.1:0", "--cameras", *scenario, "--out", tmp_path / "robot"],
        tmp_path,
        "robot",
    )
    operator = None
    try:
        deadline = time.monotonic() + DEADLINE_S
        port = _listening_port(robot, tmp_path, deadline)
        operator = _cli(
            [
                "operator",
                "--connect",
                f"127.0.0.1:{port}",
                "--console",
                "--input",
                "console",
                *scenario,
                "--out",
                tmp_path / "operator",
            ],
            tmp_path,
            "operator",
        )
        while "console is at " not in (tmp_path / "operator.out").read_text():
            assert operator.poll() is None, (tmp_path / "operator.err").read_text()
            assert time.monotonic() < deadline
            time.sleep(0.05)
        url = re.search(r"console is at (\S+)", (tmp_path / "operator.out").read_text()).group(1)
        # The left arm (WASD): clutch on, 15 presses of 2 mm on z; then the head 6 steps left (0.522 rad).
        presses = ["KeyF", *["KeyW"] * 15, *["ArrowLeft"] * 6]
        got = asyncio.run(_drive_console(url, presses, settle_s=3.0, budget_s=10.0))
        codes = {operator.wait(timeout=DEADLINE_S), robot.wait(timeout=DEADLINE_S)}
    finally:
        for process in (robot, operator):
            if process is not None and process.poll() is None:
                process.kill()
    assert codes == {0}, (tmp_path / "operator.err").read_text() + (tmp_path / "robot.err").read_text()
    robot_summary = json.loads((tmp_path / "robot" / "summary.json").read_text())
    operator_summary = json.loads((tmp_path / "operator" / "summary.json").read_text())
    assert got["sent"], "no view of every camera reached the console"
    # Every press read, in order within its queue: the arm keys are acked by their device's tick, the
    # head keys by the head tick, so a head press may be acked before an arm press made just before it
    # (seen with the operator's loop behind).
    acked = [code for code, _ in got["acks"]]
    for queue in (lambda code: code in HEAD_KEYS, lambda code: code not in HEAD_KEYS):
        assert [code for code in acked if queue(code)] == [code for code in presses if queue(code)], acked
    # The views changed: the left hand's as its arm rose, the head's as it turned.
    assert got["first"][1] != got["last"][1] and got["first"][2] != got["last"][2]
    assert got["status"]["head_pan_rad"] > 0.3  # the robot's head, as its views report it
    views = robot_summary["views"]
    assert views["head_target_rad"] == pytest.approx(6 * 0.087)  # the robot's head.pan_command
    assert views["head_clamped"] == 0 and robot_summary["frame_rejects"] == {}
    assert operator_summary["console"]["views_received"] == views["views_sent"] > 0
    log = np.load(tmp_path / "robot" / "log.npz")
    # Rate control: the hand's speed is the gain times the keys' offset, so how far it went depends on how
    # long the clutch stayed on (until the page closed); the undriven right hand stays put.
    moved = {
        side: np.linalg.norm(log[f"{side}/ee_pose"][:, :3] - log[f"{side}/ee_pose"][0, :3], axis=1).max()
        for side in ("left", "right")
    }
    assert moved["left"] > 0.005 and moved["right"] < 1e-4, moved
    # The operator's 3D model: its Meshcat drew the left wrist where Drake's kinematics puts it for an angle
    # vector the robot logged (the model shows the angles that came back), and it moved; the right stayed.
    assert got["model_page"] == 200
    model = {path.rsplit("/", 1)[1]: poses for path, poses in got["model"].items()}
    assert set(model) == {"left_wrist", "right_wrist"}, sorted(got["model"])
    reach = {}
    for side in ("left", "right"):
        logged = np.array([p[:3, 3] for p in _wrist_poses(log[f"{side}/state"][:, :7], side)])
        first, last = model[f"{side}_wrist"]
        reach[side] = np.linalg.norm(logged - last[:3, 3], axis=1).min(), np.linalg.norm(last[:3, 3] - first[:3, 3])
    assert reach["left"][0] < 1e-3 and reach["right"][0] < 1e-3, reach
    assert reach["left"][1] > 0.005 and reach["right"][1] < 1e-4, reach
    print(f"model: wrist to the nearest logged pose [m], its travel [m]: {reach}")
    # The wrist IR readings came as range frames: the page's last one per arm lies within the readings
    # the robot logged (its log's ir_range, at 200 Hz, not at the views' ticks; +inf, no return, reaches
    # the page as null with an empty bar).
    assert operator_summary["console"]["ranges_received"] == views["ranges_sent"] > 0
    for side in ("left", "right"):
        shown, logged = got["status"]["arms"][side], log[f"{side}/ir_range"][:, 0]
        assert shown["ir_fraction"] is not None, shown  # None: "not on the link"
        if shown["distance_m"] is None:
            assert shown["ir_fraction"] in (0.0, 1.0) and np.any(np.isinf(logged)), shown
        else:
            finite = logged[np.isfinite(logged)]
            assert finite.min() <= shown["distance_m"] <= finite.max(), (shown, finite.min(), finite.max())
    # Baxter's own safety state came as safety frames: the page's last one per arm is a state the robot logged
    # (its avoidance_state and collision_detection_state at 200 Hz).
    assert operator_summary["console"]["safety_received"] == views["safety_sent"] > 0
    for side in ("left", "right"):
        shown = got["status"]["arms"][side]["safety"]
        avoidance, detection = log[f"{side}/avoidance_state"], log[f"{side}/collision_detection_state"]
        logged = [arm_safety(a, d) for a, d in zip(avoidance, detection)]
        assert {**shown, "collision_objects": None} in [{**state, "collision_objects": None} for state in logged], (
            shown,
            logged[-1],
        )
    print(
        f"views: {views['views_sent']} in {robot_summary['duration_s']:.1f} s, "
        f"{views['view_frame_bytes'] / max(1, views['views_sent']):.0f} B a frame (unsealed); JPEG "
        f"median {np.median(got['frame_bytes']):.0f} B; frame age median {np.median(got['ages']):.0f} ms; "
        f"key ack median {np.median([latency for _, latency in got['acks']]):.0f} ms; behind real time: robot "
        f"{robot_summary['max_behind_real_time_s']:.2f} s, operator {operator_summary['max_behind_real_time_s']:.2f} s"
    )


def test_over_ros_the_robot_server_publishes_the_head_command_when_it_changes_and_reads_the_head_state():
    """(--backend ros) HeadPanPublisher sends a HeadPanCommand per change, none while holding (ratio 0);
    HeadStateReceiver gives NaN until the first HeadState, then its pan."""
    from pydrake.systems.analysis import Simulator

    from drake_baxter.ros.head_bridge import HeadPanPublisher, HeadStateReceiver
    from drake_baxter.ros.joint_bridge import Latest

    sent = []
    publisher = HeadPanPublisher(sent.append, rate_hz=100.0)
    simulator = Simulator(publisher)
    context = simulator.get_mutable_context()
    port = publisher.GetInputPort("head.pan_command")
    port.FixValue(context, [0.0, 0.0])
    simulator.AdvanceTo(0.05)
    assert sent == []  # the hold before the operator's first command
    port.FixValue(context, [0.522, 0.5])
    simulator.AdvanceTo(0.10)
    port.FixValue(context, [-0.1, 1.0])
    simulator.AdvanceTo(0.15)
    assert [(m.target, m.speed_ratio, m.enable_pan_request) for m in sent] == [(0.522, 0.5, 1), (-0.1, 1.0, 1)]
    assert sent[0]._type == "baxter_core_msgs/HeadPanCommand"

    latest = Latest()
    receiver = HeadStateReceiver(latest, rate_hz=100.0)
    simulator = Simulator(receiver)
    simulator.AdvanceTo(0.02)
    assert np.isnan(receiver.GetOutputPort("head.pan_state").Eval(simulator.get_context())[0])
    latest.put((0.3, True))
    simulator.AdvanceTo(0.04)
    assert list(receiver.GetOutputPort("head.pan_state").Eval(simulator.get_context())) == [0.3, 1.0]


@pytest.mark.slow
@pytest.mark.flaky(reruns=1, only_rerun=["machine is too busy"])
def test_over_ros_the_console_shows_fake_baxters_cameras_and_its_head_keys_reach_command_head_pan(tmp_path):
    """fake-baxter (its cameras on, as a real Baxter's), robot-server --backend ros --cameras, operator
    --console: the views are fake-baxter's /cameras/{name}/image, the head keys reach
    /robot/head/command_head_pan and the head's own /robot/head/head_state comes back in the views."""
    import signal

    from test_roscore import require_roscore

    from drake_baxter.ros.roscore import free_port, start_roscore, stop_roscore
    from tests.test_ros_end_to_end import SCENARIO, Processes, _without_safety, command

    require_roscore()
    core, _uri, env = start_roscore(tmp_path)
    processes = Processes(dict(env, PYTHONUNBUFFERED="1"), tmp_path)
    scenario = [*SCENARIO[:2], "--scenario-text", "{duration_s: 10}"]
    try:
        port = free_port()
        fake = processes.start("fake", command("fake-baxter", *_without_safety(scenario), "--duration", "120"))
        server = processes.start(
            "server",
            command(
                "robot-server",
                "--backend",
                "ros",
                "--cameras",
                *scenario,
                "--listen",
                f"127.0.0.1:{port}",
                "--wait",
                "90",
                "--out",
                str(tmp_path / "robot"),
            ),
        )
        operator = processes.start(
            "operator",
            command(
                "operator",
                "--console",
                *scenario,
                "--connect",
                f"127.0.0.1:{port}",
                "--wait",
                "90",
                "--out",
                str(tmp_path / "operator"),
            ),
        )
        deadline = time.monotonic() + 90
        while "console is at " not in processes.output("operator"):
            assert operator.poll() is None and time.monotonic() < deadline, processes.output("operator")[-2000:]
            time.sleep(0.05)
        url = re.search(r"console is at (\S+)", processes.output("operator")).group(1)
        got = asyncio.run(_drive_console(url, ["ArrowLeft"] * 6, settle_s=3.0, budget_s=9.0))
        codes = processes.wait(operator, 90), processes.wait(server, 30)
        fake.send_signal(signal.SIGINT)
        processes.wait(fake, 20)
    finally:
        processes.stop_all()
        stop_roscore(core)
    assert codes == (0, 0), processes.output("server")[-2000:] + processes.output("operator")[-2000:]
    robot_summary = json.loads((tmp_path / "robot" / "summary.json").read_text())
    # The robot-server's pacing only: fake-baxter with its cameras on warns of its first render (0.6 s at
    # t = 0.05 s in one run), before the session; its images and head state come at their own pace anyway.
    if robot_summary["max_behind_real_time_s"] > 0.5:
        pytest.fail("the machine is too busy: the robot-server fell behind real time")
    assert got["sent"], "no view of every camera reached the console"
    assert [code for code, _ in got["acks"]] == ["ArrowLeft"] * 6
    assert robot_summary["views"]["head_target_rad"] == pytest.approx(6 * 0.087)
    assert got["status"]["head_pan_rad"] > 0.3  # fake-baxter's head_state, through the robot-server's views
    assert got["first"][2] != got["last"][2]  # the head camera's view turned with it
    # The ROS station's wrist IR readings (fake-baxter's /robot/range/{side}_hand_range/state) go out
    # as range frames too: each arm's bar has a reading.
    assert robot_summary["views"]["ranges_sent"] > 0
    assert all(arm["ir_fraction"] is not None for arm in got["status"]["arms"].values()), got["status"]["arms"]
    # A real Baxter's safety state is on its own topics, not the ROS station's: none comes, the page says so.
    assert all(arm["safety"] is None for arm in got["status"]["arms"].values()), got["status"]["arms"]


@pytest.mark.slow
@pytest.mark.flaky(reruns=1, only_rerun=["machine is too busy"])
def test_the_operators_console_in_a_real_browser_shows_the_robots_views_and_pans_its_head(tmp_path):
    """headless chromium on operator --console --input console: three tiles drawn from the robot's
    views, the left hand's tile changes with the page's WASD keys, ArrowLeft pans the robot's head (the
    status reads its angle), each arm's IR reading shows, the page says what is not on the link."""
    from test_teleop_browser import require_chromium

    from tests.test_two_processes import DEADLINE_S, _cli

    require_chromium()
    scenario = ["--scenario-text", "{duration_s: 60}"]
    robot = _cli(
        ["robot-server", "--listen", "127.0.0.1:0", "--cameras", *scenario, "--out", tmp_path / "robot"],
        tmp_path,
        "robot",
    )
    operator = None
    try:
        deadline = time.monotonic() + DEADLINE_S
        port = _listening_port(robot, tmp_path, deadline)
        operator = _cli(
            ["operator", "--connect", f"127.0.0.1:{port}", "--console", "--input", "console", *scenario]
            + ["--out", tmp_path / "operator"],
            tmp_path,
            "operator",
        )
        while "console is at " not in (tmp_path / "operator.out").read_text():
            assert operator.poll() is None and time.monotonic() < deadline, (tmp_path / "operator.err").read_text()
            time.sleep(0.05)
        url = re.search(r"console is at (\S+)", (tmp_path / "operator.out").read_text()).group(1)
        failure = None
        try:
            _in_the_browser(url, tmp_path)
        except AssertionError as error:
            failure = error
    finally:
        for process in (operator, robot):
            if process is not None and process.poll() is None:
                process.send_signal(2)
        for process in (operator, robot):
            if process is not None:
                process.wait(timeout=DEADLINE_S)
    if failure is not None:
        # Judged on what the page showed; the robot's lag with chromium's software WebGL on the same 2 cores is
        # measured in docs/console.md (it fell 1.03 s behind in a CI run whose checks all passed), not tested.
        behind = json.loads((tmp_path / "robot" / "summary.json").read_text())["max_behind_real_time_s"]
        if behind > 0.5:
            pytest.fail(f"the machine is too busy: the robot fell {behind:.2f} s behind real time ({failure})")
        raise failure


def _in_the_browser(url: str, tmp_path) -> None:
    """The browser's half of the test above (its assertions: a failure is judged after the processes end)."""
    from playwright.sync_api import sync_playwright
    from test_console import _tile_pixels, _wait

    from drake_baxter.jobs.live_bench import CHROMIUM, CHROMIUM_ARGS

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(url)
            assert _wait(page, "consoleStats.frames.every((n) => n >= 1)", 60), "no view on some tile"
            assert _wait(page, "consoleStats.lastStatus !== undefined", 30)
            time.sleep(1.0)
            still = [_tile_pixels(page, i) for i in range(3)]
            assert all(tile.std() > 5.0 for tile in still), "a tile is blank"
            # The 3D model: the operator's own Meshcat, another site (a renderer process of its own), and its note.
            meshcat_src = page.evaluate("document.getElementById('model').src")
            targets = page.context.new_cdp_session(page).send("Target.getTargets")["targetInfos"]
            assert any(t["type"] == "iframe" and t["url"] == meshcat_src for t in targets), (meshcat_src, targets)
            assert "came back over the link" in page.inner_text("#model-note")
            arms_text = page.inner_text("#arms")  # the IR readings and the safety state come over the link
            assert "not on the link" not in arms_text and "avoidance" in arms_text, arms_text
            assert "WASD: " in page.inner_text("#keymap") and "stop" not in page.inner_text("#keymap")
            page.mouse.click(1100, 700)  # the panel takes the keys
            page.keyboard.press("KeyF")  # WASD's clutch: the left arm
            for _ in range(10):
                page.keyboard.press("KeyS")
            for _ in range(6):
                page.keyboard.press("ArrowLeft")
            assert _wait(page, "consoleStats.keyLatencies.length >= 17", 60), "key presses not acknowledged"
            assert _wait(page, "consoleStats.lastStatus.head_pan_rad > 0.4", 60), "the robot's head did not pan"
            time.sleep(3.0)
            moved = [np.abs(_tile_pixels(page, i) - still[i]).mean() for i in range(3)]
            assert moved[1] > 3.0 and moved[2] > 3.0, f"the left hand's or the head's tile did not change ({moved})"
            page.screenshot(path=str(tmp_path / "operator_console.png"))
            stats = page.evaluate("consoleStats")
            print(
                "key latencies [ms]",
                sorted(round(x) for x in stats["keyLatencies"]),
                "frame ages median [ms]",
                sorted(stats["frameAges"])[len(stats["frameAges"]) // 2],
                "frames per tile",
                stats["frames"],
            )
        finally:
            browser.close()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--input", "console"], "--input console reads the console's keys: add --console"),
        (["--console", "--console-port", "70000"], "--console-port 70000: must be in [0, 65535]"),
        (["--no-console-model"], "--no-console-model is an option of --console"),
    ],
)
def test_bad_operator_console_flags_are_one_line_errors_before_anything_is_written(argv, message, tmp_path):
    import subprocess
    import sys

    out = tmp_path / "operator"
    run = subprocess.run(
        [sys.executable, "-m", "drake_baxter.cli", "operator", *argv, "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 2 and message in run.stderr and "Traceback" not in run.stderr, run.stderr
    assert not out.exists()


class _Outbox(_Inbox):
    """An endpoint stand-in that also keeps what is sent."""

    def __init__(self, commands):
        super().__init__(commands)
        self.sent = []

    def send(self, frame):
        self.sent.append(frame)
        return True


def test_a_view_carries_its_renders_stamps_where_the_station_has_them_else_the_ticks():
    """A camera whose ``camera.{name}.rendered`` holds a render's (simulated time, wall ms) sends its view
    with them; one without (unconnected) or before its first render (-1) is stamped with the tick's."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.sensors import ImageRgba8U

    outbox = _Outbox([HeadCommand(1, 0.0, 0.0, 0.5)])  # the operator asks for views
    cameras = {"right_hand_camera": (32, 20), "left_hand_camera": (32, 20), "head_camera": (32, 20)}
    views = RobotViews(cameras, outbox, 20.0, 100.0)
    context = views.CreateDefaultContext()
    for k, name in enumerate(cameras):
        image = ImageRgba8U(32, 20)
        image.mutable_data[:, :, :3] = 40 * (k + 1)  # not blank: a blank frame is not sent
        views.GetInputPort(f"camera.{name}.rgb").FixValue(context, image)
    views.GetInputPort("camera.right_hand_camera.rendered").FixValue(context, [0.125, 1.5e12])
    views.GetInputPort("camera.left_hand_camera.rendered").FixValue(context, [-1.0, -1.0])
    simulator = Simulator(views, context)
    before_ms = 1e3 * time.time()
    deadline = time.monotonic() + 10.0
    while len(outbox.sent) < 3 and time.monotonic() < deadline:
        simulator.AdvanceTo(context.get_time() + 0.05)
        time.sleep(0.01)  # the encoder thread's turn
    views.close()
    sent = {view.camera: view for view in map(decode, outbox.sent)}
    assert sorted(sent) == [0, 1, 2]
    assert (sent[0].stamp, sent[0].taken_epoch_ms) == (0.125, 1.5e12)
    for index in (1, 2):  # the tick's: a multiple of the 20 Hz period, the wall clock of this run
        assert sent[index].stamp == pytest.approx(round(sent[index].stamp / 0.05) * 0.05)
        assert before_ms <= sent[index].taken_epoch_ms <= 1e3 * time.time()


class _LinkEnd:
    """An operator's link end stand-in: ``poll(kind)`` hands out what was queued for that kind, ``send``
    keeps the frames."""

    def __init__(self):
        self.queued, self.sent = {}, []

    def poll(self, kind=None, side=None):
        return self.queued.pop(kind, [])

    def send(self, frame):
        self.sent.append(frame)
        return True


class _Page:
    """A ConsoleServer stand-in: keeps each status and offer."""

    def __init__(self):
        self.statuses, self.offers, self.acks = [], [], []

    def set_run_status(self, rate, behind, head_pan_rad):
        self.statuses.append(head_pan_rad)

    def offer(self, sim_t, epoch_ms, frames, arms):
        self.offers.append((sim_t, dict(frames), arms))

    def ack(self, page_ms, code):
        self.acks.append(code)


class _Keys:
    def __init__(self, presses):
        self.presses = list(presses)

    def take(self, name):
        taken, self.presses = (self.presses, []) if name == "head" else ([], self.presses)
        return taken


def test_operator_views_show_the_links_views_ranges_and_safety_and_keep_the_newest_head_pan_as_state():
    """OperatorViews: head.pan is NaN before a view carried one, then the newest carried (a view without
    one keeps it), a discrete state; the page gets the views by camera, the IR bar and the safety state
    (null until the first safety frame); a head key goes out as a head pan frame with its ack."""
    from pydrake.systems.analysis import Simulator

    end, page = _LinkEnd(), _Page()
    views = OperatorViews(end, page, _Keys([(HEAD_KEYS[0], 5.0)]), ["right"], 10.0, 100.0)
    context = views.CreateDefaultContext()
    for name, value in (("force_W", [0.0, 0.0, 1.5]), ("clutch", [1.0]), ("gripper", [0.0])):
        views.GetInputPort(f"right.{name}").FixValue(context, value)
    simulator = Simulator(views, context)
    pan = views.GetOutputPort("head.pan")
    simulator.AdvanceTo(0.05)
    assert math.isnan(pan.Eval(context)[0]) and math.isnan(page.statuses[-1])
    assert page.offers[-1][2]["right"]["safety"] is None and math.isnan(page.offers[-1][2]["right"]["distance_m"])
    end.queued = {
        "camera": [view(1, camera=0, pan=0.3), view(2, camera=2, pan=None)],
        "range": [RangeMessage(1, 0.1, {"right": 0.25})],
        "safety": [SafetyMessage(1, 0.1, {"right": ArmSafety(True, False, 0.04, False, 2, ("torso",))})],
    }
    simulator.AdvanceTo(0.15)
    assert pan.Eval(context)[0] == 0.3 and page.statuses[-1] == 0.3
    _, frames, arms = page.offers[-1]
    assert sorted(frames) == [0, 2] and frames[2].jpeg == JPEG
    assert arms["right"]["distance_m"] == 0.25 and arms["right"]["force_W"] == [0.0, 0.0, 1.5]
    assert arms["right"]["clutch"] and not arms["right"]["gripper"]
    assert arms["right"]["safety"] == {
        "held": True, "other_arm": False, "collision_objects": ["torso"], "min_distance_m": 0.04, "impact": False,
        "impacts": 2,
    }  # fmt: skip
    end.queued = {"camera": [view(3, camera=1, pan=None)]}
    simulator.AdvanceTo(0.25)
    assert pan.Eval(context)[0] == 0.3  # a view without a pan keeps the newest
    assert views.summary()["views_received"] == 3 and views.summary()["safety_received"] == 1
    heads = [decode(frame) for frame in end.sent]
    assert page.acks == [HEAD_KEYS[0]] and heads and heads[-1].target_rad == views.head.target != 0.0


def test_the_robot_sends_its_safety_state_with_the_names_of_what_holds_each_arm():
    """RobotViews sends a safety frame per view tick with each connected arm's avoidance and detection
    state (console/tap.arm_safety) and the names on its collision_objects port; an arm whose names port
    is unconnected is held by none named."""
    from pydrake.common.value import AbstractValue
    from pydrake.systems.analysis import Simulator

    outbox = _Outbox([HeadCommand(1, 0.0, 0.0, 0.5)])  # the operator asks for views
    views = RobotViews({}, outbox, 20.0, 100.0, sides=["right", "left"])
    context = views.CreateDefaultContext()
    views.GetInputPort("right.avoidance_state").FixValue(context, [1.0, 1.0, 0.003, 12.0, 0.0])
    views.GetInputPort("right.collision_detection_state").FixValue(context, [0.0, 2.0, 0.1, 0.4])
    views.GetInputPort("right.collision_objects").FixValue(context, AbstractValue.Make(("left_wrist", "torso")))
    views.GetInputPort("left.avoidance_state").FixValue(context, [0.0, 0.0, 1e9, 0.0, 0.0])
    views.GetInputPort("left.collision_detection_state").FixValue(context, [1.0, 1.0, 0.9, 1.2])
    Simulator(views, context).AdvanceTo(0.12)
    views.close()
    frames = [decode(frame) for frame in outbox.sent]
    safety = [message for message in frames if isinstance(message, SafetyMessage)]
    assert safety and views.summary()["safety_sent"] == len(safety)
    assert safety[-1].arms == {
        "right": ArmSafety(True, True, 0.003, False, 2, ("left_wrist", "torso")),
        "left": ArmSafety(False, False, None, True, 1),
    }


def test_a_safety_state_not_on_the_link_is_null_in_the_status():
    """The operator's arms before the robot's first safety frame (or from a ROS robot): null, which the page
    shows as "safety state not on the link" (an exception here once stopped every status and frame)."""
    from drake_baxter.console.messages import status_message

    arm = {"distance_m": 0.2, "ir_fraction": 0.5, "force_W": [0.0] * 3, "clutch": False, "gripper": False}
    status = json.loads(status_message(1.0, 1.0, False, {"right": {**arm, "safety": None}}, 0.0, 0))
    assert status["arms"]["right"]["safety"] is None
