"""The teleoperation diagram: three stations along the thesis's network (chapter 5).

::

    OperatorStation  --{side}.q_command,    NetworkLink  --{side}.q_command, command_age,     RobotStation
                         gripper-->                          gripper-->
    (Omni, planner)  <--{side}.q_measured,  (both link    <--{side}.q_measured,              (plant, guard,
                         force_W--           directions)      collision_feedback--           FK, collision)

Each station is a Drake Diagram with ports named ``{side}.{signal}``, built from its part
of the scenario and the timing plan (:func:`drake_baxter.stations.timing.plan_timing`),
and can be built alone and connected to something else at the same ports. Inside, the
subsystems are named ``{side}.haptic``, ``{side}.planner`` (operator), ``{side}.command_link``,
``{side}.feedback_link`` (network), ``{side}.safety``, ``{side}.fk``, ``{side}.collision``
(robot); :meth:`TeleopDiagram.subsystem` finds them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import SceneGraph
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder

from drake_baxter.devices.stylus import Stylus
from drake_baxter.robot.model import BaxterInstances, start_poses
from drake_baxter.scenario import Scenario, validate
from drake_baxter.stations.arm_log import ArmLogger, add_arm_logger
from drake_baxter.stations.network import make_network_link
from drake_baxter.stations.operator import make_operator_station, styluses_of
from drake_baxter.stations.robot import make_robot_station
from drake_baxter.stations.timing import TimingPlan, plan_timing, styluses_in_batches
from drake_baxter.stations.visualization import add_meshcat_visualization
from drake_baxter.systems.head_pan import HeadPanScript

__all__ = ["STATIONS", "TeleopDiagram", "add_stations", "build_teleop_diagram", "connect_stations", "set_initial_state"]

#: The stations, operator side first.
STATIONS = ("operator", "network", "robot")


@dataclass
class TeleopDiagram:
    """The built diagram and handles into it."""

    diagram: Diagram
    stations: dict[str, Diagram]
    plant: MultibodyPlant
    instances: BaxterInstances
    scenario: Scenario
    timing: TimingPlan
    #: Per side: the logged signals (LOGGED_SIGNALS).
    loggers: dict[str, ArmLogger] = field(default_factory=dict)

    @property
    def scene_graph(self) -> SceneGraph:
        return self.stations["robot"].GetSubsystemByName("scene_graph")

    def subsystem(self, side: str, name: str):
        """A named subsystem of one arm's chain, in whichever station holds it, e.g.
        ``subsystem("right", "planner")``; a system serving every arm (a lossless link) by its
        own name."""
        for full_name in (f"{side}.{name}", name):
            for station in self.stations.values():
                if station.HasSubsystemNamed(full_name):
                    return station.GetSubsystemByName(full_name)
        raise KeyError(f"no subsystem {side}.{name} in the stations {list(self.stations)}")

    def set_initial_state(self, root_context) -> None:
        """Puts each driven arm at its scenario q0 and any other arm at its ready pose, at rest."""
        set_initial_state(self.stations, self.plant, self.instances, self.scenario, root_context)


def set_initial_state(
    stations: dict, plant: MultibodyPlant, instances: BaxterInstances, scenario: Scenario, root_context
) -> None:
    """Each driven arm at its scenario q0 (plant, and Drake's DiffIK integrator where there is one),
    any other arm at its ready pose, all at rest, in ``root_context``."""
    operator = stations.get("operator")
    for arm in scenario.arms:
        if operator is not None and operator.HasSubsystemNamed(f"{arm.side}.drake_diff_ik"):
            integrator = operator.GetSubsystemByName(f"{arm.side}.drake_diff_ik")
            integrator.SetPositions(integrator.GetMyMutableContextFromRoot(root_context), np.asarray(arm.q0))
    plant_context = plant.GetMyMutableContextFromRoot(root_context)
    for side, q in start_poses(scenario.arms).items():
        plant.SetPositions(plant_context, instances.arms[side], q)
        plant.SetVelocities(plant_context, instances.arms[side], np.zeros(7))


def add_stations(
    builder: DiagramBuilder,
    scenario: Scenario,
    timing: TimingPlan,
    styluses: dict[str, Stylus] | None = None,
    *,
    frame_wanted=None,
) -> tuple[dict[str, Diagram], MultibodyPlant, BaxterInstances]:
    """Adds the three stations of ``scenario`` to ``builder`` and wires them; returns (name -> station,
    the plant, its model instances). ``frame_wanted``: the robot station's camera gate (add_cameras)."""
    robot, plant, instances = make_robot_station(scenario, timing, frame_wanted=frame_wanted)
    stations = {
        "operator": make_operator_station(scenario, timing, styluses),
        "network": make_network_link(scenario, timing),
        "robot": robot,
    }
    for name in STATIONS:
        builder.AddSystem(stations[name])
    connect_stations(builder, *(stations[name] for name in STATIONS), [arm.side for arm in scenario.arms])
    return stations, plant, instances


def connect_stations(builder: DiagramBuilder, operator, network, robot, sides) -> None:
    """Wires operator -> network -> robot and back, port by port, for each side."""
    for side in sides:
        builder.Connect(operator.GetOutputPort(f"{side}.q_command"), network.GetInputPort(f"{side}.q_command"))
        builder.Connect(network.GetOutputPort(f"{side}.q_command"), robot.GetInputPort(f"{side}.q_command"))
        builder.Connect(network.GetOutputPort(f"{side}.command_age"), robot.GetInputPort(f"{side}.command_age"))
        builder.Connect(operator.GetOutputPort(f"{side}.gripper"), network.GetInputPort(f"{side}.gripper"))
        builder.Connect(network.GetOutputPort(f"{side}.gripper"), robot.GetInputPort(f"{side}.gripper"))
        for name in ("q_measured", "collision_feedback"):
            builder.Connect(robot.GetOutputPort(f"{side}.{name}"), network.GetInputPort(f"{side}.{name}"))
        for name in ("q_measured", "force_W"):
            builder.Connect(network.GetOutputPort(f"{side}.{name}"), operator.GetInputPort(f"{side}.{name}"))


def build_teleop_diagram(
    scenario: Scenario,
    *,
    log: bool = True,
    meshcat=None,
    planner_batches: bool = True,
    styluses: dict[str, Stylus] | None = None,
    extras=None,
    meshcat_period_s: float | None = None,
    frame_wanted=None,
) -> TeleopDiagram:
    """Builds the teleoperation diagram of ``scenario`` (validated first; not mutated).

    ``planner_batches=False`` makes the planner update at every tick even where it could
    batch with the same results (ForecastWLNDiffIK), e.g. to check that it does.
    ``styluses`` (side -> stylus) replaces the scenario's scripted ones. ``extras(builder, stations)``,
    if given, adds the caller's own systems (a live run's pacing monitor) before the diagram is built.
    ``meshcat_period_s``: Meshcat's publish period (default Drake's 1/64 s). ``frame_wanted``: a live
    console's gate on the camera frames (stations/cameras.py: rendered only when someone will see them).
    """
    validate(scenario)
    styluses = styluses_of(scenario) if styluses is None else styluses
    timing = plan_timing(scenario, batches=planner_batches, precomputed_stylus=styluses_in_batches(styluses))
    builder = DiagramBuilder()
    stations, plant, instances = add_stations(builder, scenario, timing, styluses, frame_wanted=frame_wanted)
    sides = [arm.side for arm in scenario.arms]
    handles = TeleopDiagram(
        diagram=None, stations=stations, plant=plant, instances=instances, scenario=scenario, timing=timing
    )
    if log:
        for side in sides:
            haptic = stations["operator"].GetSubsystemByName(f"{side}.haptic")
            handles.loggers[side] = add_arm_logger(
                builder,
                side,
                scenario.log_rate_hz,
                stations,
                haptic,
                log_feedback=(
                    scenario.collision.estimator == "scene_graph" or scenario.collision.obstacles_from == "kinect"
                ),
            )
    if meshcat is not None:
        shown = scenario.safety.collision_avoidance or scenario.safety.contact_safety  # Baxter's own safety drawn
        add_meshcat_visualization(
            builder,
            meshcat,
            stations,
            sides,
            publish_period_s=meshcat_period_s,
            safety=scenario.safety if shown else None,
        )
    if scenario.head_pan_commands:  # a replay's head pan (docs/cameras.md, "Recording the cameras")
        script = builder.AddNamedSystem("head.pan_script", HeadPanScript(scenario.head_pan_commands))
        builder.Connect(script.get_output_port(), stations["robot"].GetInputPort("head.pan_command"))
    if extras is not None:
        extras(builder, stations)
    handles.diagram = builder.Build()
    handles.diagram.set_name(f"teleop[{scenario.name}]")
    return handles
