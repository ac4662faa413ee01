"""The Phantom Omni as a sampled Drake system: clutch, velocity command, gripper, force (thesis 5.4).

The maths (clutch displacement, gains and saturation, the vectorised command recursion
:func:`~drake_baxter.numerics.haptics.process_samples`, force rendering with the Omni's
peak and continuous limits) lives in :mod:`drake_baxter.numerics.haptics`; this module
owns the ports, the state and the rates.

One class per way of sampling the stylus, all with the same ports and, at every tick time, the
same outputs bit for bit (tests/test_haptic_source.py); the operator station picks one:

- :class:`HapticSource`: per tick, any stylus (a live device);
- :class:`BatchedHapticSource`: a stylus known in advance (``sample_many``, e.g. a ScriptedStylus),
  computed in blocks with no per-tick event;
- :class:`LiveBatchHapticSource`: a live stylus with ``sample_many`` (a LiveStylus), sampled in
  batches of the ticks the simulation has reached.

:class:`HapticSourceBase` holds what they share: the parameters, the ports and the force rendering.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np
from pydrake.math import RotationMatrix
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_baxter.devices.stylus import Stylus, StylusSample
from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.haptics import (
    COMMAND_COLUMNS,
    CONTROL_FRAMES,
    IDENTITY_ROTATION,
    NUM_COMMAND_COLUMNS,
    OMNI_CONTINUOUS_FORCE_N,
    OMNI_PEAK_FORCE_N,
    HapticParams,
    HapticState,
    process_sample,
    process_samples,
    render_force,
    validated_rotation,
)
from drake_baxter.validation import nonnegative_finite, positive_finite

__all__ = ["BatchedHapticSource", "HapticSource", "HapticSourceBase", "LIVE_HISTORY_TICKS", "LiveBatchHapticSource"]


# Per-tick path: one discrete group, the latest command row (10) then the rest of the carried
# state: button 2 (index 10), the clutch zero position (11:14) and orientation (14:23).
_ZERO_P, _ZERO_R = slice(11, 14), slice(14, 23)
# Force group: rendered force (3), moving average of |F|^2, index of the last device tick.
_FORCE_INITIAL = np.array([0.0, 0.0, 0.0, 0.0, -1.0])  # the rendered force group is its first 3


def _pack_live_state(row: np.ndarray, state: HapticState) -> np.ndarray:
    return np.concatenate([row, [float(state.button2)], state.p_DZ_D, state.R_DZ.ravel()])


def _unpack_live_state(x: np.ndarray) -> HapticState:
    return HapticState(
        x[_ZERO_P],
        x[_ZERO_R].reshape(3, 3),
        bool(x[6] > 0.5),
        bool(x[10] > 0.5),
        bool(x[7] > 0.5),
        float(x[8]),
        int(x[9]),
    )


#: Ticks of a live device's command rows kept for late readers (8 s at 1 kHz; a reader lags by a
#: planner period or a log period at most).
LIVE_HISTORY_TICKS = 8192


def checked_R_BD(R_BD) -> np.ndarray:
    """The device-to-base rotation as a contiguous 3x3 array (None: identity), or ConfigurationError."""
    if R_BD is None:
        R_BD = np.eye(3)
    elif isinstance(R_BD, RotationMatrix):
        R_BD = R_BD.matrix()
    checked = validated_rotation(R_BD, tolerance=1e-6)
    if checked is None:
        raise ConfigurationError(
            f"R_BD must be a finite 3x3 rotation matrix (orthonormal, det +1), got {np.asarray(R_BD).tolist()}"
        )
    return np.ascontiguousarray(checked)


def force_period_s(rate_hz: float, force_rate_hz: float | None) -> float:
    """The force update's period [s]: a whole number of device ticks, or ConfigurationError."""
    force_rate_hz = rate_hz if force_rate_hz is None else positive_finite(force_rate_hz, "force_rate_hz")
    ticks = round(rate_hz / force_rate_hz)
    if ticks < 1 or abs(ticks * force_rate_hz - rate_hz) > 1e-9 * rate_hz:
        raise ConfigurationError(
            f"force_rate_hz = {force_rate_hz} must divide rate_hz = {rate_hz} "
            "(rate_hz / force_rate_hz a whole number >= 1)"
        )
    return ticks * (1.0 / rate_hz)


def _sample_many_of(stylus, cls: str):
    sample_many = getattr(stylus, "sample_many", None)
    if not callable(sample_many):
        raise ConfigurationError(f"{cls} needs a stylus with sample_many(times), got {type(stylus).__name__}")
    return sample_many


