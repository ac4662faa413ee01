"""Tests for drake_baxter.systems.haptic_source: clutch, gripper, frames, rejection, force."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Sine, VectorLogSink, ZeroOrderHold

from drake_baxter.devices.stylus import ScriptedStylus, StylusSample
from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.haptics import (
    COMMAND_COLUMNS,
    HapticParams,
    HapticState,
    clutch_displacement,
    displacement_to_twist,
    process_samples,
    render_force,
    rotation_vector,
    saturate_norm,
)
from drake_baxter.systems.haptic_source import BatchedHapticSource, HapticSource, LiveBatchHapticSource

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


@pytest.mark.parametrize(
    "make",
    [
        lambda: HapticSource(ManualStylus()),
        lambda: BatchedHapticSource(hard_script()),
        lambda: LiveBatchHapticSource(LiveBatch(hard_script())),
    ],
)
def test_ports_names_and_sizes(make):
    """Each source has one 3-vector input and the six named outputs with their sizes."""
    system = make()
    assert system.num_input_ports() == 1
    assert system.GetInputPort("force_W").size() == 3
    sizes = {
        "twist_command": 6,
        "clutch": 1,
        "gripper": 1,
        "command_stamp": 1,
        "rejected_samples": 1,
        "rendered_force": 3,
    }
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


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"rate_hz": 0.0}, "rate_hz"),
        ({"rate_hz": -5.0}, "rate_hz"),
        ({"rate_hz": math.nan}, "rate_hz"),
        ({"rate_hz": math.inf}, "rate_hz"),
        ({"linear_gain": 0.0}, "linear_gain"),
        ({"angular_gain": math.nan}, "angular_gain"),
        ({"max_linear_speed": -1.0}, "max_linear_speed"),
        ({"max_angular_speed": math.inf}, "max_angular_speed"),
        ({"deadband_m": -0.001}, "deadband_m"),
        ({"deadband_rad": math.nan}, "deadband_rad"),
        ({"control_frame": "world"}, "control_frame.*base.*end_effector"),
        ({"R_BD": 2 * np.eye(3)}, "R_BD"),
        ({"R_BD": np.diag([1.0, 1.0, -1.0])}, "R_BD"),
        ({"R_BD": np.eye(2)}, "R_BD"),
        ({"R_BD": np.full((3, 3), np.nan)}, "R_BD"),
        ({"max_force_N": 0.0}, "max_force_N"),
        ({"continuous_force_N": 4.0}, "continuous_force_N"),
        ({"force_time_constant": 0.0}, "force_time_constant"),
    ],
)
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
    np.testing.assert_allclose(rig.out("twist_command"), np.concatenate([4.0 * dp, expected_w]), atol=1e-12)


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
@given(
    dp=st.lists(st.floats(-0.08, 0.08), min_size=3, max_size=3),
    rv=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
)
def test_twist_norms_bounded_and_parallel_to_displacement(dp, rv):
    """For any displacement the twist parts stay within their caps and parallel to it."""
    dp, rv = np.array(dp), np.array(rv)
    twist = displacement_to_twist(
        dp, rv, linear_gain=5.0, angular_gain=2.0, max_linear_speed=0.25, max_angular_speed=1.0
    )
    assert np.linalg.norm(twist[:3]) <= 0.25 + 1e-12
    assert np.linalg.norm(twist[3:]) <= 1.0 + 1e-12
    np.testing.assert_allclose(np.cross(twist[:3], dp), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(twist[3:], rv), 0.0, atol=1e-12)
    assert twist[:3] @ dp >= 0.0 and twist[3:] @ rv >= 0.0


@settings(max_examples=40, deadline=None)
@given(
    axis=st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(lambda a: np.linalg.norm(a) > 0.1),
    angle=st.floats(0.0, 3.0),
    rpy=st.lists(st.floats(-3, 3), min_size=3, max_size=3),
)
def test_clutch_displacement_rotation_is_expressed_in_device_frame(axis, angle, rpy):
    """If R_DS = R(axis_D, angle) R_DZ the angular displacement is angle * axis_D."""
    R_DZ = RotationMatrix(RollPitchYaw(rpy)).matrix()
    _, theta_D = clutch_displacement(np.zeros(3), R_DZ, np.zeros(3), axis_angle_matrix(axis, angle) @ R_DZ)
    k = np.array(axis) / np.linalg.norm(axis)
    np.testing.assert_allclose(theta_D, angle * k, atol=1e-9)


def test_deadband_shrinks_displacement():
    """Displacements within the deadband give zero; beyond it the excess drives the twist."""
    settings = dict(linear_gain=5.0, angular_gain=2.0, max_linear_speed=1.0, max_angular_speed=1.0)
    settings.update(deadband_m=0.002, deadband_rad=0.02)
    twist = displacement_to_twist([0.001, 0, 0], [0, 0.01, 0], **settings)
    np.testing.assert_array_equal(twist, np.zeros(6))
    twist = displacement_to_twist([0.005, 0, 0], [0, 0.05, 0], **settings)
    np.testing.assert_allclose(twist, [0.015, 0, 0, 0, 0.06, 0], atol=1e-15)


@pytest.mark.parametrize("control_frame", ["base", "end_effector"])
def test_control_frames_with_rotated_device(control_frame):
    """Base frame: [R_BD v_D, R_BD w_D]; end-effector frame: the D components as-is."""
    rig = Rig(
        R_BD=R_BD,
        control_frame=control_frame,
        linear_gain=5.0,
        angular_gain=2.0,
        max_linear_speed=10.0,
        max_angular_speed=10.0,
    )
    rig.step(b1=True)
    dp, axis, angle = np.array([0.01, 0.02, -0.01]), np.array([0.0, 0.0, 1.0]), 0.3
    rig.step(dp, axis_angle_matrix(axis, angle), b1=True)
    v_D, w_D = 5.0 * dp, 2.0 * angle * axis
    R = R_BD if control_frame == "base" else np.eye(3)
    np.testing.assert_allclose(rig.out("twist_command"), np.concatenate([R @ v_D, R @ w_D]), atol=1e-12)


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


@pytest.mark.parametrize(
    "p, R",
    [
        (with_entry(P_OK, 1, np.nan), np.eye(3)),
        (with_entry(P_OK, 2, -np.inf), np.eye(3)),
        (P_OK, with_entry(np.eye(3), (0, 1), np.nan)),
        (P_OK, with_entry(np.eye(3), (2, 2), np.inf)),
        (P_OK, 1.1 * np.eye(3)),
        (P_OK, np.diag([1.0, 1.0, -1.0])),
    ],
    ids=["p_nan", "p_inf", "R_nan", "R_inf", "R_not_rotation", "R_reflection"],
)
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
@given(forces=st.lists(st.floats(0.0, 10.0), min_size=1, max_size=60), alpha=st.floats(1e-3, 0.5))
def test_force_average_never_exceeds_continuous_limit(forces, alpha):
    """For any force history the moving average of |F|^2 stays at or below Fc^2, |F| <= peak."""
    mean_sq = 0.0
    for magnitude in forces:
        force_D, mean_sq = render_force(
            [magnitude, 0.0, 0.0], np.eye(3), mean_sq, alpha=alpha, max_force=3.3, continuous_force=0.88
        )
        assert np.linalg.norm(force_D) <= 3.3 + 1e-12
        assert mean_sq <= 0.88**2 * (1 + 1e-12)


def test_force_recovers_after_rest():
    """After the limit engages, rest lets the average decay so the peak is available again."""
    mean_sq = 0.88**2
    force_D, _ = render_force([3.3, 0, 0], np.eye(3), mean_sq, alpha=0.01, max_force=3.3, continuous_force=0.88)
    assert np.linalg.norm(force_D) == pytest.approx(0.88)
    for _ in range(2000):
        _, mean_sq = render_force([0, 0, 0], np.eye(3), mean_sq, alpha=0.01, max_force=3.3, continuous_force=0.88)
    force_D, _ = render_force([3.3, 0, 0], np.eye(3), mean_sq, alpha=0.01, max_force=3.3, continuous_force=0.88)
    assert np.linalg.norm(force_D) == pytest.approx(3.3)


def test_rotation_vector_and_saturate_norm_closed_forms():
    """rotation_vector inverts Rodrigues' formula; saturate_norm only shortens long vectors."""
    axis = np.array([2.0, -1.0, 2.0]) / 3.0
    np.testing.assert_allclose(rotation_vector(axis_angle_matrix(axis, 2.5)), 2.5 * axis, atol=1e-12)
    np.testing.assert_allclose(saturate_norm(np.array([3.0, 4.0]), 1.0), [0.6, 0.8])
    np.testing.assert_array_equal(saturate_norm(np.array([0.3, 0.4]), 1.0), [0.3, 0.4])


