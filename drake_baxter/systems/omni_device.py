"""The Omni with its stylus and the operator's hand as a body the rendered force moves (scenario ``omni.device_model``).

:class:`HapticSource` reads a stylus that goes where its script says, so the force it renders never
moves it. :class:`OmniDeviceSource` is a HapticSource whose stylus tip is the lumped device + hand of
:mod:`drake_baxter.numerics.haptic_device` (the force-feedback study's model, its default assumed
values), one independent axis per axis of the device frame D: the script is where the *hand* wants
the tip (the hand's set-point, dragging the tip through the hand's spring and damper), and the
rendered force pushes the tip. Orientation and buttons come from the script.

Order at a device tick ``t``: HapticSource samples the tip at ``x(t)`` and renders the force of
``t``; then (``DEVICE_SHIFT_S`` later, after both) the tip moves exactly over ``[t, t + dt]`` with
that force and the set-point's own motion over the tick held. That is the study's loop, tick for
tick (``drake_baxter.analysis.force_feedback_stability``).

:class:`PortDeviceSource` is the same device for an operator that is a system of the diagram (the
simulated operator of ``drake-baxter task``): its stylus port is where its hand wants the tip. Only
the port's past is known, so the set-point is held over each tick (its velocity in the tick's step is
0: the operator's 100 Hz staircase drags the tip through the hand's spring and damper).
"""

from __future__ import annotations

import numpy as np

from drake_baxter.devices.stylus import StylusSample
from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.haptic_device import DeviceParams, discrete_device, held_stylus
from drake_baxter.systems.haptic_source import HapticSource
from drake_baxter.systems.stylus_port import STYLUS_PORT_SIZE, PortStylus, port_reading
from drake_baxter.systems.tick_order import COMMIT_SHIFT_S

__all__ = ["DEVICE_SHIFT_S", "HandSetpoint", "OmniDeviceSource", "PortDeviceSource"]

#: The tip moves this long after the device tick [s]: after the tick's sample and force update.
DEVICE_SHIFT_S = COMMIT_SHIFT_S / 2


class HandSetpoint:
    """A stylus script read as the hand's set-point: ``sample(t)`` only (the tip is not known in
    advance, so the diagram samples it tick by tick), and ``setpoint(t)``, the scripted tip [m]."""

    def __init__(self, script):
        if not callable(getattr(script, "sample", None)):
            raise ConfigurationError(f"a hand set-point needs a stylus script, got {type(script).__name__}")
        self._script = script

    def sample(self, t: float) -> StylusSample:
        return self._script.sample(t)

    def setpoint(self, t: float) -> np.ndarray:
        return np.asarray(self._script.sample(t).p_DS_D, dtype=float)


class _TipReading:
    """The stylus HapticSource samples: the script's orientation and buttons at the tip the device holds."""

    def __init__(self, hand: HandSetpoint):
        self.hand, self.tip = hand, np.zeros(3)

    def sample(self, t: float) -> StylusSample:
        script = self.hand.sample(t)
        return StylusSample(self.tip, script.R_DS, script.button1, script.button2)


class _DeviceSource(HapticSource):
    """What both device sources share: the stylus + hand model, its tip state ``[x, x', x_h]`` per axis of
    D, moved at ``DEVICE_SHIFT_S`` after each tick (``_move_tip``), and the output ``p_DS_D``."""

    def _declare_device(self, device: DeviceParams | None, tip0: np.ndarray) -> None:
        self._device = held_stylus() if device is None else device
        self._step = discrete_device(self._device, self.period)
        self._tip = self.DeclareDiscreteState(tip0)  # rows x, x', x_h
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, DEVICE_SHIFT_S, self._move_tip)
        self.DeclareVectorOutputPort("p_DS_D", 3, self._calc_tip, prerequisites_of_calc={self.xd_ticket()})

    @property
    def device(self) -> DeviceParams:
        """The stylus + hand model."""
        return self._device

    def _calc_tip(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._tip).get_value()[:3])

    def _step_tip(self, context, discrete_state, z, setpoint, setpoint_velocity) -> None:
        """One tick of the tip from ``z`` (3 x 3: rows x, x', x_h) with the set-point at ``setpoint`` moving
        at ``setpoint_velocity`` and the force rendered at the tick (just before)."""
        force = self.GetOutputPort("rendered_force").Eval(context)
        u = np.stack([force, setpoint_velocity, np.zeros(3)])
        z_next = self._step.Ad @ np.stack([z[0], z[1], setpoint]) + self._step.Bd @ u
        discrete_state.get_mutable_vector(self._tip).SetFromVector(z_next.reshape(-1))


