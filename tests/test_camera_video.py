"""``--record``'s camera videos (systems/video_file.py, systems/camera_video.py): MP4s decoded back with
PyAV against the rendered frames, their count and times, a replay's renders against the video, the
console's head-pan commands replayed, and a full disk or an unwritable path."""

import errno
import io
import subprocess
import sys

import numpy as np
import pytest
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_baxter.console.head_keys import ConsoleHeadKeys
from drake_baxter.console.keyboard import ConsoleKeys
from drake_baxter.errors import ConfigurationError
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.model import READY_POSE
from drake_baxter.scenario import load_scenario
from drake_baxter.stations.robot import make_robot_station
from drake_baxter.stations.teleop import build_teleop_diagram
from drake_baxter.stations.timing import plan_timing
from drake_baxter.systems.camera_video import video_path
from drake_baxter.systems.head_pan import HeadPanScript
from drake_baxter.systems.video_file import PARTIAL_SUFFIX, CameraVideoFile, VideoError, read_video

#: Largest mean absolute difference [of 255] between a decoded frame and its render: H.264 at CRF 18
#: in yuv420p (colour at half resolution) measured 1.9 to 2.5 on our renders; 4 leaves room for a busier view.
VIDEO_MAD_BOUND = 4.0
CAMERAS = "[{name: right_hand_camera}, {name: head_camera}]"


def _mad(a, b) -> float:
    return float(np.abs(np.asarray(a, dtype=float) - np.asarray(b, dtype=float)).mean())


@pytest.fixture(scope="module")
def renders():
    """Two cameras' renders at the ready pose in grip-a-bottle's scene (RGB, 200 x 320)."""
    scenario = load_scenario("diagrams/task_grip_bottle.yaml", overlay=f"cameras: {CAMERAS}")
    station, plant, instances = make_robot_station(scenario, plan_timing(scenario))
    context = station.CreateDefaultContext()
    for side in spec.SIDES:
        plant.SetPositions(plant.GetMyMutableContextFromRoot(context), instances.arms[side], READY_POSE[side])
    images = []
    for name in ("right_hand_camera", "head_camera"):
        sensor = station.GetSubsystemByName(f"camera.{name}")
        images.append(
            np.array(sensor.color_image_output_port().Eval(sensor.GetMyContextFromRoot(context)).data)[:, :, :3]
        )
    return images


def test_a_video_decodes_to_its_frames_at_their_sample_times(tmp_path, renders):
    """Each decoded frame is its render within VIDEO_MAD_BOUND, at PTS = its time, and no other frame's."""
    path = tmp_path / "a.mp4"
    video = CameraVideoFile(path, 320, 200, 20.0)
    order = [k % 2 for k in range(30)]
    for k, which in enumerate(order):
        video.add(renders[which], k / 20.0)
    assert not path.exists() and (tmp_path / ("a.mp4" + PARTIAL_SUFFIX)).exists()  # renamed only when closed
    assert video.close() == path and not (tmp_path / ("a.mp4" + PARTIAL_SUFFIX)).exists()
    frames, times, rate = read_video(path)
    assert rate == 20.0 and len(frames) == 30
    np.testing.assert_allclose(times, np.arange(30) / 20.0, atol=1e-12)
    assert _mad(renders[0], renders[1]) > 10 * VIDEO_MAD_BOUND  # the two views differ: the check can fail
    for frame, which in zip(frames, order):
        assert _mad(frame, renders[which]) <= VIDEO_MAD_BOUND


class _FullDisk(io.FileIO):
    """A file whose device fills after ``limit`` bytes."""

    limit = 30_000

    def write(self, data):
        if self.tell() + len(data) > self.limit:
            raise OSError(errno.ENOSPC, "No space left on device")
        return super().write(data)


