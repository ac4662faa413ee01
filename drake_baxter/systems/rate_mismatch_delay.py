"""A network link between two sampled clocks: transport delay, jitter, loss, hold.

The thesis linked the operator side (Phantom Omni, planner) and the robot side (Baxter)
over TCP/IP: joint commands go to the robot, measured joint angles and force-feedback
vectors come back. :class:`RateMismatchDelay` models one direction of that link; use
two instances for the loop.

The model (the maths lives in plain functions below; the LeafSystem owns ports, state
and rates):

- Sender clock: ticks at ``t_n = n / sender_rate_hz``. Each tick samples the input and
  sends packet ``n`` = (value, send time ``t_n``). A non-finite sample is not sent
  (counted in ``rejected_count``). A finite one is lost with probability
  ``loss_probability`` (counted in ``lost_count``), otherwise it arrives at
  ``t_n + delay_s + jitter_s * u_n``, with ``u_n`` uniform in [0, 1): the jitter is
  uniform in [0, jitter_s). The loss and jitter draws of packet ``n`` are a pure
  function of ``(seed, n)`` (:func:`packet_uniforms`, a SplitMix64 hash), so results
  do not depend on evaluation order or on how often Drake evaluates anything.
- Receiver clock: ticks at ``offset_s + m / receiver_rate_hz``. Each tick delivers the
  newest packet (by send time) that has arrived, was sent strictly before this tick,
  and is newer than the last delivered one. Packets overtaken by a newer one are
  dropped (no reordering). With nothing new, the output holds (packet loss = hold).
- The output is a zero-order hold of the delivered value: a pure function of discrete
  state, so the system has no direct feedthrough and breaks algebraic loops.

Event ordering and latency. A packet is never delivered at the tick it was sent, even
with zero delay: Drake applies simultaneous discrete updates from the pre-update state,
and the receiver also refuses packets sent within ``TIME_TOLERANCE_S`` of its tick, so
the result is the same whether Drake treats two nearly equal tick times as simultaneous
or as two steps a few ulps apart (sends fire ``LINK_SHIFT_S`` before the nominal tick and
deliveries after it, or the other way round with ``send_after_tick`` / ``deliver_before_tick``, the
planner's ends under ``planner.link_phase: same_tick``). Consequences:

- Equal rates (period ``T``), no jitter, no loss, zero offset: the sample sent at
  ``t_k`` is the output on ``[t_{k+L}, t_{k+L+1})`` with ``L = max(1, ceil(delay_s / T))``.
  Zero delay is a ``ZeroOrderHold`` followed by one sample of ``DiscreteTimeDelay``
  (exactly one period of latency); a delay of ``k T`` is exactly ``k`` samples.
- At a delivery tick ``r`` the delivered packet's age is in
  ``[delay_s, delay_s + jitter_s + 1 / sender_rate_hz]`` (no loss); it then grows for up
  to one receiver period while the output holds.
- Arrival times are compared with a tolerance of ``TIME_TOLERANCE_S`` [s], so a delay
  that is a whole number of periods is not pushed a tick later by rounding.

State. Three discrete groups (numeric state is copied cheaply, no Python objects per
event): the delivered value ``(size)``, the receiver group ``[delivered_send_time, delivered_count]``
and the sender group ``[tick_count, stored_count, lost_count, rejected_count, ring]``,
where the ring holds the last :func:`ring_capacity` sent packets as rows
``[send_time, arrival_time, value (size)]``. Each event handler writes only its own
group (the receiver the first two), so the two handlers commute when they fire together. The ring of
``ceil((delay_s + jitter_s) sender_rate_hz) + 2`` rows is enough: the oldest row was
sent at least ``delay_s + jitter_s`` before any receiver tick that can still see it,
so it has already arrived and every packet older than it is superseded. The ring is
scanned each receiver tick and copied each event, so very long delays at high sender
rates cost memory bandwidth (10 ms at 2 kHz is 22 rows).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_baxter.errors import ConfigurationError
from drake_baxter.systems.tick_order import LINK_SHIFT_S
from drake_baxter.validation import finite_real, nonnegative_finite, positive_finite, whole_number

__all__ = [
    "TIME_TOLERANCE_S",
    "link_event_schedule",
    "RateMismatchDelay",
    "packet_uniforms",
    "ring_capacity",
    "select_delivery",
    "splitmix64",
]

#: Two event times closer than this are the same instant [s] (far below a 2 kHz period).
TIME_TOLERANCE_S = 1e-9

_MASK64 = (1 << 64) - 1
_TWO_POW_MINUS_53 = 2.0**-53

# Sender group header: tick count, stored (sent and not lost) count, lost, rejected.
_TICKS, _STORED, _LOST, _REJECTED = range(4)
_SENDER_HEADER = 4
# Ring row layout: send time, arrival time, then the value.
_SEND, _ARRIVAL = 0, 1
_ROW_HEADER = 2


def splitmix64(x: int) -> int:
    """One SplitMix64 step (Steele, Lea, Flood 2014) from state ``x``: a 64-bit hash.

    ``splitmix64(0) == 0xE220A8397B1DCDAF``, the generator's first output from state 0.
    """
    z = (x + 0x9E3779B97F4A7C15) & _MASK64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK64
    return z ^ (z >> 31)


def packet_uniforms(seed: int, packet_index: int) -> tuple[float, float]:
    """The (loss, jitter) uniforms in [0, 1) of packet ``packet_index`` for ``seed``.

    A counter-based draw: a pure function of its arguments (53-bit floats from
    SplitMix64 hashes of the seed and of ``2 n`` and ``2 n + 1``), so each packet's fate
    does not depend on which other packets were drawn or in what order.
    """
    key = splitmix64(seed & _MASK64)
    counter = 2 * packet_index
    loss = splitmix64(key ^ splitmix64(counter & _MASK64))
    jitter = splitmix64(key ^ splitmix64((counter + 1) & _MASK64))
    return (loss >> 11) * _TWO_POW_MINUS_53, (jitter >> 11) * _TWO_POW_MINUS_53


def ring_capacity(delay_s: float, jitter_s: float, sender_rate_hz: float) -> int:
    """Rows of packet buffer needed: ``ceil((delay_s + jitter_s) sender_rate_hz) + 2`` [-]."""
    return int(math.ceil((delay_s + jitter_s) * sender_rate_hz)) + 2


def select_delivery(
    send_times: np.ndarray,
    arrival_times: np.ndarray,
    last_send_time: float,
    now: float,
    tolerance: float = TIME_TOLERANCE_S,
) -> int:
    """Index of the packet to deliver at receiver time ``now`` [s], or -1 for none.

    Eligible: arrived (``arrival <= now + tolerance``), sent strictly before this tick
    (``send < now - tolerance``) and newer than the last delivered packet
    (``send > last_send_time``). Among those, the newest by send time wins. Empty slots
    carry send time -inf and arrival +inf, so they are never eligible.
    """
    eligible = (arrival_times <= now + tolerance) & (send_times < now - tolerance) & (send_times > last_send_time)
    if not eligible.any():
        return -1
    return int(np.argmax(np.where(eligible, send_times, -np.inf)))


def link_event_schedule(
    T_s: float,
    T_r: float,
    offset: float,
    delay_s: float,
    jitter_s: float,
    loss_probability: float,
    every_tick: bool = False,
) -> tuple[tuple[float, float], tuple[float, float]]:
    """(period, offset) [s] of a link's send and receive events at their nominal times, for sender
    period ``T_s``, receiver period ``T_r`` and receiver phase ``offset``.

    Without jitter the ticks that cannot change the output are not scheduled (each
    Python event costs tens of microseconds, and links run at up to 2 kHz):

    - a receiver faster than the sender by a whole factor only ticks where a packet
      can first be delivered (a packet arrives exactly ``delay_s`` after its send tick);
    - a sender faster than the receiver by a whole factor, with no loss, only sends the
      packets a receiver tick will deliver (the newest sent ``delay_s`` or more, and
      strictly, before that tick); the others would be overtaken. A non-finite sample
      at a sent tick is then followed by the previous *sent* sample, not the previous
      sender tick.

    The delivered values, send times and ages are the same as with every tick, for the
    piecewise-constant inputs of a diagram (ticks run ``LINK_SHIFT_S`` off their nominal
    times, so a continuous-time input is read 1 us early).
    """
    sender, receiver = (T_s, 0.0), (T_r, offset)
    if jitter_s > 0.0 or every_tick:
        return sender, receiver
    tol = TIME_TOLERANCE_S
    ratio = T_r / T_s
    if (
        ratio > 1.5
        and abs(ratio - round(ratio)) < 1e-9 * ratio
        and loss_probability == 0.0
        and abs(offset / T_s - round(offset / T_s)) < 1e-9
    ):
        lag = T_s * max(1, math.ceil((delay_s - tol) / T_s))
        return (T_r, (offset - lag) % T_r), receiver
    ratio = T_s / T_r
    if ratio > 1.5 and abs(ratio - round(ratio)) < 1e-9 * ratio:
        first = offset + T_r * max(0, math.ceil((max(delay_s, tol) - tol - offset) / T_r))
        if first <= tol:  # never in the tick the packet was sent
            first += T_r
        return sender, (T_s, first)
    return sender, receiver


class RateMismatchDelay(LeafSystem):
    """One direction of a network link between a sender clock and a receiver clock.

    See the module docstring for the model, the event ordering and the latency.

    .. pydrake_system::

        name: RateMismatchDelay
        input_ports:
        - input
        output_ports:
        - output
        - age
        - delivered_count
        - lost_count
        - rejected_count

    Ports:

    - ``input`` (size): the signal to send, sampled at the sender rate.
    - ``output`` (size): the last delivered value (``initial_value`` before the first
      delivery), held between receiver ticks.
    - ``age`` (1): time since the delivered value was sent [s], growing between receiver
      ticks; before the first delivery, the time since t = 0. A stale-data detector.
    - ``delivered_count``, ``lost_count``, ``rejected_count`` (1 each): packets delivered
      by the receiver, lost in transit, and samples not sent because they were not
      finite [-].
    """

    def __init__(
        self,
        size: int,
        *,
        sender_rate_hz: float,
        receiver_rate_hz: float,
        delay_s: float = 0.0,
        jitter_s: float = 0.0,
        loss_probability: float = 0.0,
        seed: int = 0,
        initial_value=None,
        offset_s: float = 0.0,
        every_tick: bool = False,
        send_after_tick: bool = False,
        deliver_before_tick: bool = False,
    ):
        """
        Args:
            size: length of the transported vector [-], >= 1.
            sender_rate_hz: sender tick rate [Hz], finite and > 0.
            receiver_rate_hz: receiver tick rate [Hz], finite and > 0.
            delay_s: fixed transport delay [s], >= 0.
            jitter_s: width of the extra uniform delay in [0, jitter_s) [s], >= 0.
            loss_probability: probability that a sent packet is lost [-], in [0, 1).
            seed: non-negative integer seeding the loss and jitter draws.
            initial_value: output before the first delivery (size finite numbers);
                zeros by default.
            offset_s: phase of the receiver clock [s], >= 0: the receiver ticks at
                ``offset_s + m / receiver_rate_hz``, the sender at
                ``n / sender_rate_hz``.
            every_tick: schedule every sender and receiver tick, even those that cannot
                change the output (see ``event_schedule``); for checks and debugging.
            send_after_tick, deliver_before_tick: send ``LINK_SHIFT_S`` after the nominal tick
                (what a system ticking then computed) instead of before it; deliver
                ``LINK_SHIFT_S`` before it (a system ticking then uses it) instead of after
                (the planner's ends under ``planner.link_phase: same_tick``, tick_order).
        """
        super().__init__()
        size = whole_number(size, "size", minimum=1, maximum=_MASK64)
        self._sender_period_s = 1.0 / positive_finite(sender_rate_hz, "sender_rate_hz")
        self._receiver_period_s = 1.0 / positive_finite(receiver_rate_hz, "receiver_rate_hz")
        self._delay_s = nonnegative_finite(delay_s, "delay_s")
        self._jitter_s = nonnegative_finite(jitter_s, "jitter_s")
        loss = finite_real(loss_probability, "loss_probability")
        if not 0.0 <= loss < 1.0:
            raise ConfigurationError(f"loss_probability must be in [0, 1), got {loss!r}")
        self._loss_probability = loss
        self._seed = whole_number(seed, "seed", minimum=0, maximum=_MASK64)
        self._offset_s = nonnegative_finite(offset_s, "offset_s")
        self._every_tick = bool(every_tick)
        # Each handler's event time minus its nominal time [s].
        self._send_shift_s = LINK_SHIFT_S if send_after_tick else -LINK_SHIFT_S
        self._receive_shift_s = -LINK_SHIFT_S if deliver_before_tick else LINK_SHIFT_S
        if initial_value is None:
            initial = np.zeros(size)
        else:
            try:
                initial = np.array(initial_value, dtype=float).reshape(-1)
            except (TypeError, ValueError) as error:
                raise ConfigurationError(f"initial_value must be {size} finite numbers: {error}") from None
            if initial.shape != (size,) or not np.all(np.isfinite(initial)):
                raise ConfigurationError(f"initial_value must be {size} finite numbers, got {initial_value!r}")

        self._size = size
        self._capacity = ring_capacity(self._delay_s, self._jitter_s, 1.0 / self._sender_period_s)
        self._row_width = _ROW_HEADER + size
        # Draws are skipped when they cannot change anything.
        self._random = loss > 0.0 or self._jitter_s > 0.0

        receiver = np.array([-np.inf, 0.0])  # [delivered send time, delivered count]
        ring = np.zeros((self._capacity, self._row_width))
        ring[:, _SEND] = -np.inf
        ring[:, _ARRIVAL] = np.inf
        sender = np.concatenate([np.zeros(_SENDER_HEADER), ring.reshape(-1)])
        self._value_group = self.DeclareDiscreteState(initial)  # its own group: a state output port
        self._receiver_group = self.DeclareDiscreteState(receiver)
        self._sender_group = self.DeclareDiscreteState(sender)
        self._delivered_send_time = 0
        self._delivered_count = 1

        self._input_port = self.DeclareVectorInputPort("input", size)
        receiver_ticket = self.discrete_state_ticket(self._receiver_group)
        sender_ticket = self.discrete_state_ticket(self._sender_group)
        self._output_port = self.DeclareStateOutputPort("output", self._value_group)
        self._age_port = self.DeclareVectorOutputPort(
            "age", 1, self._calc_age, prerequisites_of_calc={receiver_ticket, self.time_ticket()}
        )
        self._delivered_count_port = self.DeclareVectorOutputPort(
            "delivered_count", 1, self._calc_delivered_count, prerequisites_of_calc={receiver_ticket}
        )
        self._lost_count_port = self.DeclareVectorOutputPort(
            "lost_count", 1, self._calc_lost_count, prerequisites_of_calc={sender_ticket}
        )
        self._rejected_count_port = self.DeclareVectorOutputPort(
            "rejected_count", 1, self._calc_rejected_count, prerequisites_of_calc={sender_ticket}
        )

        # Sends fire LINK_SHIFT_S before their nominal times and receptions LINK_SHIFT_S after
        # (by default), so that whatever ticks at a nominal time (another schedule's tick may be
        # a few ulps off it) is read before it by a send and sees the value before a delivery;
        # the handlers use the nominal time.
        (send_period, send_offset), (receive_period, receive_offset) = self.event_schedule()
        if send_offset < TIME_TOLERANCE_S and not send_after_tick:  # the nominal t = 0 send cannot run early
            self.DeclareInitializationDiscreteUpdateEvent(self._send_at_start)
        self.DeclarePeriodicDiscreteUpdateEvent(
            send_period, (send_offset + self._send_shift_s) % send_period, self._send
        )
        # A delivery at nominal 0 could deliver nothing (nothing is sent before 0): the modulo drops it.
        self.DeclarePeriodicDiscreteUpdateEvent(
            receive_period,
            (receive_offset + self._receive_shift_s) % receive_period
            if deliver_before_tick
            else receive_offset + self._receive_shift_s,
            self._receive,
        )

    def event_schedule(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """(period, offset) of the sender and receiver events at their nominal times
        (:func:`link_event_schedule`; sends fire ``LINK_SHIFT_S`` early, receptions late, unless
        ``send_after_tick`` / ``deliver_before_tick``)."""
        return link_event_schedule(
            self._sender_period_s,
            self._receiver_period_s,
            self._offset_s,
            self._delay_s,
            self._jitter_s,
            self._loss_probability,
            self._every_tick,
        )

    @property
    def sender_period_s(self) -> float:
        """Sender tick period [s]."""
        return self._sender_period_s

    @property
    def receiver_period_s(self) -> float:
        """Receiver tick period [s]."""
        return self._receiver_period_s

    @property
    def capacity(self) -> int:
        """Packets the ring buffer holds [-]."""
        return self._capacity

    def _ring(self, sender_state: np.ndarray) -> np.ndarray:
        return sender_state[_SENDER_HEADER:].reshape(self._capacity, self._row_width)

    def _send(self, context, discrete_state):
        self._send_at(context, discrete_state, context.get_time() - self._send_shift_s)

    def _send_at_start(self, context, discrete_state):
        self._send_at(context, discrete_state, context.get_time())  # t = 0 exactly

    def _send_at(self, context, discrete_state, now: float):
        """Sends the input sampled now as the packet of the nominal sender tick ``now`` [s]."""
        sender = discrete_state.get_mutable_value(self._sender_group)
        packet_index = int(sender[_TICKS])
        sender[_TICKS] += 1.0
        value = self._input_port.Eval(context)
        if not np.all(np.isfinite(value)):
            sender[_REJECTED] += 1.0
            return
        transport_delay = self._delay_s
        if self._random:
            loss_draw, jitter_draw = packet_uniforms(self._seed, packet_index)
            if loss_draw < self._loss_probability:
                sender[_LOST] += 1.0
                return
            transport_delay += self._jitter_s * jitter_draw
        row = self._ring(sender)[int(sender[_STORED]) % self._capacity]
        sender[_STORED] += 1.0
        row[_SEND] = now
        row[_ARRIVAL] = now + transport_delay
        row[_ROW_HEADER:] = value

    def _receive(self, context, discrete_state):
        # The ring is read from the context (pre-update), never from discrete_state, so
        # a packet sent at this same tick is not visible whatever the handler order.
        ring = self._ring(context.get_discrete_state(self._sender_group).get_value())
        receiver = discrete_state.get_mutable_value(self._receiver_group)
        index = select_delivery(
            ring[:, _SEND],
            ring[:, _ARRIVAL],
            receiver[self._delivered_send_time],
            context.get_time() - self._receive_shift_s,
        )
        if index < 0:
            return
        discrete_state.get_mutable_vector(self._value_group).SetFromVector(ring[index, _ROW_HEADER:])
        receiver[self._delivered_send_time] = ring[index, _SEND]
        receiver[self._delivered_count] += 1.0

    def _calc_age(self, context, output):
        send_time = context.get_discrete_state(self._receiver_group).get_value()[self._delivered_send_time]
        now = context.get_time()
        output.SetAtIndex(0, now - send_time if send_time > -np.inf else now)

    def _calc_delivered_count(self, context, output):
        output.SetAtIndex(0, context.get_discrete_state(self._receiver_group).get_value()[self._delivered_count])

    def _calc_lost_count(self, context, output):
        output.SetAtIndex(0, context.get_discrete_state(self._sender_group).get_value()[_LOST])

    def _calc_rejected_count(self, context, output):
        output.SetAtIndex(0, context.get_discrete_state(self._sender_group).get_value()[_REJECTED])
