"""One direction of the operator/robot link over a real socket: the drop-in for RateMismatchDelay.

:class:`SocketLink` has RateMismatchDelay's ports (``input`` -> ``output``, ``age``,
``delivered_count``, ``lost_count``, ``rejected_count``), so a station can use either. Where the
simulated link carries a vector from its input to its output inside one diagram, the socket link's
two ends may live in two processes:

- the *sending end* (given a ``sender`` endpoint) samples ``input`` at ``sender_rate_hz`` and sends it
  as one frame of the wire protocol (``docs/protocol.md``), its sequence number the tick count and its
  stamp the context time of the tick;
- the *receiving end* (given a ``receiver`` endpoint) polls at ``receiver_rate_hz`` and holds the
  newest valid value on ``output``.

One system may be both ends (``sender`` and ``receiver`` connected to each other over loopback: the
simulated link replaced by a real one inside one diagram), or either; an end without an endpoint
does nothing (an unconnected ``input`` is then never read).

Packing: ``kind="command"``: ``input``/``output`` are q_command (7) [rad], plus the gripper (0 open
.. 1 closed) as an eighth entry with ``with_gripper=True`` (a frame without a gripper command holds
the last one). ``kind="feedback"``: [q measured (7) rad, force_W (3) N, distance (1) m, contact (1)],
the station's feedback packet.

Counting:

- ``lost_count``: frames the sending end dropped on purpose (injected loss) or could not send (no
  peer connected, or a TCP backlog the peer does not drain).
- ``rejected_count``: samples the sending end refused to send (NaN, infinity, or out of the wire
  format's range) plus frames the receiving end's endpoint refused (malformed, duplicated, out of
  order, stale session) since the last receive tick; none of them reaches ``output``. If several
  links share one endpoint, a refused frame counts on whichever link polled first.
- ``delivered_count``: values accepted onto ``output``.

``age``: with ``age_reference="stamp"`` (default) the receiver's context time minus the delivered
frame's stamp, like RateMismatchDelay: meaningful when both ends run on one clock (one diagram, or
two simulators paced in real time from a common start); with ``"arrival"`` the time since the value
arrived on the receiver's own clock (the transport delay not included). Before the first delivery
it is the time since t = 0. A stale value's age keeps growing.

Faults for tests, reproducible: ``loss_probability`` and ``jitter_s`` use RateMismatchDelay's
:func:`~drake_baxter.systems.rate_mismatch_delay.packet_uniforms` of ``(seed, tick)``. A jittered
frame waits ``jitter_s * u`` and leaves at the first sender tick at or after that (so the jitter is
quantised to the sender period); frames overtaken this way are dropped by the receiver as out of
order.

The sockets are not part of the Context: run one simulation per SocketLink at a time, paced in real
time (``Simulator.set_target_realtime_rate(1)``) when the peer is another process.
"""

from __future__ import annotations

import math
import os

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_baxter.errors import ConfigurationError
from drake_baxter.network.protocol import (
    ArmCommand,
    ArmFeedback,
    CommandMessage,
    FeedbackMessage,
    ProtocolError,
    encode,
)
from drake_baxter.network.transport import Endpoint
from drake_baxter.robot.baxter_spec import check_side
from drake_baxter.systems.rate_mismatch_delay import TIME_TOLERANCE_S, packet_uniforms
from drake_baxter.validation import (
    choice,
    finite_real,
    finite_vector,
    nonnegative_finite,
    positive_finite,
    whole_number,
)

__all__ = ["SocketLink", "link_size"]

_MASK64 = (1 << 64) - 1
# Sender group header: tick count, lost, rejected.
_TICKS, _LOST, _REJECTED = range(3)
_SENDER_HEADER = 3
# Jitter queue row: due time, sequence, stamp, value.
_DUE, _SEQUENCE, _STAMP = range(3)
_ROW_HEADER = 3


def link_size(kind: str, with_gripper: bool = False) -> int:
    """Length of a link's vector [-]: 7 (+1 with the gripper) for commands, 12 for feedback."""
    choice(kind, ("command", "feedback"), "kind")
    return (8 if with_gripper else 7) if kind == "command" else 12


