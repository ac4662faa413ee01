"""Tests for drake_baxter.devices.stylus: samples, scripted playback and its validation."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.common.yaml import yaml_load_typed
from pydrake.math import RollPitchYaw, RotationMatrix

from drake_baxter.devices.stylus import (
    OMNI_WORKSPACE_HALF_EXTENTS_M,
    ButtonEvent,
    ScriptedStylus,
    Stylus,
    StylusKeyframe,
    StylusSample,
    StylusScriptConfig,
)
from drake_baxter.errors import ConfigurationError


def axis_angle_matrix(axis, angle):
    """Rodrigues' formula, an independent closed form for a rotation about a fixed axis."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def rpy_of(R):
    return RollPitchYaw(RotationMatrix(R)).vector()


def two_keyframe_stylus(axis=(1.0, 2.0, -0.5), a0=0.3, a1=1.9):
    p0, p1 = [0.01, -0.02, 0.005], [-0.05, 0.04, 0.03]
    keyframes = [(1.0, p0, rpy_of(axis_angle_matrix(axis, a0))), (3.0, p1, rpy_of(axis_angle_matrix(axis, a1)))]
    return ScriptedStylus(keyframes), np.array(p0), np.array(p1)


def test_sample_stores_read_only_copies():
    """StylusSample copies its arrays, makes them read-only and coerces buttons to bool."""
    p = np.array([0.01, 0.02, 0.03])
    sample = StylusSample(p, np.eye(3), 1, 0)
    p[0] = 9.0
    assert sample.p_DS_D[0] == 0.01
    assert sample.button1 is True and sample.button2 is False
    with pytest.raises(ValueError):
        sample.p_DS_D[1] = 0.0


@pytest.mark.parametrize("p, R", [(np.zeros(2), np.eye(3)), (np.zeros(3), np.eye(2))])
def test_sample_rejects_wrong_shapes(p, R):
    """A sample with a wrongly shaped position or rotation raises ConfigurationError."""
    with pytest.raises(ConfigurationError, match="StylusSample"):
        StylusSample(p, R)


def test_scripted_stylus_is_a_stylus():
    """ScriptedStylus satisfies the Stylus protocol."""
    assert isinstance(ScriptedStylus([(0.0, [0, 0, 0], [0, 0, 0])]), Stylus)