def test_a_full_disk_is_a_clear_error_and_keeps_the_fragments_written(tmp_path):
    """ENOSPC mid-video: one VideoError naming the file and the reason; the partial file holds whole
    frames; the video's own name is never written."""
    path = tmp_path / "full.mp4"
    video = CameraVideoFile(path, 64, 48, 20.0, opener=lambda p: _FullDisk(p, "wb"))
    noise = np.random.default_rng(0).integers(0, 256, (200, 48, 64, 3), dtype=np.uint8)
    with pytest.raises(VideoError, match=r"full\.mp4: cannot write: No space left on device \(after \d+ frames"):
        for k, frame in enumerate(noise):
            video.add(frame, k / 20.0)
        video.close()
    assert not path.exists()
    frames, times, _ = read_video(str(path) + PARTIAL_SUFFIX)
    assert len(frames) >= 1 and times[0] == 0.0
    with pytest.raises(VideoError, match="already closed"):
        video.add(noise[0], 100.0)


def test_an_unwritable_path_and_an_odd_size_are_named_errors(tmp_path):
    """A video under a file (not a folder) or of an odd size: a one-line VideoError, before any frame."""
    (tmp_path / "file").write_text("x")
    with pytest.raises(VideoError, match=r"v\.mp4: cannot write: "):
        CameraVideoFile(tmp_path / "file" / "v.mp4", 64, 48, 20.0)
    with pytest.raises(VideoError, match="needs even sizes"):
        CameraVideoFile(tmp_path / "odd.mp4", 63, 48, 20.0)


def test_frames_out_of_order_or_of_another_size_are_refused(tmp_path):
    """A frame not after the previous one, or not width x height x 3: VideoError."""
    video = CameraVideoFile(tmp_path / "v.mp4", 64, 48, 10.0)
    video.add(np.zeros((48, 64, 3), np.uint8), 0.0)
    with pytest.raises(VideoError, match="not after"):
        video.add(np.zeros((48, 64, 3), np.uint8), 0.0)
    with pytest.raises(VideoError, match="a frame of"):
        video.add(np.zeros((64, 48, 3), np.uint8), 0.1)
    video.close()


def test_console_head_commands_replay_the_same_head_motion():
    """The head commands ConsoleHeadKeys records (its own tick, at the robot's command rate) played by
    HeadPanScript turn the head bit for bit as the live run did; each press is acked once, when applied."""
    scenario = load_scenario(None, overlay=f"cameras: {CAMERAS}")
    presses = {0.05: 1, 0.1: 1, 0.3: -1, 0.45: 1}  # slice end [s] -> ArrowLeft (1) / ArrowRight (-1)
    acks = []

    def run(commands=None):
        builder = DiagramBuilder()
        station, plant, instances = make_robot_station(scenario, plan_timing(scenario))
        builder.AddNamedSystem("robot", station)
        for arm in scenario.arms:  # the arms hold q0 (as stations.robot.held_robot_station)
            for port, value in (("q_command", arm.q0), ("command_age", [0.0])):
                source = builder.AddSystem(ConstantVectorSource(np.asarray(value, dtype=float)))
                builder.Connect(source.get_output_port(), station.GetInputPort(f"{arm.side}.{port}"))
        keys = ConsoleKeys(["IJKL"], on_ack=lambda page_ms, code: acks.append((page_ms, code)))
        head_keys = ConsoleHeadKeys(keys, scenario.robot.command_rate_hz)
        head = builder.AddSystem(HeadPanScript(commands) if commands is not None else head_keys)
        builder.Connect(head.get_output_port(), station.GetInputPort("head.pan_command"))
        simulator = Simulator(builder.Build())
        context = simulator.get_mutable_context()
        for arm in scenario.arms:
            plant.SetPositions(plant.GetMyMutableContextFromRoot(context), instances.arms[arm.side], arm.q0)
        pans = []
        for k in range(1, 13):
            t = 0.05 * k
            simulator.AdvanceTo(t)
            if commands is None and round(t, 9) in presses:
                keys.push("ArrowLeft" if presses[round(t, 9)] > 0 else "ArrowRight", round(t, 9))
            pans.append(plant.GetPositions(plant.GetMyContextFromRoot(context), instances.torso).copy())
        return np.array(pans), head_keys.commands

    live, commands = run()
    assert [page_ms for page_ms, _ in acks] == sorted(presses)  # each press acked once, in order
    assert len(commands) == 5 and commands[0] == [0.0, 0.0, 0.5]
    # A press pushed at a slice's end is applied at the tick there (the slice ends on one) or the next.
    assert all(t < commands[1 + i][0] <= t + 0.01 + 1e-9 for i, t in enumerate(sorted(presses)))
    replayed, _ = run(commands)
    assert np.ptp(live, axis=0).max() > 0.1  # the head did turn
    np.testing.assert_array_equal(replayed, live)


