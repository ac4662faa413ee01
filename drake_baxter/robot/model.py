"""Loads our Baxter model (``models/``) into a MultibodyPlant.

Three model instances: ``baxter_torso`` (pedestal, torso = the robot's
``base`` frame, head pan), ``baxter_right_arm`` and ``baxter_left_arm``, and
with ``add_baxter(..., grippers=True)`` (the teleoperation's robot station)
two more, ``baxter_right_gripper`` and ``baxter_left_gripper`` (the electric
parallel gripper, welded at ``{side}_gripper``). Each arm's joints are ``{side}_s0`` ..
``{side}_w2`` and its frames include ``{side}_hand`` (the official hand frame)
and ``{side}_gripper`` (0.025 m further along the wrist axis: the gripper's
base, and the tool frame the planner controls); each gripper has two finger
joints (:func:`baxter_spec.finger_joint_names`) and the frame
``{side}_gripper_tip`` between the fingertips.

Gravity: Baxter compensates gravity itself in its joint controllers, so a
position command does not sag under the arm's weight. We model that
compensation as exact, by disabling gravity on the robot instances, grippers
included (Baxter knows its gripper's mass; ``MultibodyPlant.set_gravity_enabled``);
anything else added to the plant, a grasped object too, still falls. Each arm
joint has a PD position actuator (``drake:controller_gains`` in the URDF), so
each arm instance has a desired-state input port (7 positions then 7
velocities), like Baxter's joint position mode; each gripper instance has one
of 4 (l, r finger positions, then velocities), its PD force clamped to the
fingers' effort limit (Drake's SAP-family discrete solvers apply it).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet, SceneGraph
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex

from drake_baxter.errors import ConfigurationError
from drake_baxter.robot import baxter_spec as spec

#: Baxter's "neutral" pose [rad] (s0..w2), the ready pose the thesis starts teleoperation from.
READY_POSE = {
    "right": np.array([0.0, -0.55, 0.0, 0.75, 0.0, 1.26, 0.0]),
    "left": np.array([0.0, -0.55, 0.0, 0.75, 0.0, 1.26, 0.0]),
}


def start_poses(arms) -> dict[str, np.ndarray]:
    """Side -> each arm's start pose [rad]: a driven arm's ``q0`` (``arms``: the scenario's ArmConfigs),
    any other arm's READY_POSE."""
    q0 = {side: READY_POSE[side] for side in spec.SIDES}
    q0.update({arm.side: np.asarray(arm.q0, dtype=float) for arm in arms})
    return q0


def models_dir() -> Path:
    """The folder holding our model files (``$DRAKE_BAXTER_MODELS`` overrides)."""
    override = os.environ.get("DRAKE_BAXTER_MODELS")
    directory = Path(override) if override else Path(__file__).resolve().parents[2] / "models"
    if not (directory / "baxter_torso.urdf").is_file():
        raise ConfigurationError(
            f"Baxter model files not found in {directory}; install the project from its "
            "repository (pip install -e .) or set DRAKE_BAXTER_MODELS"
        )
    return directory


def X_BaseMount(side: str) -> RigidTransform:
    """Pose of the arm mount frame in the robot's base frame."""
    spec.check_side(side)
    x, y, z = spec.MOUNT_IN_BASE
    sign = -1.0 if side == "right" else 1.0
    return RigidTransform(RollPitchYaw(0.0, 0.0, spec.MOUNT_YAW[side]), [x, sign * y, z])


@dataclass(frozen=True)
class BaxterInstances:
    """The model instances of one Baxter in a plant."""

    torso: ModelInstanceIndex
    arms: dict[str, ModelInstanceIndex]
    #: Empty unless add_baxter(..., grippers=True).
    grippers: dict[str, ModelInstanceIndex]

    def all(self) -> tuple[ModelInstanceIndex, ...]:
        return (self.torso, *self.arms.values(), *self.grippers.values())


def add_baxter(
    plant: MultibodyPlant, *, X_WBase: RigidTransform | None = None, grippers: bool = False
) -> BaxterInstances:
    """Adds Baxter to ``plant`` (not yet finalized), with its base at ``X_WBase`` (default identity)
    and, with ``grippers``, the electric gripper on each arm (fingers open by default).

    Every PD-controlled instance's desired-state port must then be connected before a discrete
    (SAP) plant is simulated: Drake 1.51 aborts on an unconnected one."""
    directory = models_dir()
    parser = Parser(plant)
    (torso,) = parser.AddModels(str(directory / "baxter_torso.urdf"))
    base = plant.GetFrameByName("base", torso)
    plant.WeldFrames(plant.world_frame(), base, X_WBase or RigidTransform())
    arms, gripper_instances = {}, {}
    for side in spec.SIDES:
        (arm,) = parser.AddModels(str(directory / f"baxter_{side}_arm.urdf"))
        plant.WeldFrames(base, plant.GetFrameByName(f"{side}_arm_mount", arm), X_BaseMount(side))
        arms[side] = arm
        if grippers:
            gripper_instances[side] = _add_gripper(parser, plant, directory, side, arm)
    instances = BaxterInstances(torso=torso, arms=arms, grippers=gripper_instances)
    for instance in instances.all():
        plant.set_gravity_enabled(instance, False)  # Baxter's own gravity compensation
    return instances


def _add_gripper(
    parser: Parser, plant: MultibodyPlant, directory: Path, side: str, arm: ModelInstanceIndex
) -> ModelInstanceIndex:
    """One arm's gripper, its base welded onto the arm's ``{side}_gripper`` frame, the fingers open."""
    (gripper,) = parser.AddModels(str(directory / f"baxter_{side}_gripper.urdf"))
    plant.WeldFrames(
        plant.GetFrameByName(f"{side}_gripper", arm), plant.GetFrameByName(f"{side}_gripper_base", gripper)
    )
    for name, sign in zip(spec.finger_joint_names(side), (1.0, -1.0)):
        plant.GetJointByName(name, gripper).set_default_translation(sign * spec.FINGER_STROKE)
    return gripper


def filter_robot_self_collisions(plant: MultibodyPlant, scene_graph: SceneGraph, instances: BaxterInstances) -> None:
    """Robot links do not collide with each other (our primitives overlap at the joints)."""
    geometries = GeometrySet()
    for instance in instances.all():
        for body_index in plant.GetBodyIndices(instance):
            geometries.Add(plant.GetCollisionGeometriesForBody(plant.get_body(body_index)))
    scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(geometries))


