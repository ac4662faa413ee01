"""The fixes: named wirings of a teleoperation scenario, the presets ``sweep`` compares and ``task --fix`` picks.

:func:`sweep_scenario` derives one run's scenario from a base scenario (``sweep``'s default
``diagrams/rate_mismatch.yaml``, the thesis's wiring) at a haptic rate, a robot rate and a delay:

- ``omni.rate_hz`` = the haptic rate; ``robot.command_rate_hz`` = ``robot.state_rate_hz``
  = the robot rate; ``command_link.delay_s`` = ``feedback_link.delay_s`` = the delay
  (``delay_ms`` is the one-way delay, so the measurement loop sees twice it);
  ``robot.servo_bandwidth_rad_s`` = the servo bandwidth (``--servo-rad-s``; default the base's);
- ``plant.time_step``: the base's step if the robot period is a whole number of them,
  else 1 ms if it is, else the base's step (and the run fails validation, recorded with
  its error);
- the fix, a named wiring (:data:`FIXES`):

  * ``none``: the thesis: planner at the haptic rate, each step from the measured angles;
  * ``rate_match``: the thesis's remedy: planner decimated to the fastest rate <= the robot
    command rate that divides the haptic rate, still from the measured angles;
  * ``own_command``: planner at the haptic rate, integrating from its own last command
    (Drake's DifferentialInverseKinematicsIntegrator default) with the base planner's
    bounded, slow correction towards the measured angles;
  * ``own_command_robot_rate``: both: own-command integration, decimated like
    ``rate_match`` (no planner tick the robot cannot use, so 1/N of the IK solves);
  * ``own_command_phased``: ``own_command``, with the IK step at the robot's command rate,
    phased to end just before each send (``planner.solve_at_robot_rate``): the target still
    follows the twist at the haptic rate;
  * ``read_compute_send`` (not in the default ``--fix`` list): ``none`` with the planner's link
    ends in its tick (``planner.link_phase: same_tick``): the thesis's loop, in which lowering
    the Omni rate is the remedy (docs/rate_mismatch.md §10).
  * ``measured_step`` (not in the default ``--fix`` list): the literal reading of thesis 4.2 and
    5.2.5: planner at the haptic rate, command = measured angles + step
    (``planner.joint_feedback: measured_step``), which does not integrate
    (docs/rate_mismatch.md §1).
"""

from __future__ import annotations

import copy
import dataclasses
import math

from drake_baxter.errors import ConfigurationError
from drake_baxter.scenario import Scenario, validate
from drake_baxter.validation import is_whole_multiple

__all__ = ["DEFAULT_FIXES", "FIXES", "decimated_rate", "sweep_scenario", "with_time_step"]

#: The wirings a sweep can compare; "none" is the thesis's.
FIXES = (
    "none",
    "rate_match",
    "own_command",
    "own_command_robot_rate",
    "own_command_phased",
    "read_compute_send",
    "measured_step",
)
#: The wirings of a sweep without ``--fix``.
DEFAULT_FIXES = FIXES[:5]


def decimated_rate(haptic_hz: float, robot_hz: float) -> float:
    """The fastest planner rate <= robot_hz whose period is a whole number of haptic periods [Hz]."""
    return haptic_hz / max(1, math.ceil(haptic_hz / robot_hz - 1e-9))


def _plant_step(robot_hz: float, preferred_s: float) -> float:
    """The plant step [s]: the preferred one, else 1 ms, whichever divides the robot period."""
    for step in (preferred_s, 0.001):
        if is_whole_multiple(1.0 / robot_hz, step):
            return step
    return preferred_s  # validate() names the mismatch


def with_time_step(plant_config, time_step: float):
    """A copy of ``plant_config`` (a MultibodyPlantConfig) with ``time_step`` [s]."""
    config = copy.copy(plant_config)  # a Drake struct: no dataclasses.replace
    config.time_step = time_step
    return config


def sweep_scenario(
    base: Scenario,
    haptic_hz: float,
    robot_hz: float,
    delay_ms: float,
    fix: str,
    duration_s: float | None = None,
    servo_rad_s: float | None = None,
) -> Scenario:
    """The validated scenario of one run of ``fix`` (see the module docstring).

    Args:
        haptic_hz, robot_hz: [Hz]; delay_ms: one-way delay of both links [ms];
        fix: one of :data:`FIXES`; duration_s: [s], None keeps the base's;
        servo_rad_s: ``robot.servo_bandwidth_rad_s`` [rad/s], None keeps the base's.
    Raises:
        ConfigurationError: an unknown fix, or a combination the diagram cannot run.
    """
    if fix not in FIXES:
        raise ConfigurationError(f"fix must be one of {list(FIXES)}, got {fix!r}")
    for name, value in (("haptic_hz", haptic_hz), ("robot_hz", robot_hz)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ConfigurationError(f"sweep {name} must be a finite number > 0, got {value!r}")
    if not (isinstance(delay_ms, (int, float)) and math.isfinite(delay_ms) and delay_ms >= 0):
        raise ConfigurationError(f"sweep delay_ms must be a finite number >= 0, got {delay_ms!r}")
    haptic_hz, robot_hz, delay_s = float(haptic_hz), float(robot_hz), float(delay_ms) / 1000.0
    decimated = fix in ("rate_match", "own_command_robot_rate")
    planner = dataclasses.replace(
        base.planner,
        rate_hz=decimated_rate(haptic_hz, robot_hz) if decimated else None,
        joint_feedback=(
            "own_command"
            if fix.startswith("own_command")
            else "measured_step"
            if fix == "measured_step"
            else "measured"
        ),
        solve_at_robot_rate=fix == "own_command_phased",
        link_phase="same_tick" if fix == "read_compute_send" else base.planner.link_phase,
    )
    servo = "" if servo_rad_s is None else f"_w{servo_rad_s:g}"
    scenario = dataclasses.replace(
        base,
        name=f"{base.name}_h{haptic_hz:g}_r{robot_hz:g}_d{delay_ms:g}{servo}_{fix}",
        duration_s=base.duration_s if duration_s is None else float(duration_s),
        omni=dataclasses.replace(base.omni, rate_hz=haptic_hz),
        planner=planner,
        robot=dataclasses.replace(
            base.robot,
            command_rate_hz=robot_hz,
            state_rate_hz=robot_hz,
            servo_bandwidth_rad_s=base.robot.servo_bandwidth_rad_s if servo_rad_s is None else servo_rad_s,
        ),
        plant=with_time_step(base.plant, _plant_step(robot_hz, base.plant.time_step)),
        command_link=dataclasses.replace(base.command_link, delay_s=delay_s),
        feedback_link=dataclasses.replace(base.feedback_link, delay_s=delay_s),
    )
    return validate(scenario)
