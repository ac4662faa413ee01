"""Issue 12: ``drake-baxter robot-server`` and ``drake-baxter operator`` as two processes over TCP (and
UDP) on 127.0.0.1, end to end: the in-process diagram's tracking reproduced, the stylus's button 2
closing the robot's gripper, the robot holding when the operator is killed, injected loss and jitter
handled as the simulated link handles them, clear one-line errors.

Why the two processes reproduce the in-process diagram, and within what. The operator starts its
clock half a robot command period T_r after one of the robot's ticks (operator_clock_phase), so
every frame arrives mid-way between the other side's ticks and is delivered at the next one, T_r / 2
after it was sent, as long as its latency plus both processes' pacing lateness stays below T_r / 2
(5 ms at 100 Hz; on loopback a frame takes 0.3 ms at p50 and 4 to 5 ms at p99 on a loaded machine,
docs/protocol.md). The two-process loop is then the in-process diagram with both link delays T_r / 2
in place of the scenario's, tick for tick; a frame later than that waits one more period (a "missed"
tick, counted in the summaries). Tolerances, with T_log the log period and v the fastest commanded
end-effector speed:

- the robot's own tracking (its logged state against the operator's commanded path, aligned with
  the clock offset the operator records) against the in-process run with T_r / 2 links: a missed tick
  moves one command by one period, and a process running L late on the wall clock (its PacingMonitor's
  largest lateness, 5 to 30 ms here) shifts the two clocks by up to L, so errors within v (T_r + L)
  (0.75 mm + 0.075 mm per ms of L), lag within T_log + L;
- the operator's summary (the robot seen through the feedback) against the in-process run of the very
  same scenario: the command path is 10 - 5 = 5 ms shorter, and the feedback adds T_r / 2, up to one
  state period of hold and one missed delivery, 5 to 25 ms: lag within [-5 ms - T_log - L, 25 ms +
  T_log + L], errors within v (25 ms + L).

Measured (default scenario, 3 s, both arms alike): in-process max 2.00 mm, rms 1.49 mm, lag 25 ms; in
process with 5 ms links 1.64, 1.19 mm, 20 ms; two processes, the robot's own 1.64 to 1.76 mm, 1.15 to
1.20 mm, 15 to 20 ms (0 to 13 missed ticks of 300); the operator's view 2.6 to 3.1 mm, 1.4 to 1.9 mm,
20 to 30 ms.

Both processes must keep real time for any of this: a test fails, saying so, when either fell more
than 0.1 s behind (a machine too busy to run them).

UDP carries the same frames, one per datagram, so the same derivation holds and the UDP run is held
to the very same tolerances: on loopback nothing is lost, and a datagram takes as long as a TCP
segment (0.3 ms at p50, docs/protocol.md); UDP differs in what happens when the peer goes (no
connection to close: the robot notices the silence, UDP_SILENCE_S) and in what a lossy network does
(a lost datagram is gone, not resent), which the fault test checks with the same draws as TCP's.
"""

import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from drake_baxter.analysis.run_metrics import summarize, tracking_lag
from drake_baxter.jobs.link_common import BEHIND_WARNING_S
from drake_baxter.outputs import read_run_status
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.runs.log import PARTS_NAME, read_parts
from drake_baxter.runs.scenario_run import run_scenario
from drake_baxter.scenario import DEFAULT_SCENARIO, load_scenario, with_overrides
from drake_baxter.stations.network import link_seed
from drake_baxter.systems.rate_mismatch_delay import packet_uniforms

# A run that found the machine too busy to keep real time runs again, at most twice (tests/test_ros_end_to_end.py).
pytestmark = [pytest.mark.slow, pytest.mark.flaky(reruns=2, only_rerun=["machine is too busy"])]