def test_simulated_with_scripted_stylus_in_a_diagram():
    """In a Simulator, a scripted press-and-move gives the closed-form twist and force."""
    stylus = ScriptedStylus(
        [(0.0, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]), (1.0, [0.02, 0.0, 0.0], [0.0, 0.0, 0.5])],
        [(0.099, 1, True), (0.199, 2, True), (0.249, 2, False)],
        nan_intervals=[(0.279, 0.281)],
    )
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
    np.testing.assert_allclose(
        haptic.GetOutputPort("twist_command").Eval(context), [5.0 * 0.004, 0, 0, 0, 0, 2.0 * 0.1], atol=1e-12
    )
    assert haptic.GetOutputPort("gripper").Eval(context)[0] == 1.0
    assert haptic.GetOutputPort("rejected_samples").Eval(context)[0] == 1.0
    assert haptic.GetOutputPort("command_stamp").Eval(context)[0] == pytest.approx(0.3)
    np.testing.assert_allclose(haptic.GetOutputPort("rendered_force").Eval(context), [0, 0, 0.5])


def test_simulates_with_force_input_unconnected():
    """A diagram that leaves force_W unconnected simulates and renders no force."""
    builder = DiagramBuilder()
    haptic = builder.AddSystem(HapticSource(ManualStylus(), rate_hz=100.0))
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(0.05)
    context = haptic.GetMyContextFromRoot(simulator.get_context())
    np.testing.assert_array_equal(haptic.GetOutputPort("rendered_force").Eval(context), np.zeros(3))


