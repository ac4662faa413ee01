"""Live input behind the stylus contract: a device reading, its guard, and velocity-driven tips.

An input backend (the Meshcat keyboard or gamepad, a SpaceMouse) is a *device*: anything with
``read(t) -> DeviceReading | None``, called at the Omni's device ticks ``t`` [s] (simulated time,
which a live run paces to the wall clock). ``None`` means the device gave nothing this tick (no
browser connected, the pad unplugged, a failed read). :class:`LiveStylus` turns a device into a
:class:`~drake_baxter.devices.stylus.Stylus` that never hands the HapticSource anything
non-finite, and that releases the clutch once the device has given no valid reading for longer
than the command timeout (so the arm holds), saying so once on stderr.

A LiveStylus reads the device once per tick and gives that sample to every caller of the tick, so
one device can feed two arms (the mirror, coupled and switch modes,
:mod:`drake_baxter.devices.arm_modes`). It also offers ``sample_many`` with ``live = True``: the
HapticSource then samples it in batches of the ticks the simulation has reached, when an output first
needs them (a planner's commit, a log sample: every few milliseconds), which lets the planner batch
its ticks as it does for a script (three times the speed of a tick-by-tick device) at the cost of up
to one planner commit period (10 ms at Baxter's 100 Hz) of input latency.
"""

from __future__ import annotations

import sys
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from pydrake.math import RollPitchYaw

from drake_baxter.devices.stylus import OMNI_WORKSPACE_HALF_EXTENTS_M, StylusSample
from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.haptics import validated_rotation
from drake_baxter.validation import positive_finite

__all__ = ["DeviceReading", "LiveStylus", "VelocityTip", "apply_deadzone", "stack_samples"]

#: Ticks a LiveStylus remembers, so that every arm reading a tick gets the same sample.
_CACHED_TICKS = 4096


@dataclass(frozen=True)
class DeviceReading:
    """One tick of a live device: the tip pose in the Omni's device frame D, the buttons.

    ``switch_presses`` counts the presses so far of the key that moves a single device to the
    other arm (the switch mode)."""

    p_DS_D: np.ndarray
    R_DS: np.ndarray
    clutch: bool = False
    button2: bool = False
    switch_presses: int = 0


