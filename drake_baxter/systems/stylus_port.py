"""A HapticSource whose stylus is an input port: an operator that is itself a Drake system.

:class:`HapticSource` samples a Python stylus. A simulated operator (systems/simulated_operator.py)
decides the stylus from what it sees of the simulation, so it must be a system of the diagram and
hand its stylus over a port. :class:`PortStylusSource` reads that port at each device tick, on the
per-tick path (a reading equal to the last accepted one only renews the command's stamp: the same
outputs as processing it), and is otherwise the HapticSource: the same guard (a non-finite or
non-rotation reading is rejected and counted, the arm holds), the same clutch, gripper and force
rendering.

A person's hand changes at their own rate. When the port is known to change only at
``t = k held_period_s`` (a :class:`~drake_baxter.systems.simulated_operator.SimulatedOperator`, whose
updates at those times come before the Omni's tick there, as Drake orders an unrestricted update before
a discrete one), :class:`HeldPortStylusSource` samples in blocks instead: one update per held period reads the port and
computes that period's device ticks at once (bit for bit the per-tick path's rows:
tests/test_task.py checks the outputs against it), and the outputs read the row of the last tick
before their time. No Python runs per tick, and a batching planner can read a command frame of the
kept blocks.

The port's layout, ``STYLUS_PORT_SIZE`` = 14: ``p_DS_D`` (3) [m], ``R_DS`` row by row (9), button 1,
button 2 (each > 0.5 pressed).
"""

from __future__ import annotations

import math

import numpy as np

from drake_baxter.devices.stylus import StylusSample
from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.haptics import COMMAND_COLUMNS, NUM_COMMAND_COLUMNS, HapticState, process_sample
from drake_baxter.systems.haptic_source import HapticSource, HapticSourceBase
from drake_baxter.validation import is_whole_multiple, positive_finite

__all__ = [
    "HeldPortStylusSource",
    "PortStylus",
    "PortStylusSource",
    "STYLUS_PORT_SIZE",
    "port_reading",
    "stylus_vector",
]

STYLUS_PORT_SIZE = 14


def stylus_vector(p_DS_D, R_DS, button1: bool, button2: bool) -> np.ndarray:
    """The port's value for one reading."""
    return np.concatenate(
        [
            np.asarray(p_DS_D, dtype=float).reshape(3),
            np.asarray(R_DS, dtype=float).reshape(9),
            [1.0 if button1 else 0.0, 1.0 if button2 else 0.0],
        ]
    )


class PortStylus:
    """Stands for "this arm's stylus comes over the operator station's ``{side}.stylus`` input"
    (``make_operator_station(styluses=...)``). Its latest reading is what the source last read.
    ``held_period_s``: the port changes only at whole multiples of it [s] (None: at any time)."""

    def __init__(self, held_period_s: float | None = None):
        self.reading = StylusSample(np.full(3, np.nan), np.eye(3), False, False)
        self.held_period_s = None if held_period_s is None else positive_finite(held_period_s, "held_period_s")

    def sample(self, t: float) -> StylusSample:
        return self.reading


_STAMP, _REJECTED = COMMAND_COLUMNS["command_stamp"].start, COMMAND_COLUMNS["rejected_samples"].start
# The carried HapticState in a block source's state: p_DZ_D (3), R_DZ (9), button1, button2, gripper,
# stamp, rejected.
_CARRIED_SIZE = 17


def _pack_carried(state: HapticState) -> np.ndarray:
    return np.concatenate(
        [state.p_DZ_D, np.ravel(state.R_DZ), [state.button1, state.button2, state.gripper, state.stamp, state.rejected]]
    )


def _unpack_carried(x: np.ndarray) -> HapticState:
    return HapticState(
        x[:3].copy(), x[3:12].reshape(3, 3).copy(), bool(x[12]), bool(x[13]), bool(x[14]), float(x[15]), int(x[16])
    )


def port_reading(port, context) -> np.ndarray:
    """The stylus port's reading; an unconnected port reads as no reading (rejected: the arm holds)."""
    return port.Eval(context) if port.HasValue(context) else np.full(STYLUS_PORT_SIZE, np.nan)


class PortStylusSource(HapticSource):
    """A HapticSource reading its stylus from the input port ``stylus`` (STYLUS_PORT_SIZE) at each
    device tick (module docstring; no ``frame_ticks``). An unconnected port reads as no reading
    (rejected: the arm holds). Other arguments as :class:`HapticSource`."""

    def __init__(self, stylus: PortStylus, **kwargs):
        if not isinstance(stylus, PortStylus):
            raise ConfigurationError(f"PortStylusSource needs a PortStylus, got {type(stylus).__name__}")
        self._port_stylus = stylus
        super().__init__(stylus, **kwargs)
        self._stylus_port = self.DeclareVectorInputPort("stylus", STYLUS_PORT_SIZE)
        # The last reading and 1 if it was accepted: a reading equal to an accepted last one gives the
        # same command with a new stamp (process_sample has no other effect then), without the arithmetic.
        self._last_index = self.DeclareDiscreteState(np.zeros(STYLUS_PORT_SIZE + 1))

    def _update_stylus(self, context, discrete_state):
        x = port_reading(self._stylus_port, context)
        last = context.get_discrete_state(self._last_index).get_value()
        if last[-1] == 1.0 and np.array_equal(x, last[:-1]):
            live = context.get_discrete_state(self._live_index).get_value().copy()
            live[COMMAND_COLUMNS["command_stamp"]] = context.get_time()
            discrete_state.get_mutable_vector(self._live_index).SetFromVector(live)
            return
        self._port_stylus.reading = StylusSample(
            x[:3].copy(), x[3:12].reshape(3, 3).copy(), bool(x[12] > 0.5), bool(x[13] > 0.5)
        )
        rejected = context.get_discrete_state(self._live_index).get_value()[COMMAND_COLUMNS["rejected_samples"]]
        super()._update_stylus(context, discrete_state)
        accepted = (
            discrete_state.get_vector(self._live_index).get_value()[COMMAND_COLUMNS["rejected_samples"]] == rejected
        )
        discrete_state.get_mutable_vector(self._last_index).SetFromVector(np.append(x, 1.0 if accepted[0] else 0.0))