# --- The shared recursion, the precomputed path and the batched force rendering. ---

COMMAND_PORTS = list(COMMAND_COLUMNS)


class FaultyScript:
    """A ScriptedStylus whose R_DS is corrupted in time windows: scaled by 1.1, reflected,
    or perturbed within the rotation tolerance; offers sample and sample_many."""

    def __init__(self, stylus, scaled=(), reflected=(), perturbed=()):
        self.stylus = stylus
        self.windows = [(w, np.diag([1.1, 1.1, 1.1])) for w in scaled]
        self.windows += [(w, np.diag([1.0, 1.0, -1.0])) for w in reflected]
        self.windows += [(w, np.eye(3) + 5e-5 * np.array([[0, 1, 0], [1, 0, 0], [0, 0, 1]])) for w in perturbed]

    def sample_many(self, times):
        times = np.asarray(times, float)
        p, R, b1, b2 = self.stylus.sample_many(times)
        for (t0, t1), M in self.windows:
            inside = (t0 <= times) & (times <= t1)
            R[inside] = R[inside] @ M
        return p, R, b1, b2

    def sample(self, t):
        p, R, b1, b2 = self.sample_many([t])
        return StylusSample(p[0], R[0], b1[0], b2[0])


class LiveOnly:
    """The same readings through sample(t) only, as a live device."""

    def __init__(self, stylus):
        self.stylus = stylus

    def sample(self, t):
        return self.stylus.sample(t)


class LiveBatch(LiveOnly):
    """The same readings as a live device sampled in batches (a LiveStylus): sample_many and live."""

    live = True

    def sample_many(self, times):
        return self.stylus.sample_many(times)


