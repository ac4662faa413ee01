"""The Phantom Omni stylus as seen by the teleoperation loop, and a scripted stand-in.

A :class:`Stylus` is anything with ``sample(t) -> StylusSample``: the stylus tip pose
in the device frame D and the two button states. A live device driver (a later issue)
implements that one method; :class:`ScriptedStylus` plays back keyframes and button
events so simulations and tests are repeatable.

Device frame D (the OpenHaptics convention): origin at the centre of the Omni's
workspace, x to the operator's right, y up, z towards the operator. The workspace is
about 160 x 120 x 70 mm (x, y, z), so scripted tip positions must lie within
:data:`OMNI_WORKSPACE_HALF_EXTENTS_M` of the origin; a script written in millimetres
fails that check with a clear error instead of commanding full speed.
"""

from dataclasses import dataclass, field
from typing import Protocol, Sequence, runtime_checkable

import numpy as np
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.trajectories import PiecewiseQuaternionSlerp

from drake_baxter.errors import ConfigurationError

__all__ = [
    "OMNI_WORKSPACE_HALF_EXTENTS_M",
    "ButtonEvent",
    "ScriptedStylus",
    "Stylus",
    "StylusKeyframe",
    "StylusSample",
    "StylusScriptConfig",
]

#: Half extents of the Omni's workspace box along D's x, y, z [m] (160 x 120 x 70 mm).
OMNI_WORKSPACE_HALF_EXTENTS_M = np.array([0.080, 0.060, 0.035])


@dataclass(frozen=True)
class StylusSample:
    """One reading of the stylus.

    Attributes:
        p_DS_D: stylus tip position in the device frame D, expressed in D, shape (3,) [m].
        R_DS: stylus orientation in D, a 3x3 rotation matrix [-].
        button1: first button (the clutch) held.
        button2: second button (the gripper toggle) held.

    The arrays are stored as read-only float copies. Non-finite values are allowed here
    (a faulty device produces them); the consumer, :class:`HapticSource`, rejects them.
    """

    p_DS_D: np.ndarray
    R_DS: np.ndarray
    button1: bool = False
    button2: bool = False

    def __post_init__(self):
        p = np.array(self.p_DS_D, dtype=float)
        R = np.array(self.R_DS, dtype=float)
        if p.shape != (3,):
            raise ConfigurationError(f"StylusSample.p_DS_D must have shape (3,), got {p.shape}")
        if R.shape != (3, 3):
            raise ConfigurationError(f"StylusSample.R_DS must have shape (3, 3), got {R.shape}")
        p.setflags(write=False)
        R.setflags(write=False)
        # Frozen dataclass: object.__setattr__ is the documented way to normalise fields.
        object.__setattr__(self, "p_DS_D", p)
        object.__setattr__(self, "R_DS", R)
        object.__setattr__(self, "button1", bool(self.button1))
        object.__setattr__(self, "button2", bool(self.button2))


@runtime_checkable
class Stylus(Protocol):
    """A source of stylus samples: a live Omni driver or a script."""

    def sample(self, t: float) -> StylusSample:
        """Returns the stylus reading at time ``t`` [s]."""
        ...


# --- YAML schema. yaml_load_typed needs a default on every field and real (not string)
# annotations, which is why this module does not use `from __future__ import annotations`.

@dataclass
class StylusKeyframe:
    """One pose of the scripted stylus."""

    # Time of the keyframe [s].
    t: float = 0.0
    # Stylus tip position in the device frame D [m], inside the Omni workspace.
    p_DS_D: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # Stylus orientation in D as roll, pitch, yaw (Drake's RollPitchYaw) [rad].
    rpy_DS: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])


@dataclass
class ButtonEvent:
    """A press or release of one stylus button."""

    # Time of the event [s]; the new state holds from this time on.
    t: float = 0.0
    # Which button: 1 (clutch) or 2 (gripper toggle).
    button: int = 1
    # True for a press, False for a release.
    pressed: bool = True


@dataclass
class StylusScriptConfig:
    """A scripted stylus session."""

    # Poses sorted by strictly increasing time; held before the first and after the last.
    keyframes: list[StylusKeyframe] = field(default_factory=lambda: [StylusKeyframe()])
    # Button events sorted by non-decreasing time; both buttons start released.
    buttons: list[ButtonEvent] = field(default_factory=list)
    # Fault injection for tests: [t0, t1] intervals [s] (closed) in which every sample is NaN.
    nan_intervals: list[list[float]] = field(default_factory=list)