SCENARIO = "{duration_s: 3}"
#: The planner at 200 Hz: a lossy link sends at every planner tick, and SocketLink's send path costs
#: about 0.3 ms a frame, too much for two arms at 1 kHz in real time on two shared cores. The feedback
#: delay of 5 ms: with a lossy command link and a 10 ms feedback delay the planner's timing plan is
#: refused in process too (its commit offset comes out equal to its period).
FAULTS = (
    "{duration_s: 3, planner: {rate_hz: 200}, command_link: {loss_probability: 0.2, jitter_s: 0.02}, "
    "feedback_link: {delay_s: 0.005, loss_probability: 0.1}}"
)
SIDES = ("right", "left")
#: Bound on every wait for a process [s].
DEADLINE_S = 90.0


def gripper_scenario(folder: Path, base: Path, duration_s: float) -> str:
    """A scenario file (in ``folder``) of the scenario file ``base`` for ``duration_s``, every arm's
    scripted stylus pressing button 2 (the gripper toggle: close) at 1.0 s for 0.2 s; its path."""
    data = yaml.safe_load(Path(base).read_text())
    data["duration_s"] = duration_s
    for arm in data["arms"]:
        buttons = [event for event in arm["stylus"]["buttons"] if event["t"] < duration_s and event["button"] == 1]
        buttons += [{"t": 1.0, "button": 2, "pressed": True}, {"t": 1.2, "button": 2, "pressed": False}]
        arm["stylus"]["buttons"] = sorted(buttons, key=lambda event: event["t"])
    path = Path(folder) / f"gripper_{Path(base).stem}.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def _cli(argv, out: Path, name: str, env: dict | None = None):
    # A session of its own: a signal the test sends reaches only that process. The child keeps its
    # own copies of the files.
    with open(out / f"{name}.out", "w") as stdout, open(out / f"{name}.err", "w") as stderr:
        return subprocess.Popen(
            [sys.executable, "-m", "drake_baxter.cli", *map(str, argv)],
            stdout=stdout,
            stderr=stderr,
            start_new_session=True,
            env=None if env is None else {**os.environ, **env},
        )


class Session:
    """A robot-server on a free loopback port and an operator connected to it, over ``transport``; both
    stopped on exit. The scenario: ``scenario_text``, over the file ``scenario`` if given."""

    def __init__(self, tmp_path: Path, scenario_text: str, transport: str = "tcp", scenario: str | None = None):
        self.dir, self.transport = tmp_path, transport
        self.scenario = ["--scenario-text", scenario_text] + (["--scenario", scenario] if scenario else [])
        self.processes = {}

    def read(self, name: str) -> str:
        return (self.dir / name).read_text()

    def _wait_for(self, name: str, text: str, deadline: float) -> str:
        while True:
            content = self.read(f"{name}.out")
            if text in content:
                return content
            process = self.processes[name]
            assert process.poll() is None, f"{name} exited {process.returncode}: {self.read(f'{name}.err')}"
            assert time.monotonic() < deadline, f"{name} printed no {text!r} in time: {content}"
            time.sleep(0.05)

    def __enter__(self):
        deadline = time.monotonic() + DEADLINE_S
        self.processes["robot"] = _cli(
            [
                "robot-server",
                "--listen",
                "127.0.0.1:0",
                "--transport",
                self.transport,
                *self.scenario,
                "--wait",
                60,
                "--out",
                self.dir / "robot",
            ],
            self.dir,
            "robot",
        )
        line = self._wait_for("robot", "listening on 127.0.0.1:", deadline)
        self.port = int(line.split("listening on 127.0.0.1:")[1].split()[0])
        self.processes["operator"] = _cli(
            [
                "operator",
                "--connect",
                f"127.0.0.1:{self.port}",
                "--transport",
                self.transport,
                *self.scenario,
                "--out",
                self.dir / "operator",
            ],
            self.dir,
            "operator",
        )
        return self

    def wait_for_line(self, name: str, text: str) -> None:
        self._wait_for(name, text, time.monotonic() + DEADLINE_S)

    def finish(self) -> dict:
        """Waits for both to exit; returns name -> exit code."""
        return {name: process.wait(timeout=DEADLINE_S) for name, process in self.processes.items()}

    def summary(self, name: str) -> dict:
        return json.loads((self.dir / name / "summary.json").read_text())

    def log(self, name: str):
        return np.load(self.dir / name / "log.npz")

    def __exit__(self, *exc):
        for process in self.processes.values():
            if process.poll() is None:
                process.kill()
            process.wait(timeout=DEADLINE_S)