def hard_script():
    """NaN intervals, non-rotations, button chatter, re-clutching (also during a fault)."""
    keyframes = [
        (0.0, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
        (0.3, [0.03, -0.02, 0.01], [0.4, -0.3, 1.2]),
        (0.6, [-0.05, 0.04, -0.02], [-0.5, 1.0, -2.9]),
        (0.9, [0.07, 0.05, 0.03], [2.0, 0.1, 3.0]),
    ]
    buttons = [(0.010, 1, True), (0.120, 1, False), (0.1205, 1, True)]
    # Chatter on both buttons, one change per tick and faster than the ticks.
    buttons += [(0.200 + 0.001 * i, 1 + i % 2, bool(i // 2 % 2)) for i in range(12)]
    buttons += [
        (0.2505, 2, True),
        (0.2507, 2, False),
        (0.305, 1, True),
        (0.4505, 1, False),
        (0.452, 1, True),
        (0.700, 2, True),
        (0.7005, 2, False),
        (0.701, 2, True),
    ]
    buttons.sort(key=lambda e: e[0])
    stylus = ScriptedStylus(keyframes, buttons, nan_intervals=[(0.05, 0.0525), (0.4495, 0.4525), (0.8, 0.8)])
    return FaultyScript(stylus, scaled=[(0.33, 0.335)], reflected=[(0.5, 0.502)], perturbed=[(0.6, 0.65)])


def per_tick_outputs(system, ticks):
    """Steps a per-tick HapticSource tick by tick; rows of the five command outputs."""
    context = system.CreateDefaultContext()
    rows = []
    for k in range(ticks):
        context.SetTime(k * system.period)
        context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context))
        rows.append(np.concatenate([system.GetOutputPort(n).Eval(context) for n in COMMAND_PORTS]))
    return np.array(rows)


def precomputed_outputs(system, times):
    context = system.CreateDefaultContext()
    rows = []
    for t in times:
        context.SetTime(t)
        rows.append(np.concatenate([system.GetOutputPort(n).Eval(context) for n in COMMAND_PORTS]))
    return np.array(rows)


@pytest.mark.parametrize("control_frame", ["base", "end_effector"])
def test_precomputed_path_equals_per_tick_path_bit_for_bit(control_frame):
    """At every tick time the precomputed outputs equal the per-tick ones exactly."""
    kwargs = dict(
        rate_hz=1000.0,
        R_BD=R_BD,
        control_frame=control_frame,
        deadband_m=0.001,
        deadband_rad=0.01,
        max_angular_speed=0.5,
    )
    script = hard_script()
    live = HapticSource(LiveOnly(script), **kwargs)
    fast = BatchedHapticSource(script, block_s=0.137, **kwargs)
    assert fast.precomputed and not live.precomputed
    ticks = 1000
    expected = per_tick_outputs(live, ticks)
    # Tick k is shown from just after t_k up to and including t_k+1.
    after = (np.arange(ticks) + 1e-6) * live.period
    np.testing.assert_array_equal(precomputed_outputs(fast, after), expected)
    np.testing.assert_array_equal(precomputed_outputs(fast, after + 0.5 * live.period), expected)
    np.testing.assert_array_equal(precomputed_outputs(fast, (np.arange(ticks) + 1) * live.period), expected)
    # Going back in time recomputes evicted blocks from their stored start states.
    np.testing.assert_array_equal(precomputed_outputs(fast, after[::-7]), expected[::-7])
    # The script exercises what it should: rejections, re-clutches, toggles, motion.
    columns = {name: expected[:, COMMAND_COLUMNS[name]] for name in COMMAND_PORTS}
    # NaN: ticks 50-52, 450-452, 800; scaled: 330-335; reflected: 500-502.
    assert columns["rejected_samples"][-1, 0] == 3 + 3 + 1 + 6 + 3
    assert np.count_nonzero(np.diff(columns["clutch"][:, 0]) > 0) >= 4
    assert np.count_nonzero(np.diff(columns["gripper"][:, 0]) != 0) >= 4
    assert np.count_nonzero(np.any(columns["twist_command"] != 0, axis=1)) > 500


def test_precomputed_output_at_a_tick_time_is_the_previous_tick():
    """At t_k the output is still tick k-1's (initial values at t = 0); just after, tick k's."""
    fast = BatchedHapticSource(hard_script(), rate_hz=1000.0)
    ticks = np.arange(1, 400)
    at_ticks = precomputed_outputs(fast, ticks * fast.period)
    np.testing.assert_array_equal(precomputed_outputs(fast, (ticks - 0.5) * fast.period), at_ticks)
    np.testing.assert_array_equal(precomputed_outputs(fast, [0.0]), np.zeros((1, 10)))
    assert precomputed_outputs(fast, [1e-9])[0, 6] == 0.0  # tick 0: clutch not yet pressed


def test_precomputed_path_in_a_simulator_matches_per_tick_logs():
    """Logged at the device rate in one Simulator, both paths log identical samples."""
    script = hard_script()
    builder = DiagramBuilder()
    logs = {}
    for name, haptic in (
        ("live", HapticSource(LiveOnly(script), rate_hz=500.0)),
        ("fast", BatchedHapticSource(script, rate_hz=500.0, block_s=0.25)),
    ):
        haptic = builder.AddNamedSystem(name, haptic)
        for port in COMMAND_PORTS:
            sink = builder.AddSystem(VectorLogSink(haptic.GetOutputPort(port).size(), 1 / 500.0))
            builder.Connect(haptic.GetOutputPort(port), sink.get_input_port())
            logs[name, port] = sink
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(0.95)
    context = simulator.get_context()
    for port in COMMAND_PORTS:
        live = logs["live", port].FindLog(context)
        fast = logs["fast", port].FindLog(context)
        np.testing.assert_array_equal(fast.sample_times(), live.sample_times())
        np.testing.assert_array_equal(fast.data(), live.data())


def test_precomputed_path_declares_only_the_force_event_and_no_feedthrough():
    """Precomputed: one periodic event, at the force rate; outputs depend on time only."""
    fast = BatchedHapticSource(hard_script(), rate_hz=1000.0, force_rate_hz=100.0)
    attribute = fast.GetUniquePeriodicDiscreteUpdateAttribute()
    assert attribute.period_sec() == pytest.approx(0.01) and attribute.offset_sec() == 0.0
    assert fast.force_period == pytest.approx(0.01)
    assert not fast.HasAnyDirectFeedthrough()
    context = fast.CreateDefaultContext()
    # The command outputs depend on time only: no state is needed to evaluate them.
    assert context.num_discrete_state_groups() == 2  # the force renderer's state and its rendered force


def test_live_path_with_slower_force_rate_updates_force_every_fourth_tick():
    """Per tick with force_rate_hz = rate_hz / 4: the stamp moves every tick, the force every 4."""
    builder = DiagramBuilder()
    live = builder.AddSystem(HapticSource(ManualStylus(), rate_hz=1000.0, force_rate_hz=250.0))
    assert live.GetUniquePeriodicDiscreteUpdateAttribute() is None  # two timings
    sine = builder.AddSystem(Sine(np.full(3, 0.5), np.full(3, 20.0), np.zeros(3)))
    builder.Connect(sine.get_output_port(0), live.GetInputPort("force_W"))
    logs = {}
    for port in ("command_stamp", "rendered_force"):
        logs[port] = builder.AddSystem(VectorLogSink(live.GetOutputPort(port).size(), 0.0005))
        builder.Connect(live.GetOutputPort(port), logs[port].get_input_port())
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(0.05)
    changes = {
        port: np.flatnonzero(np.any(np.diff(log.FindLog(simulator.get_context()).data(), axis=1) != 0, axis=0))
        for port, log in logs.items()
    }
    # Log samples are half a tick apart; a change after sample i shows the update at i / 2 ms.
    np.testing.assert_array_equal(np.unique(np.diff(changes["command_stamp"])), [2])
    np.testing.assert_array_equal(np.unique(np.diff(changes["rendered_force"])), [8])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"force_rate_hz": 300.0}, "force_rate_hz"),
        ({"force_rate_hz": 2000.0}, "force_rate_hz"),
        ({"force_rate_hz": 0.0}, "force_rate_hz"),
        ({"force_rate_hz": math.nan}, "force_rate_hz"),
        ({"block_s": 0.0}, "block_s"),
        ({"block_s": math.inf}, "block_s"),
    ],
)
def test_bad_force_rate_and_block_raise(kwargs, match):
    """force_rate_hz must divide rate_hz; block_s must be finite and positive."""
    with pytest.raises(ConfigurationError, match=match):
        BatchedHapticSource(hard_script(), rate_hz=1000.0, **kwargs)
    if "force_rate_hz" in kwargs:
        with pytest.raises(ConfigurationError, match=match):
            HapticSource(ManualStylus(), rate_hz=1000.0, **kwargs)


