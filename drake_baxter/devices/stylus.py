"""The Phantom Omni stylus as seen by the teleoperation loop, and a scripted stand-in.

A :class:`Stylus` is anything with ``sample(t) -> StylusSample``: the stylus tip pose
in the device frame D and the two button states. A live device driver (a later issue)
implements that one method; :class:`ScriptedStylus` plays back keyframes and button
events so simulations and tests are repeatable. A stylus whose readings are known in
advance may also offer ``sample_many(times)`` (see :meth:`ScriptedStylus.sample_many`),
which lets :class:`~drake_baxter.systems.haptic_source.HapticSource` compute its command
stream in blocks instead of sampling once per device tick.

Device frame D (the OpenHaptics convention): origin at the centre of the Omni's
workspace, x to the operator's right, y up, z towards the operator. The workspace is
about 160 x 120 x 70 mm (x, y, z), so scripted tip positions must lie within
:data:`OMNI_WORKSPACE_HALF_EXTENTS_M` of the origin; a script written in millimetres
fails that check with a clear error instead of commanding full speed.
"""

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from pydrake.math import RollPitchYaw, RotationMatrix

from drake_baxter.errors import ConfigurationError
from drake_baxter.validation import finite_real, finite_vector

__all__ = [
    "OMNI_MAX_RATE_HZ",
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
#: Fastest sample rate a scenario may give the Omni [Hz]: its servo loop runs at 1 kHz, and no
#: haptic device samples faster than a few kHz.
OMNI_MAX_RATE_HZ = 5000.0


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
        p = _real_array(self.p_DS_D, "StylusSample.p_DS_D")
        R = _real_array(self.R_DS, "StylusSample.R_DS")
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
    # A stylus recording (``teleop --record``) to play back instead of the keyframes and buttons:
    # a path, relative to the scenario file's folder (or to the working folder for YAML text).
    recording: str = ""


def _finite_time(value, name: str) -> float:
    """A time [s]: a finite real number (not a bool, a string or a complex number)."""
    return finite_real(value, f"{name} [s]")


def _real_array(value, name: str) -> np.ndarray:
    """A float copy of ``value`` (non-finite entries allowed: a faulty device produces them), refusing
    what a float conversion would silently mangle (a complex part) or cannot convert."""
    if np.iscomplexobj(value):
        raise ConfigurationError(f"{name} must be real numbers, got complex {value!r}")
    try:
        return np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{name} must be numbers, got {value!r}") from None


def _quaternion_to_matrix_map() -> np.ndarray:
    """(16, 9): the entries of ``q q^T`` (q = [w, x, y, z]) to ``|q|^2 R(q)`` row-major."""
    w, x, y, z = range(4)
    M = np.zeros((4, 4, 9))
    for entry, terms in enumerate(
        [
            [(w, w, 1), (x, x, 1), (y, y, -1), (z, z, -1)],
            [(x, y, 2), (w, z, -2)],
            [(x, z, 2), (w, y, 2)],
            [(x, y, 2), (w, z, 2)],
            [(w, w, 1), (x, x, -1), (y, y, 1), (z, z, -1)],
            [(y, z, 2), (w, x, -2)],
            [(x, z, 2), (w, y, -2)],
            [(y, z, 2), (w, x, 2)],
            [(w, w, 1), (x, x, -1), (y, y, -1), (z, z, 1)],
        ]
    ):
        for a, b, weight in terms:
            M[a, b, entry] = weight
    return M.reshape(16, 9)


_QUATERNION_TO_MATRIX = _quaternion_to_matrix_map()


def _quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) of non-zero quaternions (n, 4) [w, x, y, z]."""
    outer = (q[:, :, None] * q[:, None, :]).reshape(-1, 1, 16)
    # One BLAS call per row, so a row's bits do not depend on how many rows there are.
    scaled = (outer @ _QUATERNION_TO_MATRIX).reshape(-1, 3, 3)
    return scaled / np.add.reduce(q * q, axis=1)[:, None, None]


class ScriptedStylus:
    """A stylus that plays back a script.

    Position is interpolated linearly between keyframes; orientation by slerp (the
    shortest arc between consecutive keyframes, as Drake's PiecewiseQuaternionSlerp).
    Both are held constant before the first and after the last keyframe. A button's state at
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

    def __init__(self, keyframes: Sequence, button_events: Sequence = (), nan_intervals: Sequence = ()):
        for name, value in (
            ("keyframes", keyframes),
            ("button_events", button_events),
            ("nan_intervals", nan_intervals),
        ):
            if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) and not isinstance(value, np.ndarray):
                raise ConfigurationError(f"{name} must be a sequence, got {type(value).__name__}")
        if len(keyframes) == 0:
            raise ConfigurationError("keyframes must hold at least one keyframe")
        times, positions, rotations = [], [], []
        for i, keyframe in enumerate(keyframes):
            try:
                t, p, rpy = keyframe
            except (TypeError, ValueError) as e:
                raise ConfigurationError(f"keyframes[{i}] must be (t, p_DS_D, rpy_DS), got {keyframe!r}") from e
            t = _finite_time(t, f"keyframes[{i}].t")
            if times and t <= times[-1]:
                raise ConfigurationError(
                    f"keyframes[{i}].t = {t} must be greater than keyframes[{i - 1}].t = "
                    f"{times[-1]} (strictly increasing)"
                )
            p = finite_vector(p, f"keyframes[{i}].p_DS_D")
            if np.any(np.abs(p) > OMNI_WORKSPACE_HALF_EXTENTS_M):
                raise ConfigurationError(
                    f"keyframes[{i}].p_DS_D = {p.tolist()} [m] is outside the Omni workspace "
                    f"+-{OMNI_WORKSPACE_HALF_EXTENTS_M.tolist()} m (positions are in metres)"
                )
            rpy = finite_vector(rpy, f"keyframes[{i}].rpy_DS")
            times.append(t)
            positions.append(p)
            rotations.append(RotationMatrix(RollPitchYaw(rpy)))
        self._times = np.array(times)
        self._positions = np.array(positions)
        # Keyframe quaternions [w, x, y, z], each flipped to the hemisphere of the one
        # before so that every segment takes the shortest arc.
        quaternions = np.array([R.ToQuaternion().wxyz() for R in rotations])
        for i in range(1, len(quaternions)):
            if quaternions[i] @ quaternions[i - 1] < 0.0:
                quaternions[i] = -quaternions[i]
        self._quaternions = quaternions
        # Per segment: duration, position step, and the slerp arc (as Eigen's slerp: a
        # linear blend where the two ends nearly coincide).
        self._durations = np.diff(self._times)
        self._position_steps = np.diff(self._positions, axis=0)
        dots = np.minimum(np.sum(quaternions[:-1] * quaternions[1:], axis=1), 1.0)
        self._linear_segments = dots >= 1.0 - np.finfo(float).eps
        self._arcs = np.arccos(dots)
        self._arc_sines = np.where(self._linear_segments, 1.0, np.sin(self._arcs))

        # Per button: event times and the state from each event on.
        button_times = {1: [], 2: []}
        button_states = {1: [], 2: []}
        last_t = -np.inf
        for i, event in enumerate(button_events):
            try:
                t, button, pressed = event
            except (TypeError, ValueError) as e:
                raise ConfigurationError(f"button_events[{i}] must be (t, button, pressed), got {event!r}") from e
            t = _finite_time(t, f"button_events[{i}].t")
            if t < last_t:
                raise ConfigurationError(
                    f"button_events[{i}].t = {t} is before button_events[{i - 1}].t = {last_t} "
                    "(times must be non-decreasing)"
                )
            if not isinstance(button, (int, np.integer)) or isinstance(button, bool) or button not in (1, 2):
                raise ConfigurationError(f"button_events[{i}].button must be 1 or 2, got {button!r}")
            if not isinstance(pressed, (bool, np.bool_)):
                raise ConfigurationError(f"button_events[{i}].pressed must be true or false, got {pressed!r}")
            last_t = t
            button_times[button].append(t)
            button_states[button].append(bool(pressed))
        self._button_times = {b: np.array(button_times[b], dtype=float) for b in (1, 2)}
        # Entry 0 is the state before any event (released); entry i + 1 follows event i.
        self._button_states = {b: np.array([False] + button_states[b]) for b in (1, 2)}

        self._nan_intervals = []
        for i, interval in enumerate(nan_intervals):
            try:
                t0, t1 = interval
            except (TypeError, ValueError) as e:
                raise ConfigurationError(f"nan_intervals[{i}] must be [t0, t1], got {interval!r}") from e
            t0 = _finite_time(t0, f"nan_intervals[{i}][0]")
            t1 = _finite_time(t1, f"nan_intervals[{i}][1]")
            if t1 < t0:
                raise ConfigurationError(f"nan_intervals[{i}] = [{t0}, {t1}] must have t0 <= t1")
            self._nan_intervals.append((t0, t1))

    @classmethod
    def from_config(cls, cfg: StylusScriptConfig) -> "ScriptedStylus":
        """Builds the stylus from its YAML schema (the config is not modified)."""
        if not isinstance(cfg, StylusScriptConfig):
            raise ConfigurationError(f"cfg must be a StylusScriptConfig, got {type(cfg).__name__}")
        return cls(
            keyframes=[(k.t, k.p_DS_D, k.rpy_DS) for k in cfg.keyframes],
            button_events=[(b.t, b.button, b.pressed) for b in cfg.buttons],
            nan_intervals=[tuple(interval) for interval in cfg.nan_intervals],
        )

    def button(self, t: float, button: int) -> bool:
        """State of ``button`` (1 or 2) at time ``t`` [s]: its last event at or before t."""
        if not isinstance(button, (int, np.integer)) or isinstance(button, bool) or button not in (1, 2):
            raise ConfigurationError(f"button must be 1 or 2, got {button!r}")
        return bool(self._buttons(np.array([_finite_time(t, "t")]), button)[0])

    def _buttons(self, times: np.ndarray, button: int) -> np.ndarray:
        # Number of events with time <= t; with equal times the later event wins.
        count = np.searchsorted(self._button_times[button], times, side="right")
        return self._button_states[button][count]

    def _poses(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if len(self._times) == 1:
            return (
                np.repeat(self._positions, len(times), axis=0),
                _quaternion_to_matrix(np.repeat(self._quaternions, len(times), axis=0)),
            )
        # Segment [t_i, t_i+1] holding each time; outside the keyframes s is clipped.
        i = np.searchsorted(self._times, times, side="right") - 1
        i = np.minimum(np.maximum(i, 0), len(self._times) - 2)
        s = np.minimum(np.maximum((times - self._times[i]) / self._durations[i], 0.0), 1.0)
        p = self._positions[i] + s[:, None] * self._position_steps[i]
        arc, sine = self._arcs[i], self._arc_sines[i]
        linear = self._linear_segments[i]
        weight0 = np.where(linear, 1.0 - s, np.sin((1.0 - s) * arc) / sine)
        weight1 = np.where(linear, s, np.sin(s * arc) / sine)
        q = weight0[:, None] * self._quaternions[i] + weight1[:, None] * self._quaternions[i + 1]
        return p, _quaternion_to_matrix(q)

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Interpolated ``(p_DS_D [m], R_DS)`` at time ``t`` [s], without faults."""
        p, R = self._poses(np.array([_finite_time(t, "t")]))
        return p[0], R[0]

    def sample_many(self, times) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The scripted readings at many times at once (NaN pose inside a fault interval).

        Args:
            times: 1-D array of finite times [s], in any order.

        Returns:
            ``(p_DS_D (n, 3) [m], R_DS (n, 3, 3), button1 (n,) bool, button2 (n,) bool)``;
            row k equals :meth:`sample` at ``times[k]``, bit for bit.

        Raises:
            ConfigurationError: ``times`` is not a 1-D array of finite numbers.
        """
        if np.iscomplexobj(times):
            raise ConfigurationError("times must be real times [s], got complex numbers")
        try:
            times = np.asarray(times, dtype=float)
        except (TypeError, ValueError) as e:
            raise ConfigurationError(f"times must be a 1-D array of numbers [s]: {e}") from e
        if times.ndim != 1 or not np.all(np.isfinite(times)):
            raise ConfigurationError(f"times must be a 1-D array of finite times [s], got shape {times.shape}")
        p, R = self._poses(times)
        b1, b2 = self._buttons(times, 1), self._buttons(times, 2)
        if self._nan_intervals:
            faulty = np.zeros(len(times), dtype=bool)
            for t0, t1 in self._nan_intervals:
                faulty |= (t0 <= times) & (times <= t1)
            p[faulty] = np.nan
            R[faulty] = np.nan
            b1 = b1 & ~faulty
            b2 = b2 & ~faulty
        return p, R, b1, b2

    def sample(self, t: float) -> StylusSample:
        """The scripted reading at time ``t`` [s] (NaN pose inside a fault interval)."""
        p, R, b1, b2 = self.sample_many(np.array([_finite_time(t, "t")]))
        return StylusSample(p[0], R[0], b1[0], b2[0])
