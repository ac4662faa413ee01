"""Measure the real link's latency and jitter on 127.0.0.1 (issue 12; numbers in docs/protocol.md).

Two processes, like the thesis's client and server: the operator sends a command frame every tick at
``--operator-hz`` (1 kHz) and the robot, at ``--robot-hz`` (100 Hz), answers each tick with a feedback
frame whose measured joint angles echo the newest command (as a perfect servo would). The command's
sequence number rides in its first joint angle, so the operator knows which command each feedback
answers. Frame stamps are CLOCK_MONOTONIC (time.monotonic), one clock for both processes on one
machine, so one-way latencies are measured directly.

Printed per transport (TCP, UDP), in milliseconds: one-way latency operator -> robot and robot ->
operator (frame sent to frame decoded, each side waiting in select() so arrivals are timed when they
happen), their jitter (standard deviation and p99 - p50), and the round trip from a command being sent
to its echo arriving back: for the newest command at each robot tick ("round trip") and for every
command ("any command -> its echo": the first feedback echoing it or a newer one, so the wait for the
next 100 Hz robot tick is included; what the operator feels).

    python tools/measure_link_latency.py                      # both transports, 5 s each
    python tools/measure_link_latency.py --transport tcp --duration 10 --json out.json
"""

from __future__ import annotations

import argparse
import json
import select
import subprocess
import sys
import time

import numpy as np

from drake_baxter.network.protocol import ArmCommand, ArmFeedback, CommandMessage, FeedbackMessage, encode
from drake_baxter.network.transport import TcpClient, TcpServer, UdpEndpoint

HOST = "127.0.0.1"
WARM_UP_S = 0.2
# The sequence number modulo this rides in q[0] as milliradians (below a full turn).
_TAG_MODULUS = 4096


def _wait(endpoint, until: float) -> None:
    """Sleeps until ``until`` (monotonic) or until the endpoint's socket is readable."""
    remaining = until - time.monotonic()
    if remaining <= 0.0:
        return
    fileno = endpoint.fileno()
    if fileno < 0:
        time.sleep(remaining)
    else:
        select.select([fileno], [], [], remaining)


def run_robot(transport: str, port: int, rate_hz: float, deadline_s: float) -> None:
    """The robot side (a child process): prints "ready PORT", serves, then prints its statistics."""
    endpoint = TcpServer(HOST, port) if transport == "tcp" else UdpEndpoint(HOST, port)
    print(f"ready {endpoint.address[1]}", flush=True)
    one_way, newest, last_arrival = [], None, None
    start = time.monotonic()
    period, tick = 1.0 / rate_hz, 1
    while time.monotonic() - start < deadline_s:
        next_tick = start + tick * period
        while time.monotonic() < next_tick:
            _wait(endpoint, next_tick)
            for message in endpoint.poll(kind="command"):
                now = time.monotonic()
                one_way.append(now - message.stamp)
                newest, last_arrival = message, now
        tick += 1
        if newest is not None:
            arm = newest.arms["right"]
            endpoint.send(
                encode(
                    FeedbackMessage(
                        sequence=tick,
                        stamp=time.monotonic(),
                        arms={"right": ArmFeedback(arm.q, [0.0, 0.0, 0.0], 0.1, False)},
                    )
                )
            )
        if last_arrival is not None and time.monotonic() - last_arrival > 0.5:
            break  # the operator has finished
    endpoint.close()
    print(json.dumps({"one_way_s": one_way, "rejected": endpoint.stats.rejected}), flush=True)


def summary_ms(samples) -> dict:
    values = np.asarray(samples) * 1e3
    if values.size == 0:
        return {"n": 0}
    p50, p99 = np.percentile(values, [50, 99])
    return {
        "n": int(values.size),
        "p50": float(p50),
        "p99": float(p99),
        "max": float(values.max()),
        "std": float(values.std()),
        "p99_minus_p50": float(p99 - p50),
    }


