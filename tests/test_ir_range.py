"""The wrist IR range sensor: its frame against the official description, its reading convention, and the
RobotStation's ray against a box placed in front of and beside the gripper (closed forms)."""

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.math import RigidTransform, RollPitchYaw

from drake_baxter.numerics.ir_range import (
    IR_MAX_RANGE_M,
    IR_MIN_RANGE_M,
    IR_RATE_HZ,
    X_HAND_RANGE,
    first_hit,
    range_reading,
    ray_in_world,
)
from drake_baxter.numerics.kinematics import BaxterArm
from drake_baxter.scenario import BoxConfig, load_scenario
from drake_baxter.stations.robot import held_robot_station
from drake_baxter.systems.ir_range_sensor import WristRangeSensor

URDF = (
    Path(__file__).resolve().parents[1]
    / ".."
    / "shared"
    / "reference"
    / "baxter_common"
    / "baxter_description"
    / "urdf"
    / "baxter.urdf"
)


@pytest.fixture(scope="module")
def urdf():
    if not URDF.is_file():
        pytest.skip(f"official Baxter description not found at {URDF.resolve()} (only the project's machines have it)")
    return ET.parse(URDF).getroot()


@pytest.mark.parametrize("side", ["right", "left"])
def test_sensor_frame_is_the_descriptions_hand_range_frame(urdf, side):
    """X_HS equals the official {side}_hand_range joint origin (Drake's RollPitchYaw of its rpy), parent {side}_hand."""
    joint = urdf.find(f"joint[@name='{side}_hand_range']")
    assert joint.find("parent").get("link") == f"{side}_hand"
    origin = joint.find("origin")
    rpy = [float(v) for v in origin.get("rpy").split()]
    xyz = [float(v) for v in origin.get("xyz").split()]
    expected = RigidTransform(RollPitchYaw(rpy), xyz).GetAsMatrix4()
    np.testing.assert_allclose(X_HAND_RANGE, expected, atol=1e-12)


def test_sensor_range_and_rate_are_the_descriptions_gazebo_sensor(urdf):
    """Min, max range and rate are those of the description's ray sensor on right_hand_range."""
    sensor = urdf.find("gazebo[@reference='right_hand_range']/sensor")
    assert float(sensor.find("ray/range/min").text) == IR_MIN_RANGE_M
    assert float(sensor.find("ray/range/max").text) == IR_MAX_RANGE_M
    assert float(sensor.find("update_rate").text) == IR_RATE_HZ


def test_the_ray_runs_along_the_gripper_approach_axis():
    """The sensor's x-axis is the hand's z-axis (the approach axis), for any hand pose."""
    X_WH = RigidTransform(RollPitchYaw(0.3, -1.1, 2.0), [0.5, -0.2, 0.1]).GetAsMatrix4()
    p, u = ray_in_world(X_WH)
    np.testing.assert_allclose(u, X_WH[:3, 2], atol=1e-11)
    np.testing.assert_allclose(p, X_WH[:3, :3] @ [0.032, -0.020245, 0.0288] + X_WH[:3, 3], atol=1e-12)


def test_reading_convention_rep_117():
    """In range: the distance; beyond max_range: +inf; nearer than min_range or unknown: -inf."""
    assert range_reading(0.25) == 0.25
    assert range_reading(IR_MAX_RANGE_M) == IR_MAX_RANGE_M
    assert range_reading(IR_MAX_RANGE_M + 1e-9) == math.inf
    assert range_reading(math.inf) == math.inf
    assert range_reading(IR_MIN_RANGE_M / 2) == -math.inf
    assert range_reading(float("nan")) == -math.inf


