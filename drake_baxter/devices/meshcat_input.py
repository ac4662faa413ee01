"""The Meshcat page as input devices: keyboard halves and a gamepad, each a live device.

Keyboard: each half of the keyboard is one virtual Omni. Its tip position and orientation are six
Meshcat sliders bound to keys (the page moves a slider one step per key press, and a held key
repeats), so the tip stops at the workspace edge as the real device's does: the slider's range is
the Omni's 160 x 120 x 70 mm workspace. The clutch (button 1) is a key that toggles it (a browser
page sees key presses, not a held key, for a Meshcat button); the gripper (button 2) a key whose
press toggles the gripper; re-centre a key that puts the tip back to the middle while the clutch
is released. The slider and button names carry their keys: the page's control panel is the key map
(:data:`KEY_MAPS` is the same table, also printed by ``teleop``).

Units at this edge: the sliders show millimetres and degrees; readings are metres and radians.

Gamepad (``Meshcat.GetGamepad()``, the W3C standard layout): sticks give the tip's velocity
(:class:`~drake_baxter.devices.live_input.VelocityTip`) after a deadzone; a trigger held is the
clutch, a face button the gripper. No pad, or a pad that disappears, reads as nothing (the guard
then releases the clutch). See :data:`GAMEPAD_MAPS`.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.math import RollPitchYaw

from drake_baxter.devices.live_input import DeviceReading, VelocityTip, apply_deadzone
from drake_baxter.devices.stylus import OMNI_WORKSPACE_HALF_EXTENTS_M

__all__ = [
    "GAMEPAD_MAPS",
    "KEY_MAPS",
    "STOP_BUTTON",
    "SWITCH_BUTTON",
    "GamepadDevice",
    "KeyboardDevice",
    "key_map_text",
]

#: Per keyboard half: (decrement key, increment key) of x (right), y (up), z (towards the operator)
#: in the device frame, and of roll, pitch, yaw; then the clutch, gripper and re-centre keys.
KEY_MAPS = {
    "WASD": {
        "x": ("KeyA", "KeyD"),
        "y": ("KeyQ", "KeyE"),
        "z": ("KeyW", "KeyS"),
        "roll": ("Digit1", "Digit2"),
        "pitch": ("Digit3", "Digit4"),
        "yaw": ("Digit5", "Digit6"),
        "clutch": "KeyF",
        "gripper": "KeyG",
        "recentre": "KeyR",
    },
    "IJKL": {
        "x": ("KeyJ", "KeyL"),
        "y": ("KeyU", "KeyO"),
        "z": ("KeyI", "KeyK"),
        "roll": ("Digit7", "Digit8"),
        "pitch": ("Digit9", "Digit0"),
        "yaw": ("Minus", "Equal"),
        "clutch": "Semicolon",
        "gripper": "KeyH",
        "recentre": "KeyP",
    },
}
STOP_BUTTON = ("Stop", "Escape")
SWITCH_BUTTON = ("Switch arm", "KeyT")
#: Slider steps: 2 mm and 3 degrees per key press; the rotation range [deg].
_STEP_MM, _STEP_DEG, _MAX_DEG = 2.0, 3.0, 60.0
_AXES = ("x", "y", "z", "roll", "pitch", "yaw")


def _key(code: str) -> str:
    return code.removeprefix("Key").removeprefix("Digit")


def _slider_name(half: str, axis: str) -> str:
    """The slider's label: short enough for the control panel, with its keys and unit."""
    dec, inc = KEY_MAPS[half][axis]
    unit = "mm" if axis in "xyz" else "°"
    return f"{half} {axis} {_key(dec)}/{_key(inc)} {unit}"