def measure(transport: str, operator_hz: float, robot_hz: float, duration_s: float) -> dict:
    robot = subprocess.Popen(
        [sys.executable, __file__, "--serve", transport, "--robot-hz", str(robot_hz), "--duration", str(duration_s)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        word, port = robot.stdout.readline().split()
        assert word == "ready"
        if transport == "tcp":
            endpoint = TcpClient(HOST, int(port))
            endpoint.wait_connected(5.0)
        else:
            endpoint = UdpEndpoint(HOST, 0, remote=(HOST, int(port)))
        sent_at = np.full(_TAG_MODULUS, np.nan)
        one_way, round_trip, send_error = [], [], []
        echoes = []  # (arrival, sequence of the echoed command)
        send_times = []
        q = np.zeros(7)
        start = time.monotonic()
        period = 1.0 / operator_hz
        tick = 0
        while True:
            due = start + tick * period
            if due - start > duration_s:
                break
            while time.monotonic() < due:
                _wait(endpoint, due)
                for message in endpoint.poll(kind="feedback"):
                    now = time.monotonic()
                    tag = int(round(message.arms["right"].q[0] * 1e3))
                    sequence = (tick - 1) - ((tick - 1 - tag) % _TAG_MODULUS)
                    echoes.append((now, sequence))
                    if now - start > WARM_UP_S and np.isfinite(sent_at[tag]):
                        one_way.append(now - message.stamp)
                        round_trip.append(now - sent_at[tag])
            now = time.monotonic()
            send_error.append(now - due)
            q[0] = (tick % _TAG_MODULUS) * 1e-3
            sent_at[tick % _TAG_MODULUS] = now
            send_times.append(now)
            endpoint.send(encode(CommandMessage(sequence=tick, stamp=now, arms={"right": ArmCommand(q)})))
            tick += 1
        endpoint.close()
        robot_report = json.loads(robot.stdout.readline())
        robot.wait(timeout=10)
    finally:
        if robot.poll() is None:
            robot.kill()
            robot.wait(timeout=10)
        robot.stdout.close()
    warm = int(WARM_UP_S * operator_hz)
    # A command's latency as the operator sees it: from sending it to the first echo of it or of a
    # newer one (so the wait for the next robot tick is included).
    arrivals = np.array([a for a, _ in echoes])
    echoed = np.maximum.accumulate(np.array([n for _, n in echoes])) if echoes else np.array([], dtype=int)
    first = np.searchsorted(echoed, np.arange(warm, len(send_times)), side="left")
    answered = first < len(echoed)
    to_echo = arrivals[first[answered]] - np.asarray(send_times)[warm:][answered]
    return {
        "transport": transport,
        "operator_hz": operator_hz,
        "robot_hz": robot_hz,
        "duration_s": duration_s,
        "commands_sent": tick,
        "command_one_way_ms": summary_ms(robot_report["one_way_s"][warm:]),
        "feedback_one_way_ms": summary_ms(one_way),
        "round_trip_ms": summary_ms(round_trip),
        "command_to_echo_ms": summary_ms(to_echo),
        "operator_tick_lateness_ms": summary_ms(send_error[warm:]),
        "rejected_frames": robot_report["rejected"] + endpoint.stats.rejected,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--transport", choices=["tcp", "udp", "both"], default="both")
    parser.add_argument("--operator-hz", type=float, default=1000.0)
    parser.add_argument("--robot-hz", type=float, default=100.0)
    parser.add_argument("--duration", type=float, default=5.0, help="seconds per transport")
    parser.add_argument("--json", help="also write the results to this file")
    parser.add_argument("--serve", choices=["tcp", "udp"], help=argparse.SUPPRESS)  # the robot child
    args = parser.parse_args(argv)
    if args.serve:
        run_robot(args.serve, 0, args.robot_hz, args.duration + 5.0)
        return 0
    results = [
        measure(t, args.operator_hz, args.robot_hz, args.duration)
        for t in (["tcp", "udp"] if args.transport == "both" else [args.transport])
    ]
    for result in results:
        print(
            f"{result['transport'].upper()} on {HOST}, operator {result['operator_hz']:g} Hz, robot "
            f"{result['robot_hz']:g} Hz, {result['duration_s']:g} s, {result['commands_sent']} commands, "
            f"{result['rejected_frames']} rejected"
        )
        for key, label in (
            ("command_one_way_ms", "one way, operator -> robot"),
            ("feedback_one_way_ms", "one way, robot -> operator"),
            ("round_trip_ms", "round trip, newest command"),
            ("command_to_echo_ms", "any command -> its echo"),
            ("operator_tick_lateness_ms", "operator tick lateness"),
        ):
            s = result[key]
            print(
                f"  {label:30s} p50 {s['p50']:7.3f}  p99 {s['p99']:7.3f}  max {s['max']:7.3f}  "
                f"std {s['std']:6.3f} ms  (n = {s['n']})"
            )
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(results, handle, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
