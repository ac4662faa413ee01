"""The streamed log (runs.log): the same samples, bit for bit, as a run logged whole in memory;
the sinks never hold more than one chunk; a killed or interrupted run leaves a readable log; a
damaged part is refused by name, never read as a wrong log; a long log plots as its envelope."""

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

from drake_baxter.analysis.run_metrics import commanded_path
from drake_baxter.errors import Interrupted
from drake_baxter.jobs.plots import envelope, mask_envelope
from drake_baxter.jobs.simulate import simulate_to_directory
from drake_baxter.runs.log import PARTS_NAME, ChunkedRunLog, RunLogError, read_parts
from drake_baxter.scenario import load_scenario, oriented_boxes, with_overrides
from drake_baxter.stations.arm_log import ArmLog, ArmLogger, robot_side_signals
from drake_baxter.stations.teleop import build_teleop_diagram


def _simulator(scenario):
    handles = build_teleop_diagram(scenario)
    simulator = Simulator(handles.diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    handles.set_initial_state(simulator.get_mutable_context())
    simulator.Initialize()
    return handles, simulator


def _logged_whole(scenario, until: float) -> dict[str, np.ndarray]:
    """The reference: one AdvanceTo, the sinks read once at the end (how runs were logged before
    streaming), as log.npz's arrays in its order."""
    handles, simulator = _simulator(scenario)
    simulator.AdvanceTo(until)
    context, boxes, arrays = simulator.get_context(), oriented_boxes(scenario), {}
    for side, logger in handles.loggers.items():
        t, signals = logger.signals(context)
        signals.update(robot_side_signals(side, signals["state"][:, :7], scenario, boxes))
        arrays["t"] = t
        arrays.update({f"{side}/{name}": data for name, data in signals.items()})
    return arrays


def _assert_bitwise_equal(actual: dict, expected: dict, rows: int | None = None):
    assert list(actual) == list(expected)
    for key, data in expected.items():
        data = data if rows is None else data[:rows]
        assert actual[key].dtype == data.dtype and actual[key].shape == data.shape, key
        assert actual[key].tobytes() == data.tobytes(), key


def test_streamed_log_npz_equals_the_run_logged_whole_bit_for_bit(tmp_path):
    """Default scenario, 3 s, parts of 0.5 s (and the progress bar's 0.25 s steps): log.npz has the keys,
    order and every bit of the reference, plus the commanded paths; the parts folder is gone."""
    scenario = with_overrides(load_scenario(), duration_s=3.0)
    expected = _logged_whole(scenario, scenario.duration_s)
    out = tmp_path / "run"
    simulate_to_directory(scenario, out, plots=False, progress=True, chunk_s=0.5)
    with np.load(out / "log.npz") as log:
        arrays = {key: log[key] for key in log.files}
    sides = [key.split("/")[0] for key in arrays if key.endswith("/commanded_path")]
    assert sides == ["right", "left"]
    for side in sides:
        reference = ArmLog(expected["t"], {k.split("/", 1)[1]: v for k, v in expected.items() if k.startswith(side)})
        expected[f"{side}/commanded_path"] = commanded_path(reference, scenario.omni.control_frame)
    _assert_bitwise_equal(arrays, expected)
    assert not (out / PARTS_NAME).exists()


def test_the_sinks_hold_at_most_one_chunk(tmp_path):
    """Drained every 0.5 s (100 samples at 200 Hz), a sink never holds more than one chunk, and is
    empty after each drain; the parts hold every sample once."""
    scenario = with_overrides(load_scenario(), duration_s=2.0)
    handles, simulator = _simulator(scenario)
    context = simulator.get_context()
    run_log = ChunkedRunLog(tmp_path / "parts", handles.loggers)
    for step in range(1, 5):
        simulator.AdvanceTo(0.5 * step)
        assert all(logger.held_samples(context) <= 101 for logger in handles.loggers.values())  # 101: t = 0 too
        run_log.drain(context)
        assert all(logger.held_samples(context) == 0 for logger in handles.loggers.values())
    assert run_log.parts == 4 and run_log.samples == 401
    t = read_parts(tmp_path / "parts")["right"].t
    np.testing.assert_allclose(t, np.arange(401) / scenario.log_rate_hz, rtol=0, atol=1e-12)


def test_an_interrupt_between_writing_a_part_and_emptying_the_sinks_loses_and_repeats_nothing(tmp_path, monkeypatch):
    """A signal right after the second part was written (the sinks still full): the interrupted run keeps
    a log.npz of exactly the samples to 1 s, each once, and a summary marked incomplete."""
    scenario = with_overrides(load_scenario(), duration_s=3.0)
    expected = _logged_whole(scenario, 1.0)
    clear, calls = ArmLogger.clear, []

    def clear_then_signal(self, root_context):
        calls.append(1)
        if len(calls) == 3:  # the second drain, its first arm: part-000001 is on disk
            raise Interrupted("SIGTERM")
        clear(self, root_context)

    monkeypatch.setattr(ArmLogger, "clear", clear_then_signal)
    out = _interrupted_run_keeps_exactly(scenario, tmp_path / "run", expected)
    assert not (out / PARTS_NAME).exists() and not list(out.glob("*.png"))


def _interrupted_run_keeps_exactly(scenario, out, expected):
    """Runs ``scenario`` into ``out`` (a signal is due in it): it stops kept at 1 s, its log.npz ``expected``."""
    with pytest.raises(Interrupted) as stop:
        simulate_to_directory(scenario, out, plots=False, progress=False, chunk_s=0.5)
    assert "kept the 1.00 s simulated" in stop.value.kept
    with np.load(out / "log.npz") as log:
        arrays = {key: log[key] for key in log.files if not key.endswith("commanded_path")}
    _assert_bitwise_equal(arrays, expected)
    return out


def test_an_interrupt_while_a_part_is_written_loses_and_repeats_nothing(tmp_path, monkeypatch):
    """A signal inside the second part's write (no part-000001 on disk yet): the interrupted run's drain
    writes that part whole, and log.npz holds exactly the samples to 1 s, each once (CI once saw a log
    whose header counted a part that was never written)."""
    import drake_baxter.runs.log as run_log_module

    scenario = with_overrides(load_scenario(), duration_s=3.0)
    expected = _logged_whole(scenario, 1.0)
    save, calls = np.savez_compressed, []

    def signal_in_the_second_write(path, **arrays):
        calls.append(1)
        if len(calls) == 2:
            raise Interrupted("SIGINT")
        save(path, **arrays)

    monkeypatch.setattr(run_log_module.np, "savez_compressed", signal_in_the_second_write)
    _interrupted_run_keeps_exactly(scenario, tmp_path / "run", expected)


def test_a_killed_run_leaves_its_flushed_parts_readable(tmp_path):
    """SIGKILL to a process streaming a 600 s run: the parts on disk read back as the first samples of
    the run, bit for bit (a part being written when the kill came is not one of them)."""
    folder = tmp_path / "parts"
    code = (
        "from pathlib import Path\n"
        "from drake_baxter.runs.scenario_run import run_streaming\n"
        "from drake_baxter.scenario import load_scenario, with_overrides\n"
        f"run_streaming(with_overrides(load_scenario(), duration_s=600.0), Path({str(folder)!r}), progress=False,"
        " chunk_s=0.5)\n"
    )
    process = subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120.0
        while not (folder / "part-000002.npz").exists():
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline, "no third part within 120 s"
            time.sleep(0.02)
    finally:
        if process.poll() is None:
            os.kill(process.pid, signal.SIGKILL)
        process.wait()
    logs = read_parts(folder)
    rows = len(logs["right"].t)
    assert rows >= 301 and (rows - 1) % 100 == 0  # whole parts only
    expected = _logged_whole(with_overrides(load_scenario(), duration_s=600.0), (rows - 1) / 200.0)
    arrays = {"t": logs["right"].t}
    for side, log in logs.items():
        arrays.update({f"{side}/{name}": data for name, data in log.signals.items()})
    _assert_bitwise_equal(arrays, expected)


# ------------------------------------------------------------------ the format alone, with stand-in sinks


class _Sink:
    """An ArmLogger stand-in: the test appends samples; signals/clear behave as a drained sink's."""

    def __init__(self, sizes: dict[str, int]):
        self.sizes = sizes
        self.clear(None)

    def add(self, t, rows: dict[str, np.ndarray]):
        self.t = np.concatenate([self.t, t])
        self.data = {name: np.concatenate([self.data[name], rows[name]]) for name in self.sizes}

    def signals(self, root_context, after=-np.inf):
        newer = self.t > after
        return self.t[newer].copy(), {name: data[newer].copy() for name, data in self.data.items()}

    def clear(self, root_context):
        self.t = np.empty(0)
        self.data = {name: np.empty((0, size)) for name, size in self.sizes.items()}


_SIZES = {"state": 3, "clutch": 1}


def _stream(folder: Path, n: int, cuts, seed: int = 0) -> dict[str, np.ndarray]:
    """Streams n samples per arm through a ChunkedRunLog, draining after each sample count in ``cuts``
    (and once more with nothing new); returns the log and the samples as log.npz arrays (derived included)."""
    rng = np.random.default_rng(seed)
    sinks = {side: _Sink(_SIZES) for side in ("right", "left")}
    run_log = ChunkedRunLog(folder, sinks, lambda side, signals: {"twice": 2.0 * signals["state"]})
    t = np.arange(n) * 0.005
    expected = {"t": t}
    rows = {side: {name: rng.normal(size=(n, size)) for name, size in _SIZES.items()} for side in sinks}
    for side in sinks:
        expected.update({f"{side}/{name}": data for name, data in rows[side].items()})
        expected[f"{side}/twice"] = 2.0 * rows[side]["state"]
    start = 0
    for stop in [*sorted(cuts), n]:
        for side, sink in sinks.items():
            sink.add(t[start:stop], {name: data[start:stop] for name, data in rows[side].items()})
        run_log.drain(None)
        run_log.drain(None)
        start = stop
    return run_log, expected


@settings(max_examples=25, deadline=None)
@given(n=st.integers(1, 80), cuts=st.lists(st.integers(0, 80), max_size=6))
def test_any_split_into_parts_gives_the_same_log_and_log_npz(n, cuts):
    with tempfile.TemporaryDirectory() as tmp:
        run_log, expected = _stream(Path(tmp) / "parts", n, [c for c in cuts if c <= n])
        parts = read_parts(run_log.folder)
        arrays = {"t": parts["right"].t, **{f"{s}/{k}": v for s, log in parts.items() for k, v in log.signals.items()}}
        _assert_bitwise_equal(arrays, expected)
        logs = run_log.finish()
        assert isinstance(logs["left"].signals["state"], np.memmap)
        extra = {"right/commanded_path": np.ones((n, 3))}
        run_log.write_npz(Path(tmp) / "log.npz", extra)
        with np.load(Path(tmp) / "log.npz") as log:
            _assert_bitwise_equal({key: log[key] for key in log.files}, {**expected, **extra})
        run_log.remove()
        assert not run_log.folder.exists()


def _damage_truncate(path: Path):
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _damage_flip(path: Path):
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0xFF
    path.write_bytes(bytes(data))


def _damage_delete(path: Path):
    path.unlink()


def _damage_other_signals(path: Path):
    np.savez_compressed(path, t=np.array([9.0]), **{"right/state": np.zeros((1, 5))})


def _damage_time_going_back(path: Path):
    with np.load(path) as part:
        arrays = {key: part[key] for key in part.files}
    arrays["t"] = arrays["t"] - 1.0
    np.savez_compressed(path, **arrays)


@pytest.mark.parametrize(
    "damage, message",
    [
        (_damage_truncate, "part-000001.npz is truncated or corrupted"),
        (_damage_flip, "part-000001.npz is truncated or corrupted"),
        (_damage_delete, "is missing part-000001.npz"),
        (_damage_other_signals, "part-000001.npz has other signals or sizes"),
        (_damage_time_going_back, "part-000001.npz: sample times do not increase"),
    ],
)
def test_a_damaged_part_is_refused_by_name(tmp_path, damage, message):
    run_log, _ = _stream(tmp_path / "parts", 30, [10, 20])
    damage(run_log.folder / "part-000001.npz")
    with pytest.raises(RunLogError, match=message):
        read_parts(run_log.folder)


def test_an_empty_or_absent_log_folder_is_refused(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(RunLogError, match="holds no part yet"):
        read_parts(tmp_path / "empty")
    with pytest.raises(RunLogError, match="is not a streamed log's folder"):
        read_parts(tmp_path / "absent")
    (tmp_path / "used" / "x").mkdir(parents=True)
    with pytest.raises(RunLogError, match="is not empty"):
        ChunkedRunLog(tmp_path / "used", {})


@settings(max_examples=40, deadline=None)
@given(where=st.floats(0.0, 1.0, exclude_max=True), flip=st.integers(1, 255), truncate=st.booleans())
def test_a_damaged_part_never_reads_as_a_different_log(where, flip, truncate):
    """Any one byte changed, or the part cut anywhere: refused, or (a byte the data does not depend on,
    such as a timestamp) read as exactly the original."""
    with tempfile.TemporaryDirectory() as tmp:
        run_log, expected = _stream(Path(tmp) / "parts", 30, [10, 20])
        path = run_log.folder / "part-000001.npz"
        data = bytearray(path.read_bytes())
        at = int(where * len(data))
        if truncate:
            del data[at:]
        else:
            data[at] ^= flip
        path.write_bytes(bytes(data))
        try:
            logs = read_parts(run_log.folder)
        except RunLogError:
            return
        arrays = {"t": logs["right"].t, **{f"{s}/{k}": v for s, log in logs.items() for k, v in log.signals.items()}}
        _assert_bitwise_equal(arrays, expected)


# ------------------------------------------------------------------ plotting a long log


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 3000), max_points=st.integers(4, 400), seed=st.integers(0, 2**16))
def test_a_long_curve_is_drawn_as_its_envelope(n, max_points, seed):
    """Up to max_points samples: the curve itself. Beyond: at most max_points of its own samples, in
    time order, holding the minimum and the maximum of every bucket; a shaded mask stays true over
    every bucket holding a true sample."""
    rng = np.random.default_rng(seed)
    t, y = np.arange(n) * 0.005, rng.normal(size=n).cumsum()
    mask = rng.random(n) < 0.05
    t_env, y_env = envelope(t, y, max_points)
    t_mask, mask_env = mask_envelope(t, mask, max_points)
    if n <= max_points:
        assert t_env is t and y_env is y and mask_env is mask
        return
    assert len(t_env) <= max_points and np.all(np.diff(t_env) >= 0)
    index = np.rint(t_env / 0.005).astype(int)
    np.testing.assert_array_equal(y_env, y[index])  # only real samples
    size = -(-n // (max_points // 2))
    for start in range(0, n, size):
        bucket = slice(start, min(n, start + size))
        inside = (index >= bucket.start) & (index < bucket.stop)
        assert y[bucket].min() in y_env[inside] and y[bucket].max() in y_env[inside]
        shaded = mask_env[(t_mask >= t[bucket.start]) & (t_mask <= t[bucket.stop - 1])]
        assert shaded.any() == mask[bucket].any()


def test_a_background_writer_gives_the_same_parts(tmp_path):
    """A live run's log (parts derived and written by a worker thread) equals the in-line one."""
    from pydrake.systems.analysis import Simulator

    from drake_baxter.runs.log import ChunkedRunLog
    from drake_baxter.scenario import load_scenario, with_overrides
    from drake_baxter.stations.arm_log import robot_side_signals
    from drake_baxter.stations.teleop import build_teleop_diagram

    scenario = with_overrides(load_scenario(), duration_s=1.5)
    boxes = oriented_boxes(scenario)
    logs = {}
    for background in (False, True):
        handles = build_teleop_diagram(scenario)
        simulator = Simulator(handles.diagram)
        handles.set_initial_state(simulator.get_mutable_context())
        run_log = ChunkedRunLog(
            tmp_path / str(background),
            handles.loggers,
            lambda side, signals: robot_side_signals(side, signals["state"][:, :7], scenario, boxes),
            background=background,
        )
        for t in (0.5, 1.0, 1.5):
            simulator.AdvanceTo(t)
            run_log.drain(simulator.get_context())
        logs[background] = run_log.finish()
        assert run_log.parts == 3
    for side, log in logs[False].items():
        np.testing.assert_array_equal(logs[True][side].t, log.t)
        for name, data in log.signals.items():
            np.testing.assert_array_equal(logs[True][side].signals[name], data, err_msg=name)


class _FakeLogger:
    """An ArmLogger's two methods over fixed samples: times t, one signal equal to t."""

    def __init__(self, t):
        self.t = np.asarray(t, dtype=float)

    def signals(self, root_context, after=-np.inf):
        t = self.t[self.t > after]
        return t, {"q": t[:, None].copy()}

    def clear(self, root_context):
        self.t = self.t[:0]


def test_a_step_cut_short_by_a_signal_keeps_the_samples_every_arm_has(tmp_path):
    """One arm's sink a sample ahead (a signal between two loggers' publishes of one step): the part is the
    samples both arms have; two samples apart is no such cut and is refused."""
    run_log = ChunkedRunLog(
        tmp_path / "parts", {"right": _FakeLogger([0.0, 0.1, 0.2]), "left": _FakeLogger([0.0, 0.1])}
    )
    assert run_log.drain(None) == 2
    logs = read_parts(tmp_path / "parts")
    assert np.array_equal(logs["right"].t, [0.0, 0.1]) and np.array_equal(logs["left"].signals["q"][:, 0], [0.0, 0.1])
    apart = ChunkedRunLog(tmp_path / "apart", {"right": _FakeLogger([0.0, 0.1, 0.2]), "left": _FakeLogger([0.0])})
    with pytest.raises(RunLogError, match="other sample times"):
        apart.drain(None)