def _arm(summary: dict, side: str) -> tuple[float, float, float]:
    arm = summary["arms"][side]
    return arm["max_tracking_error_m"], arm["rms_tracking_error_m"], arm["lag_s"]


def _robot_tracking(session: Session, side: str) -> tuple[float, float, float]:
    """(max, rms error [m], lag [s]) of the robot's own end effector (its log, on its clock) against the
    operator's commanded path (its log, on its clock), the clocks aligned by the operator's offset."""
    operator, robot = session.log("operator"), session.log("robot")
    offset = session.summary("operator")["robot_clock_offset_s"]
    t, p_cmd = operator["t"], operator[f"{side}/commanded_path"]
    clutch = operator[f"{side}/clutch"][:, 0] > 0.5
    p_robot = robot[f"{side}/ee_pose"][:, :3]
    p = np.stack([np.interp(t + offset, robot["t"], p_robot[:, i]) for i in range(3)], axis=1)
    error = np.linalg.norm(p - p_cmd, axis=1)[clutch]
    return float(error.max()), float(np.sqrt(np.mean(error**2))), tracking_lag(t, p_cmd, p)


def _fastest_command(session: Session) -> float:
    """The fastest commanded end-effector speed of the run [m/s]."""
    operator = session.log("operator")
    t = operator["t"]
    return max(
        float(np.max(np.linalg.norm(np.diff(operator[f"{side}/commanded_path"], axis=0), axis=1) / np.diff(t)))
        for side in SIDES
    )


def _reference(text: str, scenario_file: str | None = None, **delays) -> dict:
    """The in-process run's summary of the scenario ``text`` (over ``scenario_file``), with the named
    links' delays replaced."""
    scenario = load_scenario(scenario_file, overlay=text)
    scenario = with_overrides(
        scenario,
        **{name: dataclasses.replace(getattr(scenario, name), delay_s=delay) for name, delay in delays.items()},
    )
    logs, wall = run_scenario(scenario)
    return summarize(scenario, logs, wall)


def _assert_kept_real_time(session: Session) -> float:
    """The largest lateness of either process on the wall clock [s], checked below the warning level."""
    late = 0.0
    for name in ("operator", "robot"):
        behind = session.summary(name)["max_behind_real_time_s"]
        assert behind < BEHIND_WARNING_S, (
            f"the {name} fell {behind:.2f} s behind real time: this machine is too "
            "busy to run the two processes in real time, which the test needs"
        )
        late = max(late, behind)
    return late


def _assert_clean(session: Session, name: str) -> None:
    err = session.read(f"{name}.err")
    assert "Traceback" not in err, err


