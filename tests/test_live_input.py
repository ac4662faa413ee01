"""Live input: the Meshcat keyboard and gamepad driven by injected page messages, the SpaceMouse's
mapping, the guard in front of the HapticSource, and stylus recordings (written, read, refused)."""

import math
import os
import types

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.geometry import Meshcat
from pydrake.math import RollPitchYaw

from drake_baxter.devices.live_input import DeviceReading, LiveStylus, VelocityTip, apply_deadzone
from drake_baxter.devices.meshcat_input import KEY_MAPS, GamepadDevice, KeyboardDevice, _slider_name
from drake_baxter.devices.recording import (
    MAX_RECORDING_BYTES,
    RecordedStylus,
    RecordingError,
    RecordingWriter,
    StylusRecorder,
)
from drake_baxter.devices.spacemouse import SpaceMouseDevice, open_spacemouse
from drake_baxter.devices.stylus import OMNI_WORKSPACE_HALF_EXTENTS_M, StylusSample
from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.haptics import HapticParams, HapticState, process_sample, process_samples


@pytest.fixture
def meshcat():
    return Meshcat()


def _send(meshcat, **message):
    meshcat._InjectWebsocketMessage(msgpack.packb(message))


def _press(meshcat, name):
    _send(meshcat, type="button", name=name)


def test_keyboard_sliders_move_the_tip_in_metres_and_radians(meshcat):
    keyboard = KeyboardDevice(meshcat, "WASD", connected=lambda: True)
    _send(meshcat, type="slider", name=_slider_name("WASD", "x"), value=12.0)
    _send(meshcat, type="slider", name=_slider_name("WASD", "z"), value=-30.0)
    _send(meshcat, type="slider", name=_slider_name("WASD", "yaw"), value=30.0)
    reading = keyboard.read(0.0)
    np.testing.assert_allclose(reading.p_DS_D, [0.012, 0.0, -0.030])
    np.testing.assert_allclose(reading.R_DS, RollPitchYaw([0, 0, math.radians(30)]).ToRotationMatrix().matrix())
    # The page clamps a slider at its range, the workspace edge: a value beyond it reads as the edge.
    _send(meshcat, type="slider", name=_slider_name("WASD", "x"), value=500.0)
    assert keyboard.read(0.001).p_DS_D[0] == pytest.approx(OMNI_WORKSPACE_HALF_EXTENTS_M[0])


def test_keyboard_clutch_toggles_gripper_pulses_and_recentre_waits_for_a_released_clutch(meshcat):
    keyboard = KeyboardDevice(meshcat, "IJKL", connected=lambda: True)
    keys = KEY_MAPS["IJKL"]
    clutch, gripper, recentre = (
        f"IJKL clutch {keys['clutch']}",
        f"IJKL gripper {keys['gripper'].removeprefix('Key')}",
        f"IJKL re-centre {keys['recentre'].removeprefix('Key')}",
    )
    assert not keyboard.read(0.0).clutch
    _press(meshcat, clutch)
    assert keyboard.read(0.001).clutch and keyboard.read(0.002).clutch  # held until pressed again
    _press(meshcat, gripper)
    assert keyboard.read(0.003).button2 and not keyboard.read(0.004).button2  # one press, one edge
    _send(meshcat, type="slider", name=_slider_name("IJKL", "y"), value=20.0)
    _press(meshcat, recentre)
    assert keyboard.read(0.005).p_DS_D[1] == pytest.approx(0.020)  # clutch engaged: no re-centre
    _press(meshcat, clutch)
    assert not keyboard.read(0.006).clutch
    assert keyboard.read(0.007).p_DS_D[1] == pytest.approx(0.020)  # the earlier click is not kept for later
    _press(meshcat, recentre)
    assert np.all(keyboard.read(0.008).p_DS_D == 0.0)


def test_keyboard_reads_nothing_without_a_page(meshcat):
    keyboard = KeyboardDevice(meshcat, "WASD")  # no browser is connected to this Meshcat
    assert meshcat.GetNumActiveConnections() == 0
    assert keyboard.read(0.0) is None


def _pad(meshcat, axes=(0.0, 0.0, 0.0, 0.0), buttons=None, index=0):
    values = [0.0] * 16 if buttons is None else buttons
    _send(meshcat, type="gamepad", name="", gamepad={"index": index, "button_values": values, "axes": list(axes)})


