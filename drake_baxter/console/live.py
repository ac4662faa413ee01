"""LiveConsole: the console of one live session, tying the page's keys, the tap and the server.

``teleop --console`` builds one: ``devices()`` are the keyboard halves for the arms, ``frame_wanted`` the
robot station's camera gate (frames are rendered only when a page will show them), ``add_to(builder,
stations)`` wires the tap to the stations' ports, ``update(context, rate, behind)`` is called by the
live loop between slices (stop and switch keys, the run's status). The head's arrows are read at a
tick of their own (console/head_keys.py: ConsoleHeadKeys, at ``head_rate_hz``), whose output is the
robot station's ``head.pan_command`` (its HeadPanServo); the head's angle is read from ``head.pan_state``.
"""

from __future__ import annotations

from drake_baxter.console.head_keys import ConsoleHeadKeys
from drake_baxter.console.keyboard import HEAD_KEYS, ConsoleKeyboard, ConsoleKeys, known_codes
from drake_baxter.console.server import ConsoleServer
from drake_baxter.console.tap import ConsoleTap
from drake_baxter.devices.meshcat_input import KEY_MAPS, STOP_BUTTON, SWITCH_BUTTON
from drake_baxter.robot.baxter_spec import SIDES
from drake_baxter.scenario import CAMERA_NAMES, CameraConfig, validate

__all__ = ["FrameGate", "LiveConsole", "safety_hello", "scenario_with_cameras"]


def scenario_with_cameras(scenario):
    """``scenario`` with its cameras, or with the three at their defaults if it lists none (validated)."""
    import copy

    if scenario.cameras:
        return scenario
    scenario = copy.deepcopy(scenario)
    scenario.cameras = [CameraConfig(name=name) for name in CAMERA_NAMES]
    return validate(scenario)


def safety_hello(safety) -> dict:
    """What the page needs to show the arms' safety state: which parts run, the margin [m], the distance
    below which the closest pair is shown [m] (Meshcat's SafetyOverlay's), the suppressed sides.
    ``safety``: the scenario's SafetyConfig (None: both off)."""
    if safety is None:
        return {"collision_avoidance": False, "contact_safety": False}
    return {
        "collision_avoidance": bool(safety.collision_avoidance),
        "contact_safety": bool(safety.contact_safety),
        "check_body": bool(safety.check_body),
        "margin_m": float(safety.margin_m),
        "show_within_m": float(safety.margin_m + safety.influence_m),
        "suppressed": [side for side in SIDES if getattr(safety, f"suppress_{side}")],
        "suppressed_contact": [side for side in SIDES if getattr(safety, f"suppress_contact_{side}")],
    }


class FrameGate:
    """The console's gate on a live session's camera process (systems/remote_cameras.py): called, whether
    a frame rendered now would reach a page; ``deliver`` hands the frames to the server as they come back."""

    def __init__(self, server, names):
        self._server = server
        self._index = {name: i for i, name in enumerate(names)}  # the page's tiles, in the hello's order

    def __call__(self) -> bool:
        return self._server.wants_frames()

    def deliver(self, sim_t: float, epoch_ms: float, images) -> None:
        """``images``: camera name -> RGBA frame; the RGB view of each goes to the server, stamped (a
        camera the page has no tile for is not sent)."""
        index = self._index
        frames = [(index[name], rgba[:, :, :3], (sim_t, epoch_ms)) for name, rgba in images.items() if name in index]
        if frames:
            self._server.offer_frames(frames)


