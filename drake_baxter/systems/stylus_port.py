"""A HapticSource whose stylus is an input port: an operator that is itself a Drake system.

:class:`HapticSource` samples a Python stylus. A simulated operator (systems/simulated_operator.py)
decides the stylus from what it sees of the simulation, so it must be a system of the diagram and
hand its stylus over a port. :class:`PortStylusSource` reads that port at each device tick, on the
per-tick path (a reading equal to the last accepted one only renews the command's stamp: the same
outputs as processing it, for a person whose hand changes at their own rate), and is otherwise the HapticSource: the same guard (a non-finite or non-rotation
reading is rejected and counted, the arm holds), the same clutch, gripper and force rendering.

The port's layout, ``STYLUS_PORT_SIZE`` = 14: ``p_DS_D`` (3) [m], ``R_DS`` row by row (9), button 1,
button 2 (each > 0.5 pressed).
"""

from __future__ import annotations

import numpy as np

from drake_baxter.devices.stylus import StylusSample
from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.haptics import COMMAND_COLUMNS
from drake_baxter.systems.haptic_source import HapticSource

__all__ = ["PortStylus", "PortStylusSource", "STYLUS_PORT_SIZE", "stylus_vector"]

STYLUS_PORT_SIZE = 14


def stylus_vector(p_DS_D, R_DS, button1: bool, button2: bool) -> np.ndarray:
    """The port's value for one reading."""
    return np.concatenate([np.asarray(p_DS_D, dtype=float).reshape(3), np.asarray(R_DS, dtype=float).reshape(9),
                           [1.0 if button1 else 0.0, 1.0 if button2 else 0.0]])


class PortStylus:
    """Stands for "this arm's stylus comes over the operator station's ``{side}.stylus`` input"
    (``make_operator_station(styluses=...)``). Its latest reading is what the source last read."""

    def __init__(self):
        self.reading = StylusSample(np.full(3, np.nan), np.eye(3), False, False)

    def sample(self, t: float) -> StylusSample:
        return self.reading


class PortStylusSource(HapticSource):
    """A HapticSource reading its stylus from the input port ``stylus`` (STYLUS_PORT_SIZE) at each
    device tick. An unconnected port reads as no reading (rejected: the arm holds). Other arguments
    as :class:`HapticSource` (the per-tick path: no ``frame_ticks``)."""

    def __init__(self, stylus: PortStylus, **kwargs):
        if not isinstance(stylus, PortStylus):
            raise ConfigurationError(f"PortStylusSource needs a PortStylus, got {type(stylus).__name__}")
        self._port_stylus = stylus
        super().__init__(stylus, **kwargs)
        self._stylus_port = self.DeclareVectorInputPort("stylus", STYLUS_PORT_SIZE)
        # The last reading and 1 if it was accepted: a reading equal to an accepted last one gives the same
        # command with a new stamp (process_sample has no other effect then), without the arithmetic.
        self._last_index = self.DeclareDiscreteState(np.zeros(STYLUS_PORT_SIZE + 1))

    def _update_stylus(self, context, discrete_state):
        x = self._stylus_port.Eval(context) if self._stylus_port.HasValue(context) else np.full(STYLUS_PORT_SIZE, np.nan)
        last = context.get_discrete_state(self._last_index).get_value()
        if last[-1] == 1.0 and np.array_equal(x, last[:-1]):
            live = context.get_discrete_state(self._live_index).get_value().copy()
            live[COMMAND_COLUMNS["command_stamp"]] = context.get_time()
            discrete_state.get_mutable_vector(self._live_index).SetFromVector(live)
            return
        self._port_stylus.reading = StylusSample(x[:3].copy(), x[3:12].reshape(3, 3).copy(), bool(x[12] > 0.5),
                                                 bool(x[13] > 0.5))
        rejected = context.get_discrete_state(self._live_index).get_value()[COMMAND_COLUMNS["rejected_samples"]]
        super()._update_stylus(context, discrete_state)
        accepted = discrete_state.get_vector(self._live_index).get_value()[COMMAND_COLUMNS["rejected_samples"]] == rejected
        discrete_state.get_mutable_vector(self._last_index).SetFromVector(np.append(x, 1.0 if accepted[0] else 0.0))
