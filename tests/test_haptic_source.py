"""Tests for drake_baxter.systems.haptic_source: clutch, gripper, frames, rejection, force."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_baxter.errors import ConfigurationError
from drake_baxter.stylus import ScriptedStylus, StylusSample
from drake_baxter.systems.haptic_source import (
    HapticSource,
    clutch_displacement,
    displacement_to_twist,
    render_force,
    rotation_vector,
    saturate_norm,
)

R_BD = RotationMatrix(RollPitchYaw(0.3, -0.7, 2.1)).matrix()


class ManualStylus:
    """A stylus whose reading the test sets directly."""

    def __init__(self):
        self.current = StylusSample(np.zeros(3), np.eye(3))

    def set(self, p=(0, 0, 0), R=np.eye(3), b1=False, b2=False):
        self.current = StylusSample(np.asarray(p, float), R, b1, b2)

    def sample(self, t):
        return self.current


class Rig:
    """A HapticSource with a manual stylus, stepped one device tick at a time."""

    def __init__(self, **kwargs):
        self.stylus = ManualStylus()
        self.system = HapticSource(self.stylus, **kwargs)
        self.context = self.system.CreateDefaultContext()
        self.tick = 0

    def step(self, p=(0, 0, 0), R=np.eye(3), b1=False, b2=False):
        self.stylus.set(p, R, b1, b2)
        self.step_sample()

    def step_sample(self):
        # Time must advance every tick: the update cache depends on time, not on the stylus.
        self.context.SetTime(self.tick * self.system.period)
        self.context.SetDiscreteState(self.system.EvalUniquePeriodicDiscreteUpdate(self.context))
        self.tick += 1

    def out(self, name):
        return self.system.GetOutputPort(name).Eval(self.context)


def axis_angle_matrix(axis, angle):
    """Rodrigues' formula (independent of Drake)."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def test_ports_names_and_sizes():
    """The system has one 3-vector input and the six named outputs with their sizes."""
    system = HapticSource(ManualStylus())
    assert system.num_input_ports() == 1
    assert system.GetInputPort("force_W").size() == 3
    sizes = {"twist_command": 6, "clutch": 1, "gripper": 1, "command_stamp": 1,
             "rejected_samples": 1, "rendered_force": 3}
    assert system.num_output_ports() == len(sizes)
    for name, size in sizes.items():
        assert system.GetOutputPort(name).size() == size


def test_no_direct_feedthrough():
    """Every output comes from the discrete state: no input-to-output feedthrough."""
    assert not HapticSource(ManualStylus()).HasAnyDirectFeedthrough()


@pytest.mark.parametrize("rate_hz", [1000.0, 250.0, 20.0])
def test_declared_period_is_inverse_rate(rate_hz):
    """The unique periodic discrete update has period 1/rate_hz and offset 0."""
    system = HapticSource(ManualStylus(), rate_hz=rate_hz)
    attribute = system.GetUniquePeriodicDiscreteUpdateAttribute()
    assert attribute.period_sec() == pytest.approx(1.0 / rate_hz)
    assert attribute.offset_sec() == 0.0
    assert system.period == pytest.approx(1.0 / rate_hz)


@pytest.mark.parametrize("kwargs, match", [
    ({"rate_hz": 0.0}, "rate_hz"), ({"rate_hz": -5.0}, "rate_hz"),
    ({"rate_hz": math.nan}, "rate_hz"), ({"rate_hz": math.inf}, "rate_hz"),
    ({"linear_gain": 0.0}, "linear_gain"), ({"angular_gain": math.nan}, "angular_gain"),
    ({"max_linear_speed": -1.0}, "max_linear_speed"),
    ({"max_angular_speed": math.inf}, "max_angular_speed"),
    ({"deadband_m": -0.001}, "deadband_m"), ({"deadband_rad": math.nan}, "deadband_rad"),
    ({"control_frame": "world"}, "control_frame.*base.*end_effector"),
    ({"R_BD": 2 * np.eye(3)}, "R_BD"), ({"R_BD": np.diag([1.0, 1.0, -1.0])}, "R_BD"),
    ({"R_BD": np.eye(2)}, "R_BD"), ({"R_BD": np.full((3, 3), np.nan)}, "R_BD"),
    ({"max_force_N": 0.0}, "max_force_N"),
    ({"continuous_force_N": 4.0}, "continuous_force_N"),
    ({"force_time_constant": 0.0}, "force_time_constant"),
])
def test_bad_parameters_raise(kwargs, match):
    """Invalid parameters raise ConfigurationError naming the parameter."""
    with pytest.raises(ConfigurationError, match=match):
        HapticSource(ManualStylus(), **kwargs)