class OmniDeviceSource(_DeviceSource):
    """A HapticSource whose stylus tip is moved by the force it renders (see the module docstring).

    Extra output ``p_DS_D`` (3): the tip in D [m]. Extra state: per axis of D, ``[x, x', x_h]``.
    Other arguments as :class:`HapticSource` (the per-tick path: no ``frame_ticks``).
    """

    def __init__(self, hand: HandSetpoint, *, device: DeviceParams | None = None, **kwargs):
        if not isinstance(hand, HandSetpoint):
            raise ConfigurationError(f"OmniDeviceSource needs a HandSetpoint, got {type(hand).__name__}")
        self._reading = _TipReading(hand)
        super().__init__(self._reading, **kwargs)
        p0 = hand.setpoint(0.0)
        if not np.all(np.isfinite(p0)):
            raise ConfigurationError(f"OmniDeviceSource: the stylus script starts at {p0!r}")
        self._declare_device(device, np.stack([p0, np.zeros(3), p0]).reshape(-1))

    def _update_stylus(self, context, discrete_state):
        self._reading.tip = context.get_discrete_state(self._tip).get_value()[:3].copy()
        super()._update_stylus(context, discrete_state)

    def _move_tip(self, context, discrete_state):
        t = context.get_time() - DEVICE_SHIFT_S  # the device tick
        z = context.get_discrete_state(self._tip).get_value().reshape(3, 3)  # rows x, x', x_h; a column per axis
        hand = self._reading.hand
        start, end = hand.setpoint(t), hand.setpoint(t + self.period)  # as scripted, not integrated
        self._step_tip(context, discrete_state, z, start, (end - start) / self.period)


class _PortTip:
    """The stylus HapticSource samples: the port's orientation and buttons at the tip the device holds."""

    def __init__(self):
        self.reading = StylusSample(np.full(3, np.nan), np.eye(3), False, False)

    def sample(self, t: float) -> StylusSample:
        return self.reading


class PortDeviceSource(_DeviceSource):
    """A HapticSource whose input port ``stylus`` (STYLUS_PORT_SIZE, as PortStylusSource's) is the hand's
    set-point and whose tip the rendered force moves (the module docstring: OmniDeviceSource's model
    and order, the set-point held over each tick). Until the port's first finite position the tip is
    not known (the reading is rejected: the arm holds); there it starts at rest at that position.

    Extra output ``p_DS_D`` (3): the tip in D [m] (NaN before). Extra state: per axis of D,
    ``[x, x', x_h]``. ``stylus``: the PortStylus of the station's ``{side}.stylus`` input; other arguments
    as :class:`HapticSource`.
    """

    def __init__(self, stylus: PortStylus, *, device: DeviceParams | None = None, **kwargs):
        if not isinstance(stylus, PortStylus):
            raise ConfigurationError(f"PortDeviceSource needs a PortStylus, got {type(stylus).__name__}")
        self._reading = _PortTip()
        super().__init__(self._reading, **kwargs)
        self._stylus_port = self.DeclareVectorInputPort("stylus", STYLUS_PORT_SIZE)
        self._declare_device(device, np.full(9, np.nan))  # NaN: no reading yet

    def _update_stylus(self, context, discrete_state):
        x = port_reading(self._stylus_port, context)
        tip = context.get_discrete_state(self._tip).get_value()[:3]
        if not np.all(np.isfinite(tip)):  # the first reading: the tip is where the hand puts it
            tip = x[:3]
        self._reading.reading = StylusSample(tip.copy(), x[3:12].reshape(3, 3).copy(), x[12] > 0.5, x[13] > 0.5)
        super()._update_stylus(context, discrete_state)

    def _move_tip(self, context, discrete_state):
        setpoint = port_reading(self._stylus_port, context)[:3]  # as at the tick: the port holds between
        if not np.all(np.isfinite(setpoint)):
            return  # no set-point: the tip stays (the arm holds on the rejected reading)
        z = context.get_discrete_state(self._tip).get_value().reshape(3, 3)
        if not np.all(np.isfinite(z)):
            z = np.stack([setpoint, np.zeros(3), setpoint])
        self._step_tip(context, discrete_state, z, setpoint, np.zeros(3))
