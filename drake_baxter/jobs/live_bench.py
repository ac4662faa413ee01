"""``drake-baxter bench --live S``: a live dual-arm keyboard session in a real browser, measured.

A ``drake-baxter teleop --input keyboard --arms both`` runs for ``S`` seconds in its own process;
Debian's headless chromium, driven by Playwright, opens its Meshcat page (800 x 500, at nice 10: it
renders in software here, on the same 2 cores as the simulation), waits ``settle_s`` while the page
loads the meshes and starts rendering (how far the session fell behind then is reported apart),
engages both clutches and then, every 1.5 s, nudges one arm's tip by one key press from rest and,
0.6 s later, back (the arm stops). Reported, over the nudging (from the session's per-second record):

- the session's achieved real-time rate over the whole run, its slowest second, how far it fell
  behind the wall clock at most, and the device ticks that ran late (from the session's summary);
- input-to-motion latency: from each nudge's key press (the browser process's wall clock, epoch) to
  the first log sample whose commanded joints moved (the session's log at 500 Hz, its simulated time
  turned into epoch time by the session's ``started_epoch_s``), median and worst. The log's 2 ms
  sample period bounds the resolution.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from drake_baxter.errors import ConfigurationError
from drake_baxter.figures import save_figure

__all__ = [
    "CHROMIUM",
    "CHROMIUM_ARGS",
    "bench_console_gate",
    "console_session_command",
    "bench_live",
    "format_live_table",
    "free_port",
    "plot_live",
    "wait_for_line",
]

#: Debian's chromium, driven by Playwright through its path (no browser download), and its flags for
#: a root, offline, headless run (no sandbox: CI runs as root; no calls home).
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
#: A joint command change larger than this marks the motion's start [rad]: the own-command
#: correction alone moves it by about 1e-7 rad per sample.
_MOTION_RAD = 1e-6
#: Per arm: the key that nudges its tip and the one that brings it back.
_NUDGES = {"left": ("KeyA", "KeyD"), "right": ("KeyL", "KeyJ")}


def free_port() -> int:
    """A TCP port nothing listens on now."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def wait_for_line(path: Path, text: str, process, timeout_s: float) -> bool:
    """Waits until ``text`` is in the file ``path`` a child ``process`` writes; False if the process
    ended or ``timeout_s`` [s] passed first."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text():
            return True
        if process.poll() is not None:
            break
        time.sleep(0.1)
    return False


def _drive(port: int, seconds: float, settle_s: float) -> tuple[list[tuple[str, float]], float]:
    """Opens the page, lets it settle, and nudges the arms; returns (side, epoch time of the press) per
    nudge from rest, and the epoch time the nudging began."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise ConfigurationError("bench --live needs playwright: pip install 'drake-baxter[test]'") from None
    if not Path(CHROMIUM).exists():
        raise ConfigurationError(f"bench --live needs Debian's chromium at {CHROMIUM} (apt-get install chromium)")
    presses = []
    # The browser runs at a lower priority (nice 10): its software rendering would otherwise take the
    # simulation's core; with a GPU, as on a user's desk, it costs next to nothing.
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=niced_chromium(10), args=CHROMIUM_ARGS)
        try:
            # A small page: this browser renders in software on the same 2 cores as the simulation.
            page = browser.new_page(viewport={"width": 800, "height": 500})
            page.goto(f"http://localhost:{port}")
            page.get_by_text("WASD clutch F").wait_for(timeout=60_000)
            time.sleep(settle_s)  # the page's first seconds (meshes sent, parsed, first frames) are not the session
            page.mouse.click(300, 300)
            page.keyboard.press("KeyF")
            page.keyboard.press("Semicolon")
            time.sleep(1.0)
            begun = time.time()
            end = begun + seconds
            side = "left"
            while time.time() < end:
                nudge, back = _NUDGES[side]
                presses.append((side, time.time()))
                page.keyboard.press(nudge)
                time.sleep(0.6)
                page.keyboard.press(back)
                time.sleep(0.9)
                side = "right" if side == "left" else "left"
            page.keyboard.press("Escape")
        finally:
            browser.close()
    return presses, begun