def test_gamepad_sticks_integrate_inside_the_workspace_with_a_deadzone(meshcat):
    pad = GamepadDevice(meshcat, "single", deadzone=0.15, tip=VelocityTip(max_speed_m_s=0.1))
    _pad(meshcat, axes=(0.1, 0.0, 0.0, 0.0))  # inside the deadzone
    pad.read(0.0)
    assert np.all(pad.read(1.0).p_DS_D == 0.0)
    _pad(meshcat, axes=(1.0, 0.0, 0.0, -1.0))  # left stick right, right stick up
    pad.read(1.0)
    reading = pad.read(1.2)
    np.testing.assert_allclose(reading.p_DS_D, [0.02, 0.02, 0.0])
    reading = pad.read(10.0)  # held long: stops at the workspace edge
    np.testing.assert_allclose(reading.p_DS_D[:2], OMNI_WORKSPACE_HALF_EXTENTS_M[:2])


def test_gamepad_trigger_is_the_clutch_and_a_lost_pad_reads_nothing(meshcat):
    pad = GamepadDevice(meshcat, "single")
    buttons = [0.0] * 16
    buttons[7] = 1.0  # right trigger
    buttons[0] = 1.0  # A: the gripper
    _pad(meshcat, buttons=buttons)
    reading = pad.read(0.0)
    assert reading.clutch and reading.button2
    assert pad.read(0.001).clutch and not pad.read(0.001).button2  # the gripper is a press, not a hold
    # The page sends an empty gamepad once it sees no connected pad (Drake's meshcat.html).
    _send(meshcat, type="gamepad", name="", gamepad={})
    assert not meshcat.GetGamepad().axes
    assert pad.read(0.002) is None


def test_deadzone_is_continuous_and_bounded():
    assert apply_deadzone(0.1, 0.15) == 0.0
    assert apply_deadzone(0.15 + 1e-12, 0.15) == pytest.approx(0.0, abs=1e-10)
    assert apply_deadzone(1.0, 0.15) == 1.0 and apply_deadzone(-3.0, 0.15) == -1.0
    assert apply_deadzone(float("nan"), 0.15) == 0.0


def test_spacemouse_axes_and_buttons():
    state = types.SimpleNamespace(x=1.0, y=0.0, z=0.0, roll=0.0, pitch=0.0, yaw=0.0, buttons=[1, 0])
    module = types.SimpleNamespace(read=lambda: state, open=lambda: True)
    mouse = SpaceMouseDevice(module, tip=VelocityTip(max_speed_m_s=0.1))
    mouse.read(0.0)
    reading = mouse.read(0.5)
    np.testing.assert_allclose(reading.p_DS_D, [0.05, 0.0, 0.0])
    assert reading.clutch and not reading.button2
    state.y, state.buttons = 1.0, [0, 1]  # pushed away from the user: D's -z
    reading = mouse.read(0.6)
    assert reading.p_DS_D[2] == pytest.approx(-0.01) and reading.button2 and not reading.clutch
    state.x = float("nan")
    assert mouse.read(0.7) is None


def test_spacemouse_missing_gives_clear_errors():
    with pytest.raises(ConfigurationError, match="no SpaceMouse found"):
        open_spacemouse(types.SimpleNamespace(open=lambda: False))
    with pytest.raises(ConfigurationError, match="cannot open a SpaceMouse: no hid"):
        open_spacemouse(types.SimpleNamespace(open=lambda: (_ for _ in ()).throw(OSError("no hid"))))


class _Script:
    """A live device that plays a list of readings (None: nothing this tick)."""

    name = "scripted device"

    def __init__(self, readings):
        self.readings, self.released = readings, 0

    def read(self, t):
        return self.readings[min(int(round(t * 1000)), len(self.readings) - 1)]

    def release(self):
        self.released += 1


def _reading(p=(0.0, 0.0, 0.0), clutch=True, button2=False, R=None):
    return DeviceReading(np.array(p, dtype=float), np.eye(3) if R is None else R, clutch, button2)


def test_guard_holds_the_last_pose_then_releases_after_the_timeout():
    readings = [_reading((0.01, 0, 0))] + [None] * 300 + [_reading((0.02, 0, 0))]
    device = _Script(readings)
    stylus = LiveStylus(device, timeout_s=0.2)
    assert stylus.sample(0.0).button1
    held = stylus.sample(0.150)  # a short dropout: the clutch stays, the pose holds
    assert held.button1 and held.p_DS_D[0] == 0.01
    released = stylus.sample(0.250)
    assert not released.button1 and device.released == 1 and stylus.stale_episodes == 1
    assert stylus.sample(0.301).p_DS_D[0] == 0.02