def test_bad_head_pan_commands_are_named_errors():
    """Past the limit, a speed ratio over 1, times going back, a malformed row: ConfigurationError."""
    for rows, what in (
        ("[[0, 2.0, 0.5]]", "past head_pan's limits"),
        ("[[0, 0.1, 1.5]]", "speed ratio"),
        ("[[0.5, 0.1, 0.5], [0.2, 0, 0.5]]", "after the previous"),
        ("[[0, 0.1]]", "must be"),
        ("[[0, .nan, 0.5]]", "head_pan_commands"),
    ):
        with pytest.raises(ConfigurationError, match=what):
            load_scenario(None, overlay=f"head_pan_commands: {rows}")


@pytest.mark.slow
def test_teleop_record_keeps_one_video_per_camera_and_a_replay_renders_its_frames(tmp_path):
    """teleop --record with two cameras and a head-pan script: one MP4 per camera beside the recording,
    duration x rate frames at the sample times; replay.yaml's run renders each frame within the bound."""
    duration, rate = 1.5, 20.0
    record = tmp_path / "session.rec"
    overlay = f"{{cameras: {CAMERAS}, head_pan_commands: [[0.2, 0.6, 1.0], [0.9, -0.3, 1.0]]}}"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "drake_baxter.cli",
            "teleop",
            "--input",
            "script",
            "--arms",
            "both",
            "--duration",
            str(duration),
            "--port",
            "0",
            "--record",
            str(record),
            "--out",
            str(tmp_path / "out"),
            "--scenario-text",
            overlay,
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    videos = {name: read_video(video_path(record, name)) for name in ("right_hand_camera", "head_camera")}
    for frames, times, video_rate in videos.values():
        assert video_rate == rate and len(frames) == round(duration * rate)
        np.testing.assert_allclose(times, np.arange(len(frames)) / rate, atol=1e-12)
    replay = load_scenario(tmp_path / "out" / "replay.yaml")
    assert replay.head_pan_commands == [[0.2, 0.6, 1.0], [0.9, -0.3, 1.0]]
    handles = build_teleop_diagram(replay, log=False)
    simulator = Simulator(handles.diagram)
    ApplySimulatorConfig(replay.simulator, simulator)
    context = simulator.get_mutable_context()
    handles.set_initial_state(context)
    simulator.Initialize()
    robot = handles.stations["robot"]
    worst = {}
    for k in range(round(duration * rate)):
        simulator.AdvanceTo(k / rate)  # the state at the sample time, before its updates: what the hold samples
        for name, (frames, _, _) in videos.items():
            sensor = robot.GetSubsystemByName(f"camera.{name}")
            render = np.array(sensor.color_image_output_port().Eval(sensor.GetMyContextFromRoot(context)).data)
            worst[name] = max(worst.get(name, 0.0), _mad(frames[k], render[:, :, :3]))
            if name == "head_camera" and k in (4, 18):  # the frame is this instant's, not its neighbour's
                assert _mad(frames[k + 4], render[:, :, :3]) > _mad(frames[k], render[:, :, :3])
    print("largest mean absolute difference, video against the replay renders:", worst)
    assert max(worst.values()) <= VIDEO_MAD_BOUND, worst