def bench_live(seconds: float = 60.0, settle_s: float = 20.0) -> dict:
    """Runs and measures one live session: ``settle_s`` [s] with the page open (it loads the meshes and
    starts rendering; reported apart), then ``seconds`` [s] (at least 10) of nudges, measured."""
    if not seconds >= 10.0:
        raise ConfigurationError(f"bench --live {seconds:g}: give at least 10 seconds")
    with tempfile.TemporaryDirectory(prefix="drake-baxter-live-bench.") as folder:
        folder = Path(folder)
        port, out, stdout = free_port(), folder / "session", folder / "teleop.out"
        with open(stdout, "w") as so, open(folder / "teleop.err", "w") as se:
            teleop = subprocess.Popen(
                keyboard_session_command(
                    "both", seconds + settle_s + 60.0, port, out, "--scenario-text", "{log_rate_hz: 500}"
                ),
                stdout=so,
                stderr=se,
                start_new_session=True,
            )
        try:
            if not wait_for_line(stdout, "Meshcat is serving the scene", teleop, 120):
                raise ConfigurationError(
                    f"bench --live: the teleop session did not start: {(folder / 'teleop.err').read_text()[-2000:]}"
                )
            presses, begun = _drive(port, seconds, settle_s)
            teleop.wait(timeout=300)
        finally:
            if teleop.poll() is None:
                teleop.kill()
                teleop.wait()
        if teleop.returncode != 0:
            raise ConfigurationError(f"bench --live: teleop failed: {(folder / 'teleop.err').read_text()[-2000:]}")
        summary = json.loads((out / "summary.json").read_text())
        log = np.load(out / "log.npz")
        epoch0 = summary["live"]["started_epoch_s"]
        t = log["t"]
        latencies = []
        for side, pressed in presses:
            q = log[f"{side}/q_command"]
            k0 = int(np.searchsorted(t, pressed - epoch0))
            if k0 >= len(t) - 1:
                continue
            moved = np.flatnonzero(np.abs(q[k0:] - q[k0]).max(axis=1) > _MOTION_RAD)
            if moved.size:
                latencies.append(float(t[k0 + moved[0]] + epoch0 - pressed))
    live = summary["live"]
    values = np.array(latencies) if latencies else np.full(1, np.nan)
    # The measured window: the simulated seconds whose wall time falls in the nudging.
    start_wall = begun - epoch0
    window = (
        np.array([entry for entry in live["seconds"] if entry[1] >= start_wall])
        if live["seconds"]
        else np.zeros((0, 3))
    )
    if len(window) < 2:
        raise ConfigurationError("bench --live: the session logged too few seconds to measure")
    rates = np.diff(window[:, 0]) / np.diff(window[:, 1])
    settling = [entry[2] for entry in live["seconds"] if entry[1] < start_wall]
    return {
        "seconds": float(window[-1, 0] - window[0, 0]),
        "settle_s": settle_s,
        "realtime_rate": float((window[-1, 0] - window[0, 0]) / (window[-1, 1] - window[0, 1])),
        "slowest_second_rate": float(rates.min()),
        "max_behind_s": float(window[:, 2].max()),
        "settling_max_behind_s": float(max(settling, default=0.0)),
        "session_realtime_rate": live["realtime_rate"],
        "late_ticks": live["late_ticks"],
        "device_ticks": live["device_ticks"],
        "kept_up": bool(window[:, 2].max() <= 0.1),
        "nudges": len(presses),
        "latency_ms": {
            "median": float(1e3 * np.median(values)),
            "max": float(1e3 * np.max(values)),
            "samples": (1e3 * values).tolist(),
        },
    }


def niced_chromium(nice: int) -> str:
    """The path of a wrapper script (in a temporary folder) that runs Debian's chromium at niceness ``nice``
    (the process and, when it leads a session as Playwright starts it, its scheduler autogroup) and,
    when we are root (CI is), without CAP_SYS_NICE, as a user's browser runs: as root chromium gives
    its display and compositor threads nice -8 (seen in top, 2026-12-24), ahead of the simulation
    whatever niceness it was started at. ``setpriv`` is util-linux's (Debian's essential packages)."""
    drop = (
        "setpriv --bounding-set -sys_nice --inh-caps -sys_nice "
        if os.geteuid() == 0 and shutil.which("setpriv")
        else ""
    )
    wrapper = Path(tempfile.mkdtemp(prefix="drake-baxter-chromium.")) / "chromium"
    # Playwright starts the browser in a session of its own, so the kernel's autogroup scheduler gives
    # it a group of its own, which shares the cores equally with the session's group whatever the
    # processes' niceness (seen 2026-12-25: chromium at nice 10 took a core against the session's one):
    # the group's own niceness is set as well (raising it needs no privilege), when the wrapper leads a
    # session (field 6 of its stat): a caller's own group is left alone.
    autogroup = f'[ "$(cut -d" " -f6 /proc/$$/stat)" = "$$" ] && echo {int(nice)} > /proc/$$/autogroup 2>/dev/null; '
    wrapper.write_text(f'#!/bin/sh\n{autogroup}exec {drop}nice -n {int(nice)} {CHROMIUM} "$@"\n')
    wrapper.chmod(0o755)
    return str(wrapper)


