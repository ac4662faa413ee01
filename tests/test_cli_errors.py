"""Issue 15: every command, given a user's mistake, answers with one line and a non-zero exit, never a
traceback, and refuses before it starts any work (families 1, 2, 4, 6, 9, 10 at the command line)."""

import subprocess
import sys
import time

import pytest

from drake_baxter.cli import main
from drake_baxter.outputs import RunFolder

GOAL = "1,0,0,0.6,0,1,0,-0.8,0,0,1,0.2"
MOVE = ["move", "--arm", "right", "--start-q", "0,-0.55,0,0.75,0,1.26,0"]


def _cli(argv, capsys):
    """Runs the command in this process: an exception escaping main() is what prints a traceback."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exit_:  # argparse's usage error
        code = exit_.code
    return code, capsys.readouterr().err


@pytest.fixture
def paths(tmp_path):
    (tmp_path / "a_file").write_text("x")
    (tmp_path / "a_dir").mkdir()
    (tmp_path / "tab.yaml").write_text("omni:\n\trate_hz: 10\n")
    RunFolder(tmp_path / "old_run", "simulate").__enter__().__exit__(None, None, None)
    return tmp_path


# Each case: the arguments ({p} is the tmp folder) and a fragment of the one-line message.
CASES = [
    (["info", "--bogus"], "unrecognized arguments"),
    (["simulate", "--duration", "abc"], "invalid float value"),
    (["simulate", "--duration", "nan"], "--duration nan: scenario field duration_s: must be finite"),
    (["simulate", "--duration", "1e9"], "duration_s: must be at most 3600"),
    (["simulate", "--duration", "0.01"], "the summary needs at least 8"),
    (["simulate", "--out", ""], "argument --out: has an empty value"),
    (["simulate", "--out", "a", "--out", "b"], "argument --out: given twice"),
    (["simulate", "--duration", "1", "--duration", "2"], "argument --duration: given twice"),
    (["simulate", "--out", "{p}/a_file"], "is a file, not a folder"),
    (["simulate", "--out", "{p}/a_file/deeper"], "is a file, not a folder"),
    (["simulate", "--out", "{p}/old_run"], "already holds a drake-baxter simulate run"),
    (["simulate", "--scenario", "{p}/a_dir"], "not a regular file"),
    (["simulate", "--scenario", "{p}/missing.yaml"], "scenario file not found"),
    (["simulate", "--scenario", "{p}/tab.yaml"], "tab.yaml:2:1: found character"),
    (["simulate", "--scenario-text", "name: ../../escape"], "scenario field name"),
    (["simulate", "--scenario-text", "name: /etc"], "scenario field name"),
    (["simulate", "--scenario-text", "omni: {rate_hz: 1e7}"], "omni.rate_hz: must be at most 5000"),
    (["simulate", "--scenario-text", "command_link: {delay_s: 1e4}"], "command_link.delay_s: must be at most"),
    (["simulate", "--scenario-text", "log_rate_hz: 1e6"], "log_rate_hz: must be at most 500"),
    (["simulate", "--scenario-text", "plant: {time_step: 1e-9}"], "plant.time_step: must be at least"),
    (["simulate", "--scenario-text", "{omni: {rate_hz: 100}, omni: {rate_hz: 200}}"], "given twice"),
    (["simulate", "--scenario-text", "robot: {command_timeout_s: 0.001}"], "robot.command_timeout_s"),
    (
        [
            "simulate",
            "--scenario-text",
            "obstacles: [{name: t, p_WBo_W: [0.6, -0.8, 0.3], half_extents: [0.5, 0.5, 0.5]}]",
        ],
        "encloses",
    ),
    (["diagram"], "the following arguments are required: --out"),
    (["diagram", "--out", "{p}/a_dir"], "is a folder"),
    (["diagram", "--out", "{p}/a_file"], "exists; pass --force"),
    (["diagram", "--out", "{p}/d.dot", "--scenario", "{p}/tab.yaml"], "tab.yaml:2:1"),
    (["move"], "the following arguments are required"),
    (MOVE + ["--goal-pose=1,0,0,1e6,0,1,0,0,0,0,1,0"], "a move is at most 3 m"),
    (MOVE + [f"--goal-pose={GOAL}", "--dt", "1e-9"], "dt must be at least"),
    (MOVE + [f"--goal-pose={GOAL}", "--speed", "1e-4", "--dt", "1e-4"], "raise the speed or dt"),
    (MOVE + [f"--goal-pose={GOAL}", "--speed", "0"], "speed must be a finite number > 0"),
    (MOVE + [f"--goal-pose={GOAL}", "--speed", "1", "--speed", "2"], "argument --speed: given twice"),
    (MOVE + [f"--goal-pose={GOAL}", "--json", "{p}/a_dir"], "is a folder"),
    (MOVE + [f"--goal-pose={GOAL}", "--plots", "{p}/a_file"], "is a file, not a folder"),
    (MOVE + ["--goal-pose=a,b"], "expected 12 comma-separated numbers"),
    (
        ["move", "--arm", "right", f"--start-pose={GOAL}", "--fix-joint", "left_w0=0", f"--goal-pose={GOAL}"],
        "names a joint of the left arm",
    ),
    (
        [
            "move",
            "--arm",
            "right",
            f"--start-pose={GOAL}",
            "--fix-joint",
            "w0=0",
            "--fix-joint",
            "w0=1",
            f"--goal-pose={GOAL}",
        ],
        "fixed twice",
    ),
    (["reproduce"], "required"),
    (["reproduce", "thesis-ch5"], "invalid choice"),
    (["reproduce", "thesis-ch4", "--out", "{p}/a_file"], "is a file, not a folder"),
    (["sweep"], "required"),
    (
        ["sweep", "--haptic-hz", "a", "--robot-hz", "100", "--out", "{p}/s"],
        "comma-separated numbers 'a': 'a' is not valid",
    ),
    (["sweep", "--haptic-hz", "1e7", "--robot-hz", "100", "--out", "{p}/s"], "haptic_hz must be finite numbers"),
    (["sweep", "--haptic-hz", "100", "--robot-hz", "100", "--delay-ms", "-5", "--out", "{p}/s"], "delay_ms"),
    (
        [
            "sweep",
            "--haptic-hz",
            ",".join(str(h) for h in range(1, 201)),
            "--robot-hz",
            ",".join(str(r) for r in range(1, 101)),
            "--out",
            "{p}/s",
        ],
        "split it into several sweeps",
    ),
    (
        ["sweep", "--haptic-hz", "100", "--robot-hz", "100", "--scheduler", "", "--out", "{p}/s"],
        "argument --scheduler: has an empty value",
    ),
    (
        ["sweep", "--haptic-hz", "100", "--robot-hz", "100", "--scheduler", "nonsense", "--out", "{p}/s"],
        "is not an address",
    ),
    (["sweep", "--haptic-hz", "100", "--robot-hz", "100", "--workers", "0", "--out", "{p}/s"], "workers"),
    (["sweep", "--remedy", "local_wall", "--out", "{p}/s"], "--remedy: only with --stiffness"),
    (
        ["sweep", "--haptic-hz", "100,100", "--out", "{p}/s"],
        "argument --haptic-hz: comma-separated numbers '100,100': 100.0 given more than once",
    ),
    (["sweep", "--robot-hz", ",", "--out", "{p}/s"], "argument --robot-hz: comma-separated numbers ',': an empty list"),
    (
        ["sweep", "--fix", "none,,own_command", "--out", "{p}/s"],
        "argument --fix: comma-separated fix names 'none,,own_command': an empty item between commas",
    ),
    (["sweep", "--jitter-ms", "1e6", "--out", "{p}/s"], "--jitter-ms: only with --stiffness"),
    (
        ["sweep", "--haptic-hz", "100", "--robot-hz", "100", "--force", "--resume", "--out", "{p}/s"],
        "not allowed with argument",
    ),
    (["sweep", "--haptic-hz", "100", "--robot-hz", "100", "--out", "{p}/a_file"], "is a file, not a folder"),
    (
        ["sweep", "--haptic-hz", "100", "--robot-hz", "100", "--out", "{p}/old_run", "--resume"],
        "--resume continues only a sweep run",
    ),
    (
        [
            "simulate",
            "--scenario-text",
            "{plant: {contact_model: hydroelastic_with_fallback}, arms: [{side: right}], "
            "scene: {models: [{file: table.sdf, name: table, X_WM: {xyz: [0.8, 0.0, -0.93]}}], "
            "objects: [{file: bottle_white.sdf, name: b, X_WO: {xyz: [0.65, -0.35, -0.05]}}]}}",
            "--out",
            "{p}/s",
        ],
        "invalid scenario --scenario-text: scenario field scene: 'b' overlaps ",
    ),
    (  # with --force over a previous run: refused, and the previous run is put back (test_..._one_line)
        [
            "simulate",
            "--scenario-text",
            "{plant: {contact_model: hydroelastic_with_fallback}, arms: [{side: right}], "
            "scene: {models: [{file: table.sdf, name: table, X_WM: {xyz: [0.8, 0.0, -0.93]}}], "
            "objects: [{file: bottle_white.sdf, name: b, X_WO: {xyz: [0.65, -0.35, -0.05]}}]}}",
            "--force",
            "--out",
            "{p}/old_run",
        ],
        "invalid scenario --scenario-text: scenario field scene: 'b' overlaps ",
    ),
    (["bench", "--json", "{p}/a_dir"], "is a folder"),
    (["bench", "--json", ""], "has an empty value"),
    (["bench", "--quick", "--quick"], "given twice"),
]


def _tree(folder):
    """Every file and folder below ``folder``, with each file's bytes."""
    return {p.relative_to(folder).as_posix(): p.read_bytes() if p.is_file() else None for p in folder.rglob("*")}


