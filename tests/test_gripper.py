"""Baxter's electric gripper: the model against Rethink's published description, the servo's
invariants, a grasp that holds a bottle and drops it, and the command's path through the stations."""

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydrake.geometry import AddContactMaterial, AddRigidHydroelasticProperties, Cylinder, ProximityProperties
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.model import READY_POSE, add_baxter, filter_robot_self_collisions
from drake_baxter.scenario import load_scenario
from drake_baxter.stations.teleop import build_teleop_diagram
from drake_baxter.systems.gripper_servo import WINDUP_CLOSURE, GripperServo, finger_desired_state, step_closure

XACRO = (
    Path(__file__).resolve().parents[1]
    / ".."
    / "shared"
    / "reference"
    / "baxter_common"
    / "rethink_ee_description"
    / "urdf"
    / "electric_gripper"
)

# The test bottle: a 0.25 kg cylinder, 40 mm across and 100 mm tall, friction 0.5 (a plastic bottle).
BOTTLE_RADIUS, BOTTLE_LENGTH, BOTTLE_MASS, BOTTLE_FRICTION = 0.02, 0.10, 0.25, 0.5
# The half-round tips' inner faces are 3.25 mm from the base's mid-plane when closed (our tip boxes).
TIP_INNER_Y = 0.00325


@pytest.fixture(scope="module")
def xacro_text():
    """The official electric gripper and extended_narrow finger xacros (a test reference only)."""
    gripper, finger = XACRO / "rethink_electric_gripper.xacro", XACRO / "fingers" / "extended_narrow.xacro"
    if not gripper.is_file():
        pytest.skip(
            f"official gripper description not found at {gripper.resolve()} (only the project's CI machines have it)"
        )
    return gripper.read_text(), finger.read_text()


@pytest.fixture(scope="module")
def gripper_plant():
    plant = MultibodyPlant(0.002)
    instances = add_baxter(plant, grippers=True)
    plant.Finalize()
    return plant, instances, plant.CreateDefaultContext()


def test_fingers_match_the_published_gripper(xacro_text, gripper_plant):
    """Stroke, force and velocity limits, base offset, finger slot, tip frame and masses equal the xacros'."""
    gripper, finger = xacro_text
    plant, instances, context = gripper_plant
    limits = re.findall(r'<limit effort="([\d.]+)" lower="([-\d.]+)" upper="([-\d.]+)" velocity="([\d.]+)"/>', gripper)
    base_z = float(
        re.search(
            r'name="\$\{side\}_gripper_base" type="fixed">\s*<origin rpy="0 0 0" xyz="0 0 ([\d.]+)"', gripper
        ).group(1)
    )
    finger_length = float(re.search(r'name="finger_length" value="([\d.]+)"', finger).group(1))
    base_mass = float(re.search(r'<mass value="([\d.]+)"/>', gripper).group(1))
    finger_mass = float(re.search(r'<mass value="([\d.]+)"/>', finger).group(1))
    for side in spec.SIDES:
        for name, (effort, lower, upper, velocity) in zip(spec.finger_joint_names(side), limits):
            joint = plant.GetJointByName(name, instances.grippers[side])
            assert joint.position_lower_limits()[0] == float(lower)
            assert joint.position_upper_limits()[0] == float(upper)
            assert joint.velocity_upper_limits()[0] == float(velocity)
            motor = plant.GetJointActuatorByName(name.replace("_joint", "_motor"), instances.grippers[side])
            assert motor.joint().index() == joint.index() and motor.effort_limit() == float(effort)
        assert float(upper) - float(lower) == spec.FINGER_STROKE
        hand = plant.GetFrameByName(f"{side}_hand")
        X_HB = plant.GetFrameByName(f"{side}_gripper_base").CalcPose(context, hand)
        assert np.allclose(X_HB.translation(), [0, 0, base_z], atol=1e-12)
        # slot 2: l finger at (2 - 1) * 0.0095 - 0.011, r at the mirror, 0.02 above the base
        X_BL = plant.GetJointByName(spec.finger_joint_names(side)[0]).frame_on_parent().GetFixedPoseInBodyFrame()
        assert np.allclose(X_BL.translation(), [0, 0.0095 - 0.011, 0.02], atol=1e-12)
        X_HT = plant.GetFrameByName(f"{side}_gripper_tip").CalcPose(context, hand)
        assert np.allclose(X_HT.translation(), [0, 0, base_z + finger_length + 0.02], atol=1e-12)
        assert plant.GetBodyByName(f"{side}_gripper_base").default_mass() == base_mass
        assert plant.GetBodyByName(f"{side[0]}_gripper_l_finger").default_mass() == finger_mass


