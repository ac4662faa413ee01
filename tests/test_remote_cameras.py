"""A live session's cameras rendered in a process of their own (stations/camera_process.py) and held by
RemoteCameras (systems/remote_cameras.py).

References: the in-process RgbdSensor of the same scenario (stations/cameras.py without a gate, which
tests/test_cameras.py checks against the official description and the pinhole model) for what the child
draws; a stand-in renderer that records what it is asked for the system's schedule and gate.
"""

import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.model import READY_POSE
from drake_baxter.scenario import load_scenario
from drake_baxter.stations.camera_process import CameraProcess
from drake_baxter.stations.robot import make_robot_station
from drake_baxter.stations.timing import plan_timing
from drake_baxter.systems.remote_cameras import RemoteCameras

ROOT = Path(__file__).resolve().parents[1]
CAMERAS = "cameras: [{name: right_hand_camera}, {name: left_hand_camera, width: 160, height: 120}, {name: head_camera}]"


def _scenario(overlay: str = CAMERAS):
    return load_scenario(str(ROOT / "diagrams" / "task_grip_bottle.yaml"), overlay=overlay)


def _wait(condition, seconds: float = 60.0) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline, "the render process did not answer in time"
        time.sleep(0.01)


@pytest.fixture(scope="module")
def reference():
    """The in-process station of the scenario (its sensors render on this thread) and a context at a
    posed state: the arms off their ready pose, the head turned."""
    scenario = _scenario()
    station, plant, instances = make_robot_station(scenario, plan_timing(scenario))
    context = station.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    for i, side in enumerate(spec.SIDES):
        plant.SetPositions(plant_context, instances.arms[side], READY_POSE[side] + 0.15 * (i + 1))
    plant.GetJointByName("head_pan").set_angle(plant_context, -0.4)
    return scenario, station, plant, context


def _render_here(station, context, name):
    sensor = station.GetSubsystemByName(f"camera.{name}")
    return np.array(sensor.color_image_output_port().Eval(sensor.GetMyContextFromRoot(context)).data)


def test_the_child_draws_what_the_station_would_byte_for_byte(reference):
    """At the same positions the child's frames are the in-process sensors' renders, byte for byte, at
    each camera's own size; the child reports its positions' names and ends when closed."""
    scenario, station, plant, context = reference
    q = plant.GetPositions(plant.GetMyContextFromRoot(context))
    process = CameraProcess(scenario, plant.GetPositionNames())
    try:
        _wait(lambda: process.request(1.25, q, [c.name for c in scenario.cameras]))
        assert not process.request(1.3, q, ["head_camera"])  # one request at a time
        frames = []
        _wait(lambda: frames.append(process.take()) or frames[-1] is not None)
        sim_t, epoch_ms, images = frames[-1]
        assert sim_t == 1.25 and abs(epoch_ms - 1e3 * time.time()) < 60e3
        for c in scenario.cameras:
            assert images[c.name].shape == (c.height, c.width, 4)
            assert images[c.name].tobytes() == _render_here(station, context, c.name).tobytes(), c.name
        assert np.any(images["head_camera"][:, :, :3])  # not a blank frame
    finally:
        process.close()
    assert process.failed is None and process._process.poll() == 0


def test_a_child_that_dies_is_reported_once_and_the_frames_hold(reference, capsys):
    """A killed child: one warning line naming it, no more requests, nothing raised."""
    scenario, _, plant, context = reference
    process = CameraProcess(scenario, plant.GetPositionNames())
    q = plant.GetPositions(plant.GetMyContextFromRoot(context))
    try:
        _wait(lambda: process.request(0.0, q, ["head_camera"]))
        _wait(lambda: process.take() is not None)
        os.kill(process._process.pid, signal.SIGKILL)
        process._process.wait(10)
        assert not process.request(0.05, q, ["head_camera"]) and process.take() is None
        assert not process.request(0.10, q, ["head_camera"])
    finally:
        process.close()
    assert "exit code -9" in process.failed
    assert capsys.readouterr().err.count("the cameras' render process stopped") == 1


def test_positions_that_are_not_the_stations_are_refused(reference):
    scenario, _, plant, _ = reference
    process = CameraProcess(scenario, plant.GetPositionNames()[:-1])
    try:
        _wait(lambda: process.take() is None and process.failed is not None)
    finally:
        process.close()
    assert "positions are not the station's" in process.failed