def _finite_vector(value, name: str) -> np.ndarray:
    try:
        v = np.array(value, dtype=float)
    except (TypeError, ValueError) as e:
        raise ConfigurationError(f"{name} must be 3 numbers, got {value!r}") from e
    if v.shape != (3,):
        raise ConfigurationError(f"{name} must have 3 entries, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ConfigurationError(f"{name} must be finite, got {v.tolist()}")
    return v


def _finite_time(value, name: str) -> float:
    try:
        t = float(value)
    except (TypeError, ValueError) as e:
        raise ConfigurationError(f"{name} must be a number [s], got {value!r}") from e
    if not np.isfinite(t):
        raise ConfigurationError(f"{name} must be finite [s], got {t}")
    return t


class ScriptedStylus:
    """A stylus that plays back a script.

    Position is interpolated linearly between keyframes; orientation by slerp (the
    shortest arc between consecutive keyframes, Drake's PiecewiseQuaternionSlerp). Both
    are held constant before the first and after the last keyframe. A button's state at
    ``t`` is that of its last event at or before ``t`` (released before any event). In a
    ``nan_intervals`` interval every pose entry of the sample is NaN (buttons read as
    released), to exercise the consumer's bad-input handling.

    Args:
        keyframes: sequence of ``(t [s], p_DS_D (3,) [m], rpy_DS (3,) [rad])``, strictly
            increasing in t, positions inside the Omni workspace.
        button_events: sequence of ``(t [s], button 1|2, pressed)``, non-decreasing in t.
        nan_intervals: sequence of ``(t0, t1)`` [s] with t0 <= t1.

    Raises:
        ConfigurationError: naming the bad entry (e.g. ``keyframes[2].t``).
    """

    def __init__(self, keyframes: Sequence, button_events: Sequence = (),
                 nan_intervals: Sequence = ()):
        if len(keyframes) == 0:
            raise ConfigurationError("keyframes must hold at least one keyframe")
        times, positions, rotations = [], [], []
        for i, keyframe in enumerate(keyframes):
            try:
                t, p, rpy = keyframe
            except (TypeError, ValueError) as e:
                raise ConfigurationError(
                    f"keyframes[{i}] must be (t, p_DS_D, rpy_DS), got {keyframe!r}") from e
            t = _finite_time(t, f"keyframes[{i}].t")
            if times and t <= times[-1]:
                raise ConfigurationError(
                    f"keyframes[{i}].t = {t} must be greater than keyframes[{i - 1}].t = "
                    f"{times[-1]} (strictly increasing)")
            p = _finite_vector(p, f"keyframes[{i}].p_DS_D")
            if np.any(np.abs(p) > OMNI_WORKSPACE_HALF_EXTENTS_M):
                raise ConfigurationError(
                    f"keyframes[{i}].p_DS_D = {p.tolist()} [m] is outside the Omni workspace "
                    f"+-{OMNI_WORKSPACE_HALF_EXTENTS_M.tolist()} m (positions are in metres)")
            rpy = _finite_vector(rpy, f"keyframes[{i}].rpy_DS")
            times.append(t)
            positions.append(p)
            rotations.append(RotationMatrix(RollPitchYaw(rpy)))
        self._times = np.array(times)
        self._positions = np.array(positions)
        self._rotations = rotations
        self._slerp = (PiecewiseQuaternionSlerp(times, rotations) if len(times) >= 2 else None)

        # Per button: event times and the state from each event on.
        self._button_times = {1: [], 2: []}
        self._button_states = {1: [], 2: []}
        last_t = -np.inf
        for i, event in enumerate(button_events):
            try:
                t, button, pressed = event
            except (TypeError, ValueError) as e:
                raise ConfigurationError(
                    f"button_events[{i}] must be (t, button, pressed), got {event!r}") from e
            t = _finite_time(t, f"button_events[{i}].t")
            if t < last_t:
                raise ConfigurationError(
                    f"button_events[{i}].t = {t} is before button_events[{i - 1}].t = {last_t} "
                    "(times must be non-decreasing)")
            if button not in (1, 2) or isinstance(button, bool):
                raise ConfigurationError(
                    f"button_events[{i}].button must be 1 or 2, got {button!r}")
            if not isinstance(pressed, (bool, np.bool_)):
                raise ConfigurationError(
                    f"button_events[{i}].pressed must be true or false, got {pressed!r}")
            last_t = t
            self._button_times[button].append(t)
            self._button_states[button].append(bool(pressed))

        self._nan_intervals = []
        for i, interval in enumerate(nan_intervals):
            try:
                t0, t1 = interval
            except (TypeError, ValueError) as e:
                raise ConfigurationError(
                    f"nan_intervals[{i}] must be [t0, t1], got {interval!r}") from e
            t0 = _finite_time(t0, f"nan_intervals[{i}][0]")
            t1 = _finite_time(t1, f"nan_intervals[{i}][1]")
            if t1 < t0:
                raise ConfigurationError(f"nan_intervals[{i}] = [{t0}, {t1}] must have t0 <= t1")
            self._nan_intervals.append((t0, t1))

    @classmethod
    def from_config(cls, cfg: StylusScriptConfig) -> "ScriptedStylus":
        """Builds the stylus from its YAML schema (the config is not modified)."""
        return cls(
            keyframes=[(k.t, k.p_DS_D, k.rpy_DS) for k in cfg.keyframes],
            button_events=[(b.t, b.button, b.pressed) for b in cfg.buttons],
            nan_intervals=[tuple(interval) for interval in cfg.nan_intervals],
        )

    def button(self, t: float, button: int) -> bool:
        """State of ``button`` (1 or 2) at time ``t`` [s]: its last event at or before t."""
        times = self._button_times[button]
        # Index of the last event with time <= t; with equal times the later event wins.
        k = int(np.searchsorted(times, t, side="right")) - 1
        return self._button_states[button][k] if k >= 0 else False

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Interpolated ``(p_DS_D [m], R_DS)`` at time ``t`` [s], without faults."""
        p = np.array([np.interp(t, self._times, self._positions[:, i]) for i in range(3)])
        if self._slerp is None:
            R = self._rotations[0].matrix()
        else:
            R = self._slerp.orientation(t).rotation()
        return p, R

    def sample(self, t: float) -> StylusSample:
        """The scripted reading at time ``t`` [s] (NaN pose inside a fault interval)."""
        if any(t0 <= t <= t1 for t0, t1 in self._nan_intervals):
            return StylusSample(np.full(3, np.nan), np.full((3, 3), np.nan), False, False)
        p, R = self.pose(t)
        return StylusSample(p, R, self.button(t, 1), self.button(t, 2))
