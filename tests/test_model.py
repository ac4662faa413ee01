"""Our Baxter model against the official description, and the model files against their generator."""

import importlib.util
import re
from pathlib import Path

import numpy as np
import pytest
from pydrake.geometry import Role
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.framework import DiagramBuilder

from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.model import READY_POSE, add_baxter, arm_position_indices, models_dir

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / ".." / "shared" / "reference" / "baxter_common"


@pytest.fixture(scope="module")
def official_plant(official_urdf_text):
    plant = MultibodyPlant(0.0)
    (instance,) = Parser(plant).AddModelsFromString(official_urdf_text, "urdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base"))
    plant.Finalize()
    return plant, plant.CreateDefaultContext()


def test_model_files_match_generator(tmp_path):
    """The committed models/ files are exactly what tools/make_baxter_models.py writes."""
    module_spec = importlib.util.spec_from_file_location("make_models", ROOT / "tools" / "make_baxter_models.py")
    module = importlib.util.module_from_spec(module_spec)
    module_spec.loader.exec_module(module)
    for path in module.write_models(tmp_path):
        assert path.read_text() == (models_dir() / path.name).read_text(), path.name


def test_instances_joints_and_ports(baxter_plant):
    """Three named instances, 15 revolute joints, and a 14-entry desired-state port per arm."""
    plant, instances, _ = baxter_plant
    assert plant.GetModelInstanceName(instances.torso) == "baxter_torso"
    assert plant.num_positions() == 15
    discrete = MultibodyPlant(0.001)
    discrete_instances = add_baxter(discrete)
    discrete.Finalize()
    for side in spec.SIDES:
        assert plant.GetModelInstanceName(instances.arms[side]) == f"baxter_{side}_arm"
        assert discrete.get_desired_state_input_port(discrete_instances.arms[side]).size() == 14
        for frame in ("hand", "gripper", "upper_shoulder"):
            plant.GetFrameByName(f"{side}_{frame}", instances.arms[side])
        assert not plant.is_gravity_enabled(instances.arms[side])


@pytest.mark.parametrize("side", spec.SIDES)
def test_joint_limits_equal_official(side, baxter_plant, official_plant):
    """Every arm joint's position, velocity and effort limits equal the official URDF's."""
    ours, _, _ = baxter_plant
    official, _ = official_plant
    for name in spec.arm_joint_names(side):
        a, b = ours.GetJointByName(name), official.GetJointByName(name)
        assert a.position_lower_limits()[0] == b.position_lower_limits()[0]
        assert a.position_upper_limits()[0] == b.position_upper_limits()[0]
        assert a.velocity_upper_limits()[0] == b.velocity_upper_limits()[0]
        actuator_effort = ours.get_joint_actuator(
            [i for i in ours.GetJointActuatorIndices() if ours.get_joint_actuator(i).joint().name() == name][0]
        ).effort_limit()
        assert actuator_effort == spec.arm_limits().effort[spec.arm_joint_names(side).index(name)]


@pytest.mark.parametrize("side", spec.SIDES)
@pytest.mark.parametrize("frame", ["hand", "gripper"])
def test_hand_pose_equals_official(side, frame, baxter_plant, official_plant):
    """The hand and gripper frames' poses in base agree with the official URDF to 1e-9 at 100 random configurations."""
    ours, _, ours_context = baxter_plant
    official, official_context = official_plant
    limits = spec.arm_limits()
    rng = np.random.default_rng(7)
    ours_idx = arm_position_indices(ours, side)
    official_idx = arm_position_indices(official, side)
    for _ in range(100):
        q = rng.uniform(limits.lower, limits.upper)
        x_ours = np.zeros(ours.num_positions())
        x_ours[ours_idx] = q
        x_official = np.zeros(official.num_positions())
        x_official[official_idx] = q
        ours.SetPositions(ours_context, x_ours)
        official.SetPositions(official_context, x_official)
        X_a = ours.GetFrameByName(f"{side}_{frame}").CalcPose(ours_context, ours.GetFrameByName("base"))
        X_b = official.GetFrameByName(f"{side}_{frame}").CalcPose(official_context, official.GetFrameByName("base"))
        assert np.abs(X_a.translation() - X_b.translation()).max() < 1e-9
        assert (X_a.rotation().inverse() @ X_b.rotation()).ToAngleAxis().angle() < 1e-9


