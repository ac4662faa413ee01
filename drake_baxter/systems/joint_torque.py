"""The joint torques a Baxter reports (``/robot/joint_states`` efforts): actuation plus the arm's own weight.

Baxter's joint torque sensing (series elastic actuators) measures the torque each joint transmits:
the motor's, which holds the arm against gravity as well as moving it. Our plant models Baxter's
gravity compensation as exact by disabling gravity on the robot (robot/model.py), so its actuation
output is only the joint PD's share (zero for an arm at rest). :class:`MeasuredJointTorque` adds back
what the motors would spend on the arm's weight, gripper and fingers included:

    tau_measured = tau_actuation - tau_g(q),

with tau_g Drake's gravity generalized forces (``CalcGravityGeneralizedForces``) of a copy of our
Baxter model with gravity on, so an arm held still reports its inverse-dynamics torques
(``CalcInverseDynamics`` at v = 0, vdot = 0 equals -tau_g), and loads from contact (a grasped bottle)
show through the PD's reaction in tau_actuation.

.. pydrake_system::

    name: MeasuredJointTorque
    input_ports:
    - {side}.state (14: q, v)
    - {side}.gripper_state (4: finger q_l, q_r, v_l, v_r)
    - {side}.actuation (7) [N m]
    output_ports:
    - {side}.effort (7) [N m]
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import LeafSystem

from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.model import add_baxter

__all__ = ["MeasuredJointTorque", "gravity_plant"]


def gravity_plant() -> tuple[MultibodyPlant, object]:
    """(finalized plant, its instances): our Baxter with grippers and gravity on every body."""
    plant = MultibodyPlant(0.0)
    instances = add_baxter(plant, grippers=True)
    for instance in instances.all():
        plant.set_gravity_enabled(instance, True)
    plant.Finalize()
    return plant, instances


class MeasuredJointTorque(LeafSystem):
    """Each arm's ``{side}.effort``: ``{side}.actuation`` minus the gravity generalized forces of the
    arm at ``{side}.state``'s q (its fingers at ``{side}.gripper_state``) (module docstring)."""

    def __init__(self, sides):
        super().__init__()
        self._plant, _ = gravity_plant()
        self._context = self._plant.CreateDefaultContext()
        self._inputs, self._indices = {}, {}
        for side in (spec.check_side(side) for side in sides):
            joints = [self._plant.GetJointByName(name) for name in spec.arm_joint_names(side)]
            fingers = [self._plant.GetJointByName(name) for name in spec.finger_joint_names(side)]
            self._indices[side] = (
                [j.position_start() for j in joints],
                [j.velocity_start() for j in joints],
                [j.position_start() for j in fingers],
            )
            self._inputs[side] = (
                self.DeclareVectorInputPort(f"{side}.state", 14),
                self.DeclareVectorInputPort(f"{side}.gripper_state", 4),
                self.DeclareVectorInputPort(f"{side}.actuation", 7),
            )
            self.DeclareVectorOutputPort(
                f"{side}.effort",
                7,
                lambda context, output, side=side: output.SetFromVector(self._effort(context, side)),
            )

    def _effort(self, context, side: str) -> np.ndarray:
        state, fingers, actuation = (port.Eval(context) for port in self._inputs[side])
        q_index, v_index, finger_index = self._indices[side]
        q = self._plant.GetPositions(self._context).copy()
        q[q_index], q[finger_index] = state[:7], fingers[:2]
        self._plant.SetPositions(self._context, q)
        return np.asarray(actuation) - self._plant.CalcGravityGeneralizedForces(self._context)[v_index]