def _assert_tracks_like_in_process_and_button_2_closes_the_fingers(tmp_path: Path, transport: str) -> None:
    """The default scenario for 3 s, with button 2 pressed at 1 s, over ``transport``: the tracking of
    the module docstring, and the robot-server's fingers closed by the operator's toggle."""
    scenario_file = gripper_scenario(tmp_path, DEFAULT_SCENARIO, 3.0)
    scenario = load_scenario(scenario_file, overlay=SCENARIO)
    T_r, T_s, T_log = (
        1.0 / scenario.robot.command_rate_hz,
        1.0 / scenario.robot.state_rate_hz,
        1.0 / scenario.log_rate_hz,
    )
    # The references first, so that they do not take CPU from the real-time processes.
    same = _reference(SCENARIO, scenario_file)
    equivalent = _reference(SCENARIO, scenario_file, command_link=T_r / 2, feedback_link=T_r / 2)
    with Session(tmp_path, SCENARIO, transport, scenario_file) as session:
        codes = session.finish()
        late = _assert_kept_real_time(session)  # first: a machine too busy fails saying so
        assert codes == {"robot": 0, "operator": 0}, (session.read("robot.err"), session.read("operator.err"))
        for name in ("robot", "operator"):
            _assert_clean(session, name)
            assert session.summary(name)["transport"] == transport
        v = _fastest_command(session)
        assert 0.05 < v < 0.2  # the scenario's stylus moves the tool at about 0.075 m/s
        operator, robot = session.summary("operator"), session.summary("robot")
        assert operator["complete"] and robot["operator_left_at_s"] >= scenario.duration_s - 0.25
        assert scenario.duration_s - 0.25 <= robot["operator_last_stamp_s"] <= scenario.duration_s  # its clock
        robot_log, operator_log = session.log("robot"), session.log("operator")
        for side in SIDES:
            own = _robot_tracking(session, side)
            reference = _arm(equivalent, side)
            slack = T_r + late
            assert abs(own[0] - reference[0]) <= v * slack and abs(own[1] - reference[1]) <= v * slack, (
                own,
                reference,
                late,
            )
            # Identical schedules give the same lag, give or take one log period and the lateness.
            assert abs(own[2] - reference[2]) <= T_log + late + 1e-9, (own, reference, late)

            seen = _arm(operator, side)
            reference = _arm(same, side)
            view = 0.025 + late
            assert abs(seen[0] - reference[0]) <= v * view and abs(seen[1] - reference[1]) <= v * view, (
                seen,
                reference,
                late,
            )
            assert -0.005 - T_log - late - 1e-9 <= seen[2] - reference[2] <= view + T_log + 1e-9, (
                seen,
                reference,
                late,
            )

            arm = robot["arms"][side]
            assert arm["limit_violations"] == 0 and arm["commands_rejected"] == 0 and arm["safety_rejected"] == 0
            assert arm["commands_delivered"] >= 0.9 * scenario.duration_s / T_r
            # A command misses its tick only when latency plus lateness exceed T_r / 2: on an idle machine
            # none or one in a hundred, on one shared with other work a few (with a clock phase of 0 it
            # would be a coin toss at every tick).
            assert arm["missed_command_ticks"] <= 0.1 * arm["commands_delivered"], arm
            # The operator leaving at its end: the arm holds within the timeout of its last command.
            assert arm["hold_after_last_command_s"] <= scenario.robot.command_timeout_s + T_log
            assert operator["arms"][side]["feedback_delivered"] >= 0.9 * scenario.duration_s / T_s

            # Button 2 at 1 s toggled the operator's gripper command to closed, and it travelled with the
            # joints: the robot's fingers were open until it came, then closed at the gripper's speed (a
            # full stroke in GRIPPER_STROKE_TIME_S, 1 s) and stayed closed through the hold.
            t, gripper = operator_log["t"], operator_log[f"{side}/gripper"][:, 0]
            assert np.all(gripper[t < 1.0] == 0.0) and np.all(gripper[t > 1.01] == 1.0)
            t_robot, fingers = robot_log["t"], robot_log[f"{side}/gripper_state"]
            opening = (fingers[:, 0] - fingers[:, 1]) / (2 * spec.FINGER_STROKE)
            pressed_at = 1.0 + operator["robot_clock_offset_s"]  # on the robot's clock
            assert np.all(opening[t_robot < pressed_at] > 0.99), opening[::20]
            closed_by = pressed_at + spec.GRIPPER_STROKE_TIME_S + 0.1
            assert np.all(opening[t_robot > closed_by] < 0.05), opening[::20]


def test_two_processes_reproduce_the_in_process_tracking_and_button_2_closes_the_fingers(tmp_path):
    _assert_tracks_like_in_process_and_button_2_closes_the_fingers(tmp_path, "tcp")


