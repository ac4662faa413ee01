"""The operator's 3D model over the link (stations/link_model.py, systems/linked_positions.py): the plant's
positions from the angles that came back, against Drake's per-instance position setters, and the
Meshcat transforms the model publishes against Drake's own kinematics of those angles."""

import math

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.geometry import Meshcat, MeshcatParams
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.model import READY_POSE, add_baxter, arm_position_indices, finger_position_indices
from drake_baxter.scenario import load_scenario
from drake_baxter.stations.link_model import add_linked_model
from drake_baxter.systems.gripper_servo import finger_desired_state
from drake_baxter.systems.linked_positions import LinkedRobotPositions, linked_positions


@pytest.fixture(scope="module")
def plant():
    plant = MultibodyPlant(time_step=0.001)
    instances = add_baxter(plant, grippers=True)
    plant.Finalize()
    plant.instances = instances
    return plant


def _indices(plant):
    indices = {
        side: {"arm": arm_position_indices(plant, side), "fingers": finger_position_indices(plant, side)}
        for side in spec.SIDES
    }
    indices["head"] = plant.GetJointByName("head_pan").position_start()
    return indices


def test_the_positions_put_each_arm_finger_and_the_head_where_drakes_own_setters_put_them(plant):
    rng = np.random.default_rng(4)
    q = {side: rng.uniform(-1.0, 1.0, 7) for side in spec.SIDES}
    got = linked_positions(plant.GetDefaultPositions(), _indices(plant), q, {"right": 1.0, "left": 0.25}, 0.6)
    context = plant.CreateDefaultContext()
    for side in spec.SIDES:  # the reference: Drake's setter per model instance, not our index map
        plant.SetPositions(context, plant.instances.arms[side], q[side])
    plant.SetPositions(context, plant.instances.grippers["right"], finger_desired_state(1.0, 0.0)[:2])
    plant.SetPositions(context, plant.instances.grippers["left"], finger_desired_state(0.25, 0.0)[:2])
    plant.SetPositions(context, plant.instances.torso, [0.6])
    np.testing.assert_array_equal(got, plant.GetPositions(context))


def test_what_the_link_has_not_told_keeps_the_default_and_the_head_is_clipped(plant):
    default = plant.GetDefaultPositions()
    indices = _indices(plant)
    q = {"right": np.array([0.1, math.nan, 0.3, math.inf, 0.5, 0.6, 0.7])}
    got = linked_positions(default, indices, q, {"right": math.nan}, math.nan)
    arm = indices["right"]["arm"]
    np.testing.assert_array_equal(got[arm], [0.1, default[arm[1]], 0.3, default[arm[3]], 0.5, 0.6, 0.7])
    np.testing.assert_array_equal(got[indices["right"]["fingers"]], default[indices["right"]["fingers"]])
    assert got[indices["head"]] == default[indices["head"]]
    assert linked_positions(default, indices, {}, {}, 9.0)[indices["head"]] == spec.HEAD_PAN_LIMITS[1]


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=7, max_size=7),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(allow_nan=True, allow_infinity=True),
)
def test_the_positions_are_always_finite_and_the_fingers_within_their_stroke(plant, q, closure, pan):
    indices = _indices(plant)
    got = linked_positions(plant.GetDefaultPositions(), indices, {"left": np.array(q)}, {"left": closure}, pan)
    assert np.all(np.isfinite(got))
    fingers = got[indices["left"]["fingers"]]
    assert 0.0 <= fingers[0] <= spec.FINGER_STROKE and fingers[1] == -fingers[0]
    assert spec.HEAD_PAN_LIMITS[0] <= got[indices["head"]] <= spec.HEAD_PAN_LIMITS[1]


def test_the_system_holds_the_arms_not_driven_at_their_rest_pose(plant):
    system = LinkedRobotPositions(plant, ["right"], {"left": READY_POSE["left"]})
    context = system.CreateDefaultContext()
    system.GetInputPort("right.q_measured").FixValue(context, np.full(7, 0.2))
    system.GetInputPort("right.gripper").FixValue(context, [0.0])
    system.GetInputPort("head.pan").FixValue(context, [math.nan])
    q = system.GetOutputPort("positions").Eval(context)
    np.testing.assert_array_equal(q[arm_position_indices(plant, "right")], np.full(7, 0.2))
    np.testing.assert_array_equal(q[arm_position_indices(plant, "left")], READY_POSE["left"])