class HapticSourceBase(LeafSystem):
    """What the Phantom Omni's sources share: the parameters, the force input and its rendering, and
    the command outputs; a subclass samples the stylus and calls :meth:`_declare_command_ports`.

    .. pydrake_system::

        name: HapticSource
        input_ports:
        - force_W (optional)
        output_ports:
        - twist_command
        - clutch
        - gripper
        - command_stamp
        - rejected_samples
        - rendered_force
        - command_frame (with frame_ticks > 0)

    Input port:
        force_W (3): force to render, expressed in the robot base frame [N]. Optional:
        when it is not connected (``HasValue`` false) no force is rendered. A non-finite
        value renders as zero.

    Output ports (no direct feedthrough):
        twist_command (6): ``[v_x, v_y, v_z, w_x, w_y, w_z]`` [m/s, rad/s], linear first,
            in the base frame (or the end-effector frame, see ``control_frame``).
        clutch (1): 1 while the clutch button is held, else 0.
        gripper (1): 0 open, 1 closed; toggled on each press of button 2.
        command_stamp (1): time of the latest valid sample [s] (0 before the first).
        rejected_samples (1): number of rejected samples so far.
        rendered_force (3): force the operator feels, in the device frame D [N].
        command_frame (1 + 7 n, with ``frame_ticks`` n > 0; not on the per-tick path): [index of the
            last device tick strictly before t; then for each of the n ticks up to it, oldest first,
            twist (6) and stamp (1)] (rows of ticks before 0 are zeros). A consumer that runs in
            frames (the planner catching up on several ticks in one update) reads the command of
            every tick it missed.

    The stylus is sampled on the device ticks ``t_k = k / rate_hz`` (computed as
    ``k * period``, the times at which Drake fires a periodic event). A sample with any
    non-finite entry, or whose R_DS is not a rotation, is rejected: the twist becomes
    zero (the arm holds), ``rejected_samples`` increments, and neither ``command_stamp``
    nor the remembered buttons change (so downstream staleness timeouts see the command
    age and button edges are judged against the last valid sample). The clutch zero
    survives a rejected sample. A clutch press sets the zero to that sample, so the
    command at the press tick is zero. See :func:`process_samples`.

    Force rendering is a periodic discrete update at ``force_rate_hz`` (a divisor of
    rate_hz). Each update reads force_W once and applies the per-device-tick recursion of
    :func:`render_force` over the device ticks since the previous update, with that value
    held: when force_W changes only on the force_rate_hz grid (a zero-order hold at that
    rate), the thermal average and the force at each update equal those of rendering
    at every device tick. The rendered_force output is then held at force_rate_hz: it is
    the force of the update's own tick until the next update.

    Args:
        stylus: the device or script.
        rate_hz: device sampling rate [Hz] (the Omni servo loop runs at about 1 kHz).
        linear_gain: stylus displacement [m] to end-effector speed [m/s], [1/s]. Default
            5 /s: 5 cm of stylus travel reaches the 0.25 m/s cap.
        angular_gain: stylus rotation [rad] to angular speed [rad/s], [1/s]. Default 2 /s:
            0.5 rad (29 deg) of wrist rotation reaches the 1 rad/s cap.
        max_linear_speed: norm cap of the linear part [m/s]; default 0.25.
        max_angular_speed: norm cap of the angular part [rad/s]; default 1.0.
        deadband_m, deadband_rad: radial deadbands on the displacement [m], [rad].
        R_BD: device-to-robot-base rotation (3x3 array or RotationMatrix).
        control_frame: "base" or "end_effector".
        max_force_N: peak force of the device [N] (Omni: 3.3).
        continuous_force_N: continuous force limit [N] (Omni: 0.88).
        force_time_constant: time constant of the continuous-limit average [s].
        force_rate_hz: rate of the force-rendering update [Hz]; rate_hz / force_rate_hz
            must be a whole number. Default (None): rate_hz. Pass the rate at which the
            force input changes.
        frame_ticks: n of the ``command_frame`` output (0: no such output).

    Raises:
        ConfigurationError: a parameter is not finite, out of range, or of the wrong shape.
    """

    def __init__(
        self,
        stylus: Stylus,
        *,
        rate_hz: float = 1000.0,
        linear_gain: float = 5.0,
        angular_gain: float = 2.0,
        max_linear_speed: float = 0.25,
        max_angular_speed: float = 1.0,
        deadband_m: float = 0.0,
        deadband_rad: float = 0.0,
        R_BD=None,
        control_frame: str = "base",
        max_force_N: float = OMNI_PEAK_FORCE_N,
        continuous_force_N: float = OMNI_CONTINUOUS_FORCE_N,
        force_time_constant: float = 1.0,
        force_rate_hz: float | None = None,
        frame_ticks: int = 0,
    ):
        super().__init__()
        if not isinstance(stylus, Stylus):
            raise ConfigurationError(
                f"stylus must have a sample(t) -> StylusSample method, got {type(stylus).__name__}"
            )
        self._stylus = stylus
        self._rate_hz = positive_finite(rate_hz, "rate_hz")
        self._period = 1.0 / self._rate_hz
        if control_frame not in CONTROL_FRAMES:
            raise ConfigurationError(f"control_frame must be one of {CONTROL_FRAMES}, got {control_frame!r}")
        self._control_frame = control_frame
        self._R_BD = checked_R_BD(R_BD)
        self._params = HapticParams(
            linear_gain=positive_finite(linear_gain, "linear_gain"),
            angular_gain=positive_finite(angular_gain, "angular_gain"),
            max_linear_speed=positive_finite(max_linear_speed, "max_linear_speed"),
            max_angular_speed=positive_finite(max_angular_speed, "max_angular_speed"),
            deadband_m=nonnegative_finite(deadband_m, "deadband_m"),
            deadband_rad=nonnegative_finite(deadband_rad, "deadband_rad"),
            R_out_D=self._R_BD if control_frame == "base" else None,
        )
        self._max_force = positive_finite(max_force_N, "max_force_N")
        self._continuous_force = positive_finite(continuous_force_N, "continuous_force_N")
        if self._continuous_force > self._max_force:
            raise ConfigurationError(
                f"continuous_force_N = {continuous_force_N} must not exceed max_force_N = {max_force_N}"
            )
        tau = positive_finite(force_time_constant, "force_time_constant")
        self._force_alpha = 1.0 - math.exp(-self._period / tau)
        self._force_period = force_period_s(self._rate_hz, force_rate_hz)
        if not (isinstance(frame_ticks, int) and frame_ticks >= 0):
            raise ConfigurationError(f"frame_ticks must be a whole number >= 0, got {frame_ticks!r}")
        self._frame_ticks = frame_ticks

        self._force_port = self.DeclareVectorInputPort("force_W", 3)
        self._force_index = self.DeclareDiscreteState(_FORCE_INITIAL[3:])  # [mean |F|^2, last device tick]
        self._rendered = self.DeclareDiscreteState(_FORCE_INITIAL[:3])  # its own group: a state output port
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=self._force_period, offset_sec=0.0, update=self._update_force
        )

    def _declare_command_ports(self, row_at, prerequisites: set, frames: bool) -> None:
        """The five command outputs from ``row_at(context)`` (a row of COMMAND_COLUMNS), rendered_force
        and, with ``frame_ticks`` (only where ``frames``: the subclass has _frame_rows), command_frame."""

        def command_output(name):
            columns = COMMAND_COLUMNS[name]

            def calc(context, output):
                output.SetFromVector(row_at(context)[columns])

            return self.DeclareVectorOutputPort(
                name, BasicVector(columns.stop - columns.start), calc, prerequisites_of_calc=prerequisites
            )

        self._twist_port = command_output("twist_command")
        self._clutch_port = command_output("clutch")
        self._gripper_port = command_output("gripper")
        self._stamp_port = command_output("command_stamp")
        self._rejected_port = command_output("rejected_samples")
        self._rendered_force_port = self.DeclareStateOutputPort("rendered_force", self._rendered)
        if self._frame_ticks and not frames:
            raise ConfigurationError(
                "frame_ticks needs a stylus known in advance (with sample_many): "
                "a live device's ticks are sampled one at a time"
            )
        if self._frame_ticks:
            self.DeclareVectorOutputPort(
                "command_frame",
                BasicVector(1 + 7 * self._frame_ticks),
                self._calc_command_frame,
                prerequisites_of_calc=prerequisites,
            )

    @property
    def period(self) -> float:
        """Sampling period [s]."""
        return self._period

    @property
    def force_period(self) -> float:
        """Period of the force-rendering update [s]."""
        return self._force_period

    #: True when the command outputs are functions of time known in advance (BatchedHapticSource):
    #: a logger may compute them with ``command_rows`` instead of reading the ports.
    precomputed = False

    @property
    def R_BD(self) -> np.ndarray:
        """Device-to-base rotation (a copy)."""
        return self._R_BD.copy()

    def force_mean_square(self, context) -> float:
        """The continuous-limit moving average of the rendered |F|^2 in ``context`` [N^2]."""
        return float(context.get_discrete_state(self._force_index).get_value()[0])

    def _last_tick_before(self, t: float) -> int:
        """Index of the last device tick strictly before ``t`` (-1 if none)."""
        tick = math.ceil(t * self._rate_hz) - 1
        # Settle the estimate's rounding against the tick times k * period themselves,
        # the very products at which Drake fires the per-tick path's event.
        while (tick + 1) * self._period < t:
            tick += 1
        while tick >= 0 and tick * self._period >= t:
            tick -= 1
        return tick

    def _update_force(self, context, discrete_state):
        force_B = self._force_port.Eval(context) if self._force_port.HasValue(context) else np.zeros(3)
        x = context.get_discrete_state(self._force_index).get_value()
        tick = round(context.get_time() * self._rate_hz)
        force_D, mean_sq = render_force(
            force_B,
            self._R_BD,
            float(x[0]),
            alpha=self._force_alpha,
            max_force=self._max_force,
            continuous_force=self._continuous_force,
            ticks=max(tick - int(x[1]), 1),
        )
        discrete_state.get_mutable_vector(self._force_index).SetFromVector([mean_sq, tick])
        discrete_state.get_mutable_vector(self._rendered).SetFromVector(force_D)

    def _calc_command_frame(self, context, output):
        newest = self._last_tick_before(context.get_time())
        frame = np.zeros((self._frame_ticks, 7))
        first = newest - self._frame_ticks + 1
        if newest >= 0:
            rows = self._frame_rows(context, max(first, 0), newest)
            frame[len(frame) - len(rows) :, :6] = rows[:, COMMAND_COLUMNS["twist_command"]]
            frame[len(frame) - len(rows) :, 6] = rows[:, COMMAND_COLUMNS["command_stamp"].start]
        values = output.get_mutable_value()
        values[0] = newest
        values[1:] = frame.reshape(-1)

    # The batch sources' rows are functions of time: the row at t is that of the last tick before it.
    def _row_at_time(self, t: float) -> np.ndarray:
        tick = self._last_tick_before(t)
        if tick < 0:
            return np.zeros(NUM_COMMAND_COLUMNS)
        return self._rows(tick, tick)[0]

    def _row_at(self, context) -> np.ndarray:
        return self._row_at_time(context.get_time())

    def _frame_rows(self, context, first: int, last: int) -> np.ndarray:
        """The command rows of ticks ``first`` to ``last`` (0 <= first <= last) for a command frame."""
        return self._rows(first, last)


