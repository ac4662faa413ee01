"""Energy-based remedies for a sampled, delayed virtual wall: passivity observer and controller, wave
variables, force-rate limiting, and the operator-side (local) wall.

Sign convention (one axis, the wall's free side is ``x < wall_position``): ``f`` is the force the stylus
applies *on* the rendered environment (the reaction of the force the operator feels, which is ``-f``) and
``v`` the stylus velocity, so ``f v`` is the power flowing *into* the environment. An ideal spring wall
stores what it absorbs: its energy ``sum f v dt`` is never below zero. A wall whose energy goes negative has
given the operator energy it never received: it is *active*, and held lightly it buzzes.

- **Wall** (:func:`wall_force`): the project's spring model (``drake_baxter.numerics.collision``): force
  = stiffness x penetration, saturated at the Omni's peak (3.3 N), zero off the wall. Returned as the
  force on the stylus (``<= 0``).
- **Passivity observer and controller** (Hannaford and Ryu 2002, "Time-domain passivity control of
  haptic interfaces", IEEE T-RA 18(1); impedance causality: velocity in, force out). The observer sums
  ``E_n = sum_k f_k v_k dt``. When the next step would make it negative, the controller adds the damping
  ``alpha = -E / (dt v^2)`` that dissipates exactly the deficit: ``f <- f + alpha v``
  (:func:`passivity_control`, :func:`passivity_observer_controller`). Which velocity is paired with each
  force matters for a zero-order-held force. The energy a held force ``f_k`` really exchanges is
  ``f_k (x_{k+1} - x_k)``: the mean velocity *over its hold*. Pairing it instead with the backward
  difference ``(x_k - x_{k-1}) / dt``, the velocity before the force was applied, makes a sampled spring
  look passive: ``sum K x_k (x_k - x_{k-1}) = K x_n^2 / 2 + K sum dx^2 / 2 >= 0``. But the true exchange is
  ``K x_n^2 / 2 - K sum dx^2 / 2``, which is exactly the energy Colgate's bound is about. So the loop of
  ``drake_baxter.analysis.force_feedback_stability`` observes with the hold's own displacement, known one
  tick later. The controller predicts the next increment with the latest velocity estimate, and any
  prediction error is corrected on the following tick.
- **Wave variables** (Niemeyer and Slotine 1991, "Stable adaptive teleoperation", IEEE J. Oceanic Eng.
  16(1); 2004, "Telemanipulation with time delays", IJRR 23(9)): ``u = (b v + f) / sqrt(2 b)`` travels
  forward, ``w = (b v - f) / sqrt(2 b)`` back. The port's power is ``f v = (u^2 - w^2) / 2``
  (:func:`wave_power`), so a channel that only delays waves stores energy and never makes it. With jitter,
  loss and a rate change, a receiver that simply holds the newest wave can replay a wave's energy. So
  :func:`energy_limited_hold` caps the wave energy a receiver outputs at the cumulative energy the sender
  put in, which each packet carries. This is the energy-bookkeeping idea of Niemeyer and Slotine's wave
  integrals, in its simplest form. The robot side closes the channel on the wall with an implicit step
  (:func:`implicit_wall_step`), which is passive because the wall force is monotone in position. The
  operator side low-passes the returning wave (:func:`wave_lowpass`; Niemeyer and Slotine filter the
  waves against reflections). A delayed wave line resonates, and its reactance changes sign at each
  resonance. The Omni's velocity is a backward difference, one tick late, and that lag turns part of
  the reactance into negative damping. A first-order filter on a wave never adds energy, so the channel
  stays passive.
- **Force-rate limiting** (:func:`rate_limit`): the rendered force moves towards the request by at most
  ``max_rate dt`` per tick. It bounds how fast energy can be injected, not whether it is.
- **Local wall** (:func:`local_wall_force`): the force is computed on the operator side at the Omni's
  rate from the stylus's own position and the last wall geometry received from the robot side, so the
  link's delay leaves the force loop (only the geometry is late).

The scalar functions are compiled with numba (cache=True) so that the loop kernel calls the same code;
they are callable from Python as they stand.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from drake_baxter.errors import ConfigurationError
from drake_baxter.validation import nonnegative_finite, positive_finite

__all__ = [
    "MIN_CONTROL_SPEED_M_S",
    "energy_limited_hold",
    "implicit_wall_step",
    "local_wall_force",
    "observed_energy",
    "passivity_control",
    "passivity_observer_controller",
    "rate_limit",
    "wall_force",
    "wave_decode",
    "wave_encode",
    "wave_master",
    "wave_lowpass",
    "wave_power",
    "wave_slave",
]

#: Below this speed the passivity controller adds no damping: alpha = -E / (dt v^2) would divide by ~0.
#: A guard against division by zero (a thousandth of the Omni's 0.055 mm resolution per 1 ms tick), not
#: a tuning [m/s].
MIN_CONTROL_SPEED_M_S = 5.5e-5


# ---------------------------------------------------------------------------
# The wall
# ---------------------------------------------------------------------------


@njit(cache=True)
def wall_force(x, wall_position, stiffness, max_force):
    """Force on the stylus [N] from a spring wall at ``wall_position`` [m] (free side ``x < wall_position``).

    ``-min(stiffness * penetration, max_force)`` while penetrating, else 0: the project's spring model
    with the Omni's peak saturation.
    """
    penetration = x - wall_position
    if penetration <= 0.0:
        return 0.0
    return -min(stiffness * penetration, max_force)


@njit(cache=True)
def local_wall_force(x, received_wall_position, stiffness, max_force):
    """The operator-side wall: :func:`wall_force` against the last geometry received, 0 before any (NaN)."""
    if math.isnan(received_wall_position):
        return 0.0
    return wall_force(x, received_wall_position, stiffness, max_force)


# ---------------------------------------------------------------------------
# Passivity observer and controller (Hannaford and Ryu 2002)
# ---------------------------------------------------------------------------


@njit(cache=True)
def passivity_control(energy, force, velocity, dt, min_speed):
    """One controller step: ``(force_out, alpha)``.

    Args:
        energy: observed energy into the environment so far [J].
        force: the environment's force this step (on the environment, ``f``) [N].
        velocity: the velocity the step is expected to move at [m/s].
        dt: step [s]; min_speed: below this |velocity| no damping is added [m/s].

    The step's energy is predicted as ``energy + force velocity dt``. If that is negative (and the
    stylus moves), ``alpha = -prediction / (dt velocity^2)`` [N s/m] and the force becomes
    ``force + alpha velocity``, which brings the prediction to exactly zero.
    """
    predicted = energy + force * velocity * dt
    if predicted < 0.0 and abs(velocity) > min_speed:
        alpha = -predicted / (dt * velocity * velocity)
        return force + alpha * velocity, alpha
    return force, 0.0


def observed_energy(force, velocity, dt: float) -> np.ndarray:
    """The passivity observer ``E_n = sum_{k <= n} f_k v_k dt`` [J] of paired force and velocity samples."""
    f, v = _paired(force, velocity)
    return np.cumsum(f * v * positive_finite(dt, "dt"))


def passivity_observer_controller(force, velocity, dt: float, min_speed: float = MIN_CONTROL_SPEED_M_S):
    """Observer and controller on recorded signals (the velocity is given: open loop).

    Returns ``(force_out, energy, alpha)`` arrays: the corrected forces [N], the observed energy after
    each sample including the controller's dissipation [J], and the damping used [N s/m]. With the
    correction on, the energy is never negative except where ``|v| <= min_speed``.
    """
    f, v = _paired(force, velocity)
    dt = positive_finite(dt, "dt")
    min_speed = nonnegative_finite(min_speed, "min_speed")
    out, energy, alpha = np.empty_like(f), np.empty_like(f), np.empty_like(f)
    e = 0.0
    for k in range(len(f)):
        out[k], alpha[k] = passivity_control(e, f[k], v[k], dt, min_speed)
        e += out[k] * v[k] * dt
        energy[k] = e
    return out, energy, alpha


def _paired(force, velocity) -> tuple[np.ndarray, np.ndarray]:
    f = np.asarray(force, dtype=float)
    v = np.asarray(velocity, dtype=float)
    if f.ndim != 1 or f.shape != v.shape:
        raise ConfigurationError(f"force and velocity must be 1-D arrays of one length, got {f.shape}, {v.shape}")
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(v))):
        raise ConfigurationError("force and velocity must be finite")
    return f, v


# ---------------------------------------------------------------------------
# Wave variables (Niemeyer and Slotine)
# ---------------------------------------------------------------------------


@njit(cache=True)
def wave_encode(velocity, force, impedance):
    """``(u, w) = ((b v + f) / sqrt(2 b), (b v - f) / sqrt(2 b))`` with wave impedance ``b`` [N s/m]."""
    s = math.sqrt(2.0 * impedance)
    return (impedance * velocity + force) / s, (impedance * velocity - force) / s


@njit(cache=True)
def wave_decode(u, w, impedance):
    """The inverse of :func:`wave_encode`: ``(v, f) = ((u + w) / sqrt(2 b), (u - w) sqrt(b / 2))``."""
    return (u + w) / math.sqrt(2.0 * impedance), (u - w) * math.sqrt(0.5 * impedance)


@njit(cache=True)
def wave_power(u, w):
    """Power into the channel at a port, ``f v = (u^2 - w^2) / 2`` [W]."""
    return 0.5 * (u * u - w * w)


@njit(cache=True)
def wave_master(velocity, w_in, impedance):
    """Operator side (impedance causality): from the stylus velocity and the returning wave ``w``,
    ``(f, u_out)`` with ``f = b v - sqrt(2 b) w`` [N], the force on the channel (the stylus feels ``-f``)."""
    s = math.sqrt(2.0 * impedance)
    force = impedance * velocity - s * w_in
    return force, (impedance * velocity + force) / s


@njit(cache=True)
def wave_slave(u_in, force, impedance):
    """Robot side: from the arriving wave ``u`` and the environment force ``f``, the commanded velocity and
    the returning wave ``(v, w_out)`` with ``v = (sqrt(2 b) u - f) / b``."""
    s = math.sqrt(2.0 * impedance)
    velocity = (s * u_in - force) / impedance
    return velocity, (impedance * velocity - force) / s


@njit(cache=True)
def wave_lowpass(previous, sample, coefficient):
    """First-order low-pass of a wave, ``coefficient * previous + (1 - coefficient) * sample``.

    With ``0 <= coefficient < 1`` the output's energy never exceeds the input's: by convexity
    ``out_n^2 <= c out_{n-1}^2 + (1 - c) in_n^2``, which summed from rest gives ``sum out^2 <= sum in^2``.
    """
    return coefficient * previous + (1.0 - coefficient) * sample


@njit(cache=True)
def energy_limited_hold(sample, budget, spent, dt):
    """Receiver of a wave: output ``sample`` for ``dt`` unless that spends more than was sent.

    Args:
        sample: the newest wave received (held while nothing new arrives).
        budget: wave energy the sender has put in up to that packet, ``sum w^2 dt_s / 2`` [J].
        spent: wave energy this receiver has output so far [J].
        dt: the receiver's tick [s].

    Returns:
        ``(out, spent_after)``: ``out`` has the sample's sign and the largest magnitude ``<= |sample|``
        with ``spent + out^2 dt / 2 <= budget``.
    """
    need = 0.5 * sample * sample * dt
    if spent + need <= budget:
        return sample, spent + need
    room = max(budget - spent, 0.0)
    out = math.copysign(math.sqrt(2.0 * room / dt), sample)
    return out, spent + 0.5 * out * out * dt


@njit(cache=True)
def implicit_wall_step(x_prev, u_in, impedance, dt, wall_position, stiffness, max_force):
    """The robot side's wall behind a wave channel, one backward-Euler step.

    Solves ``x = x_prev + dt (sqrt(2 b) u - f(x)) / b`` with ``f(x) = min(K max(0, x - x_w), f_max)``
    (unique: the right side falls as ``x`` rises). Because ``f`` is monotone, the environment's energy
    ``sum f(x_{k+1}) (x_{k+1} - x_k)`` is at least the rise of its potential, so this side is passive;
    the explicit step would pair ``f(x_k)`` with the same displacement and make energy like a sampled wall.

    Returns:
        ``(x, f, v, w_out)``: new position [m], wall force on the environment (``>= 0``) [N], velocity
        ``(x - x_prev) / dt`` [m/s] and the returning wave.
    """
    s = math.sqrt(2.0 * impedance)
    free = x_prev + dt * s * u_in / impedance
    if free <= wall_position:
        x, force = free, 0.0
    else:
        gain = dt * stiffness / impedance
        x = (free + gain * wall_position) / (1.0 + gain)
        force = stiffness * (x - wall_position)
        if force > max_force:
            x = free - dt * max_force / impedance
            force = max_force
    velocity = (x - x_prev) / dt
    return x, force, velocity, (impedance * velocity - force) / s


# ---------------------------------------------------------------------------
# Force-rate limiting
# ---------------------------------------------------------------------------


@njit(cache=True)
def rate_limit(previous, target, max_rate, dt):
    """``target`` if within ``max_rate dt`` of ``previous``, else ``previous`` moved that far towards it [N]."""
    step = max_rate * dt
    return min(max(target, previous - step), previous + step)
