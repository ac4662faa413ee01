"""CameraProcess: a live session's camera renders, in a process of their own.

Why a process. pydrake holds Python's GIL while VTK renders: a Python thread beside 100 renders of a
640 x 480 camera ran at 0.27 of its speed alone (2026-12-24, this machine), so a render thread would still
stop the live loop. On the simulation's thread the three default cameras took a dual-arm session
from 0.983 to 0.695 of real time (docs/console.md, "On a quiet machine"), and a renderer in the
simulation's SceneGraph costs it 0.08 to 0.09 s per simulated second even when idle ("Measured on the
link"). So a live session's colour frames (``add_cameras`` with a gate) are rendered by a child that builds
the same plant and cameras from the same scenario (``add_robot_plant``, ``add_cameras``), sets the
positions it is sent and renders them; the robot station holds what comes back (systems/remote_cameras.py)
and its SceneGraph has no renderer.

The child is ``python -m drake_baxter.stations.camera_process FD``, a fresh interpreter (not a fork: the
parent has threads; not multiprocessing's spawn, which re-runs a script's ``__main__``), talking over a
socket pair wrapped as a ``multiprocessing`` Connection:

- parent to child, once: the scenario;
- child to parent, once: ``("ready", position_names)`` or ``("error", text)``;
- parent to child: ``(sim_t, q, names)``, render the cameras ``names`` at positions ``q``; ``None``, stop;
- child to parent, per request: ``(sim_t, epoch_ms, {name: rgba bytes})``, ``epoch_ms`` the wall time the
  renders were done [ms since the epoch].

One request at a time: ``request`` refuses while the last one's frames have not come (``busy``), so the
pipe never backs up and the newest positions are the ones rendered. The child runs at nice +5 (ours): when
the cores are short its frames wait, not the control loop. It ignores SIGINT (Ctrl-C is the parent's, which
stops it) and ends by itself when the parent's end of the pipe closes (the parent exited or was killed).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import weakref
from multiprocessing.connection import Connection

import numpy as np

__all__ = ["CameraProcess", "CameraRenderer"]

#: How long ``close`` waits for the child to end before it is terminated [s].
_JOIN_S = 5.0


class CameraRenderer:
    """The plant and colour cameras of ``scenario`` (its ``cameras``), rendered at given positions."""

    def __init__(self, scenario):
        # Imported here: the robot station imports the cameras, which start this process.
        from pydrake.systems.framework import DiagramBuilder

        from drake_baxter.stations.cameras import add_cameras
        from drake_baxter.stations.robot import add_robot_plant

        builder = DiagramBuilder()
        self.plant, scene_graph, _, _ = add_robot_plant(builder, scenario)
        self._sensors = add_cameras(builder, self.plant, scene_graph, scenario.cameras)
        self._diagram = builder.Build()
        self._context = self._diagram.CreateDefaultContext()
        self._plant_context = self.plant.GetMyContextFromRoot(self._context)
        self._sensor_contexts = {
            name: sensor.GetMyContextFromRoot(self._context) for name, sensor in self._sensors.items()
        }
        self.position_names = list(self.plant.GetPositionNames())

    def render(self, q, names) -> dict[str, np.ndarray]:
        """Each camera of ``names`` rendered with the plant at positions ``q``: (h, w, 4) uint8 RGBA."""
        self.plant.SetPositions(self._plant_context, np.asarray(q, dtype=float))
        return {
            name: self._sensors[name].color_image_output_port().Eval(self._sensor_contexts[name]).data.copy()
            for name in names
        }


def _serve(connection) -> None:
    """The child: builds the renderer, then renders each request until told to stop or the pipe closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        os.nice(5)
    except OSError:  # not allowed here: render at the parent's priority
        pass
    try:
        scenario = connection.recv()
    except (EOFError, OSError) as error:  # no parent on the other end
        sys.exit(f"drake-baxter camera process: no scenario came ({type(error).__name__})")
    try:
        renderer = CameraRenderer(scenario)
    except Exception as error:  # noqa: BLE001 - reported by the parent in one line
        connection.send(("error", f"{type(error).__name__}: {error}"))
        return
    connection.send(("ready", renderer.position_names))
    while True:
        try:
            message = connection.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        sim_t, q, names = message
        images = renderer.render(q, names)
        try:
            connection.send((sim_t, 1e3 * time.time(), {name: image.tobytes() for name, image in images.items()}))
        except OSError:
            return


