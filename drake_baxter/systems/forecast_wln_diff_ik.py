"""The thesis's motion planner as a sampled Drake system: forecast weighted least-norm differential IK."""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.kinematics import BaxterArm, pose_from_vector, pose_to_vector
from drake_baxter.numerics.methods import COMPILED_METHODS
from drake_baxter.numerics.planner import (
    JOINT_FEEDBACK,
    PlannerSettings,
    PlannerState,
    follow_operator,
    ik_step,
    reference_angles,
)
from drake_baxter.numerics.planner_kernel import CompiledPlanner
from drake_baxter.numerics.redundancy import RateResolver
from drake_baxter.robot.baxter_spec import ArmLimits
from drake_baxter.systems.tick_order import COMMIT_SHIFT_S, LINK_SHIFT_S
from drake_baxter.validation import is_whole_multiple

__all__ = [
    "BatchedForecastWLNDiffIK",
    "DIAGNOSTICS_SIZE",
    "ForecastWLNDiffIK",
    "ForecastWLNDiffIKBase",
    "SIGNALS_LAYOUT",
    "SplitRateForecastWLNDiffIK",
    "TICK_TOLERANCE_S",
]

#: Diagnostics output: [w, k, W^-1 diagonal (7, 0 = frozen joint), condition codes (7)].
DIAGNOSTICS_SIZE = 16

#: A time within this of a tick's nominal time is at that tick [s] (Drake's event times are
#: offset + k period, a few ulps off the nominal ones).
TICK_TOLERANCE_S = 1e-9

#: The ``signals`` output: the other four outputs stacked (one port for a logger to read).
SIGNALS_LAYOUT = {
    "q_command": slice(0, 7),
    "target_pose": slice(7, 14),
    "diagnostics": slice(14, 30),
    "rejected_commands": slice(30, 31),
}
# A batching planner's one state group and its pending-ticks cache: the signals, q_prev, the index
# of the last tick taken, and the measurement read at the last commit.
_Q_PREV, _LAST, _HELD = slice(31, 38), 38, slice(39, 46)
_BATCH_SIZE = 46
# PlannerState's arrays (q_command, q_prev, target, diagnostics, rejected) in that layout.
_STATE_ROWS = (
    SIGNALS_LAYOUT["q_command"],
    _Q_PREV,
    SIGNALS_LAYOUT["target_pose"],
    SIGNALS_LAYOUT["diagnostics"],
    SIGNALS_LAYOUT["rejected_commands"],
)


