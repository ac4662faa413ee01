"""The robot's positions as the operator knows them over the link: the plant's full position vector of
the joint angles that came back in the feedback frames, the fingers as the operator commands them (the
measured fingers are not on the link) and the head pan of the newest camera view."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.model import arm_position_indices, finger_position_indices
from drake_baxter.systems.gripper_servo import finger_desired_state

__all__ = ["LinkedRobotPositions", "linked_positions"]


def linked_positions(
    q_default: np.ndarray,
    indices: dict,
    q_measured: dict[str, np.ndarray],
    gripper: dict[str, float],
    head_pan_rad: float,
) -> np.ndarray:
    """The plant's position vector: ``q_default`` with each arm's ``q_measured`` (7) [rad] at
    ``indices[side]["arm"]``, its two fingers at ``indices[side]["fingers"]`` where the gripper servo
    puts them for the closure ``gripper[side]`` (0 open .. 1 closed, the gripper command), and the head pan
    [rad] at ``indices["head"]``. A non-finite value keeps the default's entry (nothing known yet), and
    the pan is clipped to the joint's limits; the result is always finite."""
    q = np.array(q_default, dtype=float)
    for side, angles in q_measured.items():
        angles = np.asarray(angles, dtype=float)
        known = np.isfinite(angles)
        q[indices[side]["arm"][known]] = angles[known]
        closed = float(gripper.get(side, 0.0))
        if np.isfinite(closed):
            q[indices[side]["fingers"]] = finger_desired_state(float(np.clip(closed, 0.0, 1.0)), 0.0)[:2]
    if np.isfinite(head_pan_rad):
        q[indices["head"]] = float(np.clip(head_pan_rad, *spec.HEAD_PAN_LIMITS))
    return q


class LinkedRobotPositions(LeafSystem):
    """Inputs per arm ``{side}.q_measured`` (7) [rad] (the operator's link end) and ``{side}.gripper`` (1)
    (the operator station's command), and ``head.pan`` (1) [rad] (NaN: not known yet); output
    ``positions`` (the plant's ``num_positions()``, for MultibodyPositionToGeometryPose). ``plant``:
    a finalized plant with Baxter (robot/model.add_baxter, grippers on); its default positions stand for
    whatever the link has not told (the arms not driven: ``q_rest``, side -> 7 angles)."""

    def __init__(self, plant, sides, q_rest: dict[str, np.ndarray] | None = None):
        super().__init__()
        self._sides = list(sides)
        self._indices = {
            side: {"arm": arm_position_indices(plant, side), "fingers": finger_position_indices(plant, side)}
            for side in spec.SIDES
        }
        self._indices["head"] = plant.GetJointByName("head_pan").position_start()
        self._q_default = plant.GetDefaultPositions()
        for side, q in (q_rest or {}).items():
            self._q_default[self._indices[side]["arm"]] = np.asarray(q, dtype=float)
        self._ports = {
            side: (
                self.DeclareVectorInputPort(f"{side}.q_measured", 7),
                self.DeclareVectorInputPort(f"{side}.gripper", 1),
            )
            for side in self._sides
        }
        self._head = self.DeclareVectorInputPort("head.pan", 1)
        self.DeclareVectorOutputPort("positions", plant.num_positions(), self._calc)

    def _calc(self, context, output: BasicVector) -> None:
        q = {side: q_port.Eval(context) for side, (q_port, _) in self._ports.items()}
        gripper = {side: float(g_port.Eval(context)[0]) for side, (_, g_port) in self._ports.items()}
        head = float(self._head.Eval(context)[0])
        output.SetFromVector(linked_positions(self._q_default, self._indices, q, gripper, head))
