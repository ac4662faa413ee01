"""A drake-baxter ROS node (fake-baxter, fake-kinect) on a roscore of its own, for the end-to-end tests."""

import contextlib
import re
import subprocess
import sys
import time
from pathlib import Path

from test_roscore import require_roscore

from drake_baxter.ros.roscore import interrupt, start_roscore, stop_roscore

ROOT = Path(__file__).resolve().parents[1]
#: What fake-baxter's status line says once it has run a second.
FAKE_BAXTER_RAN = "t =   1.0 s"


def fake_seconds(output: str) -> list[tuple[int, float]]:
    """fake-baxter's status lines in ``output``, one per simulated second: (the commands its arms took so
    far, the most it fell behind real time in that second [s])."""
    seconds = []
    for line in output.splitlines():
        behind = re.search(r"at most (\d+) ms behind real time", line)
        if behind is not None:
            commands = sum(int(n) for n in re.findall(r"(\d+) commands \(", line))
            seconds.append((commands, 1e-3 * float(behind.group(1))))
    return seconds


@contextlib.contextmanager
def node_on_private_roscore(home: Path, argv, ready: str | None = None, before_start=None):
    """Starts a roscore of its own in ``home`` and ``drake-baxter ARGV`` on it (its output in home/fake.log),
    after ``before_start(environment)`` if given; waits (120 s at most) until the log holds ``ready`` if
    given; yields (environment, log path, master URI); then stops the node with Ctrl-C (killed after 20 s)
    and the roscore."""
    require_roscore()
    core, uri, env = start_roscore(home)
    env = dict(env, PYTHONUNBUFFERED="1", PYTHONPATH=str(ROOT))
    try:
        if before_start is not None:
            before_start(env)
        log = home / "fake.log"
        with open(log, "w") as out:
            process = subprocess.Popen(
                [sys.executable, "-m", "drake_baxter.cli", *argv],
                env=env,
                cwd=ROOT,
                stdout=out,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
            )
        try:
            deadline = time.monotonic() + 120
            while ready is not None and ready not in log.read_text():
                assert process.poll() is None and time.monotonic() < deadline, log.read_text()[-3000:]
                time.sleep(0.2)
            yield env, log, uri
        finally:
            interrupt(process, 20.0)
    finally:
        stop_roscore(core)
