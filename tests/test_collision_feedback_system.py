"""Tests of the CollisionFeedbackEstimator LeafSystem."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.collision import OrientedBox, feedback_force
from drake_baxter.systems.collision_feedback import CollisionFeedbackEstimator

# A 0.2 x 0.3 x 0.1 m block whose top face is at z = 0.15 m.
BLOCK = OrientedBox.from_xyz_rpy("block", [0.5, -0.2, 0.1], [0.0, 0.0, 0.3], [0.1, 0.15, 0.05])
RADIUS = 0.05
TOUCHING = np.array([0.5, -0.2, 0.18])  # 0.03 m above the top: 0.02 m penetration


def evaluate(system, p):
    """(force, distance, contact) for a fixed input."""
    context = system.CreateDefaultContext()
    system.get_position_input_port().FixValue(context, p)
    return (
        system.get_force_output_port().Eval(context),
        system.get_distance_output_port().Eval(context)[0],
        system.get_contact_output_port().Eval(context)[0],
    )


def test_ports_names_and_sizes():
    """A 3-vector input p_WEo_W and the optional abstract boxes input; outputs force_W (3), distance (1),
    contact (1) and the three stacked, feedback (5)."""
    system = CollisionFeedbackEstimator([BLOCK], RADIUS, "constant")
    assert system.num_input_ports() == 2 and system.num_output_ports() == 4
    assert system.get_input_port(0).get_name() == "p_WEo_W"
    assert system.get_input_port(0).size() == 3
    assert system.get_boxes_input_port() is system.GetInputPort("boxes")
    assert [(system.get_output_port(i).get_name(), system.get_output_port(i).size()) for i in range(4)] == [
        ("force_W", 3),
        ("distance", 1),
        ("contact", 1),
        ("feedback", 5),
    ]
    assert system.get_position_input_port() is system.GetInputPort("p_WEo_W")
    assert system.get_force_output_port() is system.GetOutputPort("force_W")
    assert system.get_distance_output_port() is system.GetOutputPort("distance")
    assert system.get_contact_output_port() is system.GetOutputPort("contact")


def test_stacked_feedback_equals_the_three_outputs():
    """feedback = [force_W, distance, contact] at a contact and in free space."""
    system = CollisionFeedbackEstimator([BLOCK], RADIUS, "spring", stiffness_N_per_m=200.0)
    context = system.CreateDefaultContext()
    for p in ([0.0, 0.0, 0.0], [0.0, 0.0, 5.0], BLOCK.X_WB.translation() + [0.0, 0.0, 0.0]):
        system.get_input_port(0).FixValue(context, np.asarray(p, dtype=float))
        expected = np.concatenate(
            [system.GetOutputPort(name).Eval(context) for name in ("force_W", "distance", "contact")]
        )
        np.testing.assert_array_equal(system.GetOutputPort("feedback").Eval(context), expected)


def test_stateless_direct_feedthrough():
    """No state and no periodic update; every output depends directly on the input."""
    system = CollisionFeedbackEstimator([BLOCK], RADIUS, "spring")
    context = system.CreateDefaultContext()
    assert context.num_total_states() == 0
    assert system.GetUniquePeriodicDiscreteUpdateAttribute() is None
    for i in range(3):
        assert system.HasDirectFeedthrough(0, i)


def test_contact_case_matches_numerics():
    """In contact the outputs equal feedback_force: force along +z, negative distance, contact 1."""
    system = CollisionFeedbackEstimator([BLOCK], RADIUS, "constant", constant_force_N=0.88)
    force, distance, contact = evaluate(system, TOUCHING)
    expected = feedback_force(TOUCHING, RADIUS, [BLOCK], model="constant", constant_force_N=0.88)
    np.testing.assert_allclose(force, expected.force_W)
    np.testing.assert_allclose(force, [0.0, 0.0, 0.88], atol=1e-12)
    assert distance == pytest.approx(-0.02)
    assert contact == 1.0


def test_constant_vs_spring_models():
    """Same contact: the constant model gives F, the spring model k * penetration, both along +z."""
    constant = CollisionFeedbackEstimator([BLOCK], RADIUS, "constant", constant_force_N=0.5)
    spring = CollisionFeedbackEstimator([BLOCK], RADIUS, "spring", stiffness_N_per_m=100.0)
    np.testing.assert_allclose(evaluate(constant, TOUCHING)[0], [0, 0, 0.5], atol=1e-12)
    np.testing.assert_allclose(evaluate(spring, TOUCHING)[0], [0, 0, 100.0 * 0.02], atol=1e-12)


def test_saturation_applies_in_system():
    """A stiff spring's force is saturated to max_force_N."""
    system = CollisionFeedbackEstimator([BLOCK], RADIUS, "spring", stiffness_N_per_m=1e5, max_force_N=3.3)
    assert np.linalg.norm(evaluate(system, TOUCHING)[0]) == pytest.approx(3.3)