class BadShapes:
    """A stylus whose sample_many returns positions of the wrong shape."""

    def sample(self, t):
        return StylusSample(np.zeros(3), np.eye(3))

    def sample_many(self, times):
        n = len(times)
        return np.zeros((n, 2)), np.tile(np.eye(3), (n, 1, 1)), np.zeros(n, bool), np.zeros(n, bool)


class NotATuple(BadShapes):
    """A stylus whose sample_many returns a list of samples."""

    def sample_many(self, times):
        return [self.sample(t) for t in times]


@pytest.mark.parametrize("stylus, match", [(BadShapes(), "p_DS_D"), (NotATuple(), "sample_many")])
def test_bad_sample_many_result_raises(stylus, match):
    """A malformed sample_many result raises ConfigurationError naming the problem."""
    system = BatchedHapticSource(stylus)
    context = system.CreateDefaultContext()
    context.SetTime(0.5)
    with pytest.raises(ConfigurationError, match=match):
        system.GetOutputPort("twist_command").Eval(context)


def random_samples(rng, n):
    """Random valid and invalid samples with chattering buttons."""
    p = rng.uniform(-0.05, 0.05, (n, 3))
    R = np.array([axis_angle_matrix(rng.normal(size=3), rng.uniform(0, np.pi)) for _ in range(n)])
    kind = rng.integers(0, 10, n)
    p[kind == 0, rng.integers(0, 3)] = np.nan
    R[kind == 1] *= 1.01
    R[kind == 2] = R[kind == 2] @ np.diag([1.0, -1.0, 1.0])
    R[kind == 3, 1, 1] = np.inf
    b1 = rng.random(n) < 0.7
    b2 = rng.random(n) < 0.5
    return np.arange(n) * 0.001, p, R, b1, b2


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 60), split=st.integers(0, 60))
def test_process_samples_batches_agree_with_one_at_a_time(seed, n, split):
    """Any split of a sample sequence into batches, carrying state, gives the same bits."""
    rng = np.random.default_rng(seed)
    t, p, R, b1, b2 = random_samples(rng, n)
    params = HapticParams(R_out_D=R_BD, deadband_m=0.002)
    whole, end = process_samples(HapticState.initial(), t, p, R, b1, b2, params)
    split = min(split, n)
    first, mid = process_samples(HapticState.initial(), t[:split], p[:split], R[:split], b1[:split], b2[:split], params)
    second, end2 = process_samples(mid, t[split:], p[split:], R[split:], b1[split:], b2[split:], params)
    np.testing.assert_array_equal(np.concatenate([first, second]), whole)
    state = HapticState.initial()
    for k in range(n):
        row, state = process_samples(
            state, t[k : k + 1], p[k : k + 1], R[k : k + 1], b1[k : k + 1], b2[k : k + 1], params
        )
        np.testing.assert_array_equal(row[0], whole[k])
    for a, b in zip(end, end2):
        np.testing.assert_array_equal(a, b)