def key_map_text(halves) -> str:
    """The key map of ``halves`` as lines of text."""
    lines = []
    for half in halves:
        keys = KEY_MAPS[half]
        moves = ", ".join(f"{axis} {_key(keys[axis][0])}/{_key(keys[axis][1])}" for axis in _AXES)
        lines.append(
            f"  {half}: {moves}; clutch {_key(keys['clutch'])}, gripper {_key(keys['gripper'])}, "
            f"re-centre {_key(keys['recentre'])}"
        )
    return "\n".join(lines + [f"  {SWITCH_BUTTON[0].lower()} {_key(SWITCH_BUTTON[1])}, stop Esc"])


class Clicks:
    """New clicks of a Meshcat button since the last call."""

    def __init__(self, meshcat, name: str, keycode: str):
        self._meshcat, self._name = meshcat, name
        meshcat.AddButton(name, keycode)
        self._seen = 0

    def new(self) -> int:
        clicks = self._meshcat.GetButtonClicks(self._name)
        fresh, self._seen = clicks - self._seen, clicks
        return max(fresh, 0)


class KeyboardDevice:
    """One keyboard half (``"WASD"`` or ``"IJKL"``) of the Meshcat page as a live device.

    It reads nothing while no page is connected (``connected``, default: Meshcat's count of open
    pages; a test that injects the page's messages passes its own)."""

    def __init__(self, meshcat, half: str, *, switch: Clicks | None = None, connected=None):
        self.name, self.half = f"keyboard {half}", half
        self._meshcat = meshcat
        self._connected = connected or (lambda: meshcat.GetNumActiveConnections() > 0)
        keys = KEY_MAPS[half]
        limits_mm = 1000.0 * OMNI_WORKSPACE_HALF_EXTENTS_M
        for i, axis in enumerate(_AXES):
            limit, step = (limits_mm[i], _STEP_MM) if i < 3 else (_MAX_DEG, _STEP_DEG)
            meshcat.AddSlider(
                _slider_name(half, axis),
                -limit,
                limit,
                step,
                0.0,
                decrement_keycode=keys[axis][0],
                increment_keycode=keys[axis][1],
            )
        self._clutch_clicks = Clicks(meshcat, f"{half} clutch {_key(keys['clutch'])}", keys["clutch"])
        self._gripper_clicks = Clicks(meshcat, f"{half} gripper {_key(keys['gripper'])}", keys["gripper"])
        self._recentre_clicks = Clicks(meshcat, f"{half} re-centre {_key(keys['recentre'])}", keys["recentre"])
        self._switch = switch
        self._switch_presses = 0
        self.clutch_engaged = False
        self._sliders = [_slider_name(half, axis) for axis in _AXES]
        self._last: tuple[list, DeviceReading] | None = None  # the slider values and the reading they gave

    def release(self) -> None:
        self.clutch_engaged = False

    def read(self, t: float) -> DeviceReading | None:
        """The tip from the sliders and the buttons' new clicks; the same reading object as last time
        while nothing changed (a key press is rare next to 1000 ticks a second)."""
        if not self._connected():
            self._clutch_clicks.new()  # clicks without a page (none) or from before a reconnect: dropped
            return None
        if self._clutch_clicks.new() % 2:
            self.clutch_engaged = not self.clutch_engaged
        if self._recentre_clicks.new() and not self.clutch_engaged:
            for name in self._sliders:
                self._meshcat.SetSliderValue(name, 0.0)
        if self._switch is not None:
            self._switch_presses += self._switch.new()
        values = [self._meshcat.GetSliderValue(name) for name in self._sliders]
        gripper = self._gripper_clicks.new() > 0
        state = [values, self.clutch_engaged, gripper, self._switch_presses]
        if self._last is not None and self._last[0] == state:
            return self._last[1]
        # The page keeps a slider inside its range, a forged message need not: clamp here too.
        p = np.clip(np.array(values[:3]) / 1000.0, -OMNI_WORKSPACE_HALF_EXTENTS_M, OMNI_WORKSPACE_HALF_EXTENTS_M)
        R = RollPitchYaw(np.radians(np.clip(values[3:], -_MAX_DEG, _MAX_DEG))).ToRotationMatrix().matrix()
        reading = DeviceReading(p, R, self.clutch_engaged, gripper, self._switch_presses)
        self._last = (state, reading)
        return reading


