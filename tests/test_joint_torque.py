"""fake-baxter's efforts (MeasuredJointTorque) against Drake's inverse dynamics of our model with gravity on."""

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import MultibodyForces

from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.model import add_baxter
from drake_baxter.systems.joint_torque import MeasuredJointTorque


def test_an_arm_at_rest_reports_the_torques_that_hold_it_against_gravity():
    """At random poses, effort = actuation + CalcInverseDynamics(q, v = 0, vdot = 0) of a plant with gravity (1e-9 N
    m)."""
    plant = MultibodyPlant(0.0)
    for instance in add_baxter(plant, grippers=True).all():
        plant.set_gravity_enabled(instance, True)
    plant.Finalize()
    plant_context = plant.CreateDefaultContext()
    system = MeasuredJointTorque(["right", "left"])
    context = system.CreateDefaultContext()
    rng = np.random.default_rng(3)
    limits = spec.arm_limits()
    for _ in range(5):
        fingers = rng.uniform(0.0, spec.FINGER_STROKE)
        actuation = rng.normal(size=7)
        for side in spec.SIDES:
            q = rng.uniform(limits.lower, limits.upper)
            for name, value in zip(spec.arm_joint_names(side), q):
                plant.GetJointByName(name).set_angle(plant_context, value)
            for name, sign in zip(spec.finger_joint_names(side), (1.0, -1.0)):
                plant.GetJointByName(name).set_translation(plant_context, sign * fingers)
            system.GetInputPort(f"{side}.state").FixValue(context, np.concatenate([q, np.zeros(7)]))
            system.GetInputPort(f"{side}.gripper_state").FixValue(context, [fingers, -fingers, 0.0, 0.0])
            system.GetInputPort(f"{side}.actuation").FixValue(context, actuation)
        forces = MultibodyForces(plant)
        plant.CalcForceElementsContribution(plant_context, forces)  # gravity, a force element in Drake
        tau = plant.CalcInverseDynamics(plant_context, np.zeros(plant.num_velocities()), forces)
        for side in spec.SIDES:
            expected = [tau[plant.GetJointByName(n).velocity_start()] for n in spec.arm_joint_names(side)]
            effort = system.GetOutputPort(f"{side}.effort").Eval(context)
            np.testing.assert_allclose(effort, actuation + np.array(expected), atol=1e-9)
            assert np.abs(expected).max() > 1.0  # gravity is felt: the test can fail


def test_the_efforts_do_not_depend_on_the_other_arm():
    """Each arm's weight torques come from its own angles only (the arms are separate branches of the tree)."""
    system = MeasuredJointTorque(["right", "left"])
    context = system.CreateDefaultContext()
    for side in spec.SIDES:
        system.GetInputPort(f"{side}.state").FixValue(context, np.zeros(14))
        system.GetInputPort(f"{side}.gripper_state").FixValue(context, np.zeros(4))
        system.GetInputPort(f"{side}.actuation").FixValue(context, np.zeros(7))
    before = system.GetOutputPort("right.effort").Eval(context).copy()
    system.GetInputPort("left.state").FixValue(context, np.concatenate([np.full(7, 0.5), np.zeros(7)]))
    np.testing.assert_array_equal(system.GetOutputPort("right.effort").Eval(context), before)