class HapticSource(HapticSourceBase):
    """The Phantom Omni: samples a :class:`~drake_baxter.devices.stylus.Stylus` at each device tick
    (a periodic discrete update at rate_hz) and turns the clutch displacement into an end-effector
    twist command with :func:`process_sample` (process_samples for one sample, bit for bit).

    Ports and arguments: :class:`HapticSourceBase` (no ``command_frame``: a live device's ticks are
    sampled one at a time).
    """

    def __init__(self, stylus: Stylus, **kwargs):
        super().__init__(stylus, **kwargs)
        initial = _pack_live_state(np.zeros(NUM_COMMAND_COLUMNS), HapticState.initial())
        self._live_index = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(period_sec=self._period, offset_sec=0.0, update=self._update_stylus)
        self._declare_command_ports(self._state_row, {self.discrete_state_ticket(self._live_index)}, frames=False)

    def _state_row(self, context) -> np.ndarray:
        return context.get_discrete_state(self._live_index).get_value()[:NUM_COMMAND_COLUMNS]

    def _update_stylus(self, context, discrete_state):
        t = context.get_time()
        sample = self._stylus.sample(t)
        if isinstance(sample, StylusSample):
            p, R, b1, b2 = sample.p_DS_D, sample.R_DS, sample.button1, sample.button2
        else:
            # Not a reading at all: rejected like a NaN sample.
            p, R, b1, b2 = np.full(3, np.nan), IDENTITY_ROTATION, False, False
        state0 = _unpack_live_state(context.get_discrete_state(self._live_index).get_value())
        command, state1 = process_sample(state0, t, p, R, b1, b2, self._params)
        discrete_state.get_mutable_vector(self._live_index).SetFromVector(_pack_live_state(command, state1))


