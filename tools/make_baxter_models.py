"""Writes our Baxter model files: ``models/baxter_torso.urdf``, ``models/baxter_{right,left}_arm.urdf``
and ``models/baxter_{right,left}_gripper.urdf`` (the electric parallel gripper).

The numbers (joint origins, axes, limits, masses, inertias) are Baxter's
published facts (see drake_baxter/robot/baxter_spec.py); the collision geometry is
our own set of primitives sized to the real links; the visual geometry is the
official meshes converted by tools/convert_baxter_meshes.py (``models/meshes/``),
placed at the official URDF's visual origins. PD gains of Drake's implicit PD
position controller are chosen per joint from the arm's inertia at the ready
pose and its published viscous damping b: p = I w^2 + b w, d = max(2 I w - b, 0)
with w = ``BANDWIDTH_RAD_S``, so that every joint servo's slowest pole sits near
w whether inertia (shoulder) or damping (wrist) dominates, like Baxter's joint
position mode.

Run from the project root:  python tools/make_baxter_models.py
``tests/test_model.py`` checks that the committed files equal this output.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drake_baxter.robot import baxter_spec as spec  # noqa: E402

HALF_PI = "1.57079632679"  # as published, 4.9e-12 rad from pi/2
#: Servo bandwidth of every arm joint [rad/s] (critically damped second order).
BANDWIDTH_RAD_S = spec.SERVO_BANDWIDTH_RAD_S
#: Joint viscous damping [N m s/rad], as published.
JOINT_DAMPING = 0.7

# (link, parent, joint suffix, xyz, rpy) of one arm, shoulder to wrist.
_CHAIN = [
    ("upper_shoulder", "arm_mount", "s0", spec.S0_IN_MOUNT, ("0", "0", "0")),
    ("lower_shoulder", "upper_shoulder", "s1", (spec.D1, 0.0, spec.L1), (f"-{HALF_PI}", "0", "0")),
    ("upper_elbow", "lower_shoulder", "e0", (spec.L2_E0, 0.0, 0.0), (HALF_PI, "0", HALF_PI)),
    ("lower_elbow", "upper_elbow", "e1", (spec.D3, 0.0, spec.L2_E1), (f"-{HALF_PI}", f"-{HALF_PI}", "0")),
    ("upper_forearm", "lower_elbow", "w0", (spec.L4_W0, 0.0, 0.0), (HALF_PI, "0", HALF_PI)),
    ("lower_forearm", "upper_forearm", "w1", (spec.D5, 0.0, spec.L4_W1), (f"-{HALF_PI}", f"-{HALF_PI}", "0")),
    ("wrist", "lower_forearm", "w2", (spec.W1_TO_W2, 0.0, 0.0), (HALF_PI, "0", HALF_PI)),
]

# Published mass [kg], centre of mass [m] and inertia about it
# (ixx, ixy, ixz, iyy, iyz, izz) [kg m^2], in each link's frame.
_INERTIA = {
    "upper_shoulder": (
        5.70044,
        (0.01783, 0.00086, 0.19127),
        (0.04709102262, 0.00012787556, 0.00614870039, 0.03766976455, 0.00078086899, 0.03595988478),
    ),
    "lower_shoulder": (
        3.22698,
        (0.06845, 0.00269, -0.00529),
        (0.01175209419, -0.00030096398, 0.00207675762, 0.0278859752, -0.00018821993, 0.02078749298),
    ),
    "upper_elbow": (
        4.31272,
        (-0.00276, 0.00132, 0.18086),
        (0.02661733557, 0.00029270634, 0.00392189887, 0.02844355207, 0.0010838933, 0.01248008322),
    ),
    "lower_elbow": (
        2.07206,
        (0.02611, 0.00159, -0.01117),
        (0.00711582686, 0.00036036173, 0.0007459496, 0.01318227876, -0.00019663418, 0.00926852064),
    ),
    "upper_forearm": (
        2.24665,
        (-0.00168, 0.0046, 0.13952),
        (0.01667742825, 0.00018403705, 0.00018657629, 0.01675457264, -0.00064732352, 0.0037463115),
    ),
    "lower_forearm": (
        1.60979,
        (0.06041, 0.00697, 0.006),
        (0.00387607152, -0.00044384784, -0.00021115038, 0.00700537914, 0.00015348067, 0.0055275524),
    ),
    "wrist": (
        0.35093,
        (0.00198, 0.00125, 0.01855),
        (0.00025289155, 0.00000575311, -0.00000159345, 0.0002688601, -0.00000519818, 0.0003074118),
    ),
    "hand": (
        0.19125,
        (0.01093, 0.00042, -0.01532),
        (0.00017588, 0.00000147073, 0.0000243633, 0.00021166377, 0.00000172689, 0.00023745397),
    ),
}

# Our primitive collision geometry per link: (kind, size, xyz of its centre in the link frame).
# Cylinders run along the link's z axis; sizes follow the real links' envelope. The hand's block
# of earlier models is gone: the gripper's own model (gripper_urdf) now fills that space.
_ARM_GEOMETRY = {
    "upper_shoulder": [("cylinder", (0.06, 0.2722), (0.0, 0.0, 0.1361))],
    "lower_shoulder": [("cylinder", (0.06, 0.12), (0.0, 0.0, 0.0))],
    "upper_elbow": [("cylinder", (0.06, 0.385), (0.0, 0.0, 0.0855))],
    "lower_elbow": [("cylinder", (0.06, 0.10), (0.0, 0.0, 0.0))],
    "upper_forearm": [("cylinder", (0.06, 0.3444), (0.0, 0.0, 0.0842))],
    "lower_forearm": [("cylinder", (0.06, 0.10), (0.0, 0.0, 0.0))],
    "wrist": [("cylinder", (0.06, 0.165), (0.0, 0.0, 0.0))],
    "hand": [("cylinder", (0.04, 0.0464), (0.0, 0.0, -0.0232))],
}
# The official visual mesh of each link (models/meshes/, at the link frame as in the official URDF).
_ARM_MESH = {
    "upper_shoulder": "S0",
    "lower_shoulder": "S1",
    "upper_elbow": "E0",
    "lower_elbow": "E1",
    "upper_forearm": "W0",
    "lower_forearm": "W1",
    "wrist": "W2",
}
#: Colours of the official description's materials: "darkred" and "darkgray".
_DARK_RED = "0.5 0.1 0.1 1"
_DARK_GREY = "0.2 0.2 0.2 1"


#: Finger PD gains of our gripper servo: p [N/m] reaches the force limit at FINGER_SATURATION_ERROR
#: (so a grasp squeezes with the force limit, like the real gripper's force-limited close);
#: d [N s/m] damps a finger with its tip (0.03 kg) critically, less the joint's damping.
FINGER_P = spec.FINGER_FORCE_LIMIT / spec.FINGER_SATURATION_ERROR
FINGER_D = 2.0 * float(np.sqrt(FINGER_P * (spec.FINGER_MASS + spec.FINGERTIP_MASS))) - JOINT_DAMPING
#: Contact of the fingers' pads and tips (assumptions, not published): Coulomb friction, and a
#: compliant hydroelastic skin (modulus [Pa], Hunt-Crossley dissipation [s/m]) used when the plant's
#: contact model is hydroelastic(_with_fallback): a pressure patch resists the grasped object's
#: twist about the line between the fingers, which one contact point per finger cannot.
FINGER_FRICTION = 1.0
FINGER_HYDROELASTIC_MODULUS = 5e6
FINGER_DISSIPATION = 5.0


def _fmt(values) -> str:
    return " ".join(v if isinstance(v, str) else repr(float(v)) for v in values)


def _shape_xml(kind: str, size) -> str:
    if kind == "cylinder":
        return f'<cylinder radius="{size[0]!r}" length="{size[1]!r}"/>'
    return f'<box size="{_fmt(size)}"/>'


def _origin_xml(xyz, rpy=(0.0, 0.0, 0.0)) -> str:
    return f'<origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>'


def _collision_xml(kind: str, size, xyz, rpy=(0.0, 0.0, 0.0), finger: bool = False) -> str:
    """A primitive collision element; a ``finger``'s carries the fingers' friction and hydroelastic skin."""
    props = ""
    if finger:
        props = (
            f'<drake:proximity_properties><drake:mu_static value="{FINGER_FRICTION!r}"/>'
            f'<drake:mu_dynamic value="{FINGER_FRICTION!r}"/><drake:compliant_hydroelastic/>'
            f'<drake:hydroelastic_modulus value="{FINGER_HYDROELASTIC_MODULUS!r}"/>'
            f'<drake:hunt_crossley_dissipation value="{FINGER_DISSIPATION!r}"/></drake:proximity_properties>'
        )
    return f"    <collision>{_origin_xml(xyz, rpy)}<geometry>{_shape_xml(kind, size)}</geometry>{props}</collision>\n"


def _mesh_visual_xml(mesh: str, color: str, xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> str:
    """A visual element showing ``models/meshes/{mesh}.obj`` (the converted official mesh)."""
    return (
        f'    <visual>{_origin_xml(xyz, rpy)}<geometry><mesh filename="meshes/{mesh}.obj"/></geometry>'
        f'<material><color rgba="{color}"/></material></visual>\n'
    )


def _frame_xml(name: str, link: str, xyz, rpy) -> str:
    """A frame fixed to ``link`` (Drake's URDF ``<frame>`` extension: a named frame, no body, no mass)."""
    return f'  <frame name="{name}" link="{link}" xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>\n'


def _inertial_xml(mass, com, inertia) -> str:
    ixx, ixy, ixz, iyy, iyz, izz = inertia
    return (
        f'    <inertial><origin xyz="{_fmt(com)}" rpy="0 0 0"/><mass value="{mass!r}"/>'
        f'<inertia ixx="{ixx!r}" ixy="{ixy!r}" ixz="{ixz!r}" iyy="{iyy!r}" iyz="{iyz!r}" izz="{izz!r}"/>'
        "</inertial>\n"
    )


def arm_urdf(side: str, gains: dict[str, tuple[float, float]] | None, *, meshes: bool = True) -> str:
    """One arm, rooted at ``{side}_arm_mount`` (welded to the torso by the loader); ``meshes=False``
    leaves the visuals out (the generator's own inertia pass, away from models/meshes)."""
    limits = spec.arm_limits()
    out = [
        f'<?xml version="1.0"?>\n<!-- Generated by tools/make_baxter_models.py: do not edit. -->\n'
        f'<robot name="baxter_{side}_arm" xmlns:drake="http://drake.mit.edu">\n'
        f'  <link name="{side}_arm_mount"/>\n'
    ]
    for i, (link, parent, joint, xyz, rpy) in enumerate(_CHAIN):
        out.append(f'  <link name="{side}_{link}">\n')
        out.append(_inertial_xml(*_INERTIA[link]))
        if meshes:
            out.append(_mesh_visual_xml(_ARM_MESH[link], _DARK_RED))
        for kind, size, gxyz in _ARM_GEOMETRY[link]:
            out.append(_collision_xml(kind, size, gxyz))
        out.append("  </link>\n")
        out.append(
            f'  <joint name="{side}_{joint}" type="revolute">\n'
            f'    <origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>\n'
            f'    <axis xyz="0 0 1"/>\n    <parent link="{side}_{parent}"/>\n    <child link="{side}_{link}"/>\n'
            f'    <limit lower="{float(limits.lower[i])!r}" upper="{float(limits.upper[i])!r}" '
            f'velocity="{float(limits.velocity[i])!r}" effort="{float(limits.effort[i])!r}"/>\n'
            f'    <dynamics damping="{JOINT_DAMPING!r}" friction="0.0"/>\n  </joint>\n'
        )
    # Hand (fixed to the wrist; no official visual: the wrist mesh covers it) and the gripper frame,
    # where the gripper's base is welded (the tool frame the planner controls).
    out.append(f'  <link name="{side}_hand">\n' + _inertial_xml(*_INERTIA["hand"]))
    for kind, size, gxyz in _ARM_GEOMETRY["hand"]:
        out.append(_collision_xml(kind, size, gxyz))
    out.append("  </link>\n")
    out.append(
        f'  <joint name="{side}_hand" type="fixed">\n    <origin xyz="0 0 {spec.W2_TO_HAND!r}" rpy="0 0 0"/>\n'
        f'    <parent link="{side}_wrist"/>\n    <child link="{side}_hand"/>\n  </joint>\n'
    )
    out.append(
        f'  <link name="{side}_gripper"/>\n'
        f'  <joint name="{side}_endpoint" type="fixed">\n'
        f'    <origin xyz="0 0 {spec.HAND_TO_GRIPPER!r}" rpy="0 0 0"/>\n'
        f'    <parent link="{side}_hand"/>\n    <child link="{side}_gripper"/>\n  </joint>\n'
    )
    # The hand camera's frame (the official description's fixed camera link, as a Drake frame: no body).
    out.append(_frame_xml(f"{side}_hand_camera", f"{side}_hand", *spec.HAND_CAMERA_IN_HAND))
    for i, (_, _, joint, _, _) in enumerate(_CHAIN):
        pd = ""
        if gains is not None:
            p, d = gains[joint]
            pd = f'\n      <drake:controller_gains p="{p:.6g}" d="{d:.6g}"/>'
        out.append(
            f'  <transmission name="{side}_{joint}_transmission">\n'
            f"    <type>transmission_interface/SimpleTransmission</type>\n"
            f'    <joint name="{side}_{joint}"/>\n'
            f'    <actuator name="{side}_{joint}_motor">{pd}\n    </actuator>\n  </transmission>\n'
        )
    out.append("</robot>\n")
    return "".join(out)


# The head's screen mesh (H1): the official URDF carries it on a fixed "screen" link, head_nod
# (xyz 0.1227 0 0, rpy 1.75057 0 pi/2 in the head), with its visual at xyz 0 -0.00953 -0.0347,
# rpy 0 -pi/2 0 there; our head link takes the composed pose.
_HEAD_NOD = ((0.1227, 0.0, 0.0), (1.75057, 0.0, 1.57079632679))
_SCREEN_VISUAL = ((0.0, -0.00953, -0.0347), (0.0, -1.57079632679, 0.0))


def _compose(*poses):
    """xyz, rpy of the product of (xyz, rpy) poses, left to right."""
    from pydrake.math import RigidTransform, RollPitchYaw

    X = RigidTransform()
    for xyz, rpy in poses:
        X = X @ RigidTransform(RollPitchYaw(rpy), xyz)
    return tuple(X.translation()), tuple(RollPitchYaw(X.rotation()).vector())


def torso_urdf() -> str:
    """Pedestal, torso (the robot's ``base`` frame) and the head on its pan joint."""
    lo, hi = spec.HEAD_PAN_LIMITS
    screen_xyz, screen_rpy = _compose(_HEAD_NOD, _SCREEN_VISUAL)
    return (
        '<?xml version="1.0"?>\n<!-- Generated by tools/make_baxter_models.py: do not edit. -->\n'
        '<robot name="baxter_torso" xmlns:drake="http://drake.mit.edu">\n'
        '  <link name="base">\n'
        + _inertial_xml(35.336455, (0.0, 0.0, 0.0), (1.849155, -0.000354, -0.154188, 1.662671, 0.003292, 0.802239))
        # The torso and pedestal meshes sit at the torso frame (= base) in the official URDF.
        + _mesh_visual_xml("base_link", _DARK_GREY)
        + _mesh_visual_xml("PEDESTAL", _DARK_GREY)
        # Torso column and shoulder block, then the pedestal down to the floor (0.93 m below base).
        + _collision_xml("box", (0.30, 0.32, 0.62), (-0.04, 0.0, 0.31))
        + _collision_xml("box", (0.22, 0.52, 0.16), (0.02, 0.0, 0.13))
        + _collision_xml("cylinder", (0.16, 0.70), (-0.04, 0.0, -0.47))
        + _collision_xml("box", (0.75, 0.65, 0.10), (-0.04, 0.0, -0.88))
        + "  </link>\n"
        '  <link name="head">\n'
        + _inertial_xml(0.547767, (0.0, 0.0, 0.0), (0.004641, 0.000159, 0.000242, 0.003295, -0.001324, 0.003415))
        + _mesh_visual_xml("H0", _DARK_GREY, xyz=(0.0, 0.0, 0.00953))
        + _mesh_visual_xml("H1", _DARK_RED, xyz=screen_xyz, rpy=screen_rpy)
        + _collision_xml("box", (0.04, 0.28, 0.20), (0.13, 0.0, 0.0))
        + "  </link>\n"
        '  <joint name="head_pan" type="revolute">\n'
        f'    <origin xyz="{_fmt(spec.HEAD_PAN_IN_TORSO)}" rpy="0 0 0"/>\n'
        '    <axis xyz="0 0 1"/>\n    <parent link="base"/>\n    <child link="head"/>\n'
        f'    <limit lower="{lo}" upper="{hi}" velocity="2.0" effort="10.0"/>\n'
        f'    <dynamics damping="{JOINT_DAMPING!r}" friction="0.0"/>\n  </joint>\n'
        + _frame_xml("head_camera", "head", *spec.HEAD_CAMERA_IN_HEAD)
        + '  <transmission name="head_pan_transmission">\n'
        "    <type>transmission_interface/SimpleTransmission</type>\n"
        '    <joint name="head_pan"/>\n'
        '    <actuator name="head_pan_motor">\n      <drake:controller_gains p="20" d="1"/>\n'
        "    </actuator>\n  </transmission>\n"
        "</robot>\n"
    )


def _box_inertia(mass: float, size) -> tuple:
    """A solid box's inertia about its centre (ixx, ixy, ixz, iyy, iyz, izz) [kg m^2]."""
    x, y, z = size
    return (mass * (y * y + z * z) / 12, 0.0, 0.0, mass * (x * x + z * z) / 12, 0.0, mass * (x * x + y * y) / 12)


def gripper_urdf(side: str) -> str:
    """The electric parallel gripper of one arm, rooted at ``{side}_gripper_base`` (welded by the loader
    onto the arm's ``{side}_gripper`` frame, 0.025 m past the hand, as the official gripper base).

    Two prismatic fingers on the base's y axis (``{s}_gripper_l_finger_joint`` in [0, stroke],
    ``{s}_gripper_r_finger_joint`` in [-stroke, 0], s = r/l; 0 is closed), each a PD position
    actuator whose force is limited to the published 20 N. Collision: the official primitives
    (a cylinder for the base, a pad and a knuckle box per finger) and a box for each half-round
    fingertip (its cylinder's bounding box). Inertias are solid-body values of those shapes (the
    official ones are placeholders: 0.01 kg m^2 for a 20 g finger). ``{side}_gripper_tip`` is the
    official endpoint with these fingers (0.1327 m past the base); the planner's tool frame stays
    ``{side}_gripper``.
    """
    s = side[0]
    base_rpy = (-np.pi / 2, np.pi, 0.0)  # the official visual/collision origin of the base
    r, length = 0.029, 0.1
    m = spec.GRIPPER_BASE_MASS
    base_inertia = (
        m * (3 * r * r + length * length) / 12,
        0.0,
        0.0,
        m * r * r / 2,
        0.0,
        m * (3 * r * r + length * length) / 12,
    )
    tip_z = spec.FINGER_JOINT_Z + spec.FINGER_LENGTH
    out = [
        f'<?xml version="1.0"?>\n<!-- Generated by tools/make_baxter_models.py: do not edit. -->\n'
        f'<robot name="baxter_{side}_gripper" xmlns:drake="http://drake.mit.edu">\n'
        f'  <link name="{side}_gripper_base">\n'
        + _inertial_xml(m, (0.0, 0.0, 0.0), base_inertia)
        + _mesh_visual_xml("electric_gripper_base", _DARK_GREY, rpy=base_rpy)
        + _collision_xml("cylinder", (r, length), (0.0, 0.0, 0.0), base_rpy)
        + "  </link>\n"
        f'  <link name="{side}_gripper_tip"/>\n'
        f'  <joint name="{side}_gripper_endpoint" type="fixed">\n    {_origin_xml((0.0, 0.0, tip_z))}\n'
        f'    <parent link="{side}_gripper_base"/>\n    <child link="{side}_gripper_tip"/>\n  </joint>\n'
    ]
    pad = (0.01, 0.0135, spec.FINGER_LENGTH)
    tip = (0.016, 0.016, 0.037)
    for finger, reflect in (("l", 1.0), ("r", -1.0)):
        name = f"{s}_gripper_{finger}_finger"
        yaw = -np.pi / 2 * (reflect + 1)  # the official finger mesh/collision yaw: l turned half a turn
        lower, upper = (0.0, spec.FINGER_STROKE) if reflect > 0 else (-spec.FINGER_STROKE, 0.0)
        out.append(
            f'  <link name="{name}">\n'
            + _inertial_xml(
                spec.FINGER_MASS, (0.0, reflect * spec.FINGER_WIDTH, 0.0615), _box_inertia(spec.FINGER_MASS, pad)
            )
            + _mesh_visual_xml("extended_narrow", _DARK_GREY, rpy=(0.0, 0.0, yaw))
            + _collision_xml("box", pad, (0.0, reflect * spec.FINGER_WIDTH, 0.0615), finger=True)
            + _collision_xml(
                "box",
                (0.01, spec.FINGER_WIDTH + 0.03275, 0.017),
                (-reflect * 0.005, -reflect * 0.003, 0.0083),
                finger=True,
            )
            + "  </link>\n"
            f'  <joint name="{name}_joint" type="prismatic">\n'
            f"    {_origin_xml((0.0, -reflect * spec.FINGER_JOINT_Y, spec.FINGER_JOINT_Z))}\n"
            f'    <axis xyz="0 1 0"/>\n    <parent link="{side}_gripper_base"/>\n    <child link="{name}"/>\n'
            f'    <limit lower="{lower!r}" upper="{upper!r}" velocity="5.0" effort="{spec.FINGER_FORCE_LIMIT!r}"/>\n'
            f'    <dynamics damping="{JOINT_DAMPING!r}" friction="0.0"/>\n  </joint>\n'
            f'  <link name="{name}_tip">\n'
            + _inertial_xml(
                spec.FINGERTIP_MASS, (0.0, -reflect * 0.0045, -0.015), _box_inertia(spec.FINGERTIP_MASS, tip)
            )
            + _mesh_visual_xml("half_round_tip", _DARK_GREY, rpy=(0.0, 0.0, np.pi * (reflect + 1) / 2))
            + _collision_xml("box", tip, (0.0, -reflect * 0.0045, -0.015), finger=True)
            + "  </link>\n"
            f'  <joint name="{name}_tip_joint" type="fixed">\n'
            f"    {_origin_xml((0.0, reflect * spec.FINGER_WIDTH, spec.FINGER_LENGTH))}\n"
            f'    <parent link="{name}"/>\n    <child link="{name}_tip"/>\n  </joint>\n'
            f'  <transmission name="{name}_transmission">\n'
            f"    <type>transmission_interface/SimpleTransmission</type>\n"
            f'    <joint name="{name}_joint"/>\n'
            f'    <actuator name="{name}_motor">\n'
            f'      <drake:controller_gains p="{FINGER_P:.6g}" d="{FINGER_D:.6g}"/>\n'
            "    </actuator>\n  </transmission>\n"
        )
    out.append("</robot>\n")
    return "".join(out)


def _gains_from_inertia(side: str) -> dict[str, tuple[float, float]]:
    """PD gains from each joint's mass-matrix diagonal at the ready pose and its damping."""
    from pydrake.math import RigidTransform
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    from drake_baxter.robot.model import READY_POSE

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "arm.urdf"
        path.write_text(arm_urdf(side, gains=None, meshes=False))
        plant = MultibodyPlant(0.0)
        (instance,) = Parser(plant).AddModels(str(path))
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(f"{side}_arm_mount", instance), RigidTransform())
        plant.Finalize()
        context = plant.CreateDefaultContext()
        plant.SetPositions(context, instance, READY_POSE[side])
        inertia = np.diag(plant.CalcMassMatrix(context))
    w, b = BANDWIDTH_RAD_S, JOINT_DAMPING
    return {
        joint: (float(m * w * w + b * w), float(max(2.0 * m * w - b, 0.0)))
        for (_, _, joint, _, _), m in zip(_CHAIN, inertia)
    }


def write_models(directory: Path) -> list[Path]:
    """Writes the five model files into ``directory`` and returns their paths."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = [directory / "baxter_torso.urdf"]
    paths[0].write_text(torso_urdf())
    for side in spec.SIDES:
        path = directory / f"baxter_{side}_arm.urdf"
        path.write_text(arm_urdf(side, gains=_gains_from_inertia(side)))
        paths.append(path)
        path = directory / f"baxter_{side}_gripper.urdf"
        path.write_text(gripper_urdf(side))
        paths.append(path)
    return paths


if __name__ == "__main__":
    for written in write_models(ROOT / "models"):
        print(f"wrote {written.relative_to(ROOT)}")