class ForecastWLNDiffIKBase(LeafSystem):
    """What the planner's systems share: the parameters, the arm, the compiled tick and the inputs
    ``twist_command``, ``command_stamp`` and ``q_measured``; a subclass declares the state, the
    events and the outputs (the ports of :class:`ForecastWLNDiffIK`).

    Args:
        side: "right" or "left". q0: the starting angles (7) [rad], within ``limits``.
        rate_hz: the planner's tick rate [Hz]. settings: the tick's PlannerSettings.
        tool: the controlled frame ("gripper"). command_timeout_s: a command older than this is stale [s].
    """

    def __init__(
        self,
        side: str,
        q0,
        limits: ArmLimits,
        *,
        rate_hz: float,
        settings: PlannerSettings,
        tool: str = "gripper",
        command_timeout_s: float = 0.2,
    ):
        super().__init__()
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise ConfigurationError(f"ForecastWLNDiffIK rate_hz must be finite and > 0, got {rate_hz!r}")
        if not (np.isfinite(command_timeout_s) and command_timeout_s > 0):
            raise ConfigurationError(
                f"ForecastWLNDiffIK command_timeout_s must be finite and > 0, got {command_timeout_s!r}"
            )
        if settings.method not in COMPILED_METHODS:
            raise ConfigurationError(f"planner method must be one of {COMPILED_METHODS}, got {settings.method!r}")
        if settings.joint_feedback not in JOINT_FEEDBACK:
            raise ConfigurationError(
                f"planner joint_feedback must be one of {JOINT_FEEDBACK}, got {settings.joint_feedback!r}"
            )
        q0 = np.asarray(q0, dtype=float)
        limits.check_within(q0, what="ForecastWLNDiffIK q0")
        self._arm = BaxterArm(side, tool=tool)
        self._limits = limits
        self._settings = settings
        self._resolver = RateResolver(limits, settings.method, settings.params)
        self._rate_hz = rate_hz
        self._period = 1.0 / rate_hz
        self._timeout = command_timeout_s
        self._compiled = CompiledPlanner(
            self._arm, limits, settings, dt=self._period, command_timeout_s=command_timeout_s
        )
        self._twist_port = self.DeclareVectorInputPort("twist_command", 6)
        self._stamp_port = self.DeclareVectorInputPort("command_stamp", 1)
        self._q_measured_port = self.DeclareVectorInputPort("q_measured", 7)
        diagnostics0 = np.zeros(DIAGNOSTICS_SIZE)
        diagnostics0[2:9] = 1.0
        # The initial (q_command, q_prev, target, diagnostics, rejected): PlannerState's arrays.
        self._initial = (q0, q0, pose_to_vector(self._arm.fk(q0)), diagnostics0, np.zeros(1))

    def _declare_groups(self) -> None:
        """One discrete state group per output, so that the outputs (and logging them) cost no Python."""
        (self._q_command, self._q_prev, self._target, self._diagnostics, self._rejected) = (
            self.DeclareDiscreteState(value) for value in self._initial
        )

    def _declare_group_outputs(self) -> None:
        groups = {
            "q_command": self._q_command,
            "target_pose": self._target,
            "diagnostics": self._diagnostics,
            "rejected_commands": self._rejected,
        }
        for name in SIGNALS_LAYOUT:
            self.DeclareStateOutputPort(name, groups[name])
        self.DeclareVectorOutputPort("signals", 31, self._calc_signals, prerequisites_of_calc={self.xd_ticket()})

    @property
    def period(self) -> float:
        """Planner period [s]."""
        return self._period

    @property
    def arm(self) -> BaxterArm:
        """The arm kinematics (and tool frame) the planner controls."""
        return self._arm

    def _state(self, discrete_state) -> PlannerState:
        """The planner state as views into ``discrete_state`` (written in place)."""
        return PlannerState(
            *(
                discrete_state.get_mutable_value(index)
                for index in (self._q_command, self._q_prev, self._target, self._diagnostics, self._rejected)
            )
        )

    def _calc_signals(self, context, output: BasicVector):
        output.SetFromVector(
            np.concatenate(
                [
                    context.get_discrete_state(index).get_value()
                    for index in (self._q_command, self._target, self._diagnostics, self._rejected)
                ]
            )
        )