def test_non_stylus_raises():
    """An object without sample(t) is refused."""
    with pytest.raises(ConfigurationError, match="stylus"):
        HapticSource(object())


def test_clutch_press_sets_zero_and_held_displacement_gives_gain_times_displacement():
    """Press: zero twist; held: twist = gain * displacement from the press pose."""
    rig = Rig(linear_gain=4.0, angular_gain=3.0, max_linear_speed=10.0, max_angular_speed=10.0)
    p0 = np.array([0.01, -0.02, 0.005])
    R0 = axis_angle_matrix([0.2, 1.0, 0.4], 0.8)
    rig.step(p0, R0)
    assert rig.out("clutch")[0] == 0.0
    rig.step(p0, R0, b1=True)
    np.testing.assert_array_equal(rig.out("twist_command"), np.zeros(6))
    assert rig.out("clutch")[0] == 1.0
    dp = np.array([0.003, 0.01, -0.004])
    axis, angle = np.array([1.0, -2.0, 0.5]), 0.2
    rig.step(p0 + dp, axis_angle_matrix(axis, angle) @ R0, b1=True)
    expected_w = 3.0 * angle * axis / np.linalg.norm(axis)
    np.testing.assert_allclose(rig.out("twist_command"), np.concatenate([4.0 * dp, expected_w]),
                               atol=1e-12)


def test_release_gives_zero_and_repress_sets_new_zero():
    """Release zeroes the twist; a new press re-zeroes at the pose of that press."""
    rig = Rig(linear_gain=5.0, max_linear_speed=10.0)
    rig.step([0, 0, 0], b1=True)
    rig.step([0.02, 0, 0], b1=True)
    np.testing.assert_allclose(rig.out("twist_command")[:3], [0.1, 0, 0])
    rig.step([0.02, 0, 0], b1=False)
    np.testing.assert_array_equal(rig.out("twist_command"), np.zeros(6))
    rig.step([0.03, 0, 0], b1=False)
    np.testing.assert_array_equal(rig.out("twist_command"), np.zeros(6))
    rig.step([0.03, 0, 0], b1=True)
    np.testing.assert_array_equal(rig.out("twist_command"), np.zeros(6))
    rig.step([0.03, 0.01, 0], b1=True)
    np.testing.assert_allclose(rig.out("twist_command")[:3], [0, 0.05, 0], atol=1e-15)


def test_saturation_by_norm_keeps_direction():
    """Linear and angular parts are capped at their own norms, directions kept."""
    rig = Rig(linear_gain=5.0, angular_gain=2.0, max_linear_speed=0.25, max_angular_speed=1.0)
    rig.step(b1=True)
    dp = np.array([0.06, -0.04, 0.02])
    axis, angle = np.array([0.0, 0.6, 0.8]), 1.2
    rig.step(dp, axis_angle_matrix(axis, angle), b1=True)
    twist = rig.out("twist_command")
    np.testing.assert_allclose(twist[:3], 0.25 * dp / np.linalg.norm(dp), atol=1e-12)
    np.testing.assert_allclose(twist[3:], 1.0 * axis, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(dp=st.lists(st.floats(-0.08, 0.08), min_size=3, max_size=3),
       rv=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3))
def test_twist_norms_bounded_and_parallel_to_displacement(dp, rv):
    """For any displacement the twist parts stay within their caps and parallel to it."""
    dp, rv = np.array(dp), np.array(rv)
    twist = displacement_to_twist(dp, rv, linear_gain=5.0, angular_gain=2.0,
                                  max_linear_speed=0.25, max_angular_speed=1.0)
    assert np.linalg.norm(twist[:3]) <= 0.25 + 1e-12
    assert np.linalg.norm(twist[3:]) <= 1.0 + 1e-12
    np.testing.assert_allclose(np.cross(twist[:3], dp), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(twist[3:], rv), 0.0, atol=1e-12)
    assert twist[:3] @ dp >= 0.0 and twist[3:] @ rv >= 0.0