def test_gripper_instances_ports_and_defaults(gripper_plant):
    """Per arm a gripper instance with a 4-entry desired-state port, gravity off, fingers open by default;
    the arm instances keep their 14-entry ports."""
    plant, instances, context = gripper_plant
    for side in spec.SIDES:
        gripper = instances.grippers[side]
        assert plant.GetModelInstanceName(gripper) == f"baxter_{side}_gripper"
        assert plant.get_desired_state_input_port(gripper).size() == 4
        assert plant.get_desired_state_input_port(instances.arms[side]).size() == 14
        assert not plant.is_gravity_enabled(gripper)
        assert np.array_equal(plant.GetPositions(context, gripper), [spec.FINGER_STROKE, -spec.FINGER_STROKE])


@given(
    closure=st.floats(0.0, 1.0),
    command=st.one_of(st.floats(-2.0, 3.0), st.just(float("nan"))),
    max_step=st.floats(1e-4, 1.0),
    measured=st.floats(-0.5, 1.5),
)
def test_servo_step_invariants(closure, command, max_step, measured):
    """The closure stays in [0, 1], moves at most max_step, never closes further than the windup band past
    the fingers, holds on NaN; the desired fingers stay within their joint ranges."""
    step = step_closure(closure, command, max_step, measured)
    assert 0.0 <= step <= 1.0 and abs(step - closure) <= max_step + 1e-15
    if np.isnan(command):
        assert step == closure
    if step > closure:
        assert step <= measured + WINDUP_CLOSURE + 1e-12
    q_l, q_r, _, _ = finger_desired_state(step, 0.0)
    assert 0.0 <= q_l <= spec.FINGER_STROKE and -spec.FINGER_STROKE <= q_r <= 0.0


def _bottle_scene(contact_model: str, time_step: float = 0.002):
    """Baxter with grippers, both arms held at the ready pose, and a free bottle; the right gripper's
    servo takes a constant command source. Returns (simulator, plant, instances, bottle, command)."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=time_step, contact_model=contact_model, discrete_contact_approximation="lagged"),
        builder,
    )
    instances = add_baxter(plant, grippers=True)
    bottle = plant.AddRigidBody(
        "bottle",
        plant.AddModelInstance("bottle"),
        SpatialInertia.SolidCylinderWithMass(BOTTLE_MASS, BOTTLE_RADIUS, BOTTLE_LENGTH, [0, 0, 1]),
    )
    props = ProximityProperties()
    AddContactMaterial(friction=CoulombFriction(BOTTLE_FRICTION, BOTTLE_FRICTION), properties=props)
    AddRigidHydroelasticProperties(0.003, props)
    plant.RegisterCollisionGeometry(bottle, RigidTransform(), Cylinder(BOTTLE_RADIUS, BOTTLE_LENGTH), "bottle", props)
    plant.Finalize()
    filter_robot_self_collisions(plant, scene_graph, instances)
    holds = {instances.torso: np.zeros(2), instances.grippers["left"]: finger_desired_state(0.0, 0.0)}
    holds.update({instances.arms[side]: np.concatenate([READY_POSE[side], np.zeros(7)]) for side in spec.SIDES})
    for instance, value in holds.items():
        builder.Connect(
            builder.AddSystem(ConstantVectorSource(value)).get_output_port(),
            plant.get_desired_state_input_port(instance),
        )
    touching = BOTTLE_RADIUS - TIP_INNER_Y  # each finger's position when its tip touches the bottle
    servo = builder.AddSystem(GripperServo(rate_hz=100.0, initial_closure=1.0 - touching / spec.FINGER_STROKE))
    command = builder.AddSystem(ConstantVectorSource([1.0]))
    builder.Connect(command.get_output_port(), servo.GetInputPort("gripper"))
    builder.Connect(plant.get_state_output_port(instances.grippers["right"]), servo.GetInputPort("finger_state"))
    builder.Connect(
        servo.GetOutputPort("desired_state"), plant.get_desired_state_input_port(instances.grippers["right"])
    )
    simulator = Simulator(builder.Build())
    plant_context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    for side in spec.SIDES:
        plant.SetPositions(plant_context, instances.arms[side], READY_POSE[side])
    plant.SetPositions(plant_context, instances.grippers["right"], [touching, -touching])
    # The bottle stands between the open tips, its axis along the gripper's (6 deg off vertical here).
    X_WBase = plant.GetFrameByName("right_gripper_base").CalcPoseInWorld(plant_context)
    plant.SetFreeBodyPose(plant_context, bottle, X_WBase @ RigidTransform([0, 0, 0.11]))
    return simulator, plant, instances, bottle, command


def _bottle_in_gripper(simulator, plant, bottle):
    context = plant.GetMyContextFromRoot(simulator.get_context())
    X_WBase = plant.GetFrameByName("right_gripper_base").CalcPoseInWorld(context)
    return (X_WBase.inverse() @ plant.EvalBodyPoseInWorld(context, bottle)).translation()


@pytest.mark.parametrize("time_step", [0.002, 0.005])  # the task scenarios' plant steps
def test_closed_gripper_holds_a_bottle_and_drops_it_when_opened(time_step):
    """Hydroelastic fingertips: after closing (0.5 s), the bottle moves < 0.2 mm in the gripper over 2 s
    against gravity, squeezed at the force limit; opened, it falls away (> 0.1 m in 0.6 s)."""
    simulator, plant, instances, bottle, command = _bottle_scene("hydroelastic_with_fallback", time_step)
    simulator.AdvanceTo(0.5)
    held = _bottle_in_gripper(simulator, plant, bottle)
    assert abs(held[2] - 0.11) < 0.01  # it slid a little while the fingers closed, no more
    actuation = plant.get_net_actuation_output_port(instances.grippers["right"])
    simulator.AdvanceTo(2.5)
    context = plant.GetMyContextFromRoot(simulator.get_context())
    assert np.allclose(actuation.Eval(context), [-spec.FINGER_FORCE_LIMIT, spec.FINGER_FORCE_LIMIT])
    assert np.linalg.norm(_bottle_in_gripper(simulator, plant, bottle) - held) < 2e-4
    command.get_mutable_source_value(command.GetMyMutableContextFromRoot(simulator.get_mutable_context())).set_value(
        [0.0]
    )
    simulator.AdvanceTo(3.1)
    assert np.linalg.norm(_bottle_in_gripper(simulator, plant, bottle) - held) > 0.1


def test_point_contact_lets_the_bottle_pivot_out():
    """Why the grasp uses hydroelastic contact: with one contact point per fingertip nothing resists the
    bottle's turn about the line between them, and it slides > 5 mm in 2 s under the same squeeze."""
    simulator, plant, _, bottle, _ = _bottle_scene("point")
    simulator.AdvanceTo(0.5)
    held = _bottle_in_gripper(simulator, plant, bottle)
    simulator.AdvanceTo(2.5)
    assert np.linalg.norm(_bottle_in_gripper(simulator, plant, bottle) - held) > 5e-3