def reference_stream(t, p, R, b1, b2, gain=5.0, angular_gain=2.0, v_max=0.25, w_max=1.0):
    """A plain per-tick loop written from the documented rules, with Drake's log map."""
    zero_p, zero_R, held1, held2, gripper, stamp, rejected = np.zeros(3), np.eye(3), 0, 0, 0, 0.0, 0
    rows = []
    for k in range(len(t)):
        ok = (
            np.all(np.isfinite(p[k]))
            and np.all(np.isfinite(R[k]))
            and np.max(np.abs(R[k] @ R[k].T - np.eye(3))) <= 1e-4
            and np.linalg.det(R[k]) > 0
        )
        twist = np.zeros(6)
        if not ok:
            rejected += 1
        else:
            if b2[k] and not held2:
                gripper = 1 - gripper
            if b1[k] and not held1:
                zero_p, zero_R = p[k], R[k]
            elif b1[k]:
                aa = RotationMatrix.ProjectToRotationMatrix(R[k] @ zero_R.T).ToAngleAxis()
                v = gain * (p[k] - zero_p)
                w = angular_gain * aa.angle() * aa.axis()
                twist = np.concatenate(
                    [
                        v * min(1, v_max / max(np.linalg.norm(v), 1e-300)),
                        w * min(1, w_max / max(np.linalg.norm(w), 1e-300)),
                    ]
                )
            held1, held2, stamp = b1[k], b2[k], t[k]
        rows.append(np.concatenate([twist, [held1, gripper, stamp, rejected]]))
    return np.array(rows)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_process_samples_matches_a_plain_per_tick_reference(seed):
    """The vectorised recursion equals a straightforward loop over ticks (to rounding)."""
    rng = np.random.default_rng(seed)
    t, p, R, b1, b2 = random_samples(rng, 80)
    commands, _ = process_samples(HapticState.initial(), t, p, R, b1, b2, HapticParams())
    np.testing.assert_allclose(commands, reference_stream(t, p, R, b1, b2), atol=1e-9)


def test_rotation_tolerance_is_the_documented_one():
    """An R_DS off by 5e-5 in R R^T is accepted, one off by 2e-4 is rejected."""
    params = HapticParams()
    for epsilon, rejected in ((2.5e-5, 0), (1e-4, 1)):
        R = np.eye(3) + epsilon * np.diag([1.0, 0.0, 0.0])
        commands, _ = process_samples(HapticState.initial(), [0.0], np.zeros((1, 3)), R[None], [True], [False], params)
        assert commands[0, 9] == rejected


def test_process_samples_rejects_bad_shapes():
    """Wrongly shaped samples raise ConfigurationError naming the argument."""
    with pytest.raises(ConfigurationError, match="R_DS"):
        process_samples(
            HapticState.initial(),
            [0.0, 1.0],
            np.zeros((2, 3)),
            np.eye(3)[None],
            [False, False],
            [False, False],
            HapticParams(),
        )