def arm_position_indices(plant: MultibodyPlant, side: str) -> np.ndarray:
    """Indices of one arm's s0..w2 in the plant's full position vector."""
    return np.array([plant.GetJointByName(name).position_start() for name in spec.arm_joint_names(side)])


def finger_position_indices(plant: MultibodyPlant, side: str) -> np.ndarray:
    """Indices of one gripper's l, r finger joints in the plant's full position vector."""
    return np.array([plant.GetJointByName(name).position_start() for name in spec.finger_joint_names(side)])


def set_servo_bandwidth(plant: MultibodyPlant, instances: BaxterInstances, bandwidth_rad_s: float) -> None:
    """Rescales every arm joint's PD gains (before Finalize) from the model's bandwidth to ``bandwidth_rad_s``.

    tools/make_baxter_models.py makes them for w0 = ``spec.SERVO_BANDWIDTH_RAD_S`` from the joint's
    inertia I at the ready pose and its damping b: p = I w^2 + b w, d = max(2 I w - b, 0); I is
    recovered from p. At w0 the gains are left as loaded (bit for bit).
    """
    w0, w = spec.SERVO_BANDWIDTH_RAD_S, float(bandwidth_rad_s)
    if w == w0:
        return
    from pydrake.multibody.tree import PdControllerGains

    for side, instance in instances.arms.items():
        for name in spec.arm_joint_names(side):
            damping = plant.GetJointByName(name, instance).default_damping()
            actuator = plant.GetJointActuatorByName(f"{name}_motor", instance)
            inertia = (actuator.get_controller_gains().p - damping * w0) / w0**2
            actuator.set_controller_gains(
                PdControllerGains(p=inertia * w * w + damping * w, d=max(2.0 * inertia * w - damping, 0.0))
            )