class LiveConsole:
    """The console for ``halves`` (keyboard halves in device order) over ``cameras`` (CameraConfigs);
    ``safety`` the scenario's SafetyConfig (what the page says of the arms' safety state)."""

    def __init__(
        self,
        cameras,
        sides,
        halves,
        *,
        meshcat_url: str,
        host: str = "127.0.0.1",
        port: int = 0,
        mounts=(),
        every_frame: bool = False,
        safety=None,
        head_rate_hz: float = 100.0,
    ):
        self.cameras, self.sides, self.halves = list(cameras), list(sides), list(halves)
        #: Render every camera frame (``teleop --console-every-frame``), not only those a page will see.
        self.every_frame = bool(every_frame)
        self.keys = ConsoleKeys(self.halves)
        #: The head's arrows at their own tick: a new one in each diagram add_to builds (a study's attempts).
        self.head_keys: ConsoleHeadKeys | None = None
        self._head_rate_hz = float(head_rate_hz)
        self.stop_requested = False
        self.switch_presses = 0
        hello = {
            "cameras": [{"name": c.name, "width": c.width, "height": c.height} for c in self.cameras],
            "sides": self.sides,
            "halves": self.halves,
            "meshcat_url": meshcat_url,
            # No halves (task --console: the simulated operator drives): only the head and stop keys act.
            "key_codes": sorted(known_codes() if self.halves else {*HEAD_KEYS, STOP_BUTTON[1]}),
            "key_map": {half: KEY_MAPS[half] for half in self.halves},
            "head_keys": list(HEAD_KEYS),
            "stop_key": STOP_BUTTON[1],
            "switch_key": SWITCH_BUTTON[1],
            "safety": safety_hello(safety),
        }
        self.server = ConsoleServer(self.keys, hello, host=host, port=port, mounts=mounts)
        self.keys.on_ack = self.server.ack
        self._second, self._rate = (0.0, 0.0), 1.0  # watch's last whole second (wall, simulated) [s] and its rate

    def start(self) -> str:
        return self.server.start()

    @property
    def frame_wanted(self):
        """The robot station's camera gate (stations/cameras.py): None (render every frame in process)
        with ``every_frame``, else a :class:`FrameGate` on the server (a page is open and ready for a
        frame; the frames reach the server as they come back)."""
        return None if self.every_frame else FrameGate(self.server, [c.name for c in self.cameras])

    @property
    def head_commands(self) -> list[list[float]]:
        """[t_s, target_rad, speed_ratio] each time the head's command changed in the last diagram
        (a replay's head_pan_commands)."""
        return [] if self.head_keys is None else self.head_keys.commands

    def devices(self) -> list[ConsoleKeyboard]:
        return [ConsoleKeyboard(self.keys, half, lambda: self.switch_presses) for half in self.halves]

    def add_to(self, builder, stations) -> None:
        """The head keys' tick, commanding the robot's ``head.pan_command``; the tap, at the fastest
        camera's rate, reading the robot's and the operator's ports; the camera frames too unless they
        render in a process of their own (they reach the server through the gate as they come back:
        FrameGate)."""
        rate = max(c.rate_hz for c in self.cameras)
        robot, operator = stations["robot"], stations["operator"]
        self.head_keys = builder.AddNamedSystem("console_head_keys", ConsoleHeadKeys(self.keys, self._head_rate_hz))
        builder.Connect(self.head_keys.GetOutputPort("pan_command"), robot.GetInputPort("head.pan_command"))
        remote = any(robot.HasOutputPort(f"camera.{c.name}.rendered") for c in self.cameras)
        tapped = [] if remote else self.cameras
        tap = builder.AddNamedSystem(
            "console_tap",
            ConsoleTap({c.name: (c.width, c.height) for c in tapped}, self.sides, rate, self.server.offer),
        )
        for c in tapped:
            builder.Connect(robot.GetOutputPort(f"camera.{c.name}.rgb"), tap.GetInputPort(f"camera.{c.name}.rgb"))
        for side in self.sides:
            for name, station in (
                ("ir_range", robot),
                ("force_W", robot),
                ("clutch", operator),
                ("gripper", operator),
                ("avoidance_state", robot),
                ("collision_detection_state", robot),
            ):
                builder.Connect(station.GetOutputPort(f"{side}.{name}"), tap.GetInputPort(f"{side}.{name}"))
            if robot.HasOutputPort(f"{side}.collision_objects"):  # the avoidance is on
                builder.Connect(
                    robot.GetOutputPort(f"{side}.collision_objects"), tap.GetInputPort(f"{side}.collision_objects")
                )

    def update(self, handles, context, rate: float, behind: bool) -> None:
        """Between slices: applies the stop and switch keys, posts the run status."""
        for code, page_ms in self.keys.take("console"):
            if code == STOP_BUTTON[1]:
                self.stop_requested = True
            elif code == SWITCH_BUTTON[1]:
                self.switch_presses += 1
            self.server.ack(page_ms, code)
        robot = handles.stations["robot"]
        angle = float(robot.GetOutputPort("head.pan_state").Eval(robot.GetMyContextFromRoot(context))[0])
        self.server.set_run_status(rate, behind, angle)

    def watch(self, handles, context, wall_s: float) -> str | None:
        """For a run paced by Drake's Simulator (``task --console``): after a step at ``wall_s`` [s since
        the run's start], ``update`` with the last whole second's real-time rate and whether the run is
        more than 0.1 s behind the wall clock; "Stop" when the page's Escape asked for it."""
        t = context.get_time()
        second_wall, second_t = self._second
        if wall_s - second_wall >= 1.0:
            self._rate, self._second = (t - second_t) / (wall_s - second_wall), (wall_s, t)
        self.update(handles, context, self._rate, wall_s - t > 0.1)
        return "Stop" if self.stop_requested else None

    def stop(self) -> None:
        self.server.stop()