class BatchedHapticSource(HapticSourceBase):
    """The Phantom Omni of a stylus known in advance (``sample_many(times)``, e.g. a ScriptedStylus):
    the first five outputs are functions of time only, with no per-tick event.

    The command stream is computed in blocks of ``block_s`` seconds of ticks on first use (the two
    most recent blocks are kept, and the carried state at every block start, so any block can be
    recomputed). The output at time t is that of the last tick strictly before t. That is what the
    rest of a Simulator sees of :class:`HapticSource`: the publishes and the simultaneous discrete
    updates at ``t_k`` read the state from before the tick's own update. (Only a by-hand
    ``EvalUniquePeriodicDiscreteUpdate`` at ``t_k`` followed by an evaluation at ``t_k`` shows tick
    k early.) :meth:`command_rows` gives the rows at any times (a logger computes them so).

    Args:
        block_s: length of one block of precomputed ticks [s]. Others: :class:`HapticSourceBase`.
    """

    precomputed = True

    def __init__(self, stylus: Stylus, *, block_s: float = 10.0, **kwargs):
        super().__init__(stylus, **kwargs)
        self._sample_many = _sample_many_of(stylus, "BatchedHapticSource")
        self._block_ticks = max(1, round(positive_finite(block_s, "block_s") * self._rate_hz))
        self._block_start_states = [HapticState.initial()]
        self._blocks = OrderedDict()
        self._declare_command_ports(self._row_at, {self.time_ticket()}, frames=True)

    def command_rows(self, times) -> np.ndarray:
        """The command outputs at each of ``times`` [s], as rows of COMMAND_COLUMNS (n, 10): what a
        logger sampling the ports at those times records."""
        return np.array([self._row_at_time(float(t)) for t in np.asarray(times, dtype=float)]).reshape(
            -1, NUM_COMMAND_COLUMNS
        )

    def _rows(self, first: int, last: int) -> np.ndarray:
        """The command rows of ticks ``first`` to ``last`` (0 <= first <= last)."""
        rows, tick = [], first
        while tick <= last:  # rarely more than one block
            block, row = divmod(tick, self._block_ticks)
            count = min(last + 1 - tick, self._block_ticks - row)
            rows.append(self._block(block)[row : row + count])
            tick += count
        return rows[0] if len(rows) == 1 else np.concatenate(rows)

    def _block(self, index: int) -> np.ndarray:
        """The command rows of block ``index``, computing the blocks before it if needed."""
        if index in self._blocks:
            self._blocks.move_to_end(index)
            return self._blocks[index]
        # Blocks are a recursion: start from the latest known start state at or before index.
        start = min(index, len(self._block_start_states) - 1)
        state = self._block_start_states[start]
        for block in range(start, index + 1):
            ticks = np.arange(block * self._block_ticks, (block + 1) * self._block_ticks, dtype=float)
            times = ticks * self._period
            readings = self._sample_many(times)
            if not (isinstance(readings, tuple) and len(readings) == 4):
                raise ConfigurationError(
                    "stylus.sample_many(times) must return a tuple (p_DS_D, R_DS, button1, "
                    f"button2), got {type(readings).__name__}"
                )
            commands, state = process_samples(state, times, *readings, self._params)
            if block + 1 == len(self._block_start_states):
                self._block_start_states.append(state)
        self._blocks[index] = commands
        while len(self._blocks) > 2:
            self._blocks.popitem(last=False)
        return commands