def _stop(connection, process) -> None:
    try:
        connection.send(None)
    except OSError:
        pass
    try:
        process.wait(_JOIN_S)
    except subprocess.TimeoutExpired:
        process.terminate()
        process.wait(_JOIN_S)
    connection.close()


class CameraProcess:
    """The child rendering ``scenario``'s cameras, started now (it is ready about 2 s later).

    ``request(sim_t, q, names)`` asks for frames (False while busy or not ready), ``take()`` returns the
    frames that came, if any: ``(sim_t, epoch_ms, {name: (h, w, 4) uint8})``. A child that fails or
    ends is reported once on stderr and asked no more (the held frames stay): ``failed`` says why."""

    def __init__(self, scenario, position_names):
        self._sizes = {c.name: (c.height, c.width) for c in scenario.cameras}
        self._names = list(position_names)
        ours, theirs = socket.socketpair()
        self._process = subprocess.Popen(
            [sys.executable, "-m", "drake_baxter.stations.camera_process", str(theirs.fileno())],
            pass_fds=[theirs.fileno()],
            stdin=subprocess.DEVNULL,
        )
        theirs.close()
        self._connection = Connection(ours.detach())
        self._connection.send(scenario)
        self.ready = False
        self.busy = False
        self.failed: str | None = None
        self.frames = 0  # frame sets received
        self._finalizer = weakref.finalize(self, _stop, self._connection, self._process)

    def request(self, sim_t: float, q, names) -> bool:
        """Sends ``q`` to be rendered for the cameras ``names``; False (nothing sent) if not ready or busy."""
        self._receive()
        if not self.ready or self.busy or self.failed is not None:
            return False
        try:
            self._connection.send((float(sim_t), np.array(q, dtype=float), list(names)))
        except OSError as error:
            self._fail(f"the pipe broke ({error})")
            return False
        self.busy = True
        return True

    def take(self):
        """The frames of the last request if they came since the last call, else None."""
        return self._receive()

    def close(self) -> None:
        """Stops the child (waits up to 5 s, then terminates it)."""
        self._finalizer()

    def _receive(self):
        if self.failed is not None:
            return None
        try:
            if not self._connection.poll():
                return None
            message = self._connection.recv()
        except (EOFError, OSError):
            self._fail(f"it ended (exit code {self._process.poll()})")  # poll: never wait in the loop
            return None
        if not self.ready:
            kind, detail = message
            if kind == "error":
                self._fail(detail)
            elif detail != self._names:
                self._fail("its plant's positions are not the station's")
            else:
                self.ready = True
            return None
        sim_t, epoch_ms, images = message
        self.busy, self.frames = False, self.frames + 1
        return (
            sim_t,
            epoch_ms,
            {name: np.frombuffer(data, dtype=np.uint8).reshape(*self._sizes[name], 4) for name, data in images.items()},
        )

    def _fail(self, why: str) -> None:
        self.failed = why
        print(f"drake-baxter: warning: the cameras' render process stopped: {why}; the views hold", file=sys.stderr)


if __name__ == "__main__":
    if len(sys.argv) != 2 or not sys.argv[1].isdigit():
        sys.exit("drake-baxter camera process: started by CameraProcess only (one argument: its socket's fd)")
    try:
        os.fstat(int(sys.argv[1]))
    except OSError as error:
        sys.exit(f"drake-baxter camera process: fd {sys.argv[1]} is not open ({error.strerror})")
    _serve(Connection(int(sys.argv[1])))