@settings(max_examples=40, deadline=None)
@given(axis=st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(
           lambda a: np.linalg.norm(a) > 0.1),
       angle=st.floats(0.0, 3.0), rpy=st.lists(st.floats(-3, 3), min_size=3, max_size=3))
def test_clutch_displacement_rotation_is_expressed_in_device_frame(axis, angle, rpy):
    """If R_DS = R(axis_D, angle) R_DZ the angular displacement is angle * axis_D."""
    R_DZ = RotationMatrix(RollPitchYaw(rpy)).matrix()
    _, theta_D = clutch_displacement(np.zeros(3), R_DZ, np.zeros(3),
                                     axis_angle_matrix(axis, angle) @ R_DZ)
    k = np.array(axis) / np.linalg.norm(axis)
    np.testing.assert_allclose(theta_D, angle * k, atol=1e-9)


def test_deadband_shrinks_displacement():
    """Displacements within the deadband give zero; beyond it the excess drives the twist."""
    twist = displacement_to_twist([0.001, 0, 0], [0, 0.01, 0], linear_gain=5.0,
                                  angular_gain=2.0, max_linear_speed=1.0, max_angular_speed=1.0,
                                  deadband_m=0.002, deadband_rad=0.02)
    np.testing.assert_array_equal(twist, np.zeros(6))
    twist = displacement_to_twist([0.005, 0, 0], [0, 0.05, 0], linear_gain=5.0,
                                  angular_gain=2.0, max_linear_speed=1.0, max_angular_speed=1.0,
                                  deadband_m=0.002, deadband_rad=0.02)
    np.testing.assert_allclose(twist, [0.015, 0, 0, 0, 0.06, 0], atol=1e-15)


@pytest.mark.parametrize("control_frame", ["base", "end_effector"])
def test_control_frames_with_rotated_device(control_frame):
    """Base frame: [R_BD v_D, R_BD w_D]; end-effector frame: the D components as-is."""
    rig = Rig(R_BD=R_BD, control_frame=control_frame, linear_gain=5.0, angular_gain=2.0,
              max_linear_speed=10.0, max_angular_speed=10.0)
    rig.step(b1=True)
    dp, axis, angle = np.array([0.01, 0.02, -0.01]), np.array([0.0, 0.0, 1.0]), 0.3
    rig.step(dp, axis_angle_matrix(axis, angle), b1=True)
    v_D, w_D = 5.0 * dp, 2.0 * angle * axis
    R = R_BD if control_frame == "base" else np.eye(3)
    np.testing.assert_allclose(rig.out("twist_command"), np.concatenate([R @ v_D, R @ w_D]),
                               atol=1e-12)


def test_gripper_toggles_on_press_edges_only():
    """Holding button 2 toggles once; each new press toggles again."""
    rig = Rig()
    assert rig.out("gripper")[0] == 0.0
    history = []
    for b2 in [False, True, True, True, False, False, True, False, True, True]:
        rig.step(b2=b2)
        history.append(rig.out("gripper")[0])
    assert history == [0, 1, 1, 1, 1, 1, 0, 0, 1, 1]


def with_entry(matrix, index, value):
    out = np.array(matrix, dtype=float)
    out[index] = value
    return out


P_OK = np.array([0.01, 0.0, 0.0])