def keyboard_session_command(arms: str, seconds: float, port: int, out, *extra: str) -> list[str]:
    """The command of a ``teleop --input keyboard`` session of ``arms`` for ``seconds`` with Meshcat on
    ``port``, writing ``out``, then ``extra``."""
    command = [sys.executable, "-m", "drake_baxter.cli", "teleop", "--input", "keyboard", "--arms", arms]
    return command + ["--duration", str(seconds), "--port", str(port), "--out", str(out), *extra]


def console_session_command(seconds: float, out, *, every_frame: bool = False) -> list[str]:
    """The command of a dual-arm ``teleop --console`` session of ``seconds`` writing ``out`` (Meshcat on
    any free port); ``every_frame``: ``--console-every-frame``."""
    command = [sys.executable, "-m", "drake_baxter.cli", "teleop", "--console", "--arms", "both"]
    command += ["--duration", str(seconds), "--port", "0", "--out", str(out)]
    return command + (["--console-every-frame"] if every_frame else [])


def _console_session_rate(seconds: float, every_frame: bool) -> float:
    """The real-time rate (summary.json) of a ``teleop --console --arms both`` session of ``seconds``
    with no page open, its camera frames gated (the default) or all rendered (``every_frame``)."""
    with tempfile.TemporaryDirectory(prefix="drake-baxter-console-bench.") as folder:
        out = Path(folder) / "session"
        result = subprocess.run(
            console_session_command(seconds, out, every_frame=every_frame),
            capture_output=True,
            text=True,
            timeout=60 * seconds + 600,
            check=False,
        )
        if result.returncode != 0:
            raise ConfigurationError(f"bench: the console session failed: {result.stderr[-2000:]}")
        return float(json.loads((out / "summary.json").read_text())["live"]["realtime_rate"])


def bench_console_gate(seconds: float = 10.0, rounds: int = 1) -> dict:
    """A live dual-arm console session with the three cameras at their defaults and no page open, its
    real-time rate with every camera frame rendered and with the frames gated (none rendered for
    nobody), alternated ``rounds`` times in one run (the ratio is what a loaded machine keeps)."""
    rates = {"every_frame": [], "gated": []}
    loads = [os.getloadavg()[0]]
    for _ in range(rounds):
        for name in ("every_frame", "gated"):
            rates[name].append(_console_session_rate(seconds, name == "every_frame"))
            loads.append(os.getloadavg()[0])
    every, gated = float(np.mean(rates["every_frame"])), float(np.mean(rates["gated"]))
    return {
        "seconds": seconds,
        "rounds": rounds,
        "every_frame_rate": every,
        "gated_rate": gated,
        "ratio": gated / every,
        "load_average": [min(loads), max(loads)],
        "rates": rates,
    }


def format_live_table(result: dict) -> str:
    latency = result["latency_ms"]
    return "\n".join(
        [
            "| live dual-arm keyboard session (real browser) | result |",
            "| --- | --- |",
            f"| measured window, after {result['settle_s']:.0f} s with the page open | "
            f"{result['seconds']:.0f} s simulated, "
            f"real-time rate {result['realtime_rate']:.3f} |",
            f"| while the page loaded | up to {1e3 * result['settling_max_behind_s']:.0f} ms behind the wall clock |",
            f"| slowest second, most behind the wall clock | {result['slowest_second_rate']:.3f}, "
            f"{1e3 * result['max_behind_s']:.0f} ms ({'kept up' if result['kept_up'] else 'did NOT keep up'}) |",
            f"| device ticks late (> 1 ms), whole session | {result['late_ticks']} of {result['device_ticks']} |",
            f"| key press to commanded motion | median {latency['median']:.1f} ms, worst {latency['max']:.1f} ms "
            f"({len(latency['samples'])} nudges) |",
        ]
    )


def plot_live(path: Path, result: dict) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(6, 3.5))
    axis.hist(result["latency_ms"]["samples"], bins=20, color="tab:blue")
    axis.set_xlabel("key press to commanded motion [ms]")
    axis.set_ylabel("nudges")
    axis.set_title(f"live session: real-time rate {result['realtime_rate']:.3f}")
    return save_figure(figure, path)