class StandIn:
    """A renderer that answers each request at once with frames whose pixels are the request's count."""

    def __init__(self, sizes, busy_for: int = 0):
        self.sizes, self.busy_for = sizes, busy_for
        self.requests, self._pending, self._idle_after = [], None, 0

    def request(self, sim_t, q, names):
        if self._pending is not None or len(self.requests) < self._idle_after:
            return False
        self.requests.append((sim_t, np.array(q), list(names)))
        self._pending = (
            sim_t,
            1e3 * time.time(),
            {n: np.full((*self.sizes[n], 4), len(self.requests), np.uint8) for n in names},
        )
        return True

    def take(self):
        came, self._pending = self._pending, None
        return came


def _system(cameras, renderer, wanted=None):
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    builder = DiagramBuilder()
    state = builder.AddSystem(ConstantVectorSource(np.arange(5.0)))
    system = builder.AddSystem(RemoteCameras(cameras, 3, 2, renderer, wanted))
    builder.Connect(state.get_output_port(), system.GetInputPort("state"))
    return Simulator(builder.Build()), system


def test_each_camera_is_asked_for_at_its_own_rate_with_the_positions():
    """Cameras at 20 and 10 Hz: a request at each 20 Hz frame time, the 10 Hz camera in every other; the
    positions are q of [q; v]; a frame is held from the tick after its request (ticks at 100 Hz),
    stamped with the request's time."""
    renderer = StandIn({"fast": (4, 6), "slow": (2, 3)})
    simulator, system = _system([("fast", 6, 4, 20.0), ("slow", 3, 2, 10.0)], renderer)
    context = system.GetMyContextFromRoot(simulator.get_context())
    simulator.AdvanceTo(0.0)
    assert not system.GetOutputPort("camera.fast.rgb").Eval(context).data.any()  # blank before the first
    np.testing.assert_array_equal(system.GetOutputPort("camera.fast.rendered").Eval(context), [-1, -1])
    simulator.AdvanceTo(0.51)
    times = [round(t, 9) for t, _, _ in renderer.requests]
    assert times == [round(0.05 * k, 9) for k in range(11)]
    assert [names for _, _, names in renderer.requests] == [
        ["fast", "slow"] if k % 2 == 0 else ["fast"] for k in range(11)
    ]
    np.testing.assert_array_equal(renderer.requests[0][1], [0.0, 1.0, 2.0])
    # The frame of the request at 0.45 s (the 10th) is held since the tick at 0.46 s; 0.50's comes at 0.51.
    assert system.GetOutputPort("camera.fast.rgb").Eval(context).data[0, 0, 0] == 10
    assert system.GetOutputPort("camera.fast.rendered").Eval(context)[0] == pytest.approx(0.45)
    assert system.GetOutputPort("camera.slow.rgb").Eval(context).data[0, 0, 0] == 9  # asked for at 0.40 s


def test_a_closed_gate_asks_for_nothing_and_a_due_camera_waits_for_it():
    """wanted() false: no request, frames stay blank; opened at a tick, the cameras due since are asked
    for together then."""
    gate = {"open": False}
    renderer = StandIn({"fast": (4, 6), "slow": (2, 3)})
    simulator, system = _system([("fast", 6, 4, 20.0), ("slow", 3, 2, 10.0)], renderer, lambda: gate["open"])
    context = system.GetMyContextFromRoot(simulator.get_context())
    simulator.AdvanceTo(0.33)
    assert renderer.requests == []
    assert not system.GetOutputPort("camera.slow.rgb").Eval(context).data.any()
    gate["open"] = True
    simulator.AdvanceTo(0.335)  # the tick at 0.33 s (AdvanceTo(0.33) stopped before it): both due
    assert [(round(t, 9), names) for t, _, names in renderer.requests] == [(0.33, ["fast", "slow"])]