@settings(max_examples=40, deadline=None)
@given(
    magnitude=st.floats(0.0, 10.0),
    mean_sq=st.floats(0.0, 0.88**2),
    ticks=st.integers(1, 40),
    alpha=st.floats(1e-3, 0.5),
)
def test_render_force_over_ticks_equals_repeated_single_ticks(magnitude, mean_sq, ticks, alpha):
    """render_force(ticks=n) is exactly n one-tick calls with the request held."""
    force_B = magnitude * np.array([0.6, -0.8, 0.0])
    limits = dict(alpha=alpha, max_force=3.3, continuous_force=0.88)
    expected_mean_sq = mean_sq
    for _ in range(ticks):
        expected_force, expected_mean_sq = render_force(force_B, R_BD, expected_mean_sq, **limits)
    force, new_mean_sq = render_force(force_B, R_BD, mean_sq, ticks=ticks, **limits)
    assert new_mean_sq == expected_mean_sq
    np.testing.assert_array_equal(force, expected_force)


def test_render_force_rejects_zero_ticks():
    """ticks < 1 raises ConfigurationError."""
    with pytest.raises(ConfigurationError, match="ticks"):
        render_force(np.zeros(3), np.eye(3), 0.0, alpha=0.1, max_force=3.3, continuous_force=0.88, ticks=0)


def test_force_rate_updates_reproduce_the_per_device_tick_recursion():
    """With a request piecewise constant at the force rate, the thermal average after N
    updates at 100 Hz equals the per-device-tick (1 kHz) recursion exactly."""
    rate_hz, force_rate_hz, tau = 1000.0, 100.0, 0.2
    # A precomputed stylus, so that the force update is the only periodic event.
    system = BatchedHapticSource(
        hard_script(), rate_hz=rate_hz, force_rate_hz=force_rate_hz, force_time_constant=tau, R_BD=R_BD
    )
    context = system.CreateDefaultContext()
    alpha = 1.0 - math.exp(-1.0 / (rate_hz * tau))
    rng = np.random.default_rng(3)
    reference_mean_sq, tick = 0.0, -1
    for update in range(60):
        t = update / force_rate_hz
        request = rng.uniform(-3.0, 3.0, 3)
        system.GetInputPort("force_W").FixValue(context, request)
        context.SetTime(t)
        # The update's own tick and those since the previous update saw this request.
        for _ in range(round(t * rate_hz) - tick):
            force, reference_mean_sq = render_force(
                request, system.R_BD, reference_mean_sq, alpha=alpha, max_force=3.3, continuous_force=0.88
            )
        tick = round(t * rate_hz)
        context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context))
        assert system.force_mean_square(context) == reference_mean_sq
        np.testing.assert_array_equal(system.GetOutputPort("rendered_force").Eval(context), force)
    assert reference_mean_sq == pytest.approx(0.88**2, rel=1e-3)  # the limit was engaged


def test_force_rate_in_a_simulator_matches_rendering_every_tick():
    """Fed by a 100 Hz zero-order hold, 100 Hz force updates hold the 1 kHz rendering: the
    thermal averages agree after each update, and the held force is the update tick's."""
    builder = DiagramBuilder()
    sine = builder.AddSystem(Sine(np.array([2.5, 1.0, 0.5]), np.array([3.0, 5.0, 7.0]), np.array([0.0, 1.0, 2.0])))
    hold = builder.AddSystem(ZeroOrderHold(0.01, 3))
    builder.Connect(sine.get_output_port(0), hold.get_input_port())
    systems, logs = {}, {}
    for force_rate_hz in (100.0, 1000.0):
        haptic = builder.AddSystem(
            BatchedHapticSource(
                hard_script(), rate_hz=1000.0, R_BD=R_BD, force_rate_hz=force_rate_hz, force_time_constant=0.1
            )
        )
        builder.Connect(hold.get_output_port(), haptic.GetInputPort("force_W"))
        log = builder.AddSystem(VectorLogSink(3, 1.0 / force_rate_hz))
        builder.Connect(haptic.GetOutputPort("rendered_force"), log.get_input_port())
        systems[force_rate_hz], logs[force_rate_hz] = haptic, log
    simulator = Simulator(builder.Build())
    root = simulator.get_context()
    for update in range(1, 40):
        # Just after the update at update / 100 s.
        simulator.AdvanceTo(update / 100.0 + 1e-4)
        slow, fast = (
            systems[rate].force_mean_square(systems[rate].GetMyContextFromRoot(root)) for rate in (100.0, 1000.0)
        )
        assert slow == fast
    assert slow > 0.5 * 0.88**2
    slow_log, fast_log = (logs[rate].FindLog(root).data() for rate in (100.0, 1000.0))
    # At 10 j ms the 100 Hz output shows tick 10 (j - 1), which the 1 kHz one shows at
    # 10 (j - 1) + 1 ms.
    np.testing.assert_array_equal(slow_log[:, 1:40], fast_log[:, 1:391:10])
    np.testing.assert_array_equal(slow_log[:, 0], np.zeros(3))


