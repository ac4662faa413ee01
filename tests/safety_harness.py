"""Runs the robot station alone on scripted joint-command trajectories (for the safety tests)."""

from __future__ import annotations

import numpy as np
from pydrake.geometry import SceneGraphInspector  # noqa: F401  (typing)
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import (
    ConstantVectorSource,
    TrajectorySource,
    VectorLogSink,
)
from pydrake.trajectories import PiecewisePolynomial

from drake_baxter.robot.collision_geometry import self_collision_pairs
from drake_baxter.robot.model import READY_POSE
from drake_baxter.scenario import ArmConfig, SafetyConfig, Scenario, validate
from drake_baxter.stations.robot import make_robot_station
from drake_baxter.stations.teleop import set_initial_state
from drake_baxter.stations.timing import plan_timing


def station_scenario(duration_s: float, **safety) -> Scenario:
    """Both arms at the ready pose, no scene, the avoidance and the speed governor on; ``safety`` overrides
    SafetyConfig fields."""
    scenario = Scenario(
        duration_s=duration_s,
        arms=[
            ArmConfig(side="right", q0=READY_POSE["right"].tolist()),
            ArmConfig(side="left", q0=READY_POSE["left"].tolist()),
        ],
    )
    scenario.safety = SafetyConfig(**{"collision_avoidance": True, "speed_governor": True, **safety})
    return validate(scenario)


def run_station(scenario: Scenario, commands: dict, *, suppress: dict | None = None, log_hz: float = 500.0):
    """Drives ``{side}.q_command`` with ``commands[side] = (times, q (7, n))`` (first-order hold; a third
    entry "zero": a staircase).
    Returns (station, plant, logs {name: (times, data)})."""
    builder = DiagramBuilder()
    station, plant, instances = make_robot_station(scenario, plan_timing(scenario))
    builder.AddSystem(station)
    logs = {}
    for side, (times, q, *hold) in commands.items():
        make = PiecewisePolynomial.ZeroOrderHold if hold == ["zero"] else PiecewisePolynomial.FirstOrderHold
        source = builder.AddSystem(TrajectorySource(make(times, q)))
        builder.Connect(source.get_output_port(), station.GetInputPort(f"{side}.q_command"))
        if suppress is not None and side in suppress:
            flag = builder.AddSystem(ConstantVectorSource([float(suppress[side])]))
            builder.Connect(flag.get_output_port(), station.GetInputPort(f"{side}.suppress_collision_avoidance"))
        for name in ("state", "avoidance_state", "servo_reference"):
            port = station.GetOutputPort(f"{side}.{name}")
            sink = builder.AddSystem(VectorLogSink(port.size(), 1.0 / log_hz))
            builder.Connect(port, sink.get_input_port())
            logs[f"{side}.{name}"] = sink
    diagram = builder.Build()
    simulator = Simulator(diagram)
    set_initial_state({}, plant, instances, scenario, simulator.get_mutable_context())
    simulator.Initialize()
    simulator.AdvanceTo(scenario.duration_s)
    out = {}
    for name, sink in logs.items():
        log = sink.FindLog(simulator.get_context())
        out[name] = (log.sample_times(), log.data())
    return station, plant, out


class DistanceMeter:
    """The smallest signed distance over the checked self-collision pairs at given arm angles, with
    its own plant (independent of the station's avoidance)."""

    def __init__(self):
        from pydrake.multibody.plant import AddMultibodyPlantSceneGraph

        from drake_baxter.robot.collision_geometry import (
            filter_self_collision_capsules,
            register_self_collision_capsules,
        )
        from drake_baxter.robot.model import add_baxter, arm_position_indices

        builder = DiagramBuilder()
        self.plant, self.scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        instances = add_baxter(self.plant, grippers=True)
        register_self_collision_capsules(self.plant, instances)
        self.plant.Finalize()
        filter_self_collision_capsules(self.plant, self.scene_graph)
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.plant_context = self.plant.GetMyContextFromRoot(self.context)
        self.sg_context = self.scene_graph.GetMyContextFromRoot(self.context)
        self.pairs = [
            (p, a, b)
            for p in self_collision_pairs(self.plant, self.scene_graph.model_inspector())
            for a in p.geometries_a
            for b in p.geometries_b
        ]
        self.index = {side: arm_position_indices(self.plant, side) for side in ("right", "left")}

    def min_distance(self, q_by_side: dict) -> tuple[float, str]:
        q = self.plant.GetPositions(self.plant_context)
        for side, q_side in q_by_side.items():
            q[self.index[side]] = q_side
        self.plant.SetPositions(self.plant_context, q)
        query = self.scene_graph.get_query_output_port().Eval(self.sg_context)
        best = (np.inf, "")
        for pair, a, b in self.pairs:
            d = query.ComputeSignedDistancePairClosestPoints(a, b).distance
            if d < best[0]:
                best = (d, f"{pair.body_a}-{pair.body_b}")
        return best
