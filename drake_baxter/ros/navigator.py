"""A fake Baxter's navigators as the Baxter SDK's ``Navigator`` (baxter_interface/navigator.py) reads them.

Baxter has four navigators (``left``, ``right`` on the arms, ``torso_left``, ``torso_right``): three
buttons (0: the wheel pressed, "OK"; 1: above the wheel, "back"; 2: below it, "Rethink"), a wheel
(0 .. 255, wrapping) and two lights (inner, outer). The SDK reads:

- ``/robot/navigators/{id}_navigator/state`` (baxter_core_msgs/NavigatorState): the buttons, wheel
  and lights; the SDK's Navigator signals each change it sees between two messages;
- ``/robot/digital_io/{id}_{inner,outer}_light/state`` (DigitalIOState, an output): the Navigator
  waits 2 s for each; ``/robot/digital_io/command`` (DigitalOutputCommand) switches a light.

On a real Baxter the buttons and wheel are hardware, so the state topic is the robot's to publish.
A simulated robot has no hands on it: fake-baxter takes the buttons and the wheel from a topic of
its own, ``/fake_baxter/navigators/{id}_navigator/buttons`` (a NavigatorState of which only
``buttons`` (3) and ``wheel`` are read), the simulator's stand-in for a person's finger, and
publishes the state as Baxter does. A message with another count of buttons, or a light command
for an output we do not have, is refused and counted. Button names (``ok``, ``back``, ``show``), the
light names and the state rate are ours.
"""

from __future__ import annotations

import threading

from pydrake.systems.framework import EventStatus, LeafSystem

from drake_baxter.ros.messages import RejectCounter, RosMessageError, message_class
from drake_baxter.validation import positive_finite

__all__ = [
    "BUTTON_NAMES",
    "DIGITAL_OUTPUT_TOPIC",
    "LIGHT_NAMES",
    "NAVIGATORS",
    "NAVIGATOR_RATE_HZ",
    "NavigatorBoard",
    "NavigatorStatePublisher",
    "add_navigators",
    "light_name",
    "light_state_topic",
    "navigator_input_topic",
    "navigator_state_topic",
]

NAVIGATORS = ("left", "right", "torso_left", "torso_right")
BUTTON_NAMES = ("ok", "back", "show")
LIGHT_NAMES = ("inner", "outer")
DIGITAL_OUTPUT_TOPIC = "/robot/digital_io/command"
#: The navigators' and lights' state rate (ours) [Hz].
NAVIGATOR_RATE_HZ = 20.0


def _check_id(navigator: str) -> str:
    if navigator not in NAVIGATORS:
        raise ValueError(f"navigator must be one of {NAVIGATORS}, got {navigator!r}")
    return navigator


def navigator_state_topic(navigator: str) -> str:
    return f"/robot/navigators/{_check_id(navigator)}_navigator/state"


def navigator_input_topic(navigator: str) -> str:
    """fake-baxter's own input: where a test (or a person at a keyboard) presses the buttons."""
    return f"/fake_baxter/navigators/{_check_id(navigator)}_navigator/buttons"


def light_name(navigator: str, light: str) -> str:
    """The digital output of a navigator's light, e.g. ``right_inner_light``."""
    if light not in LIGHT_NAMES:
        raise ValueError(f"light must be one of {LIGHT_NAMES}, got {light!r}")
    return f"{_check_id(navigator)}_{light}_light"


def light_state_topic(navigator: str, light: str) -> str:
    return f"/robot/digital_io/{light_name(navigator, light)}/state"