def _exporting(builder, name, values: dict):
    """A stand-in station: a diagram exporting constant outputs ``values`` (port name -> vector)."""
    inner = DiagramBuilder()
    for port, value in values.items():
        source = inner.AddSystem(ConstantVectorSource(np.asarray(value, dtype=float)))
        inner.ExportOutput(source.get_output_port(), port)
    diagram = inner.Build()
    diagram.set_name(name)
    return builder.AddSystem(diagram)


def _transform(meshcat, path) -> np.ndarray:
    """The 4 x 4 pose Meshcat holds at ``path`` (its packed set_transform message, column-major)."""
    packed = meshcat._GetPackedTransform(path)
    assert packed, f"Meshcat has no transform at {path}"
    return np.array(msgpack.unpackb(packed, raw=False)["matrix"], dtype=float).reshape(4, 4, order="F")


def test_the_model_draws_the_measured_arm_and_the_head_where_drakes_kinematics_puts_them():
    scenario = load_scenario("diagrams/teleop_dual.yaml")
    rng = np.random.default_rng(7)
    q = {arm.side: np.asarray(arm.q0) + rng.uniform(-0.3, 0.3, 7) for arm in scenario.arms}
    builder = DiagramBuilder()
    ports = {}
    for side in q:
        ports.update({f"{side}.q_measured": q[side], f"{side}.force_W": [1.0, 0.0, 0.0]})
    end = _exporting(builder, "end", ports)
    operator = _exporting(
        builder,
        "operator",
        {
            **{f"{side}.gripper": [1.0] for side in q},
            **{f"{side}.target_pose": [0.7, 0.0, 0.2, 1.0, 0.0, 0.0, 0.0] for side in q},
        },
    )
    head = builder.AddSystem(ConstantVectorSource([0.5]))
    meshcat = Meshcat(MeshcatParams(host="127.0.0.1"))
    add_linked_model(builder, meshcat, scenario, operator, end, head.get_output_port())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    diagram.ForcedPublish(context)

    reference = MultibodyPlant(time_step=0.001)  # Drake's kinematics of the same angles, set per instance
    instances = add_baxter(reference, grippers=True)
    reference.Finalize()
    ref_context = reference.CreateDefaultContext()
    for side, angles in q.items():
        reference.SetPositions(ref_context, instances.arms[side], angles)
    reference.SetPositions(ref_context, instances.torso, [0.5])
    bodies = []
    for side in q:  # the wrist (after all seven joints) and a finger (the commanded closure)
        reference.SetPositions(ref_context, instances.grippers[side], finger_desired_state(1.0, 0.0)[:2])
        bodies += [(f"{side}_wrist", instances.arms[side]), (f"{side[0]}_gripper_l_finger", instances.grippers[side])]
    for body, instance in bodies:
        X_WB = reference.EvalBodyPoseInWorld(ref_context, reference.GetBodyByName(body, instance)).GetAsMatrix4()
        path = f"/drake/visual/{reference.GetModelInstanceName(instance)}/{body}"
        np.testing.assert_allclose(_transform(meshcat, path), X_WB, atol=1e-9)
    head_body = reference.GetBodyByName("head", instances.torso)
    X_WH = reference.EvalBodyPoseInWorld(ref_context, head_body)
    got = RigidTransform(_transform(meshcat, f"/drake/visual/{reference.GetModelInstanceName(instances.torso)}/head"))
    np.testing.assert_allclose(got.GetAsMatrix4(), X_WH.GetAsMatrix4(), atol=1e-9)
    reference.SetPositions(ref_context, instances.torso, [0.0])
    turned = reference.EvalBodyPoseInWorld(ref_context, head_body).rotation().inverse() @ got.rotation()
    assert abs(turned.ToAngleAxis().angle() - 0.5) < 1e-9  # the head as the pan turns it
    for side in q:  # the overlay: the target triad and the force arrow
        assert meshcat.HasPath(f"/teleop/{side}/target") and meshcat.HasPath(f"/teleop/{side}/force")
