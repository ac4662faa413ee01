"""A planned move played on the simulated Baxter: the platform test of thesis 5.3 (``move --on-robot``).

The thesis ran its section 4.2 loop (our ``move``) and sent each step's joint angles to Baxter as
position commands, then compared the commanded angles with the ones the robot reached (figures 5.5
to 5.10: "the differences are within 0.6 degrees"). Here the commanded series of a
:class:`~drake_baxter.jobs.move.MoveResult` goes, one command per time increment, to the RobotStation
(our plant with its joint servo, SafetySaturation at the robot's command rate) with no obstacles and
the other arm held; the plant's measured angles are sampled at the same instants. The difference is
commanded minus measured at each instant, the command being the one in effect then (zero-order hold).
After the last command the robot holds it for ``settle_s`` more, so the final pose is the one it
settles to (the thesis's eq. 5.11).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource, VectorLogSink
from pydrake.trajectories import PiecewisePolynomial

from drake_baxter.errors import ConfigurationError
from drake_baxter.jobs.plots import plot_joint_series
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.scenario import ArmConfig, Scenario, load_scenario, validate
from drake_baxter.stations.robot import make_robot_station
from drake_baxter.stations.timing import plan_timing
from drake_baxter.validation import nonnegative_finite

__all__ = ["RobotPlayback", "play_on_robot", "playback_to_json", "write_playback_plots"]

#: How long the robot holds the last command before its final pose is read [s] (ours).
DEFAULT_SETTLE_S = 1.0


@dataclass(frozen=True)
class RobotPlayback:
    """Commanded and measured joint angles at the command instants ``t`` [s], (n, 7) [rad], and the
    angles the arm settled to after the hold (``final_q``)."""

    t: np.ndarray
    commanded: np.ndarray
    measured: np.ndarray
    final_q: np.ndarray

    @property
    def difference(self) -> np.ndarray:
        """Commanded minus measured [rad], (n, 7)."""
        return self.commanded - self.measured

    def max_difference_deg(self) -> np.ndarray:
        """Per joint the largest |commanded - measured| over the move [deg]."""
        return np.degrees(np.abs(self.difference).max(axis=0))


def _playback_scenario(side: str, q_start: np.ndarray, base: Scenario | None) -> Scenario:
    scenario = copy.deepcopy(base) if base is not None else load_scenario()
    scenario.arms = [ArmConfig(side=side, q0=[float(v) for v in q_start])]
    scenario.obstacles = []
    return validate(scenario)


def play_on_robot(
    side: str,
    q_commands: np.ndarray,
    dt: float,
    *,
    settle_s: float = DEFAULT_SETTLE_S,
    scenario: Scenario | None = None,
) -> RobotPlayback:
    """Plays ``q_commands`` (n, 7) [rad], row k commanded from t = k dt, on the RobotStation of
    ``scenario`` (default: the default scenario's robot, plant and servo) with the arm starting at
    row 0; returns the commanded and measured angles at each t = k dt and the settled angles."""
    q_commands = np.asarray(q_commands, dtype=float)
    if q_commands.ndim != 2 or q_commands.shape[1] != 7 or len(q_commands) < 2 or not np.all(np.isfinite(q_commands)):
        raise ConfigurationError(f"q_commands must be a finite (n >= 2, 7) array, got shape {q_commands.shape}")
    nonnegative_finite(settle_s, "settle_s", maximum=60.0)
    scenario = _playback_scenario(spec.check_side(side), q_commands[0], scenario)
    station, plant, instances = make_robot_station(scenario, plan_timing(scenario))
    builder = DiagramBuilder()
    builder.AddSystem(station)
    t = np.arange(len(q_commands)) * dt
    command = builder.AddSystem(
        TrajectorySource(
            PiecewisePolynomial.ZeroOrderHold(
                np.append(t, t[-1] + dt + settle_s), np.vstack([q_commands, q_commands[-1:]]).T
            )
        )
    )
    builder.Connect(command.get_output_port(), station.GetInputPort(f"{side}.q_command"))
    age = builder.AddSystem(ConstantVectorSource(np.zeros(1)))
    builder.Connect(age.get_output_port(), station.GetInputPort(f"{side}.command_age"))
    sink = builder.AddSystem(VectorLogSink(14, dt))
    builder.Connect(station.GetOutputPort(f"{side}.state"), sink.get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_context()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), instances.arms[side], q_commands[0])
    simulator.AdvanceTo(t[-1] + settle_s)
    log = sink.FindLog(context)
    samples = log.data()[:7].T
    times = log.sample_times()
    # The sink publishes at k dt (from 0): the sample at each command instant.
    index = np.searchsorted(times, t - 1e-9 * dt)
    final_q = plant.GetPositions(plant.GetMyContextFromRoot(context), instances.arms[side])
    return RobotPlayback(t=t, commanded=q_commands, measured=samples[index], final_q=np.asarray(final_q))


def write_playback_plots(out_dir: Path, playback: RobotPlayback, *, prefix: str = "robot_") -> list[Path]:
    """Commanded (dashed) against measured joint angles [deg] (thesis figures 5.5 and 5.9 in one) and
    their difference [deg] (figure 5.10)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    worst = float(playback.max_difference_deg().max())
    return [
        plot_joint_series(
            out_dir / f"{prefix}joint_angles.png",
            playback.t,
            np.degrees(playback.measured),
            title="on the simulated robot: measured (solid) and commanded (dashed) joint angles",
            ylabel="angle [deg]",
            command=np.degrees(playback.commanded),
        ),
        plot_joint_series(
            out_dir / f"{prefix}angle_difference.png",
            playback.t,
            np.degrees(playback.difference),
            title=f"commanded minus measured joint angles (max |.| {worst:.3f} deg; thesis: within 0.6)",
            ylabel="difference [deg]",
        ),
    ]


def playback_to_json(playback: RobotPlayback) -> dict:
    """The playback's metrics (and series) as a JSON-ready dict."""
    return {
        "max_difference_deg": playback.max_difference_deg().tolist(),
        "max_difference_deg_all": float(playback.max_difference_deg().max()),
        "final_q": playback.final_q.tolist(),
        "series": {
            "t": playback.t.tolist(),
            "commanded": playback.commanded.tolist(),
            "measured": playback.measured.tolist(),
        },
    }
