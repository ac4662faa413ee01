"""A fake Baxter's joint trajectory action servers, ``robot/limb/{side}/follow_joint_trajectory``
(control_msgs/FollowJointTrajectory).

On a real Baxter the SDK's ``joint_trajectory_action_server.py`` (RethinkRobotics/baxter_interface,
``src/joint_trajectory_action/joint_trajectory_action.py``) is a node of its own that follows a goal
through the SDK's Limb; fake-baxter serves the same action itself, with the same semantics, in its
default mode (``position_w_id``: raw position commands at 100 Hz):

- a goal is checked and its tolerances resolved by :mod:`drake_baxter.numerics.joint_trajectory`;
  a refused goal is aborted at once with INVALID_JOINTS or INVALID_GOAL and an ``error_string``
  saying why (counted in ``rejects``); a disabled robot aborts it too (INVALID_GOAL, ours);
- it starts at ``trajectory.header.stamp`` (now when 0) and, at ``RATE_HZ``, sends the spline's
  positions of the named joints as a RAW_POSITION_MODE JointCommand into the arm's command inbox (the
  same checks and counts as the ``joint_command`` topic) and publishes feedback (desired, actual and
  error positions and velocities, ``time_from_start``: the time since the start);
- its clock is the simulation's (:class:`SimulationClock`), as a controller inside a simulator runs
  on the simulator's: the arm follows the trajectory at its pace in simulated time even where
  fake-baxter falls behind real time on a busy machine (its status line says so). Paced at real
  time, the two clocks agree. (The SDK's server runs on ROS time, the wall clock on a real robot.)
- a joint farther than its path tolerance from the desired position aborts with
  PATH_TOLERANCE_VIOLATED; a new goal or a cancel preempts; so does a disabled robot;
- after the last point it keeps commanding it for ``goal_time``, then succeeds (SUCCESSFUL) unless a
  joint is farther than its goal tolerance from it or moves faster than the stopped velocity
  (GOAL_TOLERANCE_VIOLATED).

After an abort or a preemption it commands the arm's current angles once, so it stops where it is;
then, like after a success, it sends nothing more and the arm holds through the limb's
joint_command_timeout. (The SDK's server keeps commanding the last angles at 100 Hz until the next
goal, which fights any other client of the arm; ours does not.)
"""

from __future__ import annotations

import threading

import numpy as np
from pydrake.systems.framework import EventStatus, LeafSystem

from drake_baxter.numerics.joint_trajectory import TrajectoryGoalError, check_goal, tolerances
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.ros.messages import RAW_POSITION_MODE, RejectCounter, ensure_ros_python, message_class

__all__ = ["RATE_HZ", "JointTrajectoryServer", "SimulationClock", "start_trajectory_servers", "trajectory_action_name"]

#: The SDK server's control rate (its --rate default) [Hz].
RATE_HZ = 100.0
SUCCESSFUL, PATH_TOLERANCE_VIOLATED, GOAL_TOLERANCE_VIOLATED = 0, -4, -5


def trajectory_action_name(side: str) -> str:
    return f"/robot/limb/{spec.check_side(side)}/follow_joint_trajectory"


class SimulationClock(LeafSystem):
    """The simulation's time [s], for threads outside the simulator: ``now()`` is the time of the
    newest tick at ``rate_hz`` (thread safe)."""

    def __init__(self, *, rate_hz: float = RATE_HZ):
        super().__init__()
        self._lock, self._time = threading.Lock(), 0.0
        self.DeclarePeriodicPublishEvent(1.0 / rate_hz, 0.0, self._tick)

    def _tick(self, context):
        with self._lock:
            self._time = context.get_time()
        return EventStatus.Succeeded()

    def now(self) -> float:
        with self._lock:
            return self._time