_GRIP = """
name: grip
duration_s: 1.6
command_link: {delay_s: 0.02}
arms:
  - side: right
    stylus:
      keyframes: [{t: 0.0, p_DS_D: [0.0, 0.0, 0.0]}]
      buttons:
        - {t: 0.2, button: 2, pressed: true}
        - {t: 0.3, button: 2, pressed: false}
"""


def test_button_2_closes_the_gripper_through_the_network():
    """A full teleop run: button 2 at 0.2 s toggles the operator's gripper; the robot station receives it
    the command link's delay later (within one command period), and the fingers close at the published
    speed (half way 0.5 s after arrival, shut after 1 s)."""
    scenario = load_scenario(data=_GRIP)
    handles = build_teleop_diagram(scenario, log=False)
    simulator = Simulator(handles.diagram)
    handles.set_initial_state(simulator.get_mutable_context())
    root = simulator.get_context()
    first = {}  # station -> first time its right.gripper output reads closed
    t = 0.0
    while t < 0.3:
        t = round(t + 0.001, 9)
        simulator.AdvanceTo(t)
        for name in ("operator", "network"):
            station = handles.stations[name]
            if (
                name not in first
                and station.GetOutputPort("right.gripper").Eval(station.GetMyContextFromRoot(root))[0] == 1.0
            ):
                first[name] = t
    delay, period = scenario.command_link.delay_s, 1.0 / scenario.robot.command_rate_hz
    assert first["operator"] == pytest.approx(0.2, abs=1.5e-3)
    assert delay <= first["network"] - first["operator"] <= delay + period + 2e-3
    robot = handles.stations["robot"]
    desired = robot.GetOutputPort("right.gripper_desired_state")
    simulator.AdvanceTo(first["network"] + 0.5 + period)
    q_half = desired.Eval(robot.GetMyContextFromRoot(root))[0]
    assert q_half == pytest.approx(0.5 * spec.FINGER_STROKE, abs=2 * period * spec.FINGER_SPEED)
    simulator.AdvanceTo(scenario.duration_s)
    fingers = robot.GetOutputPort("right.gripper_state").Eval(robot.GetMyContextFromRoot(root))
    assert np.all(np.abs(fingers[:2]) < 2e-4)  # both fingers shut: nothing between them