def test_first_hit_takes_the_nearest_shape():
    """Of two boxes on the ray the nearer one's face is the hit; one beside the ray does not count."""
    shapes = [
        ("box", (0.05, 0.05, 0.05), RigidTransform([0.0, 0.0, 0.5]).GetAsMatrix4()),
        ("box", (0.05, 0.05, 0.05), RigidTransform([0.0, 0.0, 0.3]).GetAsMatrix4()),
        ("box", (0.05, 0.05, 0.05), RigidTransform([0.0, 0.2, 0.1]).GetAsMatrix4()),
    ]
    assert first_hit([0, 0, 0], [0, 0, 1], shapes) == pytest.approx(0.25)


def _station_with_box(offset_m: float, lateral_m: float, half: float = 0.05):
    """The default scenario's first arm holding q0, with one box whose near face is ``offset_m`` along the
    ray from the sensor, moved ``lateral_m`` off the ray; returns (ir_range, distance) of that arm."""
    scenario = load_scenario()
    scenario.arms = [scenario.arms[0]]
    side = scenario.arms[0].side
    X_WH = BaxterArm(side, tool="hand").fk(np.asarray(scenario.arms[0].q0))  # DH = plant (test_kinematics)
    X_WS = X_WH @ X_HAND_RANGE
    p, u = ray_in_world(X_WH)
    centre = p + (offset_m + half) * u + lateral_m * X_WS[:3, 1]
    scenario.obstacles = [
        BoxConfig(
            name="probe",
            p_WBo_W=centre.tolist(),
            rpy_WB=RollPitchYaw(X_WS[:3, :3]).vector().tolist(),
            half_extents=[half] * 3,
        )
    ]
    _, station, context = held_robot_station(scenario)
    sub = station.GetMyContextFromRoot(context)
    return (
        station.GetOutputPort(f"{side}.ir_range").Eval(sub)[0],
        station.GetOutputPort(f"{side}.distance").Eval(sub)[0],
    )


def test_station_ray_reads_the_box_in_front_and_not_the_one_beside():
    """A box face 0.2 m down the ray reads 0.2 m; moved 0.12 m sideways, the ray misses (+inf) while the
    collision feedback's nearest distance still sees it within the sensor's range."""
    ahead, _ = _station_with_box(0.2, 0.0)
    assert ahead == pytest.approx(0.2, abs=1e-9)
    beside, distance = _station_with_box(0.2, 0.12)
    assert beside == math.inf
    assert 0.0 < distance < IR_MAX_RANGE_M


def test_range_bar_reads_the_sensor_convention():
    """The bar is full nearer than the minimum (-inf), empty with no return (+inf) or NaN, linear in between."""
    from drake_baxter.stations.live_display import ir_bar_fraction, ir_text

    assert ir_bar_fraction(-math.inf) == 1.0
    assert ir_bar_fraction(math.inf) == 0.0
    assert ir_bar_fraction(float("nan")) == 0.0
    assert ir_bar_fraction(0.1) == pytest.approx(1.0 - 0.1 / IR_MAX_RANGE_M)
    assert (ir_text(-math.inf), ir_text(math.inf), ir_text(0.123)) == ("too close", "none", "12 cm")