def test_over_udp_the_two_processes_track_as_over_tcp_and_the_gripper_follows(tmp_path):
    _assert_tracks_like_in_process_and_button_2_closes_the_fingers(tmp_path, "udp")


def _assert_the_robot_held_after_the_operator_went(session: Session, scenario) -> None:
    """The operator went mid-run: the robot says so, exits 1, and each arm held within its timeout."""
    T_r, T_log, timeout = (
        1.0 / scenario.robot.command_rate_hz,
        1.0 / scenario.log_rate_hz,
        scenario.robot.command_timeout_s,
    )
    codes = session.finish()
    assert codes["robot"] == 1, session.read("robot.err")  # the operator left early: not a success
    _assert_clean(session, "robot")
    last_line = session.read("robot.err").strip().splitlines()[-1]
    assert last_line.startswith("drake-baxter robot-server: error: the operator left at t = "), last_line
    robot, log = session.summary("robot"), session.log("robot")
    t = log["t"]
    assert 1.0 < robot["operator_left_at_s"] < scenario.duration_s - 0.5
    assert robot["operator_last_stamp_s"] < scenario.duration_s - 0.5  # early by its own clock too
    for side in SIDES:
        delivered = log[f"{side}/command_delivered"][:, 0]
        last = t[np.argmax(delivered == delivered[-1])]  # the log sample the last command came by
        held = t[np.argmax((t >= last) & (log[f"{side}/timed_out"][:, 0] > 0.5))]
        # The guard ticks 2 ms after the link takes a command, so it holds 0.202 s after the newest one
        # came, which the 5 ms log grid reads as 0.200 s: well within 0.2 s plus one command period.
        assert held - last <= timeout + T_log < timeout + T_r, (side, last, held)
        desired = log[f"{side}/desired_state"][:, :7]
        # It was moving until the last command, and not at all once held; the gripper neither.
        assert np.ptp(desired[(t > last - 0.2) & (t <= last)], axis=0).max() > 1e-4
        assert np.ptp(desired[t >= held], axis=0).max() == 0.0
        assert np.ptp(log[f"{side}/gripper_desired_state"][t >= held], axis=0).max() == 0.0
        assert np.abs(log[f"{side}/state"][-1, 7:]).max() < 1e-3  # at rest by the end
        assert robot["arms"][side]["hold_after_last_command_s"] <= timeout + T_log
        assert robot["arms"][side]["limit_violations"] == 0


def test_an_operator_leaves_early_by_the_later_of_its_clock_and_ours():
    """A robot that lagged 1.35 s behind an operator that ran to its end (a CI run of a busy machine,
    2026-12-25) is not left early; an operator that went mid-run is, on either clock; no leave, no
    early leave; a frameless operator is judged by our clock."""
    from drake_baxter.jobs.robot_server import left_early

    assert not left_early(10.65, 11.999, 12.0)  # it ran to its end while we lagged
    assert left_early(5.0, 5.02, 12.0) and left_early(5.0, None, 12.0)
    assert not left_early(None, None, 12.0) and not left_early(11.8, None, 12.0)
    assert left_early(11.7, 11.74, 12.0)  # 0.25 s is the margin for the clocks' start


def _stop_the_operator_mid_run(session: Session, signal_name: str) -> None:
    session.wait_for_line("operator", "t =   1.0 s")
    time.sleep(0.3)  # the arms are moving down now
    process = session.processes["operator"]
    process.kill() if signal_name == "SIGKILL" else process.terminate()


def test_killing_the_operator_mid_run_the_robot_holds_within_its_timeout(tmp_path):
    with Session(tmp_path, SCENARIO) as session:
        _stop_the_operator_mid_run(session, "SIGKILL")  # no goodbye, the kernel closes the socket
        _assert_the_robot_held_after_the_operator_went(session, load_scenario(overlay=SCENARIO))