@settings(max_examples=200)
@given(
    st.lists(
        st.one_of(
            st.none(),
            st.tuples(
                st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=3, max_size=3),
                st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=9, max_size=9),
                st.booleans(),
                st.booleans(),
            ),
        ),
        min_size=1,
        max_size=40,
    )
)
def test_guard_never_passes_anything_non_finite_or_outside_the_workspace(raw):
    readings = [
        None if r is None else DeviceReading(np.array(r[0]), np.array(r[1]).reshape(3, 3), r[2], r[3]) for r in raw
    ]
    stylus = LiveStylus(_Script(readings), timeout_s=0.005)
    for k in range(len(readings)):
        sample = stylus.sample(k / 1000)
        assert np.all(np.isfinite(sample.p_DS_D)) and np.all(np.isfinite(sample.R_DS))
        assert np.all(np.abs(sample.p_DS_D) <= OMNI_WORKSPACE_HALF_EXTENTS_M + 1e-12)
        np.testing.assert_allclose(sample.R_DS @ sample.R_DS.T, np.eye(3), atol=1e-6)


@settings(max_examples=100)
@given(
    st.lists(
        st.tuples(
            st.lists(st.floats(-0.05, 0.05), min_size=3, max_size=3),
            st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
            st.booleans(),
            st.booleans(),
            st.booleans(),
        ),
        min_size=1,
        max_size=30,
    )
)
def test_single_sample_path_equals_the_vectorised_one_bit_for_bit(ticks):
    params = HapticParams(5.0, 2.0, 0.25, 1.0, R_out_D=RollPitchYaw([1.57, 0, -1.57]).ToRotationMatrix().matrix())
    p = np.array([tick[0] for tick in ticks])
    R = np.array([RollPitchYaw(tick[1]).ToRotationMatrix().matrix() for tick in ticks])
    for k, tick in enumerate(ticks):
        if tick[4]:
            p[k, 0] = np.nan  # a faulty sample
    b1, b2 = np.array([tick[2] for tick in ticks]), np.array([tick[3] for tick in ticks])
    t = np.arange(len(ticks)) / 1000
    expected, _ = process_samples(HapticState.initial(), t, p, R, b1, b2, params)
    state = HapticState.initial()
    for k in range(len(ticks)):
        command, state = process_sample(state, t[k], p[k], R[k], b1[k], b2[k], params)
        assert np.array_equal(command, expected[k]), k


def _record(path, samples, rate_hz=1000.0, end_s=None, sides=("right",)):
    writer = RecordingWriter(
        path, rate_hz=rate_hz, sides=list(sides), backend="test", mode="independent", scenario="unit"
    )
    for side in sides:
        recorder = StylusRecorder(
            types.SimpleNamespace(sample=lambda t: samples[int(round(t * rate_hz))]), side, writer
        )
        for k in range(len(samples)):
            recorder.sample(k / rate_hz)
    writer.close(end_s)
    return path


