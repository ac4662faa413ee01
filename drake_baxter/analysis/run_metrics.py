"""Run metrics of a teleoperation log: what ``summary.json`` reports (see the README for each field).

The tracking error compares the measured end-effector position with the pose integrated
from the operator's twist command while the clutch is held (what the operator asked for),
not with the planner's internal target.
"""

from __future__ import annotations

import numpy as np

from drake_baxter.numerics.kinematics import BaxterArm, rotation_from_quaternion
from drake_baxter.numerics.redundancy import manipulability
from drake_baxter.numerics.vibration import oscillation_metrics
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.scenario import Scenario
from drake_baxter.stations.arm_log import ArmLog
from drake_baxter.systems.self_collision_avoidance import NOT_MEASURED_M

__all__ = ["commanded_path", "summarize", "summarize_arm", "tracking_lag"]


def commanded_path(log: ArmLog, control_frame: str) -> np.ndarray:
    """The end-effector position the operator asked for: the twist integrated while the clutch is held.

    Starts at the measured position at t = 0; each sample's linear velocity
    (rotated into base with the measured orientation when the twist is in the
    end-effector frame) is integrated with the log period.
    """
    t = log.t
    v = log.signals["twist_command"][:, :3].copy()
    if control_frame == "end_effector":
        for i, pose in enumerate(log.signals["ee_pose"]):
            v[i] = rotation_from_quaternion(pose[3:]) @ v[i]
    dt = np.diff(t, prepend=t[0])
    return log.p_ee[0] + np.cumsum(v * dt[:, None], axis=0)


def tracking_lag(t: np.ndarray, p_commanded: np.ndarray, p_measured: np.ndarray, max_lag_s: float = 1.0) -> float:
    """The time shift [s] that best aligns the measured path with the commanded one (least squares)."""
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    if dt <= 0 or np.ptp(p_commanded, axis=0).max() < 1e-6:
        return 0.0
    best, best_cost = 0, np.inf
    for shift in range(0, min(int(max_lag_s / dt), len(t) - 2) + 1):
        cost = np.mean(np.sum((p_measured[shift:] - p_commanded[: len(t) - shift]) ** 2, axis=1))
        if cost < best_cost:
            best, best_cost = shift, cost
    return best * dt


def summarize_arm(side: str, log: ArmLog, scenario: Scenario) -> dict:
    """The per-arm part of ``summary.json`` (see the README for each field)."""
    limits = spec.arm_limits()
    arm = BaxterArm(side, tool=scenario.planner.tool)
    q, qdot = log.q, log.qdot
    clutch = log.signals["clutch"][:, 0] > 0.5
    p_cmd = commanded_path(log, scenario.omni.control_frame)
    error = np.linalg.norm(log.p_ee - p_cmd, axis=1)
    held = error[clutch] if clutch.any() else np.zeros(1)
    past = (q < limits.lower) | (q > limits.upper)
    contact = log.signals["contact"][:, 0] > 0.5
    w = np.array([manipulability(arm.jacobian(qi)) for qi in q[:: max(1, len(q) // 400)]])
    rejected = (
        log.signals["haptic_rejected"][-1, 0]
        + log.signals["planner_rejected"][-1, 0]
        + log.signals["safety_rejected"][-1, 0]
    )
    oscillation = oscillation_metrics(log.t, qdot)
    command = log.signals["desired_state"][:, :7]
    return {
        "max_tracking_error_m": float(held.max()),
        "rms_tracking_error_m": float(np.sqrt(np.mean(held**2))),
        "final_position_error_m": float(error[-1]),
        "lag_s": tracking_lag(log.t, p_cmd, log.p_ee),
        "limit_violations": int(past.any(axis=1).sum()),
        "command_limit_violations": int(((command < limits.lower) | (command > limits.upper)).any(axis=1).sum()),
        "max_joint_speed_ratio": float(np.max(np.abs(qdot) / limits.velocity)),
        "min_manipulability": float(w.min()),
        "contacts": int(np.count_nonzero(contact[1:] & ~contact[:-1]) + int(contact[0])),
        "contact_time_s": float(contact.sum() / scenario.log_rate_hz),
        "max_force_N": float(np.linalg.norm(log.signals["rendered_force"], axis=1).max()),
        "min_distance_m": float(log.signals["distance"][:, 0].min()),
        "rejected_commands": int(rejected),
        "timed_out_s": float(log.signals["timed_out"][:, 0].sum() / scenario.log_rate_hz),
        "oscillation_index": float(oscillation["oscillation_index"]),
        "vibrating": bool(oscillation["vibrating"]),
        "sign_reversals_per_s": float(np.max(oscillation["sign_reversals_per_s"])),
        **safety_metrics(log, scenario),
    }


def safety_metrics(log: ArmLog, scenario: Scenario) -> dict:
    """Baxter's own safety in ``summary.json``: the samples whose measured speed is past a joint's
    limit, the self-collision avoidance's holds, closest approach and contacts (a checked robot
    pair at negative distance: only a suppressed arm gets there), and contact safety's impacts, time
    held by them, the peak of max_i |r_i| / threshold_i and each joint's largest estimated external
    torque."""
    limits = spec.arm_limits()
    over = np.abs(log.qdot) > limits.velocity
    metrics = {
        "speed_limit_excess_samples": int(over.any(axis=1).sum()),
        "max_speed_excess_ratio": float(max(0.0, np.max(np.abs(log.qdot) / limits.velocity) - 1.0)),
    }
    state = log.signals.get("avoidance_state")
    if state is not None and len(state):
        held = state[:, 0] > 0.5
        finite = state[state[:, 2] < NOT_MEASURED_M, 2]
        metrics.update(
            {
                "self_collision_holds": int(np.count_nonzero(held[1:] & ~held[:-1]) + int(held[0])),
                "self_collision_held_s": float(held.sum() / scenario.log_rate_hz),
                "self_collision_min_distance_m": float(finite.min()) if finite.size else None,
                "self_contacts": int(state[-1, 4]),
            }
        )
    detection, torque = log.signals.get("collision_detection_state"), log.signals.get("external_torque")
    if detection is not None and len(detection):  # contact safety (zeros when it is off)
        metrics.update(
            {
                "impacts": int(detection[-1, 1]),
                "impact_held_s": float((detection[:, 0] > 0.5).sum() / scenario.log_rate_hz),
                "peak_impact_ratio": float(detection[:, 3].max()),
            }
        )
    if torque is not None and len(torque):
        metrics["max_external_torque_Nm"] = np.abs(torque).max(axis=0).tolist()
    return metrics


def summarize(scenario: Scenario, logs: dict[str, ArmLog], wall_s: float, collisions: dict | None = None) -> dict:
    """``summary.json``: the run's identity, its speed, and the per-arm metrics; with a scene, its
    ``collisions`` (numerics.contact_episodes.collision_metrics)."""
    summary = {
        "scenario": scenario.name,
        "duration_s": scenario.duration_s,
        "wall_s": wall_s,
        "realtime_factor": scenario.duration_s / wall_s if wall_s > 0 else float("inf"),
        "haptic_hz": scenario.omni.rate_hz,
        "planner_hz": scenario.planner_rate_hz,
        "robot_command_hz": scenario.robot.command_rate_hz,
        "method": scenario.planner.method,
        "joint_feedback": scenario.planner.joint_feedback,
        "arms": {side: summarize_arm(side, log, scenario) for side, log in logs.items()},
    }
    if collisions is not None:
        summary["collisions"] = collisions
    return summary
