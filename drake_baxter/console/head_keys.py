"""ConsoleHeadKeys: the console page's head keys as the robot station's ``head.pan_command``, at a tick.

The arrow keys (``keyboard.HEAD_KEYS``) step a :class:`~drake_baxter.console.keyboard.HeadPan` at a periodic
discrete update of their own, as the arm keys are read by their devices' ticks, so a head key waits
at most one period for the diagram (between the live loop's 50 ms slices it waited up to a slice:
50.0 to 51.2 ms median against 11.2 to 12.7 ms for arm keys, docs/console.md). Each press is
acknowledged to the page when its tick applies it.

Output ``pan_command`` (2: target [rad], speed ratio), the state. ``commands`` records
``[t, target, speed_ratio]`` at each change, the time just after the tick's (the next float): every
other system ticking at that time read the old command, as a replay's HeadPanScript then gives it
(``head_pan_commands``; the recording starts with the command at t = 0).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_baxter.console.keyboard import HeadPan
from drake_baxter.validation import positive_finite

__all__ = ["ConsoleHeadKeys"]


class ConsoleHeadKeys(LeafSystem):
    """``keys``: the console's ConsoleKeys (its ``"head"`` queue); ``rate_hz``: the tick's rate."""

    def __init__(self, keys, rate_hz: float):
        super().__init__()
        self._keys, self.head = keys, HeadPan()
        period = 1.0 / positive_finite(rate_hz, "head keys rate_hz")
        self._command = self.DeclareDiscreteState(self.head.command())
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._tick)
        self.DeclareStateOutputPort("pan_command", self._command)
        #: [t_s, target_rad, speed_ratio] each time the command changed, from t = 0.
        self.commands: list[list[float]] = [[0.0, *map(float, self.head.command())]]

    def _tick(self, context, discrete_state) -> None:
        events = self._keys.take("head")
        if not events:
            return
        for code, page_ms in events:
            self.head.press(code)
            self._keys.on_ack(page_ms, code)
        command = self.head.command()
        if not np.array_equal(command, context.get_discrete_state(self._command).get_value()):
            discrete_state.get_mutable_vector(self._command).SetFromVector(command)
            self.commands.append([math.nextafter(context.get_time(), math.inf), *map(float, command)])
