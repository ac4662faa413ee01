"""A sweep's grid: its axes, one cell's run and row (run in a worker process), and the verdict over the rows.

A row holds :data:`ROW_FIELDS`; :func:`run_one` never raises (a failure is the row's ``error``).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, VectorLogSink

from drake_baxter.analysis.rate_loop_analysis import analytic_stable, diagram_stable, servo2_stable
from drake_baxter.analysis.run_metrics import summarize_arm
from drake_baxter.errors import ConfigurationError
from drake_baxter.jobs.fixes import sweep_scenario, with_time_step
from drake_baxter.numerics.vibration import oscillation_metrics
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.model import READY_POSE, add_baxter, filter_robot_self_collisions, set_servo_bandwidth
from drake_baxter.runs.scenario_run import run_scenario
from drake_baxter.scenario import SCENARIO_DIR, SERVO_BANDWIDTH_RANGE_RAD_S, default_plant_config

__all__ = [
    "DEFAULT_GRID",
    "DEFAULT_SWEEP_SCENARIO",
    "DIVERGED_TRACKING_ERROR_M",
    "MAX_SWEEP_CELLS",
    "ROW_FIELDS",
    "check_list",
    "check_servo_list",
    "identify_servo_lag",
    "nan_row",
    "recommend_fix",
    "run_one",
]

#: The base scenario of ``drake-baxter sweep``.
DEFAULT_SWEEP_SCENARIO = SCENARIO_DIR / "rate_mismatch.yaml"
#: Columns of sweep.csv (the first eleven are the issue's; the rest are diagnostics and the servo axis).
ROW_FIELDS = (
    "haptic_hz",
    "robot_hz",
    "delay_ms",
    "fix",
    "oscillation_index",
    "vibrating",
    "diverged",
    "rms_tracking_error_m",
    "lag_s",
    "wall_s",
    "error",
    "planner_hz",
    "max_tracking_error_m",
    "sign_reversals_per_s",
    "max_joint_speed_ratio",
    "analytic_stable",
    "servo2_stable",
    "diagram_stable",
    "servo_rad_s",
)
#: The default grid of ``drake-baxter sweep`` (haptic [Hz], robot [Hz], one-way delay [ms]): the
#: thesis's 1 kHz against Baxter's 100 Hz, and down to the 10 and 20 Hz Omni of its remedy.
DEFAULT_GRID = {
    "haptic_hz": (10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0),
    "robot_hz": (10.0, 50.0, 100.0, 250.0, 1000.0),
    "delay_ms": (0.0, 50.0, 200.0),
}
#: Most cells a sweep may have (at about 2 runs a second on 2 cores, 10 000 take 1.5 h).
MAX_SWEEP_CELLS = 10_000
#: An end effector this far from the operator's commanded path [m] has lost the loop.
DIVERGED_TRACKING_ERROR_M = 0.1
#: Joint-position step of the servo identification [rad].
_IDENTIFICATION_STEP_RAD = 0.02


@lru_cache(maxsize=8)
def identify_servo_lag(time_step_s: float = 0.002, bandwidth_rad_s: float = spec.SERVO_BANDWIDTH_RAD_S) -> float:
    """Equivalent first-order lag tau [s] of the plant's PD joint servo, from a step response.

    Each arm joint of the MultibodyPlant (gravity compensated, PD position actuators at
    ``bandwidth_rad_s``) gets a ``_IDENTIFICATION_STEP_RAD`` step in its desired position (desired velocity
    0) from the ready pose; tau is the time the joint takes to cover 63.2 % of the step
    (a first-order lag's time constant), the median over the joints of the right arm.
    """

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(with_time_step(default_plant_config(), time_step_s), builder)
    instances = add_baxter(plant)
    set_servo_bandwidth(plant, instances, bandwidth_rad_s)
    plant.Finalize()
    filter_robot_self_collisions(plant, scene_graph, instances)
    hold = builder.AddSystem(ConstantVectorSource(np.zeros(2)))
    builder.Connect(hold.get_output_port(), plant.get_desired_state_input_port(instances.torso))
    for side in spec.SIDES:
        q_desired = READY_POSE[side] + (_IDENTIFICATION_STEP_RAD if side == "right" else 0.0)
        source = builder.AddSystem(ConstantVectorSource(np.concatenate([q_desired, np.zeros(7)])))
        builder.Connect(source.get_output_port(), plant.get_desired_state_input_port(instances.arms[side]))
    sink = builder.AddSystem(VectorLogSink(14, time_step_s))
    builder.Connect(plant.get_state_output_port(instances.arms["right"]), sink.get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    for side in spec.SIDES:
        plant.SetPositions(plant_context, instances.arms[side], READY_POSE[side])
    simulator.AdvanceTo(1.0)
    log = sink.FindLog(context)
    t, q = log.sample_times(), log.data()[:7].T
    progress = (q - READY_POSE["right"]) / _IDENTIFICATION_STEP_RAD
    taus = [float(t[np.argmax(progress[:, j] >= 1.0 - math.exp(-1.0))]) for j in range(7)]
    return float(np.median(taus))


def nan_row(job: dict, error: str) -> dict:
    """The row of ``job`` with no result: NaN metrics, ``error`` saying why."""
    row = {key: float("nan") for key in ROW_FIELDS}
    row.update(
        haptic_hz=float(job["haptic_hz"]),
        robot_hz=float(job["robot_hz"]),
        delay_ms=float(job["delay_ms"]),
        fix=job["fix"],
        vibrating=False,
        diverged=False,
        error=error,
        analytic_stable=None,
        servo2_stable=None,
        diagram_stable=None,
        wall_s=0.0,
        servo_rad_s=float("nan") if job.get("servo_rad_s") is None else float(job["servo_rad_s"]),
    )
    return row


def run_one(job: dict) -> dict:
    """Runs one sweep combination; never raises (a failure is returned as the row's ``error``).

    Args:
        job: ``base`` (Scenario), ``haptic_hz``, ``robot_hz``, ``delay_ms``, ``fix``,
            ``duration_s`` (or None), ``tau`` [s] for the analytic verdict, ``servo_rad_s``
            (or None: the base's), and optionally
            ``trace`` (True: the row also holds ``t`` and ``qdot`` arrays of the swept arm).
    Returns:
        A row with the :data:`ROW_FIELDS` (``error`` is "" on success).
    """
    try:
        scenario = sweep_scenario(
            job["base"],
            job["haptic_hz"],
            job["robot_hz"],
            job["delay_ms"],
            job["fix"],
            job.get("duration_s"),
            job.get("servo_rad_s"),
        )
        side = scenario.arms[0].side
        logs, wall = run_scenario(scenario, progress=False)
        log = logs[side]
        summary = summarize_arm(side, log, scenario)
        diverged = bool(
            oscillation_metrics(log.t, log.qdot, speed_limit=spec.arm_limits().velocity)["diverged"]
            or not np.all(np.isfinite(log.signals["state"]))
            or summary["max_tracking_error_m"] > DIVERGED_TRACKING_ERROR_M
        )
        row = nan_row(job, "")
        row.update(
            oscillation_index=summary["oscillation_index"],
            vibrating=summary["vibrating"],
            diverged=diverged,
            rms_tracking_error_m=summary["rms_tracking_error_m"],
            lag_s=summary["lag_s"],
            wall_s=float(wall),
            planner_hz=scenario.planner_rate_hz,
            max_tracking_error_m=summary["max_tracking_error_m"],
            sign_reversals_per_s=summary["sign_reversals_per_s"],
            max_joint_speed_ratio=summary["max_joint_speed_ratio"],
            analytic_stable=analytic_stable(scenario, job["tau"]),
            servo2_stable=servo2_stable(scenario),
            diagram_stable=diagram_stable(scenario),
            servo_rad_s=scenario.robot.servo_bandwidth_rad_s,
        )
        if job.get("trace"):
            row.update(t=log.t, qdot=log.qdot)
        return row
    except Exception as error:  # noqa: BLE001 (one bad combination must not lose the others)
        return nan_row(job, f"{type(error).__name__}: {error}")


def recommend_fix(rows: list[dict]) -> str | None:
    """The fix calm on every grid point (no error, not vibrating, not diverged), then the smallest mean lag.

    Ties on lag go to the smaller mean RMS tracking error. If no fix is calm
    everywhere, the one calm on the most grid points (then smallest lag) is returned.
    A recommendation needs successful runs: None when no run is calm (every run failed,
    vibrated or diverged), and for no rows.
    """
    by_fix: dict[str, list[dict]] = {}
    for row in rows:
        by_fix.setdefault(row["fix"], []).append(row)

    def calm(row):
        return not row["error"] and not row["vibrating"] and not row["diverged"]

    if not any(calm(row) for row in rows):
        return None

    def key(fix):
        fix_rows = by_fix[fix]
        ok = [r for r in fix_rows if calm(r)]
        lag = np.mean([r["lag_s"] for r in ok]) if ok else math.inf
        rms = np.mean([r["rms_tracking_error_m"] for r in ok]) if ok else math.inf
        return (-(len(ok) / len(fix_rows)), lag, rms, fix)

    return min(by_fix, key=key) if by_fix else None


def check_servo_list(values) -> list[float]:
    """The servo bandwidths [rad/s] as floats, each in SERVO_BANDWIDTH_RANGE_RAD_S; else ConfigurationError."""
    low, high = SERVO_BANDWIDTH_RANGE_RAD_S
    values = check_list("servo_rad_s", values, True, high, "robot.servo_bandwidth_rad_s's range")
    if any(v < low for v in values):
        raise ConfigurationError(
            f"sweep servo_rad_s must be in [{low:g}, {high:g}] rad/s "
            f"(robot.servo_bandwidth_rad_s's range), got {[v for v in values if v < low]}"
        )
    return values


def check_list(name: str, values, minimum_exclusive: bool, maximum: float, why: str) -> list[float]:
    """One axis of the grid as distinct finite floats in range (``why`` names the range); else ConfigurationError."""
    try:
        values = [float(v) for v in values]
    except (TypeError, ValueError, OverflowError):
        raise ConfigurationError(f"sweep {name} must be a list of numbers, got {values!r}") from None
    if not values:
        raise ConfigurationError(f"sweep {name} must name at least one value")
    bad = [v for v in values if not math.isfinite(v) or (v <= 0 if minimum_exclusive else v < 0) or v > maximum]
    if bad:
        bound = "> 0" if minimum_exclusive else ">= 0"
        raise ConfigurationError(f"sweep {name} must be finite numbers {bound} and <= {maximum:g} ({why}), got {bad}")
    if len(set(values)) != len(values):
        raise ConfigurationError(f"sweep {name} has duplicates: {values}")
    return values
