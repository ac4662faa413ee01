"""The timing plan: every rate, schedule and phase of a teleoperation diagram, from its scenario.

One plain function, :func:`plan_timing`, works out once what the stations need: the
links' event schedules, when a batching planner commits and how many device ticks of
command it may need at once, the rate the Omni renders new force at, and the robot side's
latency. The systems receive their part as constructor arguments; none asks another for
its schedule. The order of events that share a nominal time is fixed in
:mod:`drake_baxter.systems.tick_order`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drake_baxter.numerics.methods import TELEOP_METHODS, planner_method
from drake_baxter.scenario import Scenario
from drake_baxter.systems.rate_mismatch_delay import link_event_schedule
from drake_baxter.systems.tick_order import COMMIT_SHIFT_S, LINK_SHIFT_S
from drake_baxter.validation import is_whole_multiple

__all__ = ["LinkTiming", "TimingPlan", "plan_timing", "safety_latency_s", "solve_phase_s", "styluses_in_batches"]

#: The longest batch a planner takes at once [planner ticks] (its command frame grows with it).
MAX_BATCH_TICKS = 10_000


@dataclass(frozen=True)
class LinkTiming:
    """One direction of the link: rates [Hz], and its events' (period, offset) at nominal times [s];
    whether it sends after its sender's tick and delivers before its receiver's (RateMismatchDelay)."""

    sender_rate_hz: float
    receiver_rate_hz: float
    send: tuple[float, float]
    receive: tuple[float, float]
    send_after_tick: bool = False
    deliver_before_tick: bool = False


@dataclass(frozen=True)
class TimingPlan:
    """What each station needs to know about time (rates [Hz], times [s]).

    Attributes:
        haptic_rate_hz, planner_rate_hz: the Omni's and the planner's rates.
        command_link, feedback_link: operator -> robot and robot -> operator.
        planner_commits: (period, nominal offset, shift) of a batching planner's commits, or
            None: the planner updates every tick. With the command link's sends (shift
            -LINK_SHIFT_S, +LINK_SHIFT_S for link_phase same_tick: one evaluation serves both)
            where they are no sparser than the feedback deliveries, else just after each
            delivery's nominal tick (just before each delivery for same_tick).
        measurement_updates: (period, offset) of the feedback deliveries' nominal ticks,
            where the batching planner's measurement may change; (period, offset,
            -LINK_SHIFT_S) for same_tick (each delivery comes before its tick).
        same_tick: link_phase same_tick: a delivery is used by the planner tick at its own
            nominal time, and the command computed then is sent at once.
        command_frame_ticks: device ticks of command the haptic source keeps for a batching
            planner (0: none).
        force_rate_hz: the rate the Omni renders new feedback force at.
        safety_offset_s: phase of the robot-side guard's ticks (one plant step after the
            command link delivers).
        solve: (rate [Hz], phase [s]) of a robot-rate IK step, or None.
    """

    haptic_rate_hz: float
    planner_rate_hz: float
    command_link: LinkTiming
    feedback_link: LinkTiming
    planner_commits: tuple[float, float, float] | None
    measurement_updates: tuple[float, ...] | None
    command_frame_ticks: int
    force_rate_hz: float
    safety_offset_s: float
    solve: tuple[float, float] | None
    same_tick: bool = False


def safety_latency_s(robot, time_step_s: float) -> float:
    """How long after the command link delivers the SafetySaturation guard takes the command [s].

    The guard ticks one plant step after the link's receiver (no sooner can the plant act on
    it); when the plant step is the whole command period, that is the next receiver tick.
    """
    period = 1.0 / robot.command_rate_hz
    return time_step_s if time_step_s < period - 1e-12 else period


def solve_phase_s(scenario: Scenario) -> float:
    """Phase of a robot-rate IK step that ends one planner tick before the command link sends
    the packet the robot's next tick delivers (the newest sent ``delay`` or more, and strictly,
    before it; see RateMismatchDelay)."""
    T_r, T_p = 1.0 / scenario.robot.command_rate_hz, 1.0 / scenario.planner_rate_hz
    lag = T_p * max(1, math.ceil((scenario.command_link.delay_s - 1e-9) / T_p))
    return (-lag - T_p) % T_r


def _force_rate_hz(scenario: Scenario) -> float:
    """New force arrives at the robot's state rate: render at that rate (the Omni's thermal model
    still steps at the device rate inside each update; the force is held in between)."""
    rate = min(scenario.planner_rate_hz, scenario.robot.state_rate_hz)
    return rate if is_whole_multiple(scenario.omni.rate_hz, rate) else scenario.planner_rate_hz


def _link(scenario: Scenario, name: str, sender_rate_hz: float, receiver_rate_hz: float, **ends) -> LinkTiming:
    config = getattr(scenario, name)
    send, receive = link_event_schedule(
        1.0 / sender_rate_hz, 1.0 / receiver_rate_hz, 0.0, config.delay_s, config.jitter_s, config.loss_probability
    )
    return LinkTiming(sender_rate_hz, receiver_rate_hz, send, receive, **ends)


def _on_grid(schedule: tuple[float, float], planner_period: float) -> tuple[float, float] | None:
    """``schedule`` if it is on the planner's tick grid (period >= 2 ticks), else None. Returned as
    it is, not rounded: an event meant to coincide with another must have the same float times
    (Drake skips a periodic event a few ulps after one it stops at)."""
    period, offset = schedule
    ticks = round(period / planner_period)
    if not (
        is_whole_multiple(period, planner_period)
        and abs(offset / planner_period - round(offset / planner_period)) < 1e-6
        and 1 < ticks <= MAX_BATCH_TICKS
    ):
        return None
    return schedule


def _commit_schedule(
    planner_period: float, sends: tuple[float, float], deliveries: tuple[float, float], same_tick: bool = False
):
    """(commits (period, offset, shift), measurement updates (period, offset)), or (None, None)."""
    deliveries = _on_grid(deliveries, planner_period)
    if deliveries is None:
        return None, None
    sends = _on_grid(sends, planner_period)
    if sends is not None and sends[0] <= deliveries[0] + 1e-12:
        if same_tick:  # each delivery comes before its tick: the planner must know (its updates' shift)
            return (*sends, LINK_SHIFT_S), (*deliveries, -LINK_SHIFT_S)
        return (*sends, -LINK_SHIFT_S), deliveries
    # No evaluation to share: commit where the measurement cannot change inside a batch, just after
    # each delivery (or, when it comes before the tick, just before it).
    period, offset = deliveries
    return (period, offset % period, -LINK_SHIFT_S - COMMIT_SHIFT_S if same_tick else COMMIT_SHIFT_S), None


def styluses_in_batches(styluses) -> bool:
    """Whether each tick's command of every stylus is known by the time it is read, so that a planner may
    batch (plan_timing's ``precomputed_stylus``): a stylus known in advance or sampled in batches (with
    ``sample_many``), or a port that changes only on a grid (``held_period_s``, systems/stylus_port.py)."""
    return all(
        callable(getattr(stylus, "sample_many", None)) or getattr(stylus, "held_period_s", None)
        for stylus in styluses.values()
    )


def plan_timing(scenario: Scenario, *, batches: bool = True, precomputed_stylus: bool = True) -> TimingPlan:
    """The timing plan of ``scenario`` (validated). ``batches=False`` makes the planner update every
    tick; it batches only where nothing can tell (a stylus known in advance, our compiled planner,
    no robot-rate IK step, no coupled arms)."""
    robot, planner = scenario.robot, scenario.planner
    planner_rate = scenario.planner_rate_hz
    same_tick = planner.link_phase == "same_tick"
    command_link = _link(scenario, "command_link", planner_rate, robot.command_rate_hz, send_after_tick=same_tick)
    feedback_link = _link(scenario, "feedback_link", robot.state_rate_hz, planner_rate, deliver_before_tick=same_tick)
    solve = None
    if planner.solve_at_robot_rate and planner_rate > robot.command_rate_hz:
        solve = (robot.command_rate_hz, solve_phase_s(scenario))
    commits = updates = None
    # Coupled arms read each other's targets through CoupledTwist every tick: no batches.
    if (
        batches
        and precomputed_stylus
        and planner_method(planner.method, TELEOP_METHODS).batches
        and solve is None
        and not scenario.coupled_arms
    ):
        commits, updates = _commit_schedule(1.0 / planner_rate, command_link.send, feedback_link.receive, same_tick)
    device_ticks_per_tick = round(scenario.omni.rate_hz / planner_rate)
    frame = round(commits[0] * planner_rate) * device_ticks_per_tick + 1 if commits else 0
    return TimingPlan(
        haptic_rate_hz=scenario.omni.rate_hz,
        planner_rate_hz=planner_rate,
        command_link=command_link,
        feedback_link=feedback_link,
        planner_commits=commits,
        measurement_updates=updates,
        command_frame_ticks=frame,
        force_rate_hz=_force_rate_hz(scenario),
        safety_offset_s=safety_latency_s(robot, scenario.plant.time_step) % (1.0 / robot.command_rate_hz),
        solve=solve,
        same_tick=same_tick,
    )
