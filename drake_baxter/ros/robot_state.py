"""A fake Baxter's state and its switches, as the Baxter SDK's ``RobotEnable`` (baxter_interface/robot_enable.py)
uses them.

- ``/robot/state`` (baxter_core_msgs/AssemblyState): ready, enabled, stopped, error, e-stop button
  and source, published by :class:`RobotStatePublisher`.
- ``robot/set_super_enable`` (std_msgs/Bool): true enables, false disables; enabling a stopped robot
  is refused ("stopped": the SDK's ``enable()`` resets it first).
- ``robot/set_super_reset`` (std_msgs/Empty): clears a stop; the robot is then disabled.
- ``robot/set_super_stop`` (std_msgs/Empty): the e-stop as the SDK's ``stop()`` asserts it (source
  "unknown", as a non-button stop reports); the robot is disabled and stopped.

Our fake starts enabled (so the robot-server drives it without an enable step; a real Baxter boots
disabled). A disabled robot refuses joint commands and holds where it is (Baxter's arms go limp
instead: holding is ours, the safe side for a simulator).
"""

from __future__ import annotations

import threading

from pydrake.systems.framework import EventStatus, LeafSystem

from drake_baxter.ros.messages import RejectCounter, RosMessageError, message_class
from drake_baxter.validation import positive_finite

__all__ = ["STATE_TOPIC", "RobotStatePublisher", "RobotSwitches"]

STATE_TOPIC = "/robot/state"
#: AssemblyState's e-stop constants: button unknown, source unknown (a stop that is no button press).
_ESTOP_BUTTON_UNKNOWN, _ESTOP_SOURCE_UNKNOWN = 2, 2


class RobotSwitches(RejectCounter):
    """enabled / stopped, switched by the three topics' callbacks (thread safe); refusals counted."""

    def __init__(self, enabled: bool = True):
        super().__init__()
        self._lock = threading.Lock()
        self._enabled, self._stopped = bool(enabled), False

    def enabled(self) -> bool:
        """Whether the robot takes commands (enabled and not stopped)."""
        with self._lock:
            return self._enabled and not self._stopped

    def snapshot(self) -> tuple[bool, bool]:
        with self._lock:
            return self._enabled, self._stopped

    def _enable(self, message) -> bool:
        if not isinstance(message.data, bool):
            raise RosMessageError("bad_value", f"set_super_enable takes a Bool, got {message.data!r}")
        if message.data and self._stopped:
            raise RosMessageError("stopped", "a stopped robot must be reset before it is enabled")
        self._enabled = message.data
        return True

    def set_enable(self, message) -> None:
        with self._lock:
            self._guard(self._enable, message)

    def reset(self, _message) -> None:
        with self._lock:
            self._stopped, self._enabled = False, False
            self.accepted += 1

    def stop(self, _message) -> None:
        with self._lock:
            self._stopped, self._enabled = True, False
            self.accepted += 1

    def message(self):
        """The AssemblyState now."""
        enabled, stopped = self.snapshot()
        return message_class("baxter_core_msgs/AssemblyState")(
            ready=enabled and not stopped,
            enabled=enabled,
            stopped=stopped,
            error=False,
            estop_button=_ESTOP_BUTTON_UNKNOWN if stopped else 0,
            estop_source=_ESTOP_SOURCE_UNKNOWN if stopped else 0,
        )


class RobotStatePublisher(LeafSystem):
    """``/robot/state`` at ``rate_hz``: ``publish(switches.message())``."""

    def __init__(self, switches: RobotSwitches, publish, *, rate_hz: float):
        super().__init__()
        self._switches, self._publish = switches, publish
        self.DeclarePeriodicPublishEvent(1.0 / positive_finite(rate_hz, "rate_hz"), 0.0, self._send)

    def _send(self, context):
        self._publish(self._switches.message())
        return EventStatus.Succeeded()