class ForecastWLNDiffIK(ForecastWLNDiffIKBase):
    """Joint-position commands for one arm from the operator's twist, at the planner's own rate:
    every tick advances the target and takes one IK step (the compiled planner tick).

    .. pydrake_system::

        name: ForecastWLNDiffIK
        input_ports:
        - twist_command
        - command_stamp
        - q_measured
        - command_frame (BatchedForecastWLNDiffIK only)
        output_ports:
        - q_command
        - target_pose
        - diagnostics
        - rejected_commands
        - signals

    ``twist_command`` (6) is [v; w] [m/s, rad/s] in the control frame;
    ``command_stamp`` (1) the time it was sampled [s]: a command older than
    ``command_timeout_s`` is stale and stops the arm (the target is re-anchored
    to the reference pose, so nothing is made up afterwards). ``q_measured``
    (7) [rad] are the angles delivered by the link. A non-finite twist is
    rejected (counted in ``rejected_commands``) and the arm holds. Outputs:
    ``q_command`` (7) [rad]; ``target_pose`` (7) [p; quaternion wxyz] of the
    tool in base; ``diagnostics`` (16) = [w, k, W^-1 diagonal, condition codes];
    ``signals`` (31) the four outputs stacked (SIGNALS_LAYOUT), one port for a logger.

    The same ticks run otherwise in :class:`SplitRateForecastWLNDiffIK` (the IK step at a slower
    rate) and :class:`BatchedForecastWLNDiffIK` (in compiled batches). Arguments:
    :class:`ForecastWLNDiffIKBase`.
    """

    def __init__(self, side: str, q0, limits: ArmLimits, **kwargs):
        super().__init__(side, q0, limits, **kwargs)
        self._declare_groups()
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)
        self._declare_group_outputs()

    def _update(self, context, discrete_state):
        """Every tick: the target follows the twist and one IK step is taken (planner_update)."""
        command = np.empty((1, 7))
        command[0, :6] = self._twist_port.Eval(context)
        command[0, 6] = self._stamp_port.Eval(context)[0]
        self._compiled.run(
            self._state(discrete_state),
            command,
            0,
            1,
            1,
            round(context.get_time() / self._period),
            self._q_measured_port.Eval(context),
        )


class SplitRateForecastWLNDiffIK(ForecastWLNDiffIKBase):
    """:class:`ForecastWLNDiffIK` with the IK step (the costly part) at ``solve_rate_hz``, with phase
    ``solve_offset_s``, while the target still follows the twist at ``rate_hz`` (the scenario's
    ``planner.solve_at_robot_rate``): the diagram phases the step to finish just before the command
    link sends, so the robot gets a command as fresh as with a step every tick. The same ports.

    Args:
        solve_rate_hz: the IK step's rate [Hz], a divisor of rate_hz.
        solve_offset_s: its phase [s], in [0, 1/solve_rate_hz). Others: :class:`ForecastWLNDiffIKBase`.
    """

    def __init__(
        self,
        side: str,
        q0,
        limits: ArmLimits,
        *,
        rate_hz: float,
        solve_rate_hz: float,
        solve_offset_s: float = 0.0,
        **kwargs,
    ):
        super().__init__(side, q0, limits, rate_hz=rate_hz, **kwargs)
        if not (np.isfinite(solve_rate_hz) and solve_rate_hz > 0 and is_whole_multiple(rate_hz, solve_rate_hz)):
            raise ConfigurationError(
                f"ForecastWLNDiffIK solve_rate_hz must divide rate_hz = {rate_hz}, got {solve_rate_hz!r}"
            )
        if not (np.isfinite(solve_offset_s) and 0.0 <= solve_offset_s < 1.0 / solve_rate_hz):
            raise ConfigurationError(
                f"ForecastWLNDiffIK solve_offset_s must be in [0, 1/solve_rate_hz), got {solve_offset_s!r}"
            )
        self._solve_period = 1.0 / solve_rate_hz
        self._declare_groups()
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._follow)
        self.DeclarePeriodicDiscreteUpdateEvent(self._solve_period, solve_offset_s, self._solve)
        self._declare_group_outputs()

    def _inputs(self, context, discrete_state):
        """(twist, q_measured, q_command, reference, fresh), or None for a rejected (NaN) twist."""
        twist = self._twist_port.Eval(context)
        q_command = context.get_discrete_state(self._q_command).get_value()
        if not np.all(np.isfinite(twist)):
            rejected = discrete_state.get_mutable_vector(self._rejected)
            rejected.SetAtIndex(0, rejected.GetAtIndex(0) + 1.0)
            return None  # hold: the command and target stay as they were
        q_measured = self._q_measured_port.Eval(context)
        if not np.all(np.isfinite(q_measured)):
            q_measured = q_command  # never let a broken measurement into the solve
        fresh = context.get_time() - self._stamp_port.Eval(context)[0] <= self._timeout
        return twist, q_measured, q_command, reference_angles(self._settings, q_command, q_measured), fresh

    def _follow(self, context, discrete_state):
        """Split mode, every tick: the target follows the twist (or re-anchors when stale)."""
        inputs = self._inputs(context, discrete_state)
        if inputs is None:
            return
        twist, _, _, reference, fresh = inputs
        X_ref = self._arm.fk(reference)
        X_target = pose_from_vector(context.get_discrete_state(self._target).get_value())
        X_next = follow_operator(X_target, twist, self._period, X_ref, self._settings) if fresh else X_ref
        discrete_state.get_mutable_vector(self._target).SetFromVector(pose_to_vector(X_next))

    def _solve(self, context, discrete_state):
        """Split mode, at the solve rate: one IK step towards the current target."""
        inputs = self._inputs(context, discrete_state)
        if inputs is None or not inputs[4]:
            return
        _, q_measured, q_command, reference, _ = inputs
        q_prev = context.get_discrete_state(self._q_prev).get_value().copy()
        discrete_state.get_mutable_vector(self._q_prev).SetFromVector(reference)
        tick = ik_step(
            self._arm,
            self._limits,
            self._settings,
            q_command=q_command,
            q_measured=q_measured,
            q_prev_reference=q_prev,
            X_target=pose_from_vector(context.get_discrete_state(self._target).get_value()),
            dt=self._solve_period,
            resolver=self._resolver,
        )
        self._write_step(discrete_state, tick, write_target=False)

    def _write_step(self, discrete_state, tick, write_target: bool = True):
        discrete_state.get_mutable_vector(self._q_command).SetFromVector(tick.q_command)
        if write_target:
            discrete_state.get_mutable_vector(self._target).SetFromVector(pose_to_vector(tick.X_target))
        weights = tick.solution.weights
        discrete_state.get_mutable_vector(self._diagnostics).SetFromVector(
            np.concatenate(
                [
                    [tick.solution.w, tick.solution.k],
                    np.where(np.isinf(weights), 0.0, 1.0 / weights),
                    tick.solution.conditions,
                ]
            )
        )


