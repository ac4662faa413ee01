"""Issue 15, family 11 (one exception root) and the API side of family 6 (sizes checked before allocating):
public functions check their inputs and raise the project's error naming the argument."""

import math
import tracemalloc
import warnings

import numpy as np
import pytest

from drake_baxter.devices.stylus import ScriptedStylus, StylusSample
from drake_baxter.errors import DrakeBaxterError
from drake_baxter.jobs.move import MAX_MOVE_STEPS, linear_waypoints, parse_fixed_joints, plan_linear_move
from drake_baxter.numerics import collision, kinematics
from drake_baxter.robot.model import READY_POSE

ARM = kinematics.BaxterArm("right")
BOX = collision.OrientedBox.from_xyz_rpy("b", [1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.1, 0.1, 0.1])
STYLUS = ScriptedStylus([(0.0, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])])

#: Inputs of the wrong kind: text, None, complex (once silently truncated to its real part), NaN,
#: empty, misshapen, a bool, a dict.
BAD = [
    "abc",
    None,
    1j,
    [1j] * 7,
    np.array([1 + 1e-3j] * 7),
    math.nan,
    [],
    np.zeros(0),
    [[1.0, 2.0], [3.0, 4.0]],
    np.full(7, np.nan),
    np.zeros(6),
    True,
    {"q": 1},
]

#: Public functions, each with the one argument under test and the name its message must carry.
FUNCTIONS = {
    "BaxterArm.fk": (lambda x: ARM.fk(x), "q"),
    "BaxterArm.jacobian": (lambda x: ARM.jacobian(x), "q"),
    "BaxterArm.frames_in_arm0": (lambda x: ARM.frames_in_arm0(x), "q"),
    "BaxterArm.X_base_from_arm0": (lambda x: ARM.X_base_from_arm0(x), "X_0T"),
    "BaxterArm.X_arm0_from_base": (lambda x: ARM.X_arm0_from_base(x), "X_BT"),
    "BaxterArm(side)": (lambda x: kinematics.BaxterArm(x), "side"),
    "BaxterArm(tool)": (lambda x: kinematics.BaxterArm("right", tool=x), "tool"),
    "orientation_error": (lambda x: kinematics.orientation_error(np.eye(3), x), "R_desired"),
    "quaternion_from_rotation": (lambda x: kinematics.quaternion_from_rotation(x), "R"),
    "rotation_from_quaternion": (lambda x: kinematics.rotation_from_quaternion(x), "q"),
    "pose_to_vector": (lambda x: kinematics.pose_to_vector(x), "X"),
    "pose_from_vector": (lambda x: kinematics.pose_from_vector(x), "v"),
    "jacobian_in_end_effector_frame": (lambda x: kinematics.jacobian_in_end_effector_frame(x, np.eye(3)), "J_base"),
    "dh_transform": (lambda x: kinematics.dh_transform(0.0, 0.0, 0.0, x), "theta"),
    "sphere_box_contact": (lambda x: collision.sphere_box_contact(x, 0.05, BOX), "p_WEo_W"),
    "sphere_box_contact(radius)": (lambda x: collision.sphere_box_contact([0.0] * 3, x, BOX), "radius"),
    "feedback_force(model)": (lambda x: collision.feedback_force([0.0] * 3, 0.05, [BOX], model=x), "model"),
    "CompiledFeedback": (lambda x: collision.CompiledFeedback(0.05, [BOX], model="spring")(x), "p_WEo_W"),
    "OrientedBox(half_extents)": (
        lambda x: collision.OrientedBox.from_xyz_rpy("b", [0] * 3, [0] * 3, x),
        "half_extents",
    ),
    "StylusSample": (lambda x: StylusSample(x, np.eye(3)), "p_DS_D"),
    "ScriptedStylus.sample": (lambda x: STYLUS.sample(x), "t"),
    "ScriptedStylus.pose": (lambda x: STYLUS.pose(x), "t"),
    "ScriptedStylus.button": (lambda x: STYLUS.button(0.0, x), "button"),
    "ScriptedStylus.from_config": (lambda x: ScriptedStylus.from_config(x), "cfg"),
    "plan_linear_move(X_goal)": (lambda x: plan_linear_move(ARM, READY_POSE["right"], x), "X_goal"),
}


