"""Baxter's own safety in Meshcat: the closest self-collision pair's segment and the held arms, read back from
Meshcat."""

import sys
from pathlib import Path

import msgpack
import numpy as np
import pytest
from pydrake.geometry import Meshcat
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_baxter.robot.model import READY_POSE
from drake_baxter.scenario import ArmConfig, SafetyConfig, Scenario, validate
from drake_baxter.stations.robot import make_robot_station
from drake_baxter.stations.teleop import set_initial_state
from drake_baxter.stations.timing import plan_timing
from drake_baxter.stations.visualization import SafetyOverlay, add_safety_overlay

sys.path.insert(0, str(Path(__file__).resolve().parent))
from safety_harness import DistanceMeter

SIDES = ("right", "left")


def _visible(meshcat: Meshcat, path: str) -> bool:
    return msgpack.unpackb(meshcat._GetPackedProperty(path, "visible"))["value"]


@pytest.fixture(scope="module")
def near_station():
    """Both arms with the forearms about 5 cm apart (s0 at +-0.93 from the ready pose), the avoidance on (body too),
    the overlay on a fresh Meshcat, published once: (meshcat, closest_pair, the arms' angles)."""
    near = {side: READY_POSE[side].copy() for side in SIDES}
    near["right"][0], near["left"][0] = 0.93, -0.93
    scenario = Scenario(duration_s=1.0, arms=[ArmConfig(side=side, q0=near[side].tolist()) for side in SIDES])
    scenario.safety = SafetyConfig(collision_avoidance=True, contact_safety=True, check_body=True)  # as DistanceMeter
    scenario = validate(scenario)
    builder = DiagramBuilder()
    robot, plant, instances = make_robot_station(scenario, plan_timing(scenario))
    builder.AddSystem(robot)
    for side in SIDES:
        q = builder.AddSystem(ConstantVectorSource(near[side]))
        builder.Connect(q.get_output_port(), robot.GetInputPort(f"{side}.q_command"))
        age = builder.AddSystem(ConstantVectorSource([0.0]))
        builder.Connect(age.get_output_port(), robot.GetInputPort(f"{side}.command_age"))
    meshcat = Meshcat()
    add_safety_overlay(builder, meshcat, robot, SIDES, scenario.safety)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    set_initial_state({}, plant, instances, scenario, context)
    closest = robot.GetOutputPort("self_collision.closest_pair").Eval(robot.GetMyContextFromRoot(context)).copy()
    diagram.ForcedPublish(context)
    return meshcat, closest, near


def test_closest_pair_is_the_independent_minimum_and_its_points_are_that_far_apart(near_station):
    """The station's closest pair is the smallest checked distance of an independent plant's queries, and
    its two witness points are that distance apart."""
    _, closest, near = near_station
    assert closest[0] == pytest.approx(DistanceMeter().min_distance(near)[0], abs=1e-6)
    assert 0.0 < closest[0] < 0.1
    assert np.linalg.norm(closest[1:4] - closest[4:7]) == pytest.approx(closest[0], abs=1e-9)


def test_near_arms_show_the_closest_segment_between_the_witness_points(near_station):
    """Within margin + influence the segment /safety/closest is visible and runs between the two witness points;
    nothing is held, so neither ball shows."""
    meshcat, closest, _ = near_station
    assert _visible(meshcat, "/safety/closest")
    packed = msgpack.unpackb(meshcat._GetPackedObject("/safety/closest"))
    vertices = packed["object"]["geometries"][0]["data"]["attributes"]["position"]["array"].data
    np.testing.assert_array_equal(np.frombuffer(vertices, np.float32), closest[1:7].astype(np.float32))
    for side in SIDES:
        assert not _visible(meshcat, f"/safety/{side}/held") and not _visible(meshcat, f"/safety/{side}/impact")


def test_held_and_stopped_arms_are_marked_and_far_arms_hide_the_segment():
    """A held right arm shows its red ball, a stopped left arm its magenta one; a far pair hides the segment."""
    meshcat = Meshcat()
    overlay = SafetyOverlay(meshcat, SIDES, margin_m=0.02, show_within_m=0.12)
    context = overlay.CreateDefaultContext()
    overlay.GetInputPort("closest_pair").FixValue(context, np.array([0.5, 0, 0, 0, 0.5, 0, 0]))
    for side, held, stopped in (("right", 1.0, 0.0), ("left", 0.0, 1.0)):
        overlay.GetInputPort(f"{side}.X_WTool").FixValue(context, np.array([0.6, 0.0, 0.2, 1.0, 0.0, 0.0, 0.0]))
        overlay.GetInputPort(f"{side}.avoidance_state").FixValue(context, np.array([held, 0, 0.5, 0, 0]))
        overlay.GetInputPort(f"{side}.collision_detection_state").FixValue(context, np.array([stopped, 0, 0, 0]))
    overlay.ForcedPublish(context)
    assert _visible(meshcat, "/safety/right/held") and not _visible(meshcat, "/safety/right/impact")
    assert _visible(meshcat, "/safety/left/impact") and not _visible(meshcat, "/safety/left/held")
    assert not _visible(meshcat, "/safety/closest")
