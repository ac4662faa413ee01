"""The console page's keys as live devices, and the head pan they command.

The page reads its own keydown events and sends them over its websocket (the Meshcat page's main
thread is busy drawing meshes; its keys wait for its frames). :class:`ConsoleKeys` receives them on
the server's thread and queues them per keyboard half; each :class:`ConsoleKeyboard` (one half, the
same :data:`~drake_baxter.devices.meshcat_input.KEY_MAPS` and the same DeviceReading as the Meshcat
keyboard: 2 mm and 3 degrees a press, the Omni's workspace as the range) applies its queue when the
diagram reads it, and each applied press is acknowledged to the page with the page's own timestamp.

The head pan (thesis 5.4: the head camera's "direction can be controlled by the keyboard"): the
arrow keys step :class:`HeadPan`'s target by :data:`HEAD_PAN_STEP_RAD` within the joint's limits; the
robot station's HeadPanServo (systems/head_pan.py) moves the head to it at the speed ratio (the
Baxter SDK's HeadPanCommand: target, speed ratio).
"""

from __future__ import annotations

import threading
from collections import deque

import numpy as np
from pydrake.math import RollPitchYaw

from drake_baxter.devices.live_input import DeviceReading
from drake_baxter.devices.meshcat_input import KEY_MAPS, STOP_BUTTON, SWITCH_BUTTON
from drake_baxter.devices.stylus import OMNI_WORKSPACE_HALF_EXTENTS_M
from drake_baxter.robot.baxter_spec import HEAD_PAN_LIMITS

__all__ = ["HEAD_KEYS", "HEAD_PAN_STEP_RAD", "ConsoleKeyboard", "ConsoleKeys", "HeadPan", "half_codes", "known_codes"]

#: Head pan keys: (left, right). The head turns left (+pan) on ArrowLeft.
HEAD_KEYS = ("ArrowLeft", "ArrowRight")
#: One arrow press turns the head's target this much [rad] (ours: 18 presses from centre to a limit).
HEAD_PAN_STEP_RAD = 0.087
_STEP_M, _STEP_RAD, _MAX_RAD = 0.002, np.radians(3.0), np.radians(60.0)
_AXES = ("x", "y", "z", "roll", "pitch", "yaw")
#: Keys queued but not yet read: a page flooding keys loses the oldest, it never grows memory.
_MAX_QUEUED = 256


def half_codes(half: str) -> set[str]:
    """The key codes of one keyboard half (``"WASD"`` or ``"IJKL"``)."""
    keys = KEY_MAPS[half]
    return {code for axis in _AXES for code in keys[axis]} | {keys["clutch"], keys["gripper"], keys["recentre"]}


def known_codes() -> frozenset[str]:
    """Every key code the console acts on."""
    codes = set(HEAD_KEYS) | {STOP_BUTTON[1], SWITCH_BUTTON[1]}
    for half in KEY_MAPS:
        codes |= half_codes(half)
    return frozenset(codes)


class ConsoleKeys:
    """The page's key events, queued per consumer (a keyboard half, ``"head"`` for the head's arrows,
    ``"console"`` for the switch and the stop keys). ``on_ack(page_ms, code)`` is called when a press
    is applied."""

    def __init__(self, halves, on_ack=lambda page_ms, code: None):
        self._lock = threading.Lock()
        self._queues = {name: deque(maxlen=_MAX_QUEUED) for name in [*halves, "head", "console"]}
        self._route = {code: half for half in halves for code in half_codes(half)} | dict.fromkeys(HEAD_KEYS, "head")
        self.on_ack = on_ack
        self.connected = 0  # open pages (the server counts them)

    def push(self, code: str, page_ms: float) -> None:
        """From the server's thread: a press of ``code`` (one of known_codes()) at the page's ``page_ms``."""
        with self._lock:
            self._queues[self._route.get(code, "console")].append((code, page_ms))

    def take(self, name: str) -> list[tuple[str, float]]:
        with self._lock:
            queue = self._queues[name]
            events = list(queue)
            queue.clear()
        return events


class ConsoleKeyboard:
    """One keyboard half (``"WASD"`` or ``"IJKL"``) of the console page as a live device: what
    :class:`~drake_baxter.devices.meshcat_input.KeyboardDevice` reads from Meshcat's sliders, from
    the page's websocket. No page connected: reads nothing (the guard releases the clutch)."""

    def __init__(self, keys: ConsoleKeys, half: str, switch_presses=lambda: 0):
        self.name, self.half = f"console keyboard {half}", half
        self._keys, self._switch_presses = keys, switch_presses
        self._map = KEY_MAPS[half]
        self._limits = np.concatenate([OMNI_WORKSPACE_HALF_EXTENTS_M, np.full(3, _MAX_RAD)])
        self._values = np.zeros(6)  # x, y, z [m] and roll, pitch, yaw [rad]
        self._steps = {}
        for i, axis in enumerate(_AXES):
            step = _STEP_M if i < 3 else _STEP_RAD
            self._steps[self._map[axis][0]], self._steps[self._map[axis][1]] = (i, -step), (i, step)
        self.clutch_engaged = False
        self._last: tuple | None = None

    def release(self) -> None:
        self.clutch_engaged = False

    def _apply(self, code: str) -> bool:
        """Applies one press; True when it was the gripper key."""
        if code in self._steps:
            i, step = self._steps[code]
            self._values[i] = np.clip(self._values[i] + step, -self._limits[i], self._limits[i])
        elif code == self._map["clutch"]:
            self.clutch_engaged = not self.clutch_engaged
        elif code == self._map["recentre"] and not self.clutch_engaged:
            self._values[:] = 0.0
        return code == self._map["gripper"]

    def read(self, t: float) -> DeviceReading | None:
        events = self._keys.take(self.half)
        if not self._keys.connected:
            return None
        gripper = False
        for code, page_ms in events:
            gripper |= self._apply(code)
            self._keys.on_ack(page_ms, code)
        state = (self._values.tobytes(), self.clutch_engaged, gripper, self._switch_presses())
        if self._last is not None and self._last[0] == state:
            return self._last[1]
        R = RollPitchYaw(self._values[3:]).ToRotationMatrix().matrix()
        reading = DeviceReading(self._values[:3].copy(), R, self.clutch_engaged, gripper, state[3])
        self._last = (state, reading)
        return reading


class HeadPan:
    """The head pan's command as the keys set it: ``target`` [rad] within the joint limits and
    ``speed_ratio`` in [0, 1], a HeadPanCommand for the robot station's ``head.pan_command``."""

    def __init__(self, speed_ratio: float = 0.5):
        self.target = 0.0
        self.speed_ratio = float(np.clip(speed_ratio, 0.0, 1.0))

    def step_target(self, direction: int) -> None:
        self.target = float(np.clip(self.target + direction * HEAD_PAN_STEP_RAD, *HEAD_PAN_LIMITS))

    def press(self, code: str) -> None:
        """A key press: the first of ``HEAD_KEYS`` pans left (+), the second right; any other does nothing."""
        if code in HEAD_KEYS:
            self.step_target(1 if code == HEAD_KEYS[0] else -1)

    def command(self) -> np.ndarray:
        """[target rad, speed ratio]: the value of ``head.pan_command``."""
        return np.array([self.target, self.speed_ratio])