def test_free_space_and_no_boxes():
    """Clear of the block: no force, contact 0, the clearance; no boxes: distance = no_obstacle_distance."""
    system = CollisionFeedbackEstimator([BLOCK], RADIUS, "constant")
    force, distance, contact = evaluate(system, [0.5, -0.2, 0.5])
    np.testing.assert_array_equal(force, np.zeros(3))
    assert distance == pytest.approx(0.3) and contact == 0.0
    empty = CollisionFeedbackEstimator([], RADIUS, "constant", no_obstacle_distance=7.0)
    assert evaluate(empty, [0, 0, 0])[1:] == (7.0, 0.0)


@pytest.mark.parametrize("p", [[np.nan, 0.0, 0.0], [0.5, -0.2, np.inf], [np.nan] * 3, [-np.inf, 0, 0]])
def test_non_finite_input_gives_safe_outputs(p):
    """NaN/inf input never raises: zero force, contact 0, distance 0 (unknown treated as near)."""
    system = CollisionFeedbackEstimator([BLOCK], RADIUS, "spring")
    force, distance, contact = evaluate(system, p)
    np.testing.assert_array_equal(force, np.zeros(3))
    assert distance == 0.0 and contact == 0.0


def test_overflowing_input_gives_safe_outputs():
    """A finite input so large that the distance overflows gives the same safe outputs as NaN."""
    system = CollisionFeedbackEstimator([BLOCK], RADIUS, "spring")
    force, distance, contact = evaluate(system, [1.7e308, -1.7e308, 1.7e308])
    np.testing.assert_array_equal(force, np.zeros(3))
    assert distance == 0.0 and contact == 0.0


def test_outputs_follow_input_changes():
    """The cached result is recomputed when the input changes (contact, then free, then contact)."""
    system = CollisionFeedbackEstimator([BLOCK], RADIUS, "constant")
    context = system.CreateDefaultContext()
    port = system.get_position_input_port()
    contacts = []
    for p in (TOUCHING, [0.5, -0.2, 0.5], TOUCHING):
        port.FixValue(context, p)
        contacts.append(system.get_contact_output_port().Eval(context)[0])
    assert contacts == [1.0, 0.0, 1.0]


def test_runs_in_a_simulated_diagram():
    """Wired to a source in a Diagram, the estimator simulates and reports the contact force."""
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantVectorSource(TOUCHING))
    estimator = builder.AddSystem(CollisionFeedbackEstimator([BLOCK], RADIUS, "constant"))
    builder.Connect(source.get_output_port(), estimator.get_position_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.01)
    context = estimator.GetMyContextFromRoot(simulator.get_context())
    np.testing.assert_allclose(estimator.get_force_output_port().Eval(context), [0, 0, 0.88], atol=1e-12)


def test_boxes_are_copied():
    """The system keeps its own tuple of boxes; the caller's list may change afterwards."""
    boxes = [BLOCK]
    system = CollisionFeedbackEstimator(boxes, RADIUS, "constant")
    boxes.clear()
    assert system.boxes == (BLOCK,)


@pytest.mark.parametrize(
    "kwargs,field",
    [
        (dict(radius=0.0), "radius"),
        (dict(radius=np.nan), "radius"),
        (dict(model="magnetic"), "model"),
        (dict(constant_force_N=-1.0), "constant_force_N"),
        (dict(stiffness_N_per_m=0.0), "stiffness_N_per_m"),
        (dict(max_force_N=np.inf), "max_force_N"),
        (dict(no_obstacle_distance=0.0), "no_obstacle_distance"),
        (dict(boxes=[BLOCK, BLOCK]), "distinct names"),
        (dict(boxes=["block"]), "OrientedBox"),
    ],
)
def test_bad_parameters_raise(kwargs, field):
    """Bad construction parameters raise ConfigurationError naming the field."""
    arguments = dict(boxes=[BLOCK], radius=RADIUS, model="constant") | kwargs
    with pytest.raises(ConfigurationError, match=field):
        CollisionFeedbackEstimator(**arguments)