def test_range_publisher_sends_each_reading_at_the_sensors_rate():
    """RangePublisher's messages: one per side per 10 ms of simulated time, the input's reading, REP 117 inf kept."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from drake_baxter.ros.messages import RosUnavailableError

    try:
        from drake_baxter.ros.range_bridge import RangePublisher, range_topic

        sent = []
        publisher = RangePublisher(
            ["right", "left"], lambda side, message: sent.append((side, message)), clock=lambda: 12.25
        )
    except RosUnavailableError as error:
        pytest.skip(f"ROS's Python packages are not here: {error}")
    builder = DiagramBuilder()
    builder.AddSystem(publisher)
    for side, value in (("right", 0.2), ("left", math.inf)):
        source = builder.AddSystem(ConstantVectorSource([value]))
        builder.Connect(source.get_output_port(), publisher.GetInputPort(f"{side}.ir_range"))
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(0.1 + 1e-9)
    assert len(sent) == 2 * round(0.1 * IR_RATE_HZ + 1)  # t = 0, 0.01, ..., 0.1
    readings = {side: {message.range for s, message in sent if s == side} for side in ("right", "left")}
    assert readings["right"] == {0.2}
    assert readings["left"] == {math.inf}
    assert sent[0][1].header.stamp.secs == 12 and sent[0][1].header.stamp.nsecs == 250_000_000
    assert range_topic("left") == "/robot/range/left_hand_range/state"


def test_range_inbox_refuses_garbage_and_the_receiver_holds_the_newest():
    """NaN, a wrong frame or a reading past max_range is refused and counted; the receiver offers the
    newest accepted reading, +inf before any."""
    from pydrake.systems.framework import DiagramBuilder

    from drake_baxter.ros.messages import RosUnavailableError

    try:
        from drake_baxter.ros.range_bridge import RangeInbox, RangePublisher, RangeReceiver

        publisher = RangePublisher(["right"], lambda side, message: None)
    except RosUnavailableError as error:
        pytest.skip(f"ROS's Python packages are not here: {error}")
    inbox = RangeInbox("right")
    receiver = RangeReceiver({"right": inbox})
    builder = DiagramBuilder()
    builder.AddSystem(receiver)
    diagram = builder.Build()
    from pydrake.systems.analysis import Simulator

    simulator = Simulator(diagram)
    port = receiver.GetOutputPort("right.ir_range")
    simulator.AdvanceTo(0.015)
    assert port.Eval(receiver.GetMyContextFromRoot(simulator.get_context()))[0] == math.inf
    inbox(publisher.message("right", 0.25, 1.0))
    for bad in (
        publisher.message("right", float("nan"), 1.0),
        publisher.message("right", 0.7, 1.0),
        publisher.message("left", 0.1, 1.0),
    ):
        inbox(bad)
    assert dict(inbox.rejects) == {"non_finite": 1, "out_of_range": 1, "bad_value": 1} and inbox.accepted == 1
    simulator.AdvanceTo(0.025)
    assert port.Eval(receiver.GetMyContextFromRoot(simulator.get_context()))[0] == 0.25
    inbox(publisher.message("right", -math.inf, 1.0))
    simulator.AdvanceTo(0.035)
    assert port.Eval(receiver.GetMyContextFromRoot(simulator.get_context()))[0] == -math.inf


@pytest.fixture(scope="module")
def held_default_station():
    """The default scenario's robot standing still (both arms), with its obstacles: (station, plant, context)."""
    scenario = load_scenario()
    diagram, station, context = held_robot_station(scenario)
    plant = station.GetSubsystemByName("plant")
    return station, plant, context


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_sensor_reads_bit_for_bit_what_first_hit_gives_at_the_querys_poses(held_default_station, seed):
    """At random arm configurations the station's reading (anchored boxes' poses kept from the first
    query, stacked once) is bit for bit range_reading(first_hit(...)) with every shape's pose read from
    the query now: the cache changes nothing."""
    station, plant, root = held_default_station
    context = root.Clone()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    rng = np.random.default_rng(seed)
    plant.SetPositions(plant_context, plant.GetPositions(plant_context) + rng.uniform(-0.6, 0.6, plant.num_positions()))
    sub = station.GetMyContextFromRoot(context)
    query = station.GetOutputPort("query_object").Eval(sub)
    sensors = [s for s in station.GetSystems() if isinstance(s, WristRangeSensor)]
    assert sensors and all(s._shapes and all(fixed for *_, fixed in s._shapes) for s in sensors)  # the fast path
    for sensor in sensors:
        reading = sensor.GetOutputPort("range").Eval(sensor.GetMyContextFromRoot(context))[0]
        p, u = ray_in_world(query.GetPoseInWorld(sensor._hand).GetAsMatrix4())
        shapes = [
            (kind, parameters, query.GetPoseInWorld(g).GetAsMatrix4()) for g, kind, parameters, _ in sensor._shapes
        ]
        assert np.float64(reading).tobytes() == np.float64(range_reading(first_hit(p, u, shapes))).tobytes()