@pytest.mark.parametrize("side", spec.SIDES)
def test_link_masses_equal_official(side, baxter_plant, official_plant):
    """Each moving arm link carries the official mass."""
    ours, _, _ = baxter_plant
    official, _ = official_plant
    for link in (
        "upper_shoulder",
        "lower_shoulder",
        "upper_elbow",
        "lower_elbow",
        "upper_forearm",
        "lower_forearm",
        "wrist",
        "hand",
    ):
        name = f"{side}_{link}"
        assert ours.GetBodyByName(name).default_mass() == pytest.approx(
            official.GetBodyByName(name).default_mass(), rel=1e-12
        )


def test_ready_pose_within_limits():
    """The ready pose is inside the joint limits of both arms."""
    for side in spec.SIDES:
        spec.arm_limits().check_within(READY_POSE[side])


def test_visual_meshes_sit_at_the_official_visual_origins(official_urdf_text):
    """Each converted mesh is placed as the official URDF places it (link frame and visual origin,
    composed through the fixed screen link for H1), at a random configuration, to 1e-9 m / rad; the
    meshes keep the STL's frame (bounding boxes within the converter's clustering cell); they total < 7 MB."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    add_baxter(plant, grippers=True)
    plant.Finalize()
    official = MultibodyPlant(0.0)
    Parser(official).AddModelsFromString(official_urdf_text, "urdf")
    official.WeldFrames(official.world_frame(), official.GetFrameByName("base"))
    official.Finalize()
    q = np.random.default_rng(3).uniform(-1.0, 1.0, official.num_positions())
    ours_context, official_context = plant.CreateDefaultContext(), official.CreateDefaultContext()
    official.SetPositions(official_context, q)
    x = plant.GetPositions(ours_context)
    for side in spec.SIDES:
        x[arm_position_indices(plant, side)] = q[arm_position_indices(official, side)]
    x[plant.GetJointByName("head_pan").position_start()] = q[official.GetJointByName("head_pan").position_start()]
    plant.SetPositions(ours_context, x)
    # Official: mesh stem -> [(link, X_LinkVisual)] from the full URDF text (visuals kept there).
    expected = {}
    text = (REFERENCE / "baxter_description" / "urdf" / "baxter.urdf").read_text()
    for link, body in re.findall(r'<link name="([^"]+)">(.*?)</link>', text, flags=re.S):
        for visual in re.findall(r"<visual>(.*?)</visual>", body, flags=re.S):
            mesh = re.search(r"meshes/[\w/]*?(\w+)\.DAE", visual)
            if mesh:
                origin = re.search(r'<origin rpy="([^"]+)" xyz="([^"]+)"/>', visual)
                X = RigidTransform(
                    RollPitchYaw([float(v) for v in origin.group(1).split()]),
                    [float(v) for v in origin.group(2).split()],
                )
                expected.setdefault(mesh.group(1), []).append(
                    official.GetFrameByName(link).CalcPose(official_context, official.GetFrameByName("base")) @ X
                )
    inspector = scene_graph.model_inspector()
    seen = set()
    for geometry in inspector.GetAllGeometryIds(Role.kIllustration):
        shape = inspector.GetShape(geometry)
        stem = Path(str(shape.source().path())).stem if hasattr(shape, "source") else None
        if stem not in expected:  # primitives and the gripper's meshes (the xacro's origins, not in baxter.urdf)
            continue
        body = plant.GetBodyFromFrameId(inspector.GetFrameId(geometry))
        X_BaseG = body.body_frame().CalcPose(ours_context, plant.GetFrameByName("base")) @ inspector.GetPoseInFrame(
            geometry
        )
        match = min(
            max(
                np.abs(X_BaseG.translation() - X.translation()).max(),
                (X_BaseG.rotation().inverse() @ X.rotation()).ToAngleAxis().angle(),
            )
            for X in expected[stem]
        )
        assert match < 1e-9, stem
        seen.add(stem)
    assert seen == set(expected)  # every official arm, torso, pedestal and head mesh is shown
    convert = importlib.util.spec_from_file_location("convert", ROOT / "tools" / "convert_baxter_meshes.py")
    module = importlib.util.module_from_spec(convert)
    convert.loader.exec_module(module)
    for name, (relative, cell) in module.MESHES.items():
        stl = module.read_stl(REFERENCE / relative).reshape(-1, 3)
        obj = np.array(
            [
                line.split()[1:]
                for line in (models_dir() / "meshes" / f"{name}.obj").read_text().splitlines()
                if line.startswith("v ")
            ],
            dtype=float,
        )
        assert np.abs(obj.min(0) - stl.min(0)).max() <= cell and np.abs(obj.max(0) - stl.max(0)).max() <= cell, name
    # 7 MB: the face normals RenderEngineVtk needs (issue 22) more than doubled the 2.8 MB of OBJ text.
    assert sum(path.stat().st_size for path in (models_dir() / "meshes").iterdir()) < 7e6