def test_sigkill_of_either_program_keeps_its_log_parts_and_run_json_reads_killed(tmp_path):
    """Both programs stream their log (runs.log): SIGKILLed after 2 s, each leaves whole parts
    holding its first second or more, and its run.json's 'running' reads 'killed'."""
    with Session(tmp_path, "{duration_s: 4}") as session:
        for name in ("robot", "operator"):
            session.wait_for_line(name, "t =   2.0 s")
        for process in session.processes.values():
            process.send_signal(signal.SIGKILL)
            process.wait(timeout=DEADLINE_S)
    for name in ("robot", "operator"):
        folder = tmp_path / name
        assert read_run_status(folder)["status"] == "killed"
        logs = read_parts(folder / PARTS_NAME)
        assert set(logs) == set(SIDES) and logs["right"].t[-1] >= 0.99, name
        assert not (folder / "summary.json").exists()


def _assert_losses_are_the_simulated_links_draws(session: Session, scenario, operator_until: float = np.inf) -> None:
    """The same packets are lost as in the simulated link (its seeds and its draws, packet by packet),
    in the operator's log up to ``operator_until`` and in the robot's while the operator was there;
    frames overtaken by the jitter are refused, counted."""
    operator, robot = session.log("operator"), session.log("robot")
    left_at = session.summary("robot")["operator_left_at_s"]
    for side in SIDES:
        for log, direction, name, rate, until in (
            (operator, "command", "command_lost", scenario.planner_rate_hz, operator_until),
            (robot, "feedback", "feedback_lost", scenario.robot.state_rate_hz, left_at - 0.05),
        ):
            config = getattr(scenario, f"{direction}_link")
            seed = link_seed(scenario.random_seed, side, direction)
            t, lost = log["t"], log[f"{side}/{name}"][:, 0]
            keep = t < until
            ticks = np.floor(t[keep] * rate + 1e-9).astype(int)  # ticks at or before each sample
            draws = np.array([packet_uniforms(seed, n)[0] < config.loss_probability for n in range(ticks.max() + 1)])
            lost_by = np.cumsum(draws)
            low = np.where(ticks > 0, lost_by[np.maximum(ticks - 1, 0)], 0)
            assert np.all((lost[keep] >= low) & (lost[keep] <= lost_by[ticks])), (side, direction)
            assert lost[keep][-1] > 0.5 * config.loss_probability * ticks.max()
        assert session.summary("robot")["arms"][side]["commands_rejected"] > 0  # overtaken by jitter


def test_injected_loss_and_jitter_are_the_simulated_links_draws_counted_and_the_arm_tracks_and_holds(tmp_path):
    scenario = load_scenario(overlay=FAULTS)
    T_r, T_log = 1.0 / scenario.robot.command_rate_hz, 1.0 / scenario.log_rate_hz
    reference = _reference(FAULTS)
    with Session(tmp_path, FAULTS) as session:
        codes = session.finish()
        late = _assert_kept_real_time(session)  # first: a machine too busy fails saying so
        assert codes == {"robot": 0, "operator": 0}, (session.read("robot.err"), session.read("operator.err"))
        robot = session.log("robot")
        v = _fastest_command(session)
        _assert_losses_are_the_simulated_links_draws(session, scenario)
        for side in SIDES:
            arm = session.summary("robot")["arms"][side]
            # It tracks as the simulated link lets it, within the jitter plus one command period of delay.
            own, expected = _robot_tracking(session, side), _arm(reference, side)
            slack = scenario.command_link.jitter_s + T_r + late
            assert abs(own[0] - expected[0]) <= v * slack and abs(own[1] - expected[1]) <= v * slack, (own, expected)
            assert abs(own[2] - expected[2]) <= slack + T_log + 1e-9, (own, expected)
            # It holds only once commands stop: never timed out while they came, then within the timeout.
            t, timed_out = robot["t"], robot[f"{side}/timed_out"][:, 0]
            assert not timed_out[(t >= arm["first_command_s"]) & (t <= arm["last_command_s"])].any()
            assert arm["hold_after_last_command_s"] <= scenario.robot.command_timeout_s + T_log
            assert arm["limit_violations"] == 0