class NavigatorBoard(RejectCounter):
    """The four navigators' buttons, wheels and lights, set by the input and light-command callbacks
    (thread safe); refusals counted by reason."""

    def __init__(self):
        super().__init__()
        self._lock = threading.Lock()
        self._buttons = {navigator: (False,) * len(BUTTON_NAMES) for navigator in NAVIGATORS}
        self._wheel = dict.fromkeys(NAVIGATORS, 0)
        self._lights = {light_name(n, light): False for n in NAVIGATORS for light in LIGHT_NAMES}

    def press(self, navigator: str, message) -> None:
        """A NavigatorState on ``navigator``'s input topic: its buttons (3) and wheel become the state."""

        def check(msg):
            buttons = tuple(bool(value) for value in msg.buttons)
            if len(buttons) != len(BUTTON_NAMES):
                raise RosMessageError("wrong_count", f"a navigator has {len(BUTTON_NAMES)} buttons, got {len(buttons)}")
            return buttons, int(msg.wheel) % 256

        with self._lock:
            checked = self._guard(check, message)
            if checked is not None:
                self._buttons[navigator], self._wheel[navigator] = checked

    def command_light(self, message) -> None:
        """A DigitalOutputCommand: sets one of the navigators' lights."""

        def check(msg):
            if msg.name not in self._lights:
                raise RosMessageError(
                    "unknown_output", f"no digital output {msg.name!r} (ours: the navigators' lights only)"
                )
            return msg.name, bool(msg.value)

        with self._lock:
            checked = self._guard(check, message)
            if checked is not None:
                self._lights[checked[0]] = checked[1]

    def state(self, navigator: str) -> tuple[tuple[bool, ...], int, tuple[bool, ...]]:
        """(buttons, wheel, lights (inner, outer)) of one navigator now."""
        with self._lock:
            return (
                self._buttons[navigator],
                self._wheel[navigator],
                tuple(self._lights[light_name(navigator, light)] for light in LIGHT_NAMES),
            )


class NavigatorStatePublisher(LeafSystem):
    """Each navigator's NavigatorState and its lights' DigitalIOStates at ``rate_hz``;
    ``publish(topic, message)`` sends."""

    def __init__(self, board: NavigatorBoard, publish, *, rate_hz: float):
        super().__init__()
        self._board, self._publish = board, publish
        self.DeclarePeriodicPublishEvent(1.0 / positive_finite(rate_hz, "rate_hz"), 0.0, self._send)

    def _send(self, context):
        NavigatorState = message_class("baxter_core_msgs/NavigatorState")
        DigitalIOState = message_class("baxter_core_msgs/DigitalIOState")
        for navigator in NAVIGATORS:
            buttons, wheel, lights = self._board.state(navigator)
            self._publish(
                navigator_state_topic(navigator),
                NavigatorState(
                    button_names=list(BUTTON_NAMES),
                    buttons=list(buttons),
                    wheel=wheel,
                    light_names=list(LIGHT_NAMES),
                    lights=list(lights),
                ),
            )
            for light, on in zip(LIGHT_NAMES, lights):
                self._publish(
                    light_state_topic(navigator, light),
                    DigitalIOState(state=DigitalIOState.ON if on else DigitalIOState.OFF, isInputOnly=False),
                )
        return EventStatus.Succeeded()


def add_navigators(builder, rospy, *, rate_hz: float = NAVIGATOR_RATE_HZ, queue_size: int = 10) -> NavigatorBoard:
    """Subscribes the navigators' inputs and light commands, adds their NavigatorStatePublisher
    (named ``navigator_states``) to ``builder``; returns the board."""
    board = NavigatorBoard()
    NavigatorState = message_class("baxter_core_msgs/NavigatorState")
    DigitalIOState = message_class("baxter_core_msgs/DigitalIOState")
    for navigator in NAVIGATORS:
        rospy.Subscriber(
            navigator_input_topic(navigator),
            NavigatorState,
            lambda message, n=navigator: board.press(n, message),
            queue_size=queue_size,
        )
    rospy.Subscriber(
        DIGITAL_OUTPUT_TOPIC,
        message_class("baxter_core_msgs/DigitalOutputCommand"),
        board.command_light,
        queue_size=queue_size,
    )
    publishers = {
        navigator_state_topic(n): rospy.Publisher(navigator_state_topic(n), NavigatorState, queue_size=queue_size)
        for n in NAVIGATORS
    }
    publishers.update(
        {
            light_state_topic(n, light): rospy.Publisher(
                light_state_topic(n, light), DigitalIOState, queue_size=queue_size
            )
            for n in NAVIGATORS
            for light in LIGHT_NAMES
        }
    )
    builder.AddNamedSystem(
        "navigator_states",
        NavigatorStatePublisher(board, lambda topic, message: publishers[topic].publish(message), rate_hz=rate_hz),
    )
    return board