@pytest.mark.parametrize("p, R", [
    (with_entry(P_OK, 1, np.nan), np.eye(3)),
    (with_entry(P_OK, 2, -np.inf), np.eye(3)),
    (P_OK, with_entry(np.eye(3), (0, 1), np.nan)),
    (P_OK, with_entry(np.eye(3), (2, 2), np.inf)),
    (P_OK, 1.1 * np.eye(3)),
    (P_OK, np.diag([1.0, 1.0, -1.0])),
], ids=["p_nan", "p_inf", "R_nan", "R_inf", "R_not_rotation", "R_reflection"])
def test_bad_samples_rejected_counted_and_stamp_held(p, R):
    """A bad sample zeroes the twist, counts, leaves the stamp, and puts no NaN on any output."""
    rig = Rig(max_linear_speed=10.0)
    rig.step(b1=True)
    rig.step(P_OK, b1=True)
    stamp = rig.out("command_stamp")[0]
    assert stamp == pytest.approx(rig.system.period)
    for k in range(3):
        rig.step(p, R, b1=True)
        np.testing.assert_array_equal(rig.out("twist_command"), np.zeros(6))
        assert rig.out("rejected_samples")[0] == k + 1
        assert rig.out("command_stamp")[0] == stamp
        for port in range(rig.system.num_output_ports()):
            assert np.all(np.isfinite(rig.system.get_output_port(port).Eval(rig.context)))
    # Recovery: the clutch zero of the press still applies.
    rig.step([0.02, 0, 0], b1=True)
    np.testing.assert_allclose(rig.out("twist_command")[:3], [0.1, 0, 0])
    assert rig.out("command_stamp")[0] == pytest.approx(5 * rig.system.period)


def test_rejected_sample_does_not_produce_button_edges():
    """Button edges are judged against the last valid sample, across rejected ones."""
    rig = Rig()
    rig.step(b2=True)
    assert rig.out("gripper")[0] == 1.0
    rig.step([np.nan, 0, 0], b2=False)
    rig.step(b2=True)
    assert rig.out("gripper")[0] == 1.0


def test_force_rotated_into_device_frame_and_saturated_to_peak():
    """A 10 N base-frame request is rendered as 3.3 N along R_BD^T F in the device frame."""
    rig = Rig(R_BD=R_BD)
    force_B = np.array([6.0, -8.0, 0.0])
    rig.system.GetInputPort("force_W").FixValue(rig.context, force_B)
    rig.step()
    expected = 3.3 * R_BD.T @ force_B / np.linalg.norm(force_B)
    np.testing.assert_allclose(rig.out("rendered_force"), expected, atol=1e-12)


def test_small_force_rendered_unchanged_in_device_frame():
    """A force under both limits arrives unchanged, only re-expressed in D."""
    rig = Rig(R_BD=R_BD)
    force_B = np.array([0.1, 0.2, -0.3])
    rig.system.GetInputPort("force_W").FixValue(rig.context, force_B)
    rig.step()
    np.testing.assert_allclose(rig.out("rendered_force"), R_BD.T @ force_B, atol=1e-15)


def test_unconnected_and_nan_force_render_zero():
    """An unconnected force input or a NaN request renders zero force."""
    rig = Rig()
    rig.step()
    np.testing.assert_array_equal(rig.out("rendered_force"), np.zeros(3))
    rig.system.GetInputPort("force_W").FixValue(rig.context, [np.nan, 1.0, 0.0])
    rig.step()
    np.testing.assert_array_equal(rig.out("rendered_force"), np.zeros(3))


def test_continuous_limit_on_long_constant_force():
    """A 2 N push is felt whole until t* = -tau ln(1 - Fc^2/F^2), then at the 0.88 N limit."""
    rate_hz, tau = 200.0, 0.5
    rig = Rig(rate_hz=rate_hz, force_time_constant=tau)
    rig.system.GetInputPort("force_W").FixValue(rig.context, [0.0, 2.0, 0.0])
    t_star = -tau * math.log(1.0 - 0.88**2 / 2.0**2)
    magnitudes = []
    for _ in range(int(3 * tau * rate_hz)):
        rig.step()
        magnitudes.append(np.linalg.norm(rig.out("rendered_force")))
    times = np.arange(len(magnitudes)) / rate_hz
    dt = 1.0 / rate_hz
    np.testing.assert_allclose(np.array(magnitudes)[times < t_star - dt], 2.0)
    np.testing.assert_allclose(np.array(magnitudes)[times > t_star + dt], 0.88, rtol=1e-9)
    assert np.all(np.array(magnitudes) <= 2.0 + 1e-12)


@settings(max_examples=40, deadline=None)
@given(forces=st.lists(st.floats(0.0, 10.0), min_size=1, max_size=60),
       alpha=st.floats(1e-3, 0.5))