class LiveBatchHapticSource(HapticSourceBase):
    """The Phantom Omni of a live stylus with ``sample_many`` (a LiveStylus): the outputs of
    :class:`BatchedHapticSource` (functions of time, no per-tick event), but a tick is sampled only
    once the simulation has reached it, when an output first needs it, all new ticks in one batch,
    and their rows are kept for the last LIVE_HISTORY_TICKS ticks (a paced run reads each tick at or
    after its wall time). Not ``precomputed``: a logger reads the ports.

    Ports and arguments: :class:`HapticSourceBase`.
    """

    def __init__(self, stylus: Stylus, **kwargs):
        super().__init__(stylus, **kwargs)
        self._sample_many = _sample_many_of(stylus, "LiveBatchHapticSource")
        self._history = np.zeros((LIVE_HISTORY_TICKS, NUM_COMMAND_COLUMNS))
        self._computed, self._carried = -1, HapticState.initial()
        self._declare_command_ports(self._row_at, {self.time_ticket()}, frames=True)

    def _rows(self, first: int, last: int) -> np.ndarray:
        """The rows of ticks ``first`` to ``last``: those up to ``last`` not sampled yet are sampled now,
        in one batch."""
        if last > self._computed:
            ticks = np.arange(self._computed + 1, last + 1)
            times = ticks.astype(float) * self._period
            commands, self._carried = process_samples(self._carried, times, *self._sample_many(times), self._params)
            self._history[ticks % LIVE_HISTORY_TICKS] = commands
            self._computed = last
        if first <= self._computed - LIVE_HISTORY_TICKS:
            raise ConfigurationError(f"tick {first} of a live stylus is older than the {LIVE_HISTORY_TICKS} ticks kept")
        return self._history[np.arange(first, last + 1) % LIVE_HISTORY_TICKS]