class BatchedForecastWLNDiffIK(ForecastWLNDiffIKBase):
    """:class:`ForecastWLNDiffIK`'s ticks run compiled, in batches, with no Python per tick, reading
    the command of every tick from a HapticSource's ``command_frame`` (an extra input port) at
    ``haptic_rate_hz``. The same outputs.

    The outputs take the pending ticks (every tick before the time they are read, since the last
    commit) when they are evaluated, so any reader at any time sees what a planner updating every
    tick gives; the state commits them at ``offset + n period`` (``commits = (period, offset)``),
    ``commit_shift_s`` off the nominal tick (the diagram commits with the command link's sends, so
    both read one evaluation). ``q_measured`` may change between commits only at the nominal ticks
    ``measurement_updates = (period, offset)`` (the feedback deliveries, each taking effect from the
    tick after its own, see drake_baxter.systems.tick_order), at most once per batch: the ticks up
    to such a change use the measurement read at the last commit (q0 before the first), the later
    ones the current one. Without ``measurement_updates`` the input must not change between commits.
    The frame must hold the device ticks of the longest batch, ``period / rate_hz`` planner ticks
    (``frame_ticks``). ``planner.link_phase: same_tick``: ``measurement_updates = (period, offset,
    shift)`` with a negative ``shift``: each delivery comes just before its tick and takes effect
    from that tick itself. Others: :class:`ForecastWLNDiffIKBase`.
    """

    def __init__(
        self,
        side: str,
        q0,
        limits: ArmLimits,
        *,
        rate_hz: float,
        commits: tuple[float, float],
        haptic_rate_hz: float,
        frame_ticks: int,
        commit_shift_s: float = COMMIT_SHIFT_S,
        measurement_updates: tuple[float, ...] | None = None,
        **kwargs,
    ):
        super().__init__(side, q0, limits, rate_hz=rate_hz, **kwargs)
        commit_period, commit_offset = self._checked_commits(commits)
        self._checked_frame(haptic_rate_hz, frame_ticks, commit_period)
        if not (np.isfinite(commit_shift_s) and abs(commit_shift_s) < 0.01 * self._period):
            raise ConfigurationError(
                f"ForecastWLNDiffIK commit_shift_s must be far below a tick, got {commit_shift_s!r}"
            )
        self._updates = (
            None if measurement_updates is None else self._checked_updates(measurement_updates, commit_period)
        )
        # A delivery's event time minus its nominal tick's (default: just after the tick), and the
        # ticks by which it leads its effect (1: a delivery before its tick is used by that tick).
        self._delivery_shift_s = (
            LINK_SHIFT_S
            if measurement_updates is None or len(measurement_updates) < 3
            else float(measurement_updates[2])
        )
        if not abs(self._delivery_shift_s) < 0.01 * self._period:
            raise ConfigurationError(
                f"ForecastWLNDiffIK measurement_updates' shift must be far below a tick, got {measurement_updates!r}"
            )
        self._lead = 1 if self._delivery_shift_s < 0.0 else 0
        self._frame_port = self.DeclareVectorInputPort("command_frame", 1 + 7 * frame_ticks)
        # One group (one read per evaluation); the outputs come from the pending-ticks cache.
        state0 = np.zeros(_BATCH_SIZE)
        for rows, value in zip(_STATE_ROWS, self._initial):
            state0[rows] = value
        state0[_LAST], state0[_HELD] = -1.0, self._initial[0]
        self._batch = self.DeclareDiscreteState(state0)
        self._pending = self.DeclareCacheEntry(
            "pending ticks",
            ValueProducer(allocate=AbstractValue.Make(state0.copy()).Clone, calc=self._calc_pending),
            prerequisites_of_calc={
                self.time_ticket(),
                self.xd_ticket(),
                self._frame_port.ticket(),
                self._q_measured_port.ticket(),
            },
        )
        self.DeclarePeriodicDiscreteUpdateEvent(
            commit_period, (commit_offset + commit_shift_s) % commit_period, self._commit
        )
        for name, rows in dict(SIGNALS_LAYOUT, signals=slice(0, 31)).items():
            self.DeclareVectorOutputPort(
                name, rows.stop - rows.start, self._pending_output(rows), prerequisites_of_calc={self._pending.ticket()}
            )

    def _checked_frame(self, haptic_rate_hz, frame_ticks, commit_period: float) -> None:
        """The device ticks per planner tick and the frame's size, checked against the longest batch."""
        if not (
            haptic_rate_hz is not None
            and np.isfinite(haptic_rate_hz)
            and is_whole_multiple(haptic_rate_hz, self._rate_hz)
        ):
            raise ConfigurationError(
                f"ForecastWLNDiffIK commits need haptic_rate_hz, a whole multiple of "
                f"rate_hz = {self._rate_hz}, got {haptic_rate_hz!r}"
            )
        self._device_ticks_per_tick = round(haptic_rate_hz / self._rate_hz)
        needed = round(commit_period / self._period) * self._device_ticks_per_tick + 1
        if not (isinstance(frame_ticks, int) and frame_ticks >= needed):
            raise ConfigurationError(
                f"ForecastWLNDiffIK commits every {commit_period} s need a command frame "
                f"of frame_ticks >= {needed} device ticks, got {frame_ticks!r}"
            )
        self._frame_ticks = frame_ticks

    def _on_tick_grid(self, t: float) -> bool:
        """Whether ``t`` [s] is 0 or a whole number of ticks."""
        return t == 0.0 or (t > 0.0 and is_whole_multiple(t, self._period))

    def _checked_commits(self, commits) -> tuple[float, float]:
        try:
            period, offset = float(commits[0]), float(commits[1])
        except (TypeError, ValueError, IndexError):
            raise ConfigurationError(f"ForecastWLNDiffIK commits must be (period, offset), got {commits!r}") from None
        if not (
            np.isfinite(period)
            and is_whole_multiple(period, self._period)
            and 0.0 <= offset < period
            and self._on_tick_grid(offset)
        ):
            raise ConfigurationError(
                f"ForecastWLNDiffIK commits: the period must be a whole number of ticks ({self._period} s) and "
                f"the offset a tick time in [0, period), got {commits!r}"
            )
        return period, offset

    def _checked_updates(self, updates, commit_period: float) -> tuple[int, int]:
        """measurement_updates as (period, offset) in ticks; no two may fall inside one batch."""
        try:
            period, offset = float(updates[0]), float(updates[1])
        except (TypeError, ValueError, IndexError):
            raise ConfigurationError(
                f"ForecastWLNDiffIK measurement_updates must be (period, offset), got {updates!r}"
            ) from None
        if not (
            np.isfinite(period)
            and is_whole_multiple(period, self._period)
            and self._on_tick_grid(offset)
            and period >= commit_period - 1e-12
        ):
            raise ConfigurationError(
                f"ForecastWLNDiffIK measurement_updates {updates!r} must be on the tick grid ({self._period} s) and "
                f"no closer together than the commits ({commit_period} s)"
            )
        ticks = round(period / self._period)
        return ticks, round(offset / self._period) % ticks

    def _calc_pending(self, context, value):
        """The committed state advanced by every tick before now (the last entry: its tick). A reader
        at a tick's own time sees the state before that tick, as Drake orders simultaneous events."""
        x = value.get_mutable_value()
        x[:] = context.get_discrete_state(self._batch).get_value()
        last = int(x[_LAST])
        now = math.ceil((context.get_time() - TICK_TOLERANCE_S) / self._period) - 1
        if now <= last:
            return
        x[_LAST] = now
        frame = self._frame_port.Eval(context)
        # Tick j reads the command of the last device tick strictly before it, as in _update.
        step = self._device_ticks_per_tick
        row0 = (last + 1) * step - 1 - (int(frame[0]) - self._frame_ticks + 1)
        if row0 < 0:
            raise RuntimeError(
                f"{self.get_name()}: {now - last} ticks pending at t = {context.get_time()} s "
                f"exceed the command frame of {self._frame_ticks} device ticks"
            )
        rows = frame[1:].reshape(self._frame_ticks, 7)
        state = PlannerState(*(x[rows] for rows in _STATE_ROWS))
        change = last  # the ticks up to it see the measurement held at the commit, the later ones the input
        top = now + self._lead  # the latest delivery tick that can affect a pending tick
        if self._updates is not None and top >= self._updates[1]:
            period, offset = self._updates
            delivered = offset + period * ((top - offset) // period)  # the latest delivery tick up to top ...
            if delivered * self._period + self._delivery_shift_s > context.get_time() + TICK_TOLERANCE_S:
                delivered -= period  # ... that has arrived (a delivery comes LINK_SHIFT_S off its tick)
            change = max(last, delivered - self._lead)
        if change > last:
            self._compiled.run(state, rows, row0, step, change - last, last + 1, x[_HELD].copy())
        self._compiled.run(
            state,
            rows,
            row0 + (change - last) * step,
            step,
            now - change,
            change + 1,
            self._q_measured_port.Eval(context),
        )

    def _pending_output(self, rows: slice):
        def calc(context, output: BasicVector):
            output.SetFromVector(self._pending.Eval(context)[rows])

        return calc

    def _commit(self, context, discrete_state):
        """Makes the pending ticks the state."""
        state = discrete_state.get_mutable_value(self._batch)
        state[:] = self._pending.Eval(context)
        state[_HELD] = self._q_measured_port.Eval(context)