@settings(max_examples=50, deadline=None)
@given(t=st.floats(1.0, 3.0))
def test_position_is_linear_between_keyframes(t):
    """Between keyframes the position is p0 + s (p1 - p0) with s = (t - t0) / (t1 - t0)."""
    stylus, p0, p1 = two_keyframe_stylus()
    s = (t - 1.0) / 2.0
    np.testing.assert_allclose(stylus.sample(t).p_DS_D, p0 + s * (p1 - p0), atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(t=st.floats(1.0, 3.0))
def test_orientation_slerp_matches_fixed_axis_rotation(t):
    """Slerp between two rotations about one axis is the rotation about it by the blended angle."""
    axis, a0, a1 = (1.0, 2.0, -0.5), 0.3, 1.9
    stylus, _, _ = two_keyframe_stylus(axis, a0, a1)
    expected = axis_angle_matrix(axis, a0 + (t - 1.0) / 2.0 * (a1 - a0))
    np.testing.assert_allclose(stylus.sample(t).R_DS, expected, atol=1e-9)


@pytest.mark.parametrize("t, index", [(-5.0, 0), (0.999, 0), (3.0, 1), (100.0, 1)])
def test_pose_held_outside_the_keyframes(t, index):
    """Before the first and after the last keyframe the pose is that keyframe's."""
    axis, a0, a1 = (1.0, 2.0, -0.5), 0.3, 1.9
    stylus, p0, p1 = two_keyframe_stylus(axis, a0, a1)
    sample = stylus.sample(t)
    np.testing.assert_allclose(sample.p_DS_D, [p0, p1][index], atol=1e-12)
    np.testing.assert_allclose(sample.R_DS, axis_angle_matrix(axis, [a0, a1][index]), atol=1e-9)


def test_single_keyframe_is_constant():
    """A one-keyframe script gives that pose at every time."""
    rpy = [0.1, -0.2, 0.3]
    stylus = ScriptedStylus([(2.0, [0.01, 0.0, -0.01], rpy)])
    for t in (0.0, 2.0, 7.5):
        sample = stylus.sample(t)
        np.testing.assert_allclose(sample.p_DS_D, [0.01, 0.0, -0.01])
        np.testing.assert_allclose(sample.R_DS, RotationMatrix(RollPitchYaw(rpy)).matrix(), atol=1e-12)


def test_button_state_is_last_event_at_or_before_t():
    """A button's state is its last event at or before t; released before any event."""
    stylus = ScriptedStylus(
        [(0.0, [0, 0, 0], [0, 0, 0])],
        [(1.0, 1, True), (1.5, 2, True), (2.0, 1, False), (2.0, 1, True), (3.0, 2, False)],
    )
    expected = {
        0.5: (False, False),
        1.0: (True, False),
        1.49: (True, False),
        1.5: (True, True),
        2.0: (True, True),
        2.9: (True, True),
        3.0: (True, False),
    }
    for t, (b1, b2) in expected.items():
        sample = stylus.sample(t)
        assert (sample.button1, sample.button2) == (b1, b2), t


def test_nan_intervals_give_nan_samples():
    """Inside a fault interval (closed) the pose is NaN; outside it is the scripted pose."""
    stylus = ScriptedStylus([(0.0, [0.01, 0, 0], [0, 0, 0])], nan_intervals=[(1.0, 2.0)])
    for t in (1.0, 1.5, 2.0):
        sample = stylus.sample(t)
        assert np.all(np.isnan(sample.p_DS_D)) and np.all(np.isnan(sample.R_DS))
    assert np.all(np.isfinite(stylus.sample(2.001).p_DS_D))


def test_from_config_via_yaml():
    """A YAML script loads with yaml_load_typed and plays back like the direct constructor."""
    data = """
keyframes:
  - {t: 0.0, p_DS_D: [0.0, 0.0, 0.0], rpy_DS: [0.0, 0.0, 0.0]}
  - {t: 2.0, p_DS_D: [0.04, 0.0, 0.0], rpy_DS: [0.0, 0.0, 1.0]}
buttons:
  - {t: 0.5, button: 1, pressed: true}
nan_intervals: [[1.0, 1.1]]
"""
    cfg = yaml_load_typed(schema=StylusScriptConfig, data=data)
    assert cfg.keyframes[1] == StylusKeyframe(2.0, [0.04, 0.0, 0.0], [0.0, 0.0, 1.0])
    assert cfg.buttons == [ButtonEvent(0.5, 1, True)]
    stylus = ScriptedStylus.from_config(cfg)
    sample = stylus.sample(0.5)
    np.testing.assert_allclose(sample.p_DS_D, [0.01, 0, 0])
    np.testing.assert_allclose(sample.R_DS, RotationMatrix.MakeZRotation(0.25).matrix(), atol=1e-12)
    assert sample.button1 and not sample.button2
    assert np.isnan(stylus.sample(1.05).p_DS_D[0])


def test_default_config_is_valid():
    """The default-constructed schema builds a stylus at the workspace origin."""
    sample = ScriptedStylus.from_config(StylusScriptConfig()).sample(0.0)
    np.testing.assert_array_equal(sample.p_DS_D, np.zeros(3))


def test_workspace_extents():
    """The workspace half extents are those of the Omni's 160 x 120 x 70 mm box."""
    np.testing.assert_allclose(2 * OMNI_WORKSPACE_HALF_EXTENTS_M, [0.16, 0.12, 0.07])


GOOD = (0.0, [0, 0, 0], [0, 0, 0])


@pytest.mark.parametrize(
    "keyframes, match",
    [
        ([], "at least one"),
        ([GOOD, (0.0, [0, 0, 0], [0, 0, 0])], r"keyframes\[1\]\.t"),
        ([GOOD, (1.0, [0, 0, 0], [0, 0, 0]), (0.5, [0, 0, 0], [0, 0, 0])], r"keyframes\[2\]\.t"),
        ([(np.nan, [0, 0, 0], [0, 0, 0])], r"keyframes\[0\]\.t"),
        ([(np.inf, [0, 0, 0], [0, 0, 0])], r"keyframes\[0\]\.t"),
        ([GOOD, (1.0, [0, np.nan, 0], [0, 0, 0])], r"keyframes\[1\]\.p_DS_D"),
        ([GOOD, (1.0, [0, 0], [0, 0, 0])], r"keyframes\[1\]\.p_DS_D"),
        ([GOOD, (1.0, [50.0, 0, 0], [0, 0, 0])], r"keyframes\[1\]\.p_DS_D.*workspace"),
        ([GOOD, (1.0, [0, 0, 0.04], [0, 0, 0])], r"keyframes\[1\]\.p_DS_D.*workspace"),
        ([GOOD, (1.0, [0, 0, 0], [0, np.inf, 0])], r"keyframes\[1\]\.rpy_DS"),
        ([GOOD, (1.0, [0, 0, 0])], r"keyframes\[1\]"),
    ],
)
def test_bad_keyframes_raise(keyframes, match):
    """Bad keyframes raise ConfigurationError naming the keyframe index and field."""
    with pytest.raises(ConfigurationError, match=match):
        ScriptedStylus(keyframes)


@pytest.mark.parametrize(
    "events, match",
    [
        ([(1.0, 1, True), (0.5, 2, True)], r"button_events\[1\]\.t"),
        ([(np.nan, 1, True)], r"button_events\[0\]\.t"),
        ([(1.0, 3, True)], r"button_events\[0\]\.button"),
        ([(1.0, True, True)], r"button_events\[0\]\.button"),
        ([(1.0, 1, "yes")], r"button_events\[0\]\.pressed"),
        ([(1.0, 1)], r"button_events\[0\]"),
    ],
)
def test_bad_button_events_raise(events, match):
    """Bad button events raise ConfigurationError naming the event index and field."""
    with pytest.raises(ConfigurationError, match=match):
        ScriptedStylus([GOOD], events)


@pytest.mark.parametrize(
    "intervals, match",
    [
        ([(2.0, 1.0)], r"nan_intervals\[0\]"),
        ([(0.0, 1.0), (np.nan, 3.0)], r"nan_intervals\[1\]\[0\]"),
        ([(0.0,)], r"nan_intervals\[0\]"),
    ],
)
def test_bad_nan_intervals_raise(intervals, match):
    """Bad fault intervals raise ConfigurationError naming the interval."""
    with pytest.raises(ConfigurationError, match=match):
        ScriptedStylus([GOOD], nan_intervals=intervals)


def varied_stylus(faults=True):
    """Several keyframes (one segment of zero rotation, one past a half turn), chattering
    buttons and (optionally) two fault intervals."""
    keyframes = [
        (0.0, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
        (0.5, [0.02, -0.01, 0.03], [0.0, 0.0, 0.0]),
        (1.0, [-0.04, 0.05, -0.02], [1.0, -0.5, 2.5]),
        (2.0, [0.07, -0.05, 0.01], [-2.0, 1.0, -2.8]),
    ]
    buttons = [(0.1, 1, True), (0.1, 1, False), (0.1, 1, True), (0.7, 2, True), (0.9, 2, False), (1.5, 1, False)]
    return ScriptedStylus(keyframes, buttons, nan_intervals=[(0.3, 0.4), (1.2, 1.2)] if faults else [])


@settings(max_examples=30, deadline=None)
@given(times=st.lists(st.floats(-1.0, 3.0), min_size=1, max_size=40))
def test_sample_many_rows_equal_sample_bit_for_bit(times):
    """Row k of sample_many(times) is sample(times[k]) exactly, for any times in any order."""
    stylus = varied_stylus()
    p, R, b1, b2 = stylus.sample_many(times)
    assert p.shape == (len(times), 3) and R.shape == (len(times), 3, 3)
    assert b1.dtype == bool and b2.dtype == bool
    for k, t in enumerate(times):
        sample = stylus.sample(t)
        np.testing.assert_array_equal(p[k], sample.p_DS_D)
        np.testing.assert_array_equal(R[k], sample.R_DS)
        assert (b1[k], b2[k]) == (sample.button1, sample.button2)


def test_sample_many_matches_drake_slerp_and_numpy_interp():
    """Poses equal np.interp positions and Drake's PiecewiseQuaternionSlerp orientations."""
    from pydrake.trajectories import PiecewiseQuaternionSlerp

    stylus = varied_stylus(faults=False)
    key_times = [0.0, 0.5, 1.0, 2.0]
    key_p = np.array([[0.0, 0.0, 0.0], [0.02, -0.01, 0.03], [-0.04, 0.05, -0.02], [0.07, -0.05, 0.01]])
    key_R = [RotationMatrix(RollPitchYaw(rpy)) for rpy in ([0, 0, 0], [0, 0, 0], [1.0, -0.5, 2.5], [-2.0, 1.0, -2.8])]
    slerp = PiecewiseQuaternionSlerp(key_times, key_R)
    times = np.linspace(-0.5, 2.5, 301)
    p, R, _, _ = stylus.sample_many(times)
    for k, t in enumerate(times):
        np.testing.assert_allclose(p[k], [np.interp(t, key_times, key_p[:, i]) for i in range(3)], atol=1e-15)
        expected = slerp.orientation(np.clip(t, 0.0, 2.0)).rotation()
        np.testing.assert_allclose(R[k], expected, atol=1e-13)


def test_sample_many_faults_and_buttons():
    """Fault intervals give NaN poses and released buttons; buttons follow their events."""
    stylus = varied_stylus()
    p, R, b1, b2 = stylus.sample_many([0.05, 0.1, 0.35, 0.8, 1.2, 1.6])
    faulty = np.array([False, False, True, False, True, False])
    assert np.all(np.isnan(p[faulty])) and np.all(np.isnan(R[faulty]))
    assert np.all(np.isfinite(p[~faulty])) and np.all(np.isfinite(R[~faulty]))
    np.testing.assert_array_equal(b1, [False, True, False, True, False, False])
    np.testing.assert_array_equal(b2, [False, False, False, True, False, False])


@pytest.mark.parametrize("times", [[[0.0, 1.0]], [np.nan], [0.0, np.inf], ["a"]])
def test_sample_many_rejects_bad_times(times):
    """Times that are not a 1-D array of finite numbers raise ConfigurationError."""
    with pytest.raises(ConfigurationError, match="times"):
        varied_stylus().sample_many(times)