@pytest.mark.parametrize("argv, message", CASES, ids=[" ".join(c[0])[:60] for c in CASES])
def test_every_command_refuses_mistakes_in_one_line(paths, capsys, argv, message):
    """Non-zero exit, the expected one-line message, no traceback, and nothing written or removed."""
    before = _tree(paths)
    code, err = _cli([a.replace("{p}", str(paths)) for a in argv], capsys)
    assert code not in (0, None)
    assert "Traceback" not in err
    assert message in err, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("drake-baxter"), err
    assert _tree(paths) == before  # refused before any work, the previous run (old_run) as it was


def test_real_processes_print_no_traceback(tmp_path):
    """The entry point as a user runs it: bad YAML, a million-metre move, a closed Dask port (fast)."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("duration_s: 1\n---\nduration_s: 2\n")
    runs = [
        ["simulate", "--scenario", bad, "--out", tmp_path / "out"],
        MOVE + ["--goal-pose=1,0,0,1e6,0,1,0,0,0,0,1,0"],
        [
            "sweep",
            "--haptic-hz",
            "100",
            "--robot-hz",
            "100",
            "--scheduler",
            "tcp://127.0.0.1:1",
            "--out",
            tmp_path / "sweep",
        ],
    ]
    for argv in runs:
        start = time.perf_counter()
        done = subprocess.run(
            [sys.executable, "-m", "drake_baxter.cli", *map(str, argv)], capture_output=True, text=True, timeout=120
        )
        assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
        assert len(done.stderr.strip().splitlines()) == 1 and done.stderr.startswith("drake-baxter")
        assert time.perf_counter() - start < 30.0  # the closed scheduler port: not a 30 s client timeout
    assert "nothing answers at 127.0.0.1:1" in done.stderr
    assert not (tmp_path / "out").exists() and not (tmp_path / "sweep").exists()


@pytest.mark.parametrize("answer", [EOFError, KeyboardInterrupt])
def test_meshcat_prompt_takes_ctrl_d_and_ctrl_c(monkeypatch, capsys, answer):
    """After a --meshcat run the "press Enter" prompt ends cleanly on Ctrl-D or Ctrl-C."""
    import builtins

    import pydrake.geometry

    from drake_baxter.jobs import simulate

    class FakeMeshcat:
        def web_url(self):
            return "http://localhost:7000"

    arm = dict(
        max_tracking_error_m=0.0,
        rms_tracking_error_m=0.0,
        lag_s=0.0,
        limit_violations=0,
        max_joint_speed_ratio=0.0,
        contacts=0,
        rejected_commands=0,
    )
    monkeypatch.setattr(pydrake.geometry, "StartMeshcat", FakeMeshcat)
    monkeypatch.setattr(
        simulate,
        "simulate_to_directory",
        lambda *a, **k: dict(duration_s=1.0, wall_s=1.0, realtime_factor=1.0, arms={"right": arm}),
    )
    monkeypatch.setattr(sys.stdin, "isatty", lambda: True, raising=False)

    def prompt(text):
        raise answer()

    monkeypatch.setattr(builtins, "input", prompt)
    code, err = _cli(["simulate", "--meshcat", "--duration", "1"], capsys)
    assert code == 0 and "Traceback" not in err


def test_bench_checks_its_json_path_before_the_benchmark(monkeypatch, tmp_path, capsys):
    """An unwritable --json used to fail after the whole benchmark; now before it, and the result is
    written atomically when the path is fine."""
    from drake_baxter.jobs import bench

    calls = []
    monkeypatch.setattr(bench, "run_bench", lambda quick: calls.append(quick) or {"planner_step_us": 1.0})
    monkeypatch.setattr(bench, "format_table", lambda result: "| table |")
    existing = tmp_path / "bench.json"
    existing.write_text("{}")
    code, err = _cli(["bench", "--quick", "--json", existing], capsys)
    assert code == 2 and "exists; pass --force" in err and calls == []
    assert _cli(["bench", "--quick", "--json", existing, "--force"], capsys)[0] == 0 and calls == [True]
    assert existing.read_text() == '{\n  "planner_step_us": 1.0\n}\n'


def test_a_signal_wrapped_by_a_compiled_call_is_still_a_signal():
    """numba re-raises an exception from a signal handler as SystemErrors caused by it."""
    from drake_baxter.errors import Interrupted, interruption

    stop = Interrupted("SIGINT")
    try:
        try:
            try:
                raise stop
            except Interrupted as error:
                raise SystemError("returned a result with an exception set") from error
        except SystemError as error:
            raise SystemError("returned a result with an exception set") from error
    except SystemError as wrapped:
        assert interruption(wrapped) is stop
    assert interruption(SystemError("unrelated")) is None
    assert interruption(ValueError("no")) is None and interruption(None) is None


def test_a_signal_that_lands_inside_a_pybind_conversion_is_still_a_signal(monkeypatch, tmp_path, capsys):
    """SIGTERM arriving while pybind11 converts an argument: pybind drops the handler's KeyboardInterrupt and
    reports a TypeError (seen in CI, in HapticSource's SetFromVector). The command still stops as signalled
    and keeps the run so far."""
    import os
    import signal

    from drake_baxter.systems import haptic_source

    real = haptic_source.render_force
    calls = [0]

    class SignalledFloat:
        def __init__(self, value):
            self.value = value

        def __float__(self):  # numpy calls this inside the caster: the signal's handler runs here
            os.kill(os.getpid(), signal.SIGTERM)
            return self.value

    def render_force(*args, **kwargs):
        force_D, mean_sq = real(*args, **kwargs)
        calls[0] += 1
        return force_D, (SignalledFloat(mean_sq) if calls[0] == 20 else mean_sq)

    monkeypatch.setattr(haptic_source, "render_force", render_force)
    code, err = _cli(["simulate", "--duration", "1", "--out", tmp_path / "run"], capsys)
    assert code == 128 + signal.SIGTERM, err
    assert "Traceback" not in err and "stopped by SIGTERM; kept" in err, err
    assert '"status": "interrupted"' in (tmp_path / "run" / "run.json").read_text()