class JointTrajectoryServer(RejectCounter):
    """One arm's FollowJointTrajectory action server (module docstring). ``current()`` gives the arm's
    (q [rad], v [rad/s]) now, in Baxter's joint order; ``command(message)`` takes a JointCommand (the
    arm's LimbInbox.command); ``enabled()`` says whether the robot takes commands; ``clock()`` is the
    simulation's time [s]. ``start()`` advertises it on the master (rospy's node must be up)."""

    def __init__(self, side: str, current, command, enabled, clock, *, rospy, actionlib, rate_hz: float = RATE_HZ):
        super().__init__()
        self.side = spec.check_side(side)
        self._names = spec.arm_joint_names(self.side)
        limits = spec.arm_limits()
        self._lower, self._upper = limits.lower, limits.upper
        self._current, self._command, self._enabled, self._clock = current, command, enabled, clock
        self._rospy, self._rate_hz = rospy, float(rate_hz)
        self._messages = {
            name: message_class(f"control_msgs/FollowJointTrajectory{name}")
            for name in ("Action", "Result", "Feedback")
        }
        self._joint_command = message_class("baxter_core_msgs/JointCommand")
        self._server = actionlib.SimpleActionServer(
            trajectory_action_name(self.side), self._messages["Action"], execute_cb=self._execute, auto_start=False
        )

    def start(self) -> None:
        self._server.start()

    def _finish(self, code: int, text: str, *, aborted: bool = True) -> None:
        result = self._messages["Result"](error_code=code, error_string=text)
        (self._server.set_aborted if aborted else self._server.set_succeeded)(result, text)

    def _send(self, indices, q) -> None:
        self._command(
            self._joint_command(
                mode=RAW_POSITION_MODE, names=[self._names[i] for i in indices], command=[float(value) for value in q]
            )
        )

    def _check(self, goal):
        points = [(list(p.positions), list(p.velocities), p.time_from_start.to_sec()) for p in goal.trajectory.points]
        plan = check_goal(
            goal.trajectory.joint_names, points, self._names, self._lower, self._upper, self._current()[0]
        )
        limits = tolerances(
            goal.trajectory.joint_names,
            [(t.name, t.position) for t in goal.path_tolerance],
            [(t.name, t.position) for t in goal.goal_tolerance],
            goal.goal_time_tolerance.to_sec(),
        )
        if not self._enabled():
            raise TrajectoryGoalError(-1, "the robot is disabled or stopped")
        return plan, limits

    def _execute(self, goal) -> None:
        rospy = self._rospy
        try:
            plan, limits = self._check(goal)
        except TrajectoryGoalError as error:
            self.rejects["invalid_joints" if error.code == -2 else "invalid_goal"] += 1
            self._finish(error.code, str(error))
            return
        self.accepted += 1
        indices = list(plan.indices)
        # The goal's start on the simulation's clock: its stamp's offset from now (0: now).
        stamp = goal.trajectory.header.stamp.to_sec()
        start = self._clock() + (max(0.0, stamp - rospy.get_time()) if stamp else 0.0)
        rate = rospy.Rate(self._rate_hz)
        while True:
            if self._server.is_preempt_requested() or not self._enabled() or rospy.is_shutdown():
                self._send(indices, self._current()[0][indices])
                self._server.set_preempted(self._messages["Result"](error_code=SUCCESSFUL, error_string="preempted"))
                return
            now = self._clock() - start
            if now < 0.0:  # the goal starts later
                rate.sleep()
                continue
            q_desired, v_desired = plan.sample(now)
            q, v = (np.asarray(values, float)[indices] for values in self._current())
            error = q_desired - q
            over = np.flatnonzero((limits.path >= 0.0) & (np.abs(error) >= limits.path))
            if over.size:
                self._send(indices, q)
                j = over[0]
                self._finish(
                    PATH_TOLERANCE_VIOLATED,
                    f"{self._names[indices[j]]} is {error[j]:+.4f} rad off the "
                    f"path at {now:.2f} s (tolerance {limits.path[j]:g} rad)",
                )
                return
            self._send(indices, q_desired)
            self._feedback(indices, now, q_desired, v_desired, q, v)
            if now >= plan.duration_s + limits.goal_time_s:
                break
            rate.sleep()
        q_end, _ = plan.sample(plan.duration_s)
        error = q_end - q
        over = np.flatnonzero((limits.goal > 0.0) & (np.abs(error) > limits.goal))
        if over.size:
            j = over[0]
            self._finish(
                GOAL_TOLERANCE_VIOLATED,
                f"{self._names[indices[j]]} ended {error[j]:+.4f} rad from the goal (tolerance {limits.goal[j]:g} rad)",
            )
        elif limits.stopped_velocity > 0.0 and np.max(np.abs(v)) > limits.stopped_velocity:
            self._finish(
                GOAL_TOLERANCE_VIOLATED,
                f"still moving at {np.max(np.abs(v)):.3f} rad/s at the end "
                f"(stopped below {limits.stopped_velocity:g} rad/s)",
            )
        else:
            self._finish(SUCCESSFUL, "", aborted=False)

    def _feedback(self, indices, now, q_desired, v_desired, q, v) -> None:
        feedback = self._messages["Feedback"]()
        feedback.header.stamp = self._rospy.Time.now()
        feedback.joint_names = [self._names[i] for i in indices]
        elapsed = self._rospy.Duration.from_sec(now)
        for point, positions, velocities in (
            (feedback.desired, q_desired, v_desired),
            (feedback.actual, q, v),
            (feedback.error, q_desired - q, v_desired - v),
        ):
            point.positions, point.velocities = positions.tolist(), velocities.tolist()
            point.time_from_start = elapsed
        self._server.publish_feedback(feedback)


def start_trajectory_servers(builder, rospy, inboxes: dict, current, enabled) -> dict[str, JointTrajectoryServer]:
    """{side: its started JointTrajectoryServer} for each arm's LimbInbox in ``inboxes``, on the clock
    of a SimulationClock added to ``builder`` (named ``trajectory_clock``); ``current(side)`` gives that
    arm's (q, v) now. Needs Debian's python3-actionlib."""
    ensure_ros_python(("actionlib",))
    import actionlib

    clock = builder.AddNamedSystem("trajectory_clock", SimulationClock())
    servers = {
        side: JointTrajectoryServer(
            side, lambda side=side: current(side), inbox.command, enabled, clock.now, rospy=rospy, actionlib=actionlib
        )
        for side, inbox in inboxes.items()
    }
    for server in servers.values():
        server.start()
    return servers