@pytest.mark.parametrize("name", list(FUNCTIONS))
def test_public_functions_refuse_bad_inputs_with_the_projects_error(name):
    """No bare ValueError, IndexError or AttributeError, no NaN passed through, no complex part dropped:
    a DrakeBaxterError naming the argument, and no NumPy warning on the way."""
    function, argument = FUNCTIONS[name]
    for value in BAD:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            with pytest.raises(DrakeBaxterError, match=argument):
                function(value)


def test_stylus_samples_may_still_carry_nan():
    """A faulty device produces NaN: StylusSample keeps it for HapticSource to reject and count."""
    assert np.isnan(StylusSample([np.nan] * 3, np.eye(3)).p_DS_D).all()


def test_a_move_is_sized_before_anything_is_allocated():
    """A goal a million metres away, or a tiny dt or speed, is refused from the arithmetic alone."""
    X0 = ARM.fk(READY_POSE["right"])
    far = X0.copy()
    far[0, 3] += 1e6
    near = X0.copy()
    near[0, 3] += 0.5
    tracemalloc.start()
    try:
        for goal, kwargs, match in [
            (far, dict(speed=0.05, dt=0.01), "at most 3 m"),
            (near, dict(speed=1e-4, dt=1e-4), f"more than {MAX_MOVE_STEPS}"),
            (near, dict(speed=0.05, dt=1e-9), "dt must be at least"),
            (near, dict(speed=1e-12, dt=0.01), "speed must be at least"),
        ]:
            with pytest.raises(DrakeBaxterError, match=match):
                linear_waypoints(X0, goal, **kwargs)
        assert tracemalloc.get_traced_memory()[1] < 10 * 2**20  # peak: nowhere near the 100s of GiB
    finally:
        tracemalloc.stop()
    with pytest.raises(DrakeBaxterError, match="settle"):
        plan_linear_move(ARM, READY_POSE["right"], near, dt=1e-4, settle_s=50.0)


@pytest.mark.parametrize(
    "items, side, match",
    [
        (["left_w0=0"], "right", "left arm"),
        (["right_s1=0.2"], "left", "right arm"),
        (["w0=0", "right_w0=1"], "right", "fixed twice"),
        (["middle_w0=0"], "right", "NAME=VALUE"),
    ],
)
def test_fixed_joints_belong_to_the_moving_arm_and_appear_once(items, side, match):
    with pytest.raises(DrakeBaxterError, match=match):
        parse_fixed_joints(items, side=side)
    assert parse_fixed_joints([f"{side}_w0=0.5"], side=side) == {4: 0.5}


@pytest.mark.parametrize(
    "field_name, value, path",
    [
        ("omni", 5, "omni"),
        ("planner", "x", "planner"),
        ("robot", None, "robot"),
        ("arms", 3, "arms"),
        ("arms", [1], r"arms\[0\]"),
        ("command_link", {}, "command_link"),
        ("obstacles", [3], r"obstacles\[0\]"),
        ("simulator", 3, "simulator"),
    ],
)
def test_a_wrong_typed_section_is_named_not_an_attribute_error(field_name, value, path):
    """validate() names a section of the wrong type by its path (issue 25), as every other bad field."""
    import dataclasses

    from drake_baxter.errors import ConfigurationError
    from drake_baxter.scenario import load_scenario, validate

    with pytest.raises(ConfigurationError, match=rf"scenario field {path}: must be"):
        validate(dataclasses.replace(load_scenario(None), **{field_name: value}))