def test_over_udp_loss_and_jitter_are_the_same_draws_and_a_silent_operator_makes_the_robot_hold(tmp_path):
    """Over UDP an operator stopped by SIGTERM and one killed by SIGKILL look the same to the robot (no
    connection to close: its frames just stop); SIGTERM keeps the operator's log for the draws."""
    scenario = load_scenario(overlay=FAULTS)
    with Session(tmp_path, FAULTS, "udp") as session:
        _stop_the_operator_mid_run(session, "SIGTERM")
        _assert_the_robot_held_after_the_operator_went(session, scenario)
        assert session.processes["operator"].returncode == 143, session.read("operator.err")
        assert "no frame for 0.5 s" in session.read("robot.out")
        _assert_losses_are_the_simulated_links_draws(session, scenario, session.summary("operator")["duration_s"])


def write_key(path: Path, mode: int = 0o600) -> Path:
    """A key file of 64 hex digits at ``path`` with ``mode``."""
    path.write_text("5f" * 32 + "\n")
    os.chmod(path, mode)
    return path


def test_with_a_key_strangers_and_a_wrong_key_are_refused_and_the_operator_is_then_served(tmp_path):
    """A keyed robot-server: a scan, a silent client, an HTTP request and an operator with another key
    are refused and counted; the operator with the key (from the environment) runs to the end."""
    key, other = write_key(tmp_path / "robot.key"), tmp_path / "other.key"
    other.write_text("a0" * 32 + "\n")
    os.chmod(other, 0o600)
    scenario = ["--scenario-text", "{duration_s: 1.5}"]
    robot = _cli(
        [
            "robot-server",
            "--listen",
            "127.0.0.1:0",
            "--key-file",
            key,
            *scenario,
            "--wait",
            60,
            "--out",
            tmp_path / "robot",
        ],
        tmp_path,
        "robot",
    )
    strangers, processes = [], {"robot": robot}
    try:
        deadline = time.monotonic() + DEADLINE_S
        while "listening on" not in (tmp_path / "robot.out").read_text():
            assert robot.poll() is None and time.monotonic() < deadline, (tmp_path / "robot.err").read_text()
            time.sleep(0.05)
        line = (tmp_path / "robot.out").read_text()
        port = int(line.split("listening on 127.0.0.1:")[1].split()[0])
        socket.create_connection(("127.0.0.1", port)).close()  # a port scan
        strangers.append(socket.create_connection(("127.0.0.1", port)))  # silent
        http = socket.create_connection(("127.0.0.1", port))
        http.sendall(b"GET / HTTP/1.1\r\nHost: robot\r\n\r\n")
        strangers.append(http)
        wrong = _cli(
            [
                "operator",
                "--connect",
                f"127.0.0.1:{port}",
                "--key-file",
                other,
                *scenario,
                "--wait",
                10,
                "--out",
                tmp_path / "wrong",
            ],
            tmp_path,
            "wrong",
        )
        processes["wrong"] = wrong
        assert wrong.wait(timeout=DEADLINE_S) == 1
        assert "proof does not match this operator's key" in (tmp_path / "wrong.err").read_text()
        processes["operator"] = _cli(
            ["operator", "--connect", f"127.0.0.1:{port}", *scenario, "--out", tmp_path / "operator"],
            tmp_path,
            "operator",
            env={"DRAKE_BAXTER_KEY_FILE": str(key)},
        )
        codes = {name: processes[name].wait(timeout=DEADLINE_S) for name in ("operator", "robot")}
        assert codes == {"operator": 0, "robot": 0}, (tmp_path / "robot.err").read_text()
        summary = json.loads((tmp_path / "robot" / "summary.json").read_text())
        assert summary["authenticated"] and summary["complete"]
        assert summary["refusals"] == {"scan": 1, "silent": 1, "http": 1, "bad_key": 1}
        assert all(arm["commands_delivered"] > 0 for arm in summary["arms"].values())
        out = (tmp_path / "robot.out").read_text()
        assert out.count("(scan)") == 1 and "(bad_key)" in out
    finally:
        for sock in strangers:
            sock.close()
        for process in processes.values():
            if process.poll() is None:
                process.kill()
            process.wait(timeout=DEADLINE_S)


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_port_in_use_no_robot_and_no_ros_master_are_one_line_errors_over_tcp_and_udp(tmp_path):
    with socket.socket() as holder, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp_holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen(1)
        port = holder.getsockname()[1]
        udp_holder.bind(("127.0.0.1", 0))
        udp_port = udp_holder.getsockname()[1]
        nobody = _free_port()
        open_key = write_key(tmp_path / "open.key", mode=0o644)
        runs = {
            "in_use": (
                ["robot-server", "--listen", f"127.0.0.1:{port}", "--out", tmp_path / "in_use"],
                2,
                f"drake-baxter robot-server: error: cannot listen on 127.0.0.1:{port}: address already in use",
            ),
            "refused": (
                ["operator", "--connect", f"127.0.0.1:{nobody}", "--wait", 0.5, "--out", tmp_path / "refused"],
                1,
                f"drake-baxter operator: error: cannot reach the robot: connection to 127.0.0.1:{nobody} "
                "refused (nothing listening?)",
            ),
            "udp_in_use": (
                [
                    "robot-server",
                    "--transport",
                    "udp",
                    "--listen",
                    f"127.0.0.1:{udp_port}",
                    "--out",
                    tmp_path / "udp_in_use",
                ],
                2,
                f"drake-baxter robot-server: error: cannot bind UDP 127.0.0.1:{udp_port}: address already in use",
            ),
            "udp_nobody": (
                [
                    "operator",
                    "--transport",
                    "udp",
                    "--connect",
                    f"127.0.0.1:{nobody}",
                    "--wait",
                    0.5,
                    "--out",
                    tmp_path / "udp_nobody",
                ],
                1,
                f"drake-baxter operator: error: cannot reach the robot: no answer from a robot at "
                f"127.0.0.1:{nobody} over UDP within 0.5 s",
            ),
            # Beyond loopback without a key; a key file others may read; IPv6 (issue 25).
            "exposed": (
                ["robot-server", "--listen", "0.0.0.0:0", "--out", tmp_path / "exposed"],
                2,
                "drake-baxter robot-server: error: refusing to listen on 0.0.0.0:0 without a key",
            ),
            "open_key": (
                ["operator", "--key-file", open_key, "--out", tmp_path / "open_key"],
                2,
                f"drake-baxter operator: error: --key-file {open_key}: permissions 0644 are too open",
            ),
            "ipv6": (
                ["operator", "--connect", "[::1]:7600", "--out", tmp_path / "ipv6"],
                2,
                "drake-baxter operator: error: --connect '[::1]:7600': IPv6 is not supported",
            ),
            "ros": (
                [
                    "robot-server",
                    "--backend",
                    "ros",
                    "--ros-master",
                    f"http://127.0.0.1:{nobody}",
                    "--out",
                    tmp_path / "ros",
                ],
                1,
                f"drake-baxter robot-server: error: no ROS master answers at http://127.0.0.1:{nobody}",
            ),
        }
        processes = {name: _cli(argv, tmp_path, name) for name, (argv, _, _) in runs.items()}
        try:
            for name, (_, code, start) in runs.items():
                assert processes[name].wait(timeout=DEADLINE_S) == code, (tmp_path / f"{name}.err").read_text()
                err = (tmp_path / f"{name}.err").read_text()
                assert len(err.strip().splitlines()) == 1 and err.startswith(start), err
                assert not (tmp_path / name).exists()  # nothing written, no folder left behind
        finally:
            for process in processes.values():
                if process.poll() is None:
                    process.kill()
                process.wait(timeout=DEADLINE_S)