def stack_samples(samples) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Stylus samples as ``sample_many`` returns them: ``(p (n, 3), R (n, 3, 3), button1 (n,), button2 (n,))``."""
    return (
        np.array([s.p_DS_D for s in samples]).reshape(-1, 3),
        np.array([s.R_DS for s in samples]).reshape(-1, 3, 3),
        np.array([s.button1 for s in samples], dtype=bool),
        np.array([s.button2 for s in samples], dtype=bool),
    )


def apply_deadzone(value: float, deadzone: float) -> float:
    """A stick axis in [-1, 1] with ``|value| <= deadzone`` read as 0 and the rest rescaled to [-1, 1]."""
    if not np.isfinite(value):
        return 0.0
    value = float(np.clip(value, -1.0, 1.0))
    magnitude = abs(value)
    if magnitude <= deadzone:
        return 0.0
    return float(np.copysign((magnitude - deadzone) / (1.0 - deadzone), value))


class VelocityTip:
    """A virtual stylus tip moved by velocities (sticks, a SpaceMouse), kept inside the Omni's
    workspace: at the edge it stops, as the real device's arm does."""

    def __init__(self, max_speed_m_s: float = 0.1, max_rate_rad_s: float = 1.0, max_angle_rad: float = 1.0):
        self.max_speed = positive_finite(max_speed_m_s, "max_speed_m_s")
        self.max_rate = positive_finite(max_rate_rad_s, "max_rate_rad_s")
        self.max_angle = positive_finite(max_angle_rad, "max_angle_rad")
        self.p = np.zeros(3)
        self.rpy = np.zeros(3)
        self._t: float | None = None

    def move(self, t: float, linear: np.ndarray, angular: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advances the tip to time ``t`` [s] at ``linear`` (3, in [-1, 1] of the top speed) and
        ``angular`` (roll, pitch, yaw rates, in [-1, 1]); returns ``(p_DS_D, R_DS)``."""
        dt = 0.0 if self._t is None else max(0.0, t - self._t)
        self._t = t
        self.p = np.clip(
            self.p + self.max_speed * dt * np.clip(linear, -1, 1),
            -OMNI_WORKSPACE_HALF_EXTENTS_M,
            OMNI_WORKSPACE_HALF_EXTENTS_M,
        )
        self.rpy = np.clip(self.rpy + self.max_rate * dt * np.clip(angular, -1, 1), -self.max_angle, self.max_angle)
        return self.p.copy(), RollPitchYaw(self.rpy).ToRotationMatrix().matrix()

    def recentre(self) -> None:
        self.p = np.zeros(3)
        self.rpy = np.zeros(3)


class LiveStylus:
    """A :class:`~drake_baxter.devices.stylus.Stylus` over a live device, guarded.

    - A reading with a non-finite entry, a position outside the workspace or an R_DS that is no
      rotation is not used (counted in ``rejected``); the stylus keeps its last good pose.
    - No valid reading for longer than ``timeout_s`` (simulated time): both buttons read released
      (the clutch lets go, the arm holds) until the device reads again; the clutch then re-engages
      only with a new press (the device's ``release()``, if it has one, is called).

    Args:
        device: has ``read(t) -> DeviceReading | None`` (and optionally ``release()``, ``name``).
        timeout_s: the planner's command timeout [s].
    """

    def __init__(self, device, *, timeout_s: float):
        if not callable(getattr(device, "read", None)):
            raise ConfigurationError(f"a live device needs read(t), got {type(device).__name__}")
        self.device = device
        self.timeout_s = positive_finite(timeout_s, "timeout_s")
        self.rejected = 0
        self.stale_episodes = 0
        self._pose = (np.zeros(3), np.eye(3))
        self._last_valid_t: float | None = None
        self._stale = False
        self._clutch = False
        self.switch_presses = 0  # of the latest valid reading (the switch mode reads it)
        self._cache: OrderedDict[float, tuple[StylusSample, int]] = OrderedDict()
        self._checked: tuple = (None, None)  # the last reading and its validated pose
        self._last_sample: tuple | None = None  # the last valid reading and the sample made of it

    def _valid(self, reading) -> tuple[np.ndarray, np.ndarray] | None:
        if not isinstance(reading, DeviceReading):
            return None
        p = np.asarray(reading.p_DS_D, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)) or np.any(np.abs(p) > OMNI_WORKSPACE_HALF_EXTENTS_M + 1e-12):
            return None
        R = validated_rotation(reading.R_DS, tolerance=1e-6)
        return None if R is None else (p, R)

    #: A LiveStylus is sampled in batches as the simulation reaches its ticks (HapticSource's live path).
    live = True

    @property
    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The last good reading's (p_DS_D [m], R_DS) (the display draws it)."""
        return self._pose

    @property
    def clutch(self) -> bool:
        """The clutch of the last good reading."""
        return self._clutch

    def sample(self, t: float) -> StylusSample:
        return self._tick(t)[0]

    def presses_at(self, t: float) -> int:
        """The switch key's presses counted by tick ``t`` (read with its sample)."""
        return self._tick(t)[1]

    def _tick(self, t: float) -> tuple[StylusSample, int]:
        cached = self._cache.get(t)
        if cached is None:  # two arms on one device read one tick once
            cached = self._cache[t] = (self._sample(t), self.switch_presses)
            if len(self._cache) > _CACHED_TICKS:
                self._cache.popitem(last=False)
        return cached

    def sample_many(self, times):
        """The samples of ``times`` (ticks the simulation has reached), each read once: a new tick reads
        the device now. Returns ``(p (n, 3), R (n, 3, 3), button1 (n,), button2 (n,))``."""
        return stack_samples([self.sample(float(t)) for t in np.asarray(times, dtype=float)])

    def _sample(self, t: float) -> StylusSample:
        reading = self.device.read(t)
        # A device that returns the very reading of the last tick (nothing changed) is not checked again.
        pose = self._checked[1] if reading is self._checked[0] and reading is not None else self._valid(reading)
        self._checked = (reading, pose)
        if reading is not None and pose is None:
            self.rejected += 1
        if pose is not None:
            self._pose, self._last_valid_t, self._clutch = pose, t, bool(reading.clutch)
            self.switch_presses = reading.switch_presses
            if self._stale:
                self._stale = False
                print(
                    f"drake-baxter: {getattr(self.device, 'name', 'input')} reads again at t = {t:.2f} s; "
                    "press the clutch to move",
                    file=sys.stderr,
                    flush=True,
                )
            if self._last_sample is None or self._last_sample[0] is not reading:
                self._last_sample = (reading, StylusSample(pose[0], pose[1], reading.clutch, reading.button2))
            return self._last_sample[1]
        since = None if self._last_valid_t is None else t - self._last_valid_t
        if since is not None and since <= self.timeout_s:
            # A dropped tick is not a release: the last good pose and clutch hold until the timeout.
            return StylusSample(self._pose[0], self._pose[1], self._clutch, False)
        if since is not None and not self._stale:
            self._stale = True
            self.stale_episodes += 1
            release = getattr(self.device, "release", None)
            if callable(release):
                release()
            print(
                f"drake-baxter: {getattr(self.device, 'name', 'input')} gave no reading for {since:.2f} s "
                f"(t = {t:.2f} s): clutch released, the arm holds",
                file=sys.stderr,
                flush=True,
            )
        return StylusSample(self._pose[0], self._pose[1], False, False)