class HeldPortStylusSource(HapticSourceBase):
    """A HapticSource reading its stylus from the input port ``stylus`` (STYLUS_PORT_SIZE) of a
    PortStylus with ``held_period_s``: in blocks of the ticks of one held period (module docstring),
    with no per-tick event; ``frame_ticks`` may be given. Other arguments as :class:`HapticSource`."""

    def __init__(self, stylus: PortStylus, **kwargs):
        if not (isinstance(stylus, PortStylus) and stylus.held_period_s is not None):
            raise ConfigurationError(f"HeldPortStylusSource needs a PortStylus with held_period_s, got {stylus!r}")
        super().__init__(stylus, **kwargs)
        held = stylus.held_period_s
        if not is_whole_multiple(held, self._period):
            raise ConfigurationError(
                f"PortStylus held_period_s = {held} s must be a whole number of device ticks ({self._period} s)"
            )
        self._block_ticks = round(held / self._period)
        # Blocks kept: the newest and enough older ones for a command frame reaching back from its last tick.
        self._kept_blocks = 1 + math.ceil(max(self._frame_ticks - 1, 0) / self._block_ticks)
        rows = self._kept_blocks * self._block_ticks * NUM_COMMAND_COLUMNS
        # [first tick of the newest block, the kept blocks' rows (oldest first), the carried state after them].
        state0 = np.concatenate([[-self._block_ticks], np.zeros(rows), _pack_carried(HapticState.initial())])
        self._blocks_index = self.DeclareDiscreteState(state0)
        self.DeclarePeriodicDiscreteUpdateEvent(held, 0.0, self._sample_block)
        self._declare_command_ports(
            self._block_row_at, {self.time_ticket(), self.discrete_state_ticket(self._blocks_index)}, frames=True
        )
        self._stylus_port = self.DeclareVectorInputPort("stylus", STYLUS_PORT_SIZE)

    def _block_rows(self, x: np.ndarray) -> np.ndarray:
        return x[1:-_CARRIED_SIZE].reshape(-1, NUM_COMMAND_COLUMNS)

    def _sample_block(self, context, discrete_state):
        """At the start of a held period: this period's ticks from the one reading they all see."""
        x = context.get_discrete_state(self._blocks_index).get_value()
        reading = port_reading(self._stylus_port, context)
        n = self._block_ticks
        first = round(context.get_time() / self._period)
        times = np.arange(first, first + n, dtype=float) * self._period
        # The first tick takes the edges (a press, a toggle); from the second on the same reading gives the
        # same row with the tick's stamp, or, rejected, one more rejected sample each tick.
        p, R, b1, b2 = reading[:3], reading[3:12].reshape(3, 3), reading[12] > 0.5, reading[13] > 0.5
        rows = np.empty((n, NUM_COMMAND_COLUMNS))
        rows[0], carried = process_sample(_unpack_carried(x[-_CARRIED_SIZE:]), times[0], p, R, b1, b2, self._params)
        if n > 1:
            rows[1:], carried = process_sample(carried, times[1], p, R, b1, b2, self._params)
            if carried.rejected > rows[0, _REJECTED]:
                rows[1:, _REJECTED] = rows[0, _REJECTED] + np.arange(1, n)
                carried = carried._replace(rejected=int(rows[-1, _REJECTED]))
            else:
                rows[1:, _STAMP] = times[1:]
                carried = carried._replace(stamp=float(times[-1]))
        y = discrete_state.get_mutable_value(self._blocks_index)
        kept = self._block_rows(x)
        y[0] = first
        self._block_rows(y)[:] = np.concatenate([kept[n:], rows])
        y[-_CARRIED_SIZE:] = _pack_carried(carried)

    def _rows_in_blocks(self, context, first: int, last: int) -> np.ndarray:
        x = context.get_discrete_state(self._blocks_index).get_value()
        oldest = int(x[0]) - (self._kept_blocks - 1) * self._block_ticks
        if first < oldest or last >= int(x[0]) + self._block_ticks:
            raise RuntimeError(
                f"{self.get_name()}: ticks {first} to {last} are outside the kept blocks "
                f"(from tick {oldest}, {self._kept_blocks} of {self._block_ticks})"
            )
        return self._block_rows(x)[first - oldest : last + 1 - oldest]

    def _block_row_at(self, context) -> np.ndarray:
        tick = self._last_tick_before(context.get_time())
        return np.zeros(NUM_COMMAND_COLUMNS) if tick < 0 else self._rows_in_blocks(context, tick, tick)[0]

    def _frame_rows(self, context, first: int, last: int) -> np.ndarray:
        return self._rows_in_blocks(context, first, last)