def test_a_gate_with_deliver_gets_each_frame_at_the_tick_it_came_back_stamped():
    """The console's gate (console/live.py FrameGate): each frame that comes back is delivered at the
    tick that takes it (the request's tick + 10 ms), its RGB view offered to the server in the hello's
    tile order with the frame's own (sim_t, epoch_ms), not at a tap's tick."""
    from drake_baxter.console.live import FrameGate

    class Server:
        def __init__(self):
            self.offers, self.clock = [], None

        def wants_frames(self):
            return True

        def offer_frames(self, frames):
            self.offers.append((round(self.clock(), 9), frames))

    server = Server()
    renderer = StandIn({"fast": (4, 6), "slow": (2, 3)})
    gate = FrameGate(server, ["slow", "fast"])  # the page's tiles: slow is tile 0
    gate.deliver(0.0, 0.0, {"head_camera": np.zeros((2, 2, 4), np.uint8)})  # no tile for it: nothing sent
    assert server.offers == []
    simulator, _ = _system([("fast", 6, 4, 20.0), ("slow", 3, 2, 10.0)], renderer, gate)
    server.clock = simulator.get_context().get_time
    before_ms = 1e3 * time.time()
    simulator.AdvanceTo(0.105)
    assert [t for t, _ in server.offers] == [0.01, 0.06]  # requested at 0 and 0.05 s, taken a tick later
    first = {index: (rgb, stamp) for index, rgb, stamp in server.offers[0][1]}
    assert set(first) == {0, 1} and first[1][0].shape == (4, 6, 3) and first[0][0].shape == (2, 3, 3)
    assert first[1][0][0, 0, 0] == 1 and first[1][1][0] == 0.0  # the first request's pixels and time
    assert before_ms <= first[1][1][1] <= 1e3 * time.time()  # rendered during the run (wall clock)
    second = server.offers[1][1]
    assert [(index, stamp[0]) for index, _, stamp in second] == [(1, pytest.approx(0.05))]  # fast only


def test_a_busy_renderer_keeps_the_cameras_due_until_it_is_free():
    """A renderer that refuses (busy) is asked again at the next tick (100 Hz) for everything due since."""

    class Busy(StandIn):
        def request(self, sim_t, q, names):
            self.calls = getattr(self, "calls", 0) + 1
            return self.calls > 3 and super().request(sim_t, q, names)

    renderer = Busy({"fast": (4, 6), "slow": (2, 3)})
    simulator, _ = _system([("fast", 6, 4, 20.0), ("slow", 3, 2, 10.0)], renderer)
    simulator.AdvanceTo(0.16)
    # Refused at 0, 0.01 and 0.02 s; at 0.03 both, then each at its own frame times.
    assert [(round(t, 9), names) for t, _, names in renderer.requests] == [
        (0.03, ["fast", "slow"]),
        (0.05, ["fast"]),
        (0.1, ["fast", "slow"]),
        (0.15, ["fast"]),
    ]


def test_a_gated_station_renders_in_the_child_and_has_no_renderer():
    """The robot station with a gate: its SceneGraph has no renderer, its frames come from the child
    (nonblank, stamped with the simulated time they show), the child ends with close()."""
    from drake_baxter.stations.cameras import RENDERER_NAME

    scenario = _scenario()
    station, plant, _ = make_robot_station(scenario, plan_timing(scenario), frame_wanted=lambda: True)
    frames = station.GetSubsystemByName("camera_frames")
    assert not station.GetSubsystemByName("scene_graph").HasRenderer(RENDERER_NAME)
    context = station.CreateDefaultContext()
    for i in range(station.num_input_ports()):
        port = station.get_input_port(i)
        if port.get_name().endswith("q_command"):
            port.FixValue(context, READY_POSE[port.get_name().split(".")[0]])
        elif port.get_name() != "head.pan_command":
            port.FixValue(context, np.zeros(port.size()))
    simulator = Simulator(station, context)
    try:
        _wait(lambda: frames.renderer.take() is None and (frames.renderer.ready or frames.renderer.failed is not None))
        t = 0.0
        while frames.renderer.frames < 3:
            t += 0.05
            simulator.AdvanceTo(t)
            time.sleep(0.02)  # the child's time to render
        simulator.AdvanceTo(t + 0.05)
        stamp = station.GetOutputPort("camera.head_camera.rendered").Eval(context)
        assert 0.0 <= stamp[0] <= t and np.any(station.GetOutputPort("camera.head_camera.rgb").Eval(context).data)
    finally:
        frames.renderer.close()
    assert frames.renderer.failed is None
