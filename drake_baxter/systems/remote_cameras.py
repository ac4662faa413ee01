"""RemoteCameras: the held colour frames of cameras rendered in another process.

A live session's cameras are rendered by a child process (stations/camera_process.py: CameraProcess,
which this system is given as ``renderer``); this LeafSystem is their place in the robot station. A
periodic unrestricted update at TICKS_PER_FRAME times the fastest camera's rate, from t = 0:

1. takes the frames that came back, if any, into its state (the outputs) and, when ``wanted`` has a
   ``deliver(sim_t, epoch_ms, images)`` method (the console's gate), hands them to it at once (images:
   name -> the frame's RGBA array, not to be written to), so a page need not wait for a tap's tick;
2. marks the cameras whose frame time has come (each at its own rate: the first tick at or after
   k / rate_hz), and, if ``wanted()`` (someone will see a frame: the console's gate) and the renderer is
   free, sends the plant's positions now for those cameras (a busy renderer: again at the next tick).

So a frame shows the plant as it was when it was asked for, and is held from the first tick after it
came back (the ticks are finer than the frames so that this adds a fifth of a frame period, not a whole
one). It never waits for the renderer: a busy or failed renderer leaves the held frames as they are.

Input ``state`` (the plant's [q; v]); outputs per camera ``camera.{name}.rgb`` (ImageRgba8U, blank before
the first frame) and ``camera.{name}.rendered`` (2: the simulated time of the positions it shows [s],
the wall time it was rendered [ms since the epoch]; both -1 before the first frame).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from drake_baxter.validation import positive_finite

__all__ = ["TICKS_PER_FRAME", "RemoteCameras"]

#: Ticks per frame period of the fastest camera (ours: 100 Hz at the default 20 Hz cameras; a tick that
#: finds nothing to do costs a poll of the pipe).
TICKS_PER_FRAME = 5


class RemoteCameras(LeafSystem):
    """``cameras``: (name, width, height, rate_hz) each; ``num_positions``, ``num_velocities``: the
    plant's; ``renderer``: a CameraProcess (request, take); ``wanted``: a callable, or None (always),
    with an optional ``deliver`` (above)."""

    def __init__(self, cameras, num_positions: int, num_velocities: int, renderer, wanted=None):
        super().__init__()
        self._renderer, self._wanted, self._nq = renderer, wanted, int(num_positions)
        self._deliver = getattr(wanted, "deliver", None)
        self._rates = {name: positive_finite(rate, f"camera {name} rate_hz") for name, _, _, rate in cameras}
        self._state = self.DeclareVectorInputPort("state", self._nq + int(num_velocities))
        self._frames, self._stamps = {}, {}
        for name, width, height, _ in cameras:
            self._frames[name] = self.DeclareAbstractState(AbstractValue.Make(ImageRgba8U(width, height)))
            self._stamps[name] = self.DeclareDiscreteState(np.full(2, -1.0))
            self.DeclareStateOutputPort(f"camera.{name}.rgb", self._frames[name])
            self.DeclareStateOutputPort(f"camera.{name}.rendered", self._stamps[name])
        self._next = dict.fromkeys(self._rates, 0)  # each camera's next frame index (frame time k / rate)
        self._due: set[str] = set()
        period = 1.0 / (TICKS_PER_FRAME * max(self._rates.values()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._tick)

    def _tick(self, context, state) -> None:
        came = self._renderer.take()
        if came is not None:
            sim_t, epoch_ms, images = came
            for name, rgba in images.items():
                state.get_mutable_abstract_state(self._frames[name]).get_mutable_value().mutable_data[:] = rgba
                state.get_mutable_discrete_state(self._stamps[name]).SetFromVector([sim_t, epoch_ms])
            if self._deliver is not None:
                self._deliver(sim_t, epoch_ms, images)
        t = context.get_time()
        for name, rate in self._rates.items():
            if self._next[name] <= math.floor(t * rate + 1e-9):  # this camera's frame time has come
                self._due.add(name)
                self._next[name] = math.floor(t * rate + 1e-9) + 1
        if self._due and (self._wanted is None or self._wanted()):
            q = self._state.Eval(context)[: self._nq]
            if self._renderer.request(t, q, sorted(self._due)):
                self._due.clear()