def test_command_frame_holds_the_last_ticks_commands():
    """command_frame at t: the index of the last tick strictly before t, then twist and stamp of the
    n ticks up to it (oldest first; zeros before tick 0), across block boundaries."""
    n = 7
    fast = BatchedHapticSource(hard_script(), rate_hz=1000.0, block_s=0.137, frame_ticks=n)
    context = fast.CreateDefaultContext()
    for t in (0.0, 0.0025, 0.1365, 0.137, 0.1375, 0.9004):
        context.SetTime(t)
        frame = fast.GetOutputPort("command_frame").Eval(context)
        newest = int(frame[0])
        assert newest == math.ceil(t * 1000.0) - 1
        rows = frame[1:].reshape(n, 7)
        for i, tick in enumerate(range(newest - n + 1, newest + 1)):
            expected = (
                np.zeros(7)
                if tick < 0
                else precomputed_outputs(fast, [(tick + 0.5) * fast.period])[0][
                    np.r_[COMMAND_COLUMNS["twist_command"], COMMAND_COLUMNS["command_stamp"]]
                ]
            )
            np.testing.assert_array_equal(rows[i], expected)


def test_command_rows_are_what_the_ports_show():
    """command_rows(times) equals the five command outputs evaluated at those times."""
    fast = BatchedHapticSource(hard_script(), rate_hz=1000.0, block_s=0.137)
    times = np.linspace(0.0, 0.95, 191)
    np.testing.assert_array_equal(fast.command_rows(times), precomputed_outputs(fast, times))


def test_command_frame_needs_a_script():
    """The per-tick source has no frame of ticks known ahead and no command_rows; the batch sources
    need sample_many; a frame size must be a whole number."""
    with pytest.raises(ConfigurationError, match="sample_many"):
        HapticSource(LiveOnly(hard_script()), frame_ticks=3)
    with pytest.raises(ConfigurationError, match="sample_many"):
        HapticSource(hard_script(), frame_ticks=3)  # per tick, even with a script
    with pytest.raises(ConfigurationError, match="frame_ticks"):
        BatchedHapticSource(hard_script(), frame_ticks=2.5)
    for batch in (BatchedHapticSource, LiveBatchHapticSource):
        with pytest.raises(ConfigurationError, match="sample_many"):
            batch(LiveOnly(hard_script()))
    assert not hasattr(HapticSource(hard_script()), "command_rows")
    assert not hasattr(LiveBatchHapticSource(LiveBatch(hard_script())), "command_rows")
    assert not BatchedHapticSource(hard_script()).HasOutputPort("command_frame")


def test_live_batch_path_equals_per_tick_path_bit_for_bit():
    """Read forwards as a paced run does (tick by tick and in jumps), the live batches give the
    per-tick rows exactly, and a command frame of them; ticks older than the history are refused."""
    kwargs = dict(rate_hz=1000.0, R_BD=R_BD, deadband_m=0.001, max_angular_speed=0.5)
    script = hard_script()
    expected = per_tick_outputs(HapticSource(LiveOnly(script), **kwargs), 1000)
    live = LiveBatchHapticSource(LiveBatch(script), frame_ticks=5, **kwargs)
    assert not live.precomputed
    ticks = np.concatenate([np.arange(0, 300), np.arange(300, 1000, 37)])
    np.testing.assert_array_equal(precomputed_outputs(live, (ticks + 0.5) * live.period), expected[ticks])
    context = live.CreateDefaultContext()
    context.SetTime(999.5 * live.period)
    frame = live.GetOutputPort("command_frame").Eval(context)[1:].reshape(5, 7)
    np.testing.assert_array_equal(frame[:, :6], expected[995:, COMMAND_COLUMNS["twist_command"]])
    context.SetTime(9500.5 * live.period)
    live.GetOutputPort("clutch").Eval(context)
    context.SetTime(10.5 * live.period)
    with pytest.raises(ConfigurationError, match="older than"):
        live.GetOutputPort("clutch").Eval(context)
