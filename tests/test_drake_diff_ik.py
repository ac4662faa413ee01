"""TwistTarget and Drake's DifferentialInverseKinematicsIntegrator as the baseline planner."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.kinematics import BaxterArm, pose_from_vector
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.model import READY_POSE
from drake_baxter.systems.drake_diff_ik import TwistTarget, arm_plant, make_drake_diff_ik

Q0 = READY_POSE["right"]


def _target(**kwargs):
    return TwistTarget(
        "right",
        Q0,
        rate_hz=kwargs.pop("rate_hz", 100.0),
        tool="gripper",
        control_frame="base",
        command_timeout_s=0.2,
        max_lead_m=0.05,
        max_lead_rad=0.25,
    )


def _run(system, twist, stamp, until):
    simulator = Simulator(system)
    context = simulator.get_mutable_context()
    system.GetInputPort("twist_command").FixValue(context, twist)
    system.GetInputPort("command_stamp").FixValue(context, [stamp])
    system.GetInputPort("q_command").FixValue(context, Q0)
    simulator.AdvanceTo(until)
    return context


def test_ports_and_rate():
    """Named ports, a periodic update at its rate, and no direct feedthrough."""
    system = _target(rate_hz=50.0)
    assert system.GetOutputPort("target_pose").size() == 7
    assert system.GetUniquePeriodicDiscreteUpdateAttribute().period_sec() == pytest.approx(0.02)
    assert not system.HasAnyDirectFeedthrough()
    with pytest.raises(ConfigurationError, match="rate_hz"):
        _target(rate_hz=0.0)


def test_target_advances_within_the_lead_and_stops_when_stale():
    """A fresh twist moves the target up to max_lead from the command; a stale one re-anchors it."""
    system = _target()
    X0 = BaxterArm("right", tool="gripper").fk(Q0)
    twist = np.array([0.0, 0.0, 0.05, 0.0, 0.0, 0.0])
    context = _run(system, twist, stamp=1e9, until=2.0)  # 0.1 m asked; the command stays at Q0: clamped
    p = system.GetOutputPort("target_pose").Eval(context)[:3]
    assert p[2] - X0[2, 3] == pytest.approx(0.05, abs=1e-9)
    stale_system = _target()
    stale = _run(stale_system, twist, stamp=-1.0, until=0.5)
    np.testing.assert_allclose(pose_from_vector(stale_system.GetOutputPort("target_pose").Eval(stale)), X0, atol=1e-12)


def test_nan_twist_rejected():
    """A NaN twist is counted and leaves the target where it was."""
    system = _target()
    context = _run(system, np.full(6, np.nan), stamp=0.0, until=0.035)
    assert system.GetOutputPort("rejected_commands").Eval(context)[0] == 4


def test_integrator_respects_limits_and_reaches_target():
    """Drake's integrator for our arm plant moves towards a reachable target within the joint limits."""
    limits = spec.arm_limits()
    integrator = make_drake_diff_ik("right", Q0, limits, rate_hz=100.0, tool="gripper")
    plant = arm_plant("right")
    assert plant.num_positions() == 7
    from pydrake.common.value import AbstractValue
    from pydrake.math import RigidTransform

    context = integrator.CreateDefaultContext()
    integrator.SetPositions(context, Q0)
    X = BaxterArm("right", tool="gripper").fk(Q0)
    X[2, 3] -= 0.05
    integrator.GetInputPort("X_AE_desired").FixValue(context, RigidTransform(X))
    integrator.GetInputPort("use_robot_state").FixValue(context, AbstractValue.Make(False))
    simulator = Simulator(integrator, context)
    simulator.AdvanceTo(2.0)
    q = integrator.GetOutputPort("joint_positions").Eval(context)
    assert np.all(q >= limits.lower - 1e-9) and np.all(q <= limits.upper + 1e-9)
    np.testing.assert_allclose(BaxterArm("right", tool="gripper").fk(q)[:3, 3], X[:3, 3], atol=1e-4)