def test_force_average_never_exceeds_continuous_limit(forces, alpha):
    """For any force history the moving average of |F|^2 stays at or below Fc^2, |F| <= peak."""
    mean_sq = 0.0
    for magnitude in forces:
        force_D, mean_sq = render_force([magnitude, 0.0, 0.0], np.eye(3), mean_sq, alpha=alpha,
                                        max_force=3.3, continuous_force=0.88)
        assert np.linalg.norm(force_D) <= 3.3 + 1e-12
        assert mean_sq <= 0.88**2 * (1 + 1e-12)


def test_force_recovers_after_rest():
    """After the limit engages, rest lets the average decay so the peak is available again."""
    mean_sq = 0.88**2
    force_D, _ = render_force([3.3, 0, 0], np.eye(3), mean_sq, alpha=0.01, max_force=3.3,
                              continuous_force=0.88)
    assert np.linalg.norm(force_D) == pytest.approx(0.88)
    for _ in range(2000):
        _, mean_sq = render_force([0, 0, 0], np.eye(3), mean_sq, alpha=0.01, max_force=3.3,
                                  continuous_force=0.88)
    force_D, _ = render_force([3.3, 0, 0], np.eye(3), mean_sq, alpha=0.01, max_force=3.3,
                              continuous_force=0.88)
    assert np.linalg.norm(force_D) == pytest.approx(3.3)


def test_rotation_vector_and_saturate_norm_closed_forms():
    """rotation_vector inverts Rodrigues' formula; saturate_norm only shortens long vectors."""
    axis = np.array([2.0, -1.0, 2.0]) / 3.0
    np.testing.assert_allclose(rotation_vector(axis_angle_matrix(axis, 2.5)), 2.5 * axis,
                               atol=1e-12)
    np.testing.assert_allclose(saturate_norm(np.array([3.0, 4.0]), 1.0), [0.6, 0.8])
    np.testing.assert_array_equal(saturate_norm(np.array([0.3, 0.4]), 1.0), [0.3, 0.4])


def test_simulated_with_scripted_stylus_in_a_diagram():
    """In a Simulator, a scripted press-and-move gives the closed-form twist and force."""
    stylus = ScriptedStylus(
        [(0.0, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]), (1.0, [0.02, 0.0, 0.0], [0.0, 0.0, 0.5])],
        [(0.099, 1, True), (0.199, 2, True), (0.249, 2, False)], nan_intervals=[(0.279, 0.281)])
    builder = DiagramBuilder()
    haptic = builder.AddNamedSystem("haptic", HapticSource(stylus, rate_hz=500.0))
    force = builder.AddSystem(ConstantVectorSource([0.0, 0.0, 0.5]))
    builder.Connect(force.get_output_port(), haptic.GetInputPort("force_W"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    # Events are 2 ms apart; the tick at 0.3 s is the last one before 0.301 s.
    simulator.AdvanceTo(0.301)
    context = haptic.GetMyContextFromRoot(simulator.get_context())
    # Press registered at the 0.1 s tick: zero at x = 0.002, yaw 0.05; now 0.006, 0.15.
    np.testing.assert_allclose(haptic.GetOutputPort("twist_command").Eval(context),
                               [5.0 * 0.004, 0, 0, 0, 0, 2.0 * 0.1], atol=1e-12)
    assert haptic.GetOutputPort("gripper").Eval(context)[0] == 1.0
    assert haptic.GetOutputPort("rejected_samples").Eval(context)[0] == 1.0
    assert haptic.GetOutputPort("command_stamp").Eval(context)[0] == pytest.approx(0.3)
    np.testing.assert_allclose(haptic.GetOutputPort("rendered_force").Eval(context),
                               [0, 0, 0.5])


def test_simulates_with_force_input_unconnected():
    """A diagram that leaves force_W unconnected simulates and renders no force."""
    builder = DiagramBuilder()
    haptic = builder.AddSystem(HapticSource(ManualStylus(), rate_hz=100.0))
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(0.05)
    context = haptic.GetMyContextFromRoot(simulator.get_context())
    np.testing.assert_array_equal(haptic.GetOutputPort("rendered_force").Eval(context),
                                  np.zeros(3))