class SocketLink(LeafSystem):
    """One direction of the link over a socket endpoint; see the module docstring.

    .. pydrake_system::

        name: SocketLink
        input_ports:
        - input
        output_ports:
        - output
        - age
        - delivered_count
        - lost_count
        - rejected_count
    """

    def __init__(
        self,
        kind: str,
        side: str,
        *,
        sender: Endpoint | None = None,
        receiver: Endpoint | None = None,
        sender_rate_hz: float | None = None,
        receiver_rate_hz: float | None = None,
        with_gripper: bool = False,
        initial_value=None,
        offset_s: float = 0.0,
        loss_probability: float = 0.0,
        jitter_s: float = 0.0,
        seed: int = 0,
        age_reference: str = "stamp",
    ):
        """
        Args:
            kind: "command" (operator -> robot) or "feedback" (robot -> operator).
            side: "right" or "left": the arm entry this link sends and takes.
            sender: endpoint of the sending end, or None.
            receiver: endpoint of the receiving end, or None (at least one of the two).
            sender_rate_hz: sending rate [Hz], needed with ``sender``.
            receiver_rate_hz: polling rate [Hz], needed with ``receiver``.
            with_gripper: command links only: an eighth entry carries the gripper command.
            initial_value: ``output`` before the first delivery (finite); zeros by default.
            offset_s: phase of the receiver's ticks [s], >= 0.
            loss_probability: injected loss at the sending end [-], in [0, 1).
            jitter_s: injected extra delay at the sending end, uniform in [0, jitter_s) [s].
            seed: non-negative integer for the loss and jitter draws.
            age_reference: "stamp" or "arrival" (see the module docstring).
        """
        super().__init__()
        self._kind = choice(kind, ("command", "feedback"), "kind")
        self._side = check_side(side)
        if with_gripper and kind != "command":
            raise ConfigurationError("with_gripper is for command links only")
        self._with_gripper = bool(with_gripper)
        size = link_size(kind, self._with_gripper)
        if sender is None and receiver is None:
            raise ConfigurationError("a SocketLink needs a sender endpoint, a receiver endpoint, or both")
        for name, endpoint in (("sender", sender), ("receiver", receiver)):
            if endpoint is not None and not isinstance(endpoint, Endpoint):
                raise ConfigurationError(f"{name} must be a drake_baxter.network.transport Endpoint, got {endpoint!r}")
        self._sender, self._receiver = sender, receiver
        if sender is not None:
            if sender_rate_hz is None:
                raise ConfigurationError("sender_rate_hz is needed with a sender endpoint")
            self._sender_period_s = 1.0 / positive_finite(sender_rate_hz, "sender_rate_hz")
        if receiver is not None:
            if receiver_rate_hz is None:
                raise ConfigurationError("receiver_rate_hz is needed with a receiver endpoint")
            self._receiver_period_s = 1.0 / positive_finite(receiver_rate_hz, "receiver_rate_hz")
        offset_s = nonnegative_finite(offset_s, "offset_s")
        loss = finite_real(loss_probability, "loss_probability")
        if not 0.0 <= loss < 1.0:
            raise ConfigurationError(f"loss_probability must be in [0, 1), got {loss!r}")
        self._loss_probability = loss
        self._jitter_s = nonnegative_finite(jitter_s, "jitter_s")
        self._seed = whole_number(seed, "seed", minimum=0, maximum=_MASK64)
        self._age_reference = choice(age_reference, ("stamp", "arrival"), "age_reference")
        initial = np.zeros(size) if initial_value is None else finite_vector(initial_value, "initial_value", size)
        self._size = size
        self._session = 0

        # Receiver group: value, delivered stamp, arrival time, delivered count, rejected count, and
        # the endpoint's reject total already counted.
        self._stamp_index, self._arrival_index = size, size + 1
        self._delivered_index, self._rejected_index, self._seen_index = size + 2, size + 3, size + 4
        self._receiver_group = self.DeclareDiscreteState(np.concatenate([initial, [-np.inf, -np.inf, 0, 0, 0]]))
        # Sender group: ticks, lost, rejected, then the jitter queue (due = +inf marks a free row).
        self._capacity = (
            int(math.ceil(self._jitter_s / self._sender_period_s)) + 2
            if sender is not None and self._jitter_s > 0.0
            else 0
        )
        self._row_width = _ROW_HEADER + size
        queue = np.zeros((self._capacity, self._row_width))
        queue[:, _DUE] = np.inf
        self._sender_group = self.DeclareDiscreteState(np.concatenate([np.zeros(_SENDER_HEADER), queue.reshape(-1)]))

        self._input_port = self.DeclareVectorInputPort("input", size)
        receiver_ticket = self.discrete_state_ticket(self._receiver_group)
        sender_ticket = self.discrete_state_ticket(self._sender_group)
        self.DeclareVectorOutputPort(
            "output", BasicVector(size), self._calc_output, prerequisites_of_calc={receiver_ticket}
        )
        self.DeclareVectorOutputPort(
            "age", 1, self._calc_age, prerequisites_of_calc={receiver_ticket, self.time_ticket()}
        )
        self.DeclareVectorOutputPort(
            "delivered_count", 1, self._calc_delivered_count, prerequisites_of_calc={receiver_ticket}
        )
        self.DeclareVectorOutputPort("lost_count", 1, self._calc_lost_count, prerequisites_of_calc={sender_ticket})
        self.DeclareVectorOutputPort(
            "rejected_count", 1, self._calc_rejected_count, prerequisites_of_calc={sender_ticket, receiver_ticket}
        )
        if sender is not None:
            self.DeclarePeriodicDiscreteUpdateEvent(self._sender_period_s, 0.0, self._send)
        if receiver is not None:
            self.DeclarePeriodicDiscreteUpdateEvent(self._receiver_period_s, offset_s, self._receive)

    @property
    def size(self) -> int:
        """Length of ``input`` and ``output`` [-]."""
        return self._size

    @property
    def session(self) -> int:
        """The sending end's current session id (0 before its first tick)."""
        return self._session

    # -- sending end -------------------------------------------------------------------------

    def _message(self, value: np.ndarray, sequence: int, stamp: float):
        """The frame's message for one sample; ProtocolError if the wire format cannot carry it."""
        if self._kind == "command":
            gripper = float(value[7]) if self._with_gripper else None
            arm = ArmCommand(value[:7], gripper)
            return CommandMessage(sequence=sequence, stamp=stamp, arms={self._side: arm}, session=self._session)
        arm = ArmFeedback(value[:7], value[7:10], float(value[10]), float(value[11]))
        return FeedbackMessage(sequence=sequence, stamp=stamp, arms={self._side: arm}, session=self._session)

    def _send(self, context, discrete_state):
        sender = discrete_state.get_mutable_value(self._sender_group)
        now = context.get_time()
        tick = int(sender[_TICKS])
        sender[_TICKS] += 1.0
        if tick == 0:
            # A new run counts its ticks from 0 again: a new session id tells the receiver so.
            self._session = int.from_bytes(os.urandom(4), "little") or 1
        value = np.array(self._input_port.Eval(context), dtype=float)
        try:
            frame = encode(self._message(value, tick, max(now, 0.0)))
        except ProtocolError:
            sender[_REJECTED] += 1.0
            return
        if self._loss_probability > 0.0 or self._jitter_s > 0.0:
            loss_draw, jitter_draw = packet_uniforms(self._seed, tick)
            if loss_draw < self._loss_probability:
                sender[_LOST] += 1.0
                return
            if self._jitter_s > 0.0:
                self._release(sender, now, (now + self._jitter_s * jitter_draw, tick, now, value))
                return
        if not self._sender.send(frame):
            sender[_LOST] += 1.0

    def _release(self, sender: np.ndarray, now: float, packet) -> None:
        """Queues the jittered packet, then sends every queued one that is due, earliest first."""
        queue = sender[_SENDER_HEADER:].reshape(self._capacity, self._row_width)
        due, sequence, stamp, value = packet
        free = int(np.argmax(queue[:, _DUE] == np.inf))
        queue[free, :_ROW_HEADER] = (due, sequence, stamp)
        queue[free, _ROW_HEADER:] = value
        while True:
            index = int(np.argmin(queue[:, _DUE]))
            if not queue[index, _DUE] <= now + TIME_TOLERANCE_S:
                return
            row = queue[index]
            frame = encode(self._message(row[_ROW_HEADER:], int(row[_SEQUENCE]), float(row[_STAMP])))
            row[_DUE] = np.inf
            if not self._sender.send(frame):
                sender[_LOST] += 1.0

    # -- receiving end -----------------------------------------------------------------------

    def _receive(self, context, discrete_state):
        receiver = discrete_state.get_mutable_value(self._receiver_group)
        messages = self._receiver.poll(self._kind, self._side)
        rejected_total = self._receiver.stats.rejected
        receiver[self._rejected_index] += max(0.0, rejected_total - receiver[self._seen_index])
        receiver[self._seen_index] = rejected_total
        if not messages:
            return
        message = messages[-1]  # the endpoint's filter let only ever-newer ones through
        arm = message.arms[self._side]
        if self._kind == "command":
            receiver[:7] = arm.q
            if self._with_gripper:
                # A gripper command is an event: one in an overtaken frame still counts.
                grippers = [m.arms[self._side].gripper for m in messages if m.arms[self._side].gripper is not None]
                if grippers:
                    receiver[7] = grippers[-1]
        else:
            receiver[: self._size] = np.concatenate([arm.q, arm.force_W, [arm.distance, float(arm.contact)]])
        receiver[self._stamp_index] = message.stamp
        receiver[self._arrival_index] = context.get_time()
        receiver[self._delivered_index] += 1.0

    # -- outputs -----------------------------------------------------------------------------

    def _calc_output(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._receiver_group).get_value()[: self._size])

    def _calc_age(self, context, output):
        state = context.get_discrete_state(self._receiver_group).get_value()
        reference = state[self._stamp_index if self._age_reference == "stamp" else self._arrival_index]
        now = context.get_time()
        output.SetAtIndex(0, now - reference if reference > -np.inf else now)

    def _calc_delivered_count(self, context, output):
        output.SetAtIndex(0, context.get_discrete_state(self._receiver_group).get_value()[self._delivered_index])

    def _calc_lost_count(self, context, output):
        output.SetAtIndex(0, context.get_discrete_state(self._sender_group).get_value()[_LOST])

    def _calc_rejected_count(self, context, output):
        sent = context.get_discrete_state(self._sender_group).get_value()[_REJECTED]
        received = context.get_discrete_state(self._receiver_group).get_value()[self._rejected_index]
        output.SetAtIndex(0, sent + received)