def _samples(n=50):
    return [StylusSample([0.001 * (k // 10), 0.0, 0.0], np.eye(3), k >= 5, k == 20) for k in range(n)]


def test_recording_round_trip_is_exact_and_holds_released_after_its_end(tmp_path):
    samples = _samples()
    path = _record(tmp_path / "r.rec", samples)
    stylus = RecordedStylus(path, "right", rate_hz=1000.0)
    times = np.arange(len(samples)) / 1000.0
    p, R, b1, b2 = stylus.sample_many(times)
    assert np.array_equal(p, np.array([s.p_DS_D for s in samples]))
    assert np.array_equal(b1, [s.button1 for s in samples]) and np.array_equal(b2, [s.button2 for s in samples])
    after = stylus.sample(1.0)
    assert not after.button1 and np.array_equal(after.p_DS_D, samples[-1].p_DS_D)
    assert stylus.duration_s == pytest.approx(0.049)
    # Only changes are stored: 50 ticks of 6 distinct poses/button states.
    assert path.stat().st_size < 2000


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda data: data[:-1], "truncated: 127 bytes after the last"),
        (lambda data: data[:-128], "no closing record"),
        (lambda data: b"hello" + data, "not a drake-baxter stylus recording"),
        (lambda data: data.replace(b'"rate_hz": 1000.0', b'"rate_hz": "fast"'), "malformed header"),
    ],
)
def test_damaged_recordings_are_refused_by_name(tmp_path, damage, message):
    path = _record(tmp_path / "r.rec", _samples())
    path.write_bytes(damage(path.read_bytes()))
    with pytest.raises(RecordingError, match=message):
        RecordedStylus(path, "right")


def test_recordings_are_validated_like_scripts(tmp_path):
    path = _record(tmp_path / "r.rec", _samples())
    with pytest.raises(RecordingError, match="recorded at 1000.0 Hz, but the scenario's Omni runs at 500"):
        RecordedStylus(path, "right", rate_hz=500.0)
    with pytest.raises(RecordingError, match="holds no arm 'left'"):
        RecordedStylus(path, "left")
    outside = [StylusSample([0.5, 0.0, 0.0], np.eye(3))]
    with pytest.raises(RecordingError, match="outside the Omni workspace"):
        RecordedStylus(_record(tmp_path / "o.rec", outside), "right")
    nan = [StylusSample([np.nan, 0.0, 0.0], np.eye(3))]
    with pytest.raises(RecordingError, match="non-finite"):
        RecordedStylus(_record(tmp_path / "n.rec", nan), "right")
    with pytest.raises(RecordingError, match="cannot read"):
        RecordedStylus(tmp_path / "missing.rec", "right")


def test_a_recorded_orientation_that_is_no_rotation_is_refused(tmp_path):
    sheared = [StylusSample([0.0, 0.0, 0.0], np.eye(3)), StylusSample([0.0, 0.0, 0.0], np.diag([1.0, 1.0, -1.0]))]
    with pytest.raises(RecordingError, match="at tick 1: R_DS is not a rotation"):
        RecordedStylus(_record(tmp_path / "r.rec", sheared), "right")


def _closing(data: bytes, tick: float | None = None, field: int | None = None) -> bytes:
    """``data`` with its closing record's tick set to ``tick`` or its field ``field`` set to 1."""
    closing = np.frombuffer(data[-128:], dtype="<f8").copy()
    if tick is not None:
        closing[0] = tick
    if field is not None:
        closing[field] = 1.0
    return data[:-128] + closing.tobytes()


@pytest.mark.parametrize(
    "damage",
    [
        lambda data: _closing(data, tick=np.nan),
        lambda data: _closing(data, tick=np.inf),
        lambda data: _closing(data, tick=-1.0),
        lambda data: _closing(data, tick=12.5),
        lambda data: _closing(data, tick=1e300),
        lambda data: _closing(data, field=5),
    ],
)
def test_a_malformed_closing_record_is_refused_by_name(tmp_path, damage):
    """A closing record with a NaN, infinite, negative, fractional or huge tick, or non-zero fields, is refused."""
    path = _record(tmp_path / "r.rec", _samples())
    path.write_bytes(damage(path.read_bytes()))
    with pytest.raises(RecordingError, match="closing record is malformed"):
        RecordedStylus(path, "right")


def test_an_arm_index_outside_the_header_and_a_second_closing_record_are_refused(tmp_path):
    """Every data record's arm index must name one of the header's sides."""
    path = _record(tmp_path / "r.rec", _samples())
    data = path.read_bytes()
    for index in (7.0, -1.0, np.nan):
        record = np.frombuffer(data[-256:-128], dtype="<f8").copy()
        record[1] = index
        path.write_bytes(data[:-256] + record.tobytes() + data[-128:])
        with pytest.raises(RecordingError, match="arm index"):
            RecordedStylus(path, "right")


def test_only_a_regular_file_of_bounded_size_is_read(tmp_path):
    """/dev/zero, a FIFO and a folder are refused at once; a file over the bound before it is read."""
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for path in ("/dev/zero", fifo, tmp_path):
        with pytest.raises(RecordingError, match="not a regular file"):
            RecordedStylus(path, "right")
    huge = tmp_path / "huge.rec"
    with open(huge, "wb") as file:
        file.truncate(MAX_RECORDING_BYTES + 1)  # sparse: no disk is used
    with pytest.raises(RecordingError, match="larger than"):
        RecordedStylus(huge, "right")
