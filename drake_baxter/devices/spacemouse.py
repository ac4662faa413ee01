"""A 3Dconnexion SpaceMouse as a live device (``pyspacemouse``, the optional extra ``spacemouse``).

Its six axes (each in [-1, 1]) give the tip's velocity and angular rate
(:class:`~drake_baxter.devices.live_input.VelocityTip`), after a deadzone; its left button held
is the clutch, a press of its right button toggles the gripper. The puck's axes are those of the
device frame D (x right, y up, z towards the operator) once ``pyspacemouse``'s y (push forward)
and z (lift) are swapped and its rotations matched to them as below.
"""

from __future__ import annotations

import numpy as np

from drake_baxter.devices.live_input import DeviceReading, VelocityTip, apply_deadzone
from drake_baxter.errors import ConfigurationError

__all__ = ["SpaceMouseDevice", "open_spacemouse"]


def open_spacemouse(module=None):
    """Opens the first SpaceMouse; a clear error when ``pyspacemouse`` or the device is missing."""
    if module is None:
        try:
            import pyspacemouse as module
        except ImportError:
            raise ConfigurationError(
                "--input spacemouse needs pyspacemouse: pip install 'drake-baxter[spacemouse]' "
                "(and the hidapi library, e.g. apt-get install libhidapi-hidraw0)"
            ) from None
    try:
        device = module.open()
    except Exception as error:  # pyspacemouse raises whatever its HID layer raises
        raise ConfigurationError(f"--input spacemouse: cannot open a SpaceMouse: {error}") from None
    if not device:
        raise ConfigurationError(
            "--input spacemouse: no SpaceMouse found (is one plugged in, and may this user "
            "read its /dev/hidraw device?)"
        )
    return module


class SpaceMouseDevice:
    """A SpaceMouse read through ``module.read()`` (pyspacemouse's state: x, y, z, roll, pitch, yaw, buttons)."""

    name = "SpaceMouse"

    def __init__(self, module, *, deadzone: float = 0.1, tip: VelocityTip | None = None):
        self._module, self._deadzone = module, deadzone
        self._tip = tip or VelocityTip()
        self._gripper_was = False
        self.clutch_engaged = False

    def release(self) -> None:
        self.clutch_engaged = False

    def read(self, t: float) -> DeviceReading | None:
        try:
            state = self._module.read()
            axes = [float(getattr(state, name)) for name in ("x", "z", "y", "pitch", "yaw", "roll")]
            buttons = list(state.buttons)
        except Exception:  # an unplugged puck fails in its HID layer; the guard holds the arm
            return None
        if not np.all(np.isfinite(axes)):
            return None
        axes = [apply_deadzone(value, self._deadzone) for value in axes]
        # pyspacemouse: y is a push away from the user (D's -z), z a lift (D's +y).
        linear = np.array([axes[0], axes[1], -axes[2]])
        # Its pitch turns about D's x, its yaw about D's y (up), its roll about the push axis (D's -z).
        p, R = self._tip.move(t, linear, np.array([axes[3], axes[4], -axes[5]]))
        self.clutch_engaged = bool(buttons and buttons[0])
        gripper_down = len(buttons) > 1 and bool(buttons[1])
        gripper, self._gripper_was = gripper_down and not self._gripper_was, gripper_down
        return DeviceReading(p, R, self.clutch_engaged, gripper)
