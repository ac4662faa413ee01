"""A private roscore on 127.0.0.1 (a free port) for tests and benchmarks, started and stopped by id.

Debian's ``roscore`` (package ros-core) with its own ROS_HOME and log folder; :func:`start_roscore`
returns once the master answers and /rosout is registered (within 30 s), :func:`stop_roscore` stops
it with Ctrl-C and kills by id whatever of its master and rosout is left. Every wait is bounded.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import time
import xmlrpc.client
from pathlib import Path

from drake_baxter.errors import DrakeBaxterError

__all__ = ["HOST", "RoscoreError", "alive", "children_of", "free_port", "interrupt", "start_roscore", "stop_roscore"]

HOST = "127.0.0.1"


class RoscoreError(DrakeBaxterError):
    """roscore is missing or did not come up."""


def free_port():
    with socket.socket() as probe:
        probe.bind((HOST, 0))
        return probe.getsockname()[1]


def children_of(pid):
    """Process ids whose parent is ``pid`` (roscore's master and rosout), from /proc."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(entry.name))
    return found


def start_roscore(home: Path):
    """A roscore on 127.0.0.1 on a free port, up and serving (master and /rosout), within 30 s:
    (process, master URI, the environment its nodes need)."""
    if shutil.which("roscore") is None:
        raise RoscoreError("roscore not found: apt-get install ros-core (see docs/ros.md)")
    port = free_port()
    uri = f"http://{HOST}:{port}"
    env = dict(os.environ, ROS_MASTER_URI=uri, ROS_IP=HOST, ROS_HOME=str(home), ROS_LOG_DIR=str(home / "log"))
    env.pop("ROS_HOSTNAME", None)
    with open(home / "roscore.out", "w") as log:
        process = subprocess.Popen(
            ["roscore", "-p", str(port)],
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
    master = xmlrpc.client.ServerProxy(uri)
    deadline = time.monotonic() + 30.0
    while True:
        try:
            if "/rosout" in json.dumps(master.getSystemState("/drake_baxter_test")):
                return process, uri, env
        except OSError:
            pass
        if process.poll() is not None or time.monotonic() > deadline:
            stop_roscore(process)
            raise RoscoreError("roscore did not come up in 30 s:\n" + (home / "roscore.out").read_text()[-2000:])
        time.sleep(0.1)


def alive(pid):
    try:
        return "State:\tZ" not in Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False


def interrupt(process, grace_s: float) -> None:
    """Stops a child process with Ctrl-C (SIGINT), killing it if it has not ended after ``grace_s``."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=10)


def stop_roscore(process) -> list[int]:
    """Stops roscore with Ctrl-C (it then stops its master and rosout), waiting up to 15 s, and kills
    by id whatever of them is left; returns the helpers' ids."""
    helpers = children_of(process.pid)
    interrupt(process, 15.0)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and any(alive(pid) for pid in helpers):
        time.sleep(0.05)
    for pid in helpers:
        if alive(pid):
            os.kill(pid, signal.SIGKILL)
    return helpers