#: Gamepad roles: axes (index, sign) of the tip's x, y, z velocity and roll, pitch, yaw rates
#: (None: not driven), with buttons given as ("button", index_minus, index_plus); then the clutch
#: button (held), the gripper button (pressed) and the switch button (pressed). W3C standard layout:
#: axes 0/1 left stick x/y (down +), 2/3 right stick; buttons 0 A, 1 B, 2 X, 3 Y, 4 LB, 5 RB,
#: 6 LT, 7 RT, 12-15 d-pad up, down, left, right.
GAMEPAD_MAPS = {
    "single": {
        "x": (0, 1.0),
        "y": (3, -1.0),
        "z": (1, 1.0),
        "roll": ("button", 14, 15),
        "pitch": ("button", 13, 12),
        "yaw": (2, -1.0),
        "clutch": 7,
        "gripper": 0,
        "switch": 3,
    },
    "left": {
        "x": (0, 1.0),
        "y": ("button", 13, 12),
        "z": (1, 1.0),
        "roll": None,
        "pitch": None,
        "yaw": None,
        "clutch": 6,
        "gripper": 2,
        "switch": None,
    },
    "right": {
        "x": (2, 1.0),
        "y": ("button", 0, 3),
        "z": (3, 1.0),
        "roll": None,
        "pitch": None,
        "yaw": None,
        "clutch": 7,
        "gripper": 1,
        "switch": None,
    },
}
#: A trigger or button counts as held above this value.
_PRESSED = 0.5


class GamepadDevice:
    """The page's gamepad (``Meshcat.GetGamepad()``) in one role of :data:`GAMEPAD_MAPS`."""

    def __init__(self, meshcat, role: str = "single", *, deadzone: float = 0.15, tip: VelocityTip | None = None):
        self.name = f"gamepad ({role})"
        self._meshcat, self._map, self._deadzone = meshcat, GAMEPAD_MAPS[role], deadzone
        self._tip = tip or VelocityTip()
        self._previous: dict[int, bool] = {}
        self._switch_presses = 0
        self.clutch_engaged = False

    def release(self) -> None:
        self.clutch_engaged = False

    def _button(self, buttons, index) -> bool:
        return (
            index is not None and index < len(buttons) and math.isfinite(buttons[index]) and buttons[index] > _PRESSED
        )

    def _pressed(self, buttons, index) -> bool:
        """True on the tick the button goes down."""
        down = self._button(buttons, index)
        was = self._previous.get(index, False)
        self._previous[index] = down
        return down and not was

    def _axis(self, axes, buttons, spec) -> float:
        if spec is None:
            return 0.0
        if spec[0] == "button":
            return float(self._button(buttons, spec[2])) - float(self._button(buttons, spec[1]))
        index, sign = spec
        return sign * apply_deadzone(axes[index], self._deadzone) if index < len(axes) else 0.0

    def read(self, t: float) -> DeviceReading | None:
        pad = self._meshcat.GetGamepad()
        if pad.index is None or not pad.axes:  # no pad, or one that reads nothing any more
            self._previous.clear()
            return None
        axes, buttons = list(pad.axes), list(pad.button_values)
        linear = np.array([self._axis(axes, buttons, self._map[a]) for a in ("x", "y", "z")])
        angular = np.array([self._axis(axes, buttons, self._map[a]) for a in ("roll", "pitch", "yaw")])
        p, R = self._tip.move(t, linear, angular)
        self.clutch_engaged = self._button(buttons, self._map["clutch"])
        gripper = self._pressed(buttons, self._map["gripper"])
        if self._pressed(buttons, self._map["switch"]):
            self._switch_presses += 1
        return DeviceReading(p, R, self.clutch_engaged, gripper, self._switch_presses)
