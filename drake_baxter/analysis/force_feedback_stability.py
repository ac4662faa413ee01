"""Stability of the force-feedback channel: a sampled, delayed virtual wall felt through a held Omni.

The loop (issue 14, part 3). The collision force is computed on the robot side from the robot's state,
crosses the feedback link, and is rendered by the Omni at 1 kHz. Here the robot's motion is left out and
the robot's position is the stylus position delivered by the command link, which keeps the one-axis loop:

    hand + stylus (mass, damping, hand spring)  --x sampled at the device rate (1 kHz)-->  link
    (delay d, jitter)  -->  wall force K * penetration at the force rate f_f (robot side)  -->  link back
    (delay d, jitter)  -->  held by the Omni (zero-order hold at 1 kHz)  -->  applied to the stylus

The link is the project's (``drake_baxter.systems.rate_mismatch_delay``): a packet sent at ``t_s``
arrives at ``t_s + d + jitter u`` (``u`` from the link's SplitMix64 per-packet draw), and a receiver tick
takes the newest packet that has arrived and was sent strictly before it, never one older than the last
delivered. Between device ticks the stylus moves exactly (the device model's matrix exponential), so
the simulator has no integration error. It is compiled with numba.

Analytic boundaries (the wall is *active*, i.e. the loop gains energy, above ``K_max``):

- **Colgate and Schenkel** (1997, "Passivity of a class of sampled-data systems: application to haptic
  interfaces", J. Robotic Systems 14(1)): a wall ``K`` (virtual damping ``B``) sampled and held with
  period ``T`` is passive iff ``b > K T / 2 + |B|``, i.e. ``K_max = 2 (b - |B|) / T``
  (:func:`colgate_max_stiffness`). ``b`` is the physical damping: the device's alone for passivity
  against any operator, the device's plus the hand's for the stability of a held stylus.
- **With delay**: ``b > K (T / 2 + t_d) + |B|`` (:func:`delayed_max_stiffness`): the linear condition of
  Gil, Sanchez, Hulin, Preusche and Hirzinger (2009, "Stability boundary for haptic rendering: influence
  of damping and delay", J. Comput. Inf. Sci. Eng. 9(1)), derived for short delays and fast sampling.
  The hold counts as half a period of delay and ``t_d`` is the rest of the dead time. Both are taken
  from the loop's own schedule (:func:`effective_delay_s`): the time-average age of the stylus sample
  behind the force being applied, ``T / 2 + t_d``. With the project's link, which never delivers in the
  tick a packet was sent, aligned clocks and ``T`` a whole number of device ticks, this is
  ``T / 2 + 2 max(1, ceil(d / T_dev)) T_dev``. That is two device ticks even at ``d = 0``.
- **Delay equation** (:func:`delay_equation_max_stiffness`): the same loop in continuous time with the
  whole delay kept, ``m s^2 + b s + k_h + K exp(-s tau) = 0`` with ``tau`` the effective delay, on the
  imaginary axis. It reduces to the linear condition when ``omega tau << 1`` and says what happens
  when the delay is a sizeable part of the contact's oscillation period.
- **Exact lift** (:func:`lifted_spectral_radius`, :func:`lifted_max_stiffness`): the linear loop in
  contact, discretised exactly per device tick with the sample history as state, composed over the
  clocks' hyperperiod; stable iff the monodromy's spectral radius is below one. For the local wall of a
  bare device it reproduces Gil, Avello, Rubio and Florez's closed form (2004, IEEE T-CST 12(4)),
  :func:`zoh_wall_max_stiffness`, ``K_max = (b / T) delta (1 - e^-delta) / (1 - e^-delta - delta
  e^-delta)`` with ``delta = b T / m``. Its limit for small ``delta`` is Colgate's ``2 b / T``.

The metric (:func:`contact_metrics`). The run is a contact. The held stylus starts at rest 2 mm off the
wall, and the hand's set-point ramps in at 50 mm/s to where the hand spring pushes with 0.5 N against the
ideal wall. The force-source operator starts at rest on the wall, and its push rises to 0.5 N over five
contact periods: a step would swing it off the wall at every cycle. The oscillation's amplitude (the
peaks of ``|v|``) is fitted on a log scale over the settled part of the contact, from the later of 1 s
and 3 contact periods after the operator's motion ends. The growth rate gives the verdict. The contact
is **active** if the amplitude grows: the oscillation's energy grows, so the wall generates more than
the dampers dissipate. It is also active if, in the last third of the run, the contact is lost or the
rendered force reaches the Omni's peak (the bounded form of the same growth). Also reported: the energy
the wall generated beyond an ideal spring's, the lowest energy the passivity observer saw, and the late
RMS velocity (**buzzing** above 1 mm/s, 2 % of the approach speed). Transparency is measured by the RMS
error of the rendered force against the ideal wall at the stylus's actual position over the first
second of contact, and by the maximum and final penetration against the ideal wall's.

Remedies (:data:`REMEDIES`): ``none``; ``passivity`` (Hannaford and Ryu's observer and controller on
the rendered force); ``wave`` (wave variables on both link directions, wave impedance
``sqrt(K m)`` to match the contact; energy-limited holds; the returning wave low-passed with the round
trip as time constant); ``local_wall`` (the force computed at the Omni from the last received wall
geometry); ``rate_limit`` (force rate at most ``K x 0.1 m/s``). Their
maths is in ``drake_baxter.numerics.passivity``.

Run ``drake-baxter force-study --out DIR [--quick]`` (or ``python -m
drake_baxter.analysis.force_feedback_stability``): the boundaries, the stiffness map, the remedies, CSV/JSON
and PNGs (see docs/force_feedback_stability.md); ``drake-baxter sweep --stiffness ...`` maps the remedies
alone (:func:`run_remedy_map`).
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from dataclasses import asdict, dataclass, field, replace
from fractions import Fraction
from pathlib import Path

import numpy as np
from numba import njit

from drake_baxter.errors import ConfigurationError
from drake_baxter.figures import save_figure
from drake_baxter.numerics.haptic_device import (
    DEVICE_RATE_HZ,
    DeviceParams,
    discrete_device,
    force_source_operator,
    held_stylus,
)
from drake_baxter.numerics.haptics import OMNI_PEAK_FORCE_N
from drake_baxter.numerics.passivity import (
    MIN_CONTROL_SPEED_M_S,
    energy_limited_hold,
    implicit_wall_step,
    local_wall_force,
    passivity_control,
    rate_limit,
    wall_force,
    wave_lowpass,
    wave_master,
)
from drake_baxter.outputs import RunFolder, atomic_path, write_json
from drake_baxter.validation import choice, finite_real, nonnegative_finite, parse_list, positive_finite, whole_number

__all__ = [
    "DELAYS_S",
    "FORCE_RATES_HZ",
    "OPERATORS",
    "REMEDIES",
    "LoopConfig",
    "LoopRun",
    "add_arguments",
    "boundary_table",
    "colgate_max_stiffness",
    "colgate_table",
    "contact_metrics",
    "delay_equation_max_stiffness",
    "delayed_max_stiffness",
    "effective_delay_s",
    "is_active",
    "lifted_max_stiffness",
    "lifted_spectral_radius",
    "measured_max_stiffness",
    "operator",
    "packet_uniform_arrays",
    "recommend_remedy",
    "remedy_table",
    "plot_remedy_map",
    "remote_wall_lags",
    "run",
    "run_remedy_map",
    "run_study",
    "simulate_loop",
    "stiffness_map",
    "zoh_wall_max_stiffness",
]

#: Force (robot) rates of the study [Hz].
FORCE_RATES_HZ = (50.0, 100.0, 200.0, 500.0, 1000.0)
#: One-way link delays of the study (each direction) [s].
DELAYS_S = (0.0, 0.01, 0.05)
#: The largest force rate the study takes [Hz]: ten times the Omni's 1 kHz servo loop (finer force
#: updates than the device renders change nothing; a rate like 1e9 Hz would only exhaust memory).
MAX_FORCE_RATE_HZ = 10_000.0
#: The largest one-way delay and jitter width the study takes [s]: a second each way is past every
#: stability boundary it draws (and far larger values only exhaust memory).
MAX_STUDY_DELAY_S = 1.0
#: The remedies, in the order of the tables.
REMEDIES = ("none", "passivity", "wave", "local_wall", "rate_limit")
#: The two operators (see drake_baxter.numerics.haptic_device).
OPERATORS = ("held", "force_source")
#: The project's default wall stiffness (CollisionConfig) and the Omni's rated stiffness on its weakest
#: axis (SensAble: Z > 1.02 N/mm) [N/m]: the two stiffnesses the remedies are judged at.
JUDGED_STIFFNESSES = (100.0, 1000.0)

_MODES = {name: i for i, name in enumerate(REMEDIES)}
_TIME_TOLERANCE_S = 1e-9  # as the project's link: two event times this close are one instant
_NS = 10**9


# ---------------------------------------------------------------------------
# Closed-form bounds
# ---------------------------------------------------------------------------


def colgate_max_stiffness(damping: float, period: float, virtual_damping: float = 0.0) -> float:
    """Colgate and Schenkel: ``K_max = 2 (b - |B|) / T`` [N/m] (0 if ``|B| >= b``).

    Args:
        damping: physical damping b [N s/m], >= 0. period: the force's sample-and-hold period T [s], > 0.
        virtual_damping: the wall's own damping B [N s/m].
    """
    return delayed_max_stiffness(damping, period, 0.0, virtual_damping)


def delayed_max_stiffness(damping: float, period: float, dead_time: float, virtual_damping: float = 0.0) -> float:
    """The linear condition with delay, ``b > K (T / 2 + t_d) + |B|``: ``K_max = (b - |B|) / (T / 2 + t_d)`` [N/m]."""
    b = nonnegative_finite(damping, "damping")
    T = positive_finite(period, "period")
    t_d = nonnegative_finite(dead_time, "dead_time")
    B = abs(finite_real(virtual_damping, "virtual_damping"))
    return max(b - B, 0.0) / (0.5 * T + t_d)


def zoh_wall_max_stiffness(mass: float, damping: float, period: float) -> float:
    """Exact stability bound of a mass-damper against a sampled-and-held spring, no delay (Gil et al. 2004).

    ``K_max = (b / T) delta (1 - e^-delta) / (1 - e^-delta - delta e^-delta)``, ``delta = b T / m``: the
    complex pair of the loop's characteristic polynomial reaches the unit circle. Tends to ``2 b / T``
    (Colgate) as ``delta -> 0``, as ``2 b / T (1 + delta / 6)``.
    """
    m = positive_finite(mass, "mass")
    b = positive_finite(damping, "damping")
    T = positive_finite(period, "period")
    delta = b * T / m
    one_minus_p = -math.expm1(-delta)
    return (b / T) * delta * one_minus_p / (one_minus_p - delta * math.exp(-delta))


def delay_equation_max_stiffness(
    mass: float, damping: float, hand_stiffness: float, delay: float, branches: int = 4
) -> float:
    """The smallest ``K`` at which ``m s^2 + b s + k_h + K exp(-s tau)`` has a root on the imaginary axis.

    At ``s = j w``: ``b w = K sin(w tau)`` and ``k_h - m w^2 + K cos(w tau) = 0``, so ``w`` is a root of
    ``g(w) = k_h - m w^2 + b w cot(w tau)`` with ``sin(w tau) > 0``. On each branch
    ``w tau in (2 pi j, 2 pi j + pi)`` the function falls from +inf (from ``k_h + b / tau`` on the first)
    to -inf, so it has one root there. ``K = b w / sin(w tau)``, and the smallest over ``branches``
    branches is returned [N/m] (inf without delay: a continuous spring never destabilises a damped mass).
    """
    m = positive_finite(mass, "mass")
    b = positive_finite(damping, "damping")
    k_h = nonnegative_finite(hand_stiffness, "hand_stiffness")
    tau = nonnegative_finite(delay, "delay")
    whole_number(branches, "branches", minimum=1)
    if tau == 0.0:
        return math.inf

    def g(w):
        return k_h - m * w * w + b * w / math.tan(w * tau)

    best = math.inf
    for j in range(branches):
        lo = (2 * math.pi * j + 1e-12) / tau if j else 1e-12 / tau
        hi = (2 * math.pi * j + math.pi - 1e-12) / tau
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if g(mid) > 0.0:
                lo = mid
            else:
                hi = mid
        w = 0.5 * (lo + hi)
        best = min(best, b * w / math.sin(w * tau))
    return best


# ---------------------------------------------------------------------------
# The schedule: which stylus sample is behind the force applied at each device tick
# ---------------------------------------------------------------------------


def _exact(seconds: float) -> Fraction:
    """A time or period as an exact rational, to the nanosecond (rates like 300 Hz have no whole ns period)."""
    return Fraction(seconds).limit_denominator(_NS)


def remote_wall_lags(device_rate_hz: float, force_rate_hz: float, delay_s: float, offset_s: float = 0.0):
    """Per device tick of one hyperperiod (steady state), how many ticks old the sample behind the applied
    force is, for the jitter-free link (sent strictly before, arrived by the receiver's tick).

    Exact rational time: the hyperperiod is ``lcm(T_dev, T)``.

    Returns:
        ``(lags, ticks_per_hyperperiod)``: ``lags[i]`` for device tick ``n0 + i``, ``n0`` a multiple of the
        hyperperiod past every start-up effect.
    """
    T_d = 1 / Fraction(positive_finite(device_rate_hz, "device_rate_hz")).limit_denominator(10**6)
    T_f = 1 / Fraction(positive_finite(force_rate_hz, "force_rate_hz")).limit_denominator(10**6)
    d = _exact(nonnegative_finite(delay_s, "delay_s"))
    o = _exact(nonnegative_finite(offset_s, "offset_s")) % T_f
    # lcm of two rationals p/q and r/s (reduced) is lcm(p, r) / gcd(q, s).
    hyper = Fraction(math.lcm(T_d.numerator, T_f.numerator), math.gcd(T_d.denominator, T_f.denominator))
    ticks = int(hyper / T_d)
    n0 = ticks * (2 + math.floor((2 * d + 2 * T_f + 2 * T_d) / hyper))
    lags = np.empty(ticks, dtype=int)
    for i in range(ticks):
        t_n = (n0 + i) * T_d
        # newest robot tick k: o + k T_f + d <= t_n and o + k T_f < t_n
        k = min(math.floor((t_n - d - o) / T_f), math.ceil((t_n - o) / T_f) - 1)
        r_k = o + k * T_f
        # newest device sample m: m T_d + d <= r_k and m T_d < r_k
        m = min(math.floor((r_k - d) / T_d), math.ceil(r_k / T_d) - 1)
        lags[i] = n0 + i - m
    return lags, ticks


def effective_delay_s(device_rate_hz: float, force_rate_hz: float, delay_s: float, offset_s: float = 0.0) -> float:
    """Time-average age of the stylus sample behind the force being applied, ``T / 2 + t_d`` [s].

    Each device tick's force is held for one device period, which adds half of one to the tick's age.
    """
    lags, _ = remote_wall_lags(device_rate_hz, force_rate_hz, delay_s, offset_s)
    return (float(np.mean(lags)) + 0.5) / device_rate_hz


# ---------------------------------------------------------------------------
# Exact lift of the linear loop
# ---------------------------------------------------------------------------


def lifted_spectral_radius(
    device: DeviceParams, stiffness: float, lags, device_rate_hz: float = DEVICE_RATE_HZ
) -> float:
    """Spectral radius of the in-contact linear loop over one hyperperiod.

    State ``[x_n, v_n, x_{n-1}, ..., x_{n-L}]`` (deviations from the rest point); device tick ``n`` applies
    ``F = -K x_{n - lags[n]}`` held for the tick, then the exact device step; ``lags`` is the list over
    the hyperperiod (all zeros: the local wall).
    """
    K = nonnegative_finite(stiffness, "stiffness")
    lags = np.asarray(lags, dtype=int)
    if lags.ndim != 1 or lags.size == 0 or np.any(lags < 0):
        raise ConfigurationError("lags must be a non-empty list of integers >= 0")
    dd = discrete_device(device, 1.0 / positive_finite(device_rate_hz, "device_rate_hz"))
    Ad, Bd = dd.Ad[:2, :2], dd.Bd[:2, 0]
    L = int(lags.max())
    dim = 2 + L
    monodromy = np.eye(dim)
    for lag in lags:
        step = np.zeros((dim, dim))
        step[:2, :2] = Ad
        step[:2, 0 if lag == 0 else 1 + lag] += -K * Bd
        if L >= 1:
            step[2, 0] = 1.0
            for i in range(2, L + 1):
                step[1 + i, i] = 1.0
        monodromy = step @ monodromy
    return float(np.max(np.abs(np.linalg.eigvals(monodromy))))


def lifted_max_stiffness(
    device: DeviceParams,
    lags,
    device_rate_hz: float = DEVICE_RATE_HZ,
    guess: float | None = None,
    rel_tol: float = 1e-6,
) -> float:
    """The smallest stiffness at which :func:`lifted_spectral_radius` reaches 1 [N/m].

    Scans up from ``guess / 256`` by doublings to the first unstable stiffness, then bisects (geometric).
    """
    if guess is None:
        guess = delayed_max_stiffness(
            device.damping_Ns_per_m,
            1.0 / device_rate_hz,
            (float(np.mean(lags)) + 0.5) / device_rate_hz - 0.5 / device_rate_hz,
        )
    lo = guess / 256.0
    if lifted_spectral_radius(device, lo, lags, device_rate_hz) >= 1.0:
        raise ConfigurationError(f"the loop is unstable already at {lo:g} N/m")
    hi = lo * 2.0
    while lifted_spectral_radius(device, hi, lags, device_rate_hz) < 1.0:
        lo, hi = hi, hi * 2.0
        if hi > 1e9:
            return math.inf
    while hi / lo > 1.0 + rel_tol:
        mid = math.sqrt(lo * hi)
        if lifted_spectral_radius(device, mid, lags, device_rate_hz) < 1.0:
            lo = mid
        else:
            hi = mid
    return math.sqrt(lo * hi)


# ---------------------------------------------------------------------------
# The link's per-packet draws (the project's SplitMix64, vectorised)
# ---------------------------------------------------------------------------

_MASK = np.uint64(0xFFFFFFFFFFFFFFFF)


def _splitmix64(x: np.ndarray) -> np.ndarray:
    """``drake_baxter.systems.rate_mismatch_delay.splitmix64`` on a uint64 array (wrapping arithmetic)."""
    with np.errstate(over="ignore"):
        z = x + np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def packet_uniform_arrays(seed: int, count: int) -> tuple[np.ndarray, np.ndarray]:
    """``(loss, jitter)`` uniforms of packets ``0 .. count - 1``: ``rate_mismatch_delay.packet_uniforms``
    for each index, computed for all at once (the tests check they are equal)."""
    seed = whole_number(seed, "seed", minimum=0, maximum=2**64 - 1)
    count = whole_number(count, "count", minimum=0)
    key = _splitmix64(np.array([seed], dtype=np.uint64))[0]
    counter = 2 * np.arange(count, dtype=np.uint64)
    loss = _splitmix64(key ^ _splitmix64(counter))
    jitter = _splitmix64(key ^ _splitmix64(counter + np.uint64(1)))
    scale = 2.0**-53
    return (loss >> np.uint64(11)).astype(float) * scale, (jitter >> np.uint64(11)).astype(float) * scale


def _arrivals(send_times: np.ndarray, delay_s: float, jitter_s: float, loss: float, seed: int) -> np.ndarray:
    u_loss, u_jitter = packet_uniform_arrays(seed, len(send_times))
    arrival = send_times + delay_s + jitter_s * u_jitter
    if loss > 0.0:
        arrival[u_loss < loss] = np.inf
    return arrival


# ---------------------------------------------------------------------------
# The loop
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class LoopConfig:
    """One contact of the one-axis force-feedback loop (SI units).

    Attributes:
        device: stylus + hand (:func:`operator`); a device without hand stiffness is pushed by the constant
            ``push_N`` (force-source operator), one with it by its set-point ramp.
        stiffness_N_per_m: wall stiffness K. force_rate_hz: the rate the force is computed at (robot side).
        device_rate_hz: the Omni's rate. delay_s, jitter_s, loss_probability, seed: each link direction's
            delay, uniform jitter width, loss, and the draw's seed (backward link: seed + 1).
        force_offset_s: phase of the force clock. remedy: one of :data:`REMEDIES`.
        max_force_N: the Omni's peak force (saturates the wall and the rendered force).
        push_N: the operator's push at rest. approach_speed_m_s: the set-point's speed.
        start_gap_m: the held stylus's start distance from the wall. start_time_s: when the operator starts
            to move (after the first geometry packet can have arrived). push_ramp_s: how long the
            force-source operator's push takes to rise from 0 to ``push_N``, the stylus starting at rest on
            the wall (None: 5 contact periods). A force source has nothing to slow an approach: a step
            push on a lightly damped spring swings between the surface and twice the rest depth, off the
            wall at every cycle, while a slow rise loads the contact quasi-statically and keeps it linear.
            duration_s: simulated time (None: the end of the operator's motion plus the longer of 6 s and
            15 contact periods, at most 60 s).
        wave_impedance_Ns_per_m: None for ``sqrt(K m)``. wave_filter_s: time constant of the low-pass on
            the returning wave at the Omni (None: the round trip ``2 max(d, T_dev)``, which attenuates the
            delayed line's first resonance, ``pi / round trip`` rad/s, to 0.3; 0: no filter).
            rate_limit_speed_m_s: the rate limit is ``K`` times this [N/s].
    """

    device: DeviceParams = field(default_factory=held_stylus)
    stiffness_N_per_m: float = 100.0
    force_rate_hz: float = 100.0
    device_rate_hz: float = DEVICE_RATE_HZ
    delay_s: float = 0.0
    jitter_s: float = 0.0
    loss_probability: float = 0.0
    seed: int = 0
    force_offset_s: float = 0.0
    remedy: str = "none"
    max_force_N: float = OMNI_PEAK_FORCE_N
    push_N: float = 0.5
    approach_speed_m_s: float = 0.05
    start_gap_m: float = 0.002
    start_time_s: float = 0.3
    push_ramp_s: float | None = None
    duration_s: float | None = None
    wave_impedance_Ns_per_m: float | None = None
    wave_filter_s: float | None = None
    rate_limit_speed_m_s: float = 0.1

    def __post_init__(self):
        if not isinstance(self.device, DeviceParams):
            raise ConfigurationError(f"device must be a DeviceParams, got {type(self.device).__name__}")
        positive_finite(self.stiffness_N_per_m, "stiffness_N_per_m")
        positive_finite(self.force_rate_hz, "force_rate_hz")
        positive_finite(self.device_rate_hz, "device_rate_hz")
        nonnegative_finite(self.delay_s, "delay_s")
        nonnegative_finite(self.jitter_s, "jitter_s")
        loss = nonnegative_finite(self.loss_probability, "loss_probability")
        if loss >= 1.0:
            raise ConfigurationError(f"loss_probability must be in [0, 1), got {loss!r}")
        whole_number(self.seed, "seed", minimum=0, maximum=2**64 - 2)
        nonnegative_finite(self.force_offset_s, "force_offset_s")
        choice(self.remedy, REMEDIES, "remedy")
        positive_finite(self.max_force_N, "max_force_N")
        positive_finite(self.push_N, "push_N")
        positive_finite(self.approach_speed_m_s, "approach_speed_m_s")
        positive_finite(self.start_gap_m, "start_gap_m")
        nonnegative_finite(self.start_time_s, "start_time_s")
        if self.push_ramp_s is not None:
            positive_finite(self.push_ramp_s, "push_ramp_s")
        if self.duration_s is not None and positive_finite(self.duration_s, "duration_s") <= self.start_time_s:
            raise ConfigurationError("duration_s must be longer than start_time_s")
        if self.wave_impedance_Ns_per_m is not None:
            positive_finite(self.wave_impedance_Ns_per_m, "wave_impedance_Ns_per_m")
        if self.wave_filter_s is not None:
            nonnegative_finite(self.wave_filter_s, "wave_filter_s")
        positive_finite(self.rate_limit_speed_m_s, "rate_limit_speed_m_s")

    @property
    def held(self) -> bool:
        """Whether a hand holds the stylus (hand stiffness > 0) rather than a pure force pushing it."""
        return self.device.hand_stiffness_N_per_m > 0.0

    @property
    def rest_position_m(self) -> float:
        """Where the ideal wall holds the stylus at rest (the wall is at 0) [m]."""
        return min(self.push_N, self.max_force_N) / self.stiffness_N_per_m

    @property
    def contact_frequency_rad_s(self) -> float:
        """Natural frequency of the stylus against the ideal wall, ``sqrt((K + k_h) / m)`` [rad/s]."""
        return math.sqrt((self.stiffness_N_per_m + self.device.hand_stiffness_N_per_m) / self.device.mass_kg)

    @property
    def wave_impedance(self) -> float:
        """The wave impedance used: the given one, else ``sqrt(K m)``, the contact's own impedance [N s/m]."""
        if self.wave_impedance_Ns_per_m is not None:
            return float(self.wave_impedance_Ns_per_m)
        return math.sqrt(self.stiffness_N_per_m * self.device.mass_kg)

    @property
    def wave_filter_coefficient(self) -> float:
        """Per-tick pole of the first-order filter on the returning wave at the Omni, ``exp(-dt / tau)``."""
        tau = self.wave_filter_s
        if tau is None:
            tau = 2.0 * max(self.delay_s, 1.0 / self.device_rate_hz)
        return math.exp(-1.0 / (self.device_rate_hz * tau)) if tau > 0.0 else 0.0

    @property
    def duration(self) -> float:
        """Simulated time [s]."""
        if self.duration_s is not None:
            return float(self.duration_s)
        periods = 15.0 * 2.0 * math.pi / self.contact_frequency_rad_s
        return self.motion_end_s + min(max(6.0, periods), 60.0)

    @property
    def setpoint_target_m(self) -> float:
        """Where the held stylus's set-point stops: the hand spring then pushes with ``push_N`` at rest [m]."""
        return self.rest_position_m + self.push_N / self.device.hand_stiffness_N_per_m

    @property
    def push_ramp(self) -> float:
        """The force-source push's rise time [s]."""
        if self.push_ramp_s is not None:
            return float(self.push_ramp_s)
        return 5.0 * 2.0 * math.pi / self.contact_frequency_rad_s

    @property
    def motion_end_s(self) -> float:
        """When the operator's motion ends (set-point ramp or push ramp) [s]."""
        if self.held:
            return self.start_time_s + (self.setpoint_target_m + self.start_gap_m) / self.approach_speed_m_s
        return self.start_time_s + self.push_ramp


def operator(name: str) -> DeviceParams:
    """The device + operator of :data:`OPERATORS`: ``"held"`` or ``"force_source"``."""
    choice(name, OPERATORS, "operator")
    return held_stylus() if name == "held" else force_source_operator()


@dataclass(frozen=True)
class LoopRun:
    """The recorded run: per device tick ``n`` (time ``n dt``) and the energies after it.

    Attributes:
        config: what was run. t (n + 1,): tick times [s]. x, v (n + 1,): stylus position [m], velocity [m/s].
        force (n,): force applied on the stylus during each tick [N]. ideal_force (n,): the ideal wall's
        force at the stylus's position at the tick [N]. observed_energy (n + 1,): energy into the rendered
        environment, ``sum -force (x+ - x)`` [J] (the passivity observer with the hold's displacement).
        hand_work, device_loss (n + 1,): exact work of the hand on the stylus, device damping loss [J].
        channel_energy (n + 1,): wave energy stored in the links (wave remedy; 0 otherwise) [J].
        sample_time (n,): send time of the stylus sample behind each tick's force (NaN if none or not
        applicable) [s].
    """

    config: LoopConfig
    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    force: np.ndarray
    ideal_force: np.ndarray
    observed_energy: np.ndarray
    hand_work: np.ndarray
    device_loss: np.ndarray
    channel_energy: np.ndarray
    sample_time: np.ndarray

    @property
    def display_energy(self) -> np.ndarray:
        """Energy the operator's hand has put into the display (the stylus and all behind it) [J].

        The hand's work on the moving mass less the hand mass's own kinetic energy; never negative for a
        passive display started at rest.
        """
        m_h = self.config.device.hand_mass_kg
        return self.hand_work - 0.5 * m_h * (self.v**2 - self.v[0] ** 2)


@njit(cache=True)
def _affine3(A, z, B, u):
    """``A z + B u`` for 3-vectors, with loops (numba's @ needs SciPy's BLAS, which we do not depend on)."""
    out = np.zeros(3)
    for i in range(3):
        acc = 0.0
        for j in range(3):
            acc += A[i, j] * z[j] + B[i, j] * u[j]
        out[i] = acc
    return out


@njit(cache=True)
def _quadratic(Q, w):
    """``w^T Q w`` with loops."""
    acc = 0.0
    for i in range(w.shape[0]):
        row = 0.0
        for j in range(w.shape[0]):
            row += Q[i, j] * w[j]
        acc += w[i] * row
    return acc


@njit(cache=True)
def _loop_kernel(
    mode,
    Ad,
    Bd,
    Q_hand,
    Q_loss,
    dt,
    n_ticks,
    z0,
    setpoint_speed,
    push,
    robot_times,
    fwd_arrival,
    bwd_arrival,
    K,
    x_wall,
    f_max,
    impedance,
    wave_filter,
    max_rate,
    min_speed,
):
    tol = 1e-9
    n_robot = robot_times.shape[0]
    T_f = robot_times[1] - robot_times[0] if n_robot > 1 else dt
    x = np.empty(n_ticks + 1)
    v = np.empty(n_ticks + 1)
    force = np.zeros(n_ticks)
    ideal = np.zeros(n_ticks)
    env = np.zeros(n_ticks + 1)
    hand = np.zeros(n_ticks + 1)
    loss = np.zeros(n_ticks + 1)
    channel = np.zeros(n_ticks + 1)
    sample_time = np.full(n_ticks, np.nan)
    fwd_value = np.zeros(n_ticks)
    fwd_cum = np.zeros(n_ticks)
    bwd_value = np.zeros(n_robot)
    bwd_cum = np.zeros(n_robot)
    bwd_sample = np.full(n_robot, np.nan)
    z = z0.copy()
    x[0], v[0] = z[0], z[1]
    w = np.zeros(6)
    u = np.zeros(3)
    last_fwd, last_bwd, k_next = -1, -1, 0
    robot_value, robot_budget, robot_spent, robot_sample = np.nan, 0.0, 0.0, np.nan
    x_slave, cum_w = z0[0], 0.0
    omni_value, omni_budget, omni_spent, omni_sample = np.nan, 0.0, 0.0, np.nan
    cum_u, previous_force, w_filtered = 0.0, 0.0, 0.0
    root2b = math.sqrt(2.0 * impedance)
    for n in range(n_ticks):
        t = n * dt
        # Robot ticks up to now (one at this very instant sees only samples sent before it).
        while k_next < n_robot and robot_times[k_next] <= t + tol:
            r = robot_times[k_next]
            newest = min(int(math.ceil((r - tol) / dt)) - 1, n - 1)
            for j in range(newest, last_fwd, -1):
                if fwd_arrival[j] <= r + tol:
                    last_fwd = j
                    robot_value, robot_budget, robot_sample = fwd_value[j], fwd_cum[j], j * dt
                    break
            if mode == 2:
                held = 0.0 if math.isnan(robot_value) else robot_value
                u_in, robot_spent = energy_limited_hold(held, robot_budget, robot_spent, T_f)
                x_slave, _, _, w_out = implicit_wall_step(x_slave, u_in, impedance, T_f, x_wall, K, f_max)
                cum_w += 0.5 * w_out * w_out * T_f
                bwd_value[k_next], bwd_cum[k_next] = w_out, cum_w
            elif mode == 3:
                bwd_value[k_next] = x_wall
            else:
                bwd_value[k_next] = 0.0 if math.isnan(robot_value) else wall_force(robot_value, x_wall, K, f_max)
                bwd_sample[k_next] = robot_sample
            k_next += 1
        # The Omni's tick: newest force packet sent strictly before now that has arrived.
        for k in range(k_next - 1, last_bwd, -1):
            if robot_times[k] < t - tol and bwd_arrival[k] <= t + tol:
                last_bwd = k
                omni_value, omni_budget, omni_sample = bwd_value[k], bwd_cum[k], bwd_sample[k]
                break
        xn = z[0]
        velocity = (xn - x[n - 1]) / dt if n >= 1 else 0.0
        received = 0.0 if math.isnan(omni_value) else omni_value
        if mode == 0:
            f = received
        elif mode == 1:
            f_env, _ = passivity_control(env[n], -received, velocity, dt, min_speed)
            f = -f_env
        elif mode == 2:
            w_in, omni_spent = energy_limited_hold(received, omni_budget, omni_spent, dt)
            w_filtered = wave_lowpass(w_filtered, w_in, wave_filter)
            f_env, _ = wave_master(velocity, w_filtered, impedance)
            f = -f_env
        elif mode == 3:
            f = local_wall_force(xn, omni_value, K, f_max)
        else:
            f = rate_limit(previous_force, received, max_rate, dt)
        # The Omni cannot render more than its peak, whatever a remedy asks for.
        f = min(max(f, -f_max), f_max)
        if mode == 2:
            u_out = (impedance * velocity - f) / root2b
            cum_u += 0.5 * u_out * u_out * dt
            fwd_value[n], fwd_cum[n] = u_out, cum_u
        else:
            fwd_value[n] = xn
        if mode != 2 and mode != 3:
            sample_time[n] = omni_sample
        force[n] = f
        ideal[n] = wall_force(xn, x_wall, K, f_max)
        previous_force = f
        # Exact step with the force, the set-point's speed and the push held.
        u[0], u[1], u[2] = f, setpoint_speed[n], push[n]
        for i in range(3):
            w[i] = z[i]
            w[3 + i] = u[i]
        z_next = _affine3(Ad, z, Bd, u)
        hand[n + 1] = hand[n] + _quadratic(Q_hand, w)
        loss[n + 1] = loss[n] + _quadratic(Q_loss, w)
        env[n + 1] = env[n] - f * (z_next[0] - z[0])
        channel[n + 1] = (cum_u - robot_spent) + (cum_w - omni_spent)
        z = z_next
        x[n + 1], v[n + 1] = z[0], z[1]
    return x, v, force, ideal, env, hand, loss, channel, sample_time


def simulate_loop(config: LoopConfig) -> LoopRun:
    """Runs one contact (see the module docstring) and returns every tick."""
    dev = config.device
    dt = 1.0 / config.device_rate_hz
    n_ticks = int(round(config.duration * config.device_rate_hz))
    dd = discrete_device(dev, dt)
    x0 = -config.start_gap_m if config.held else 0.0
    z0 = np.array([x0, 0.0, x0])
    setpoint_speed = np.zeros(n_ticks)
    push = np.zeros(n_ticks)
    start = int(math.ceil(config.start_time_s * config.device_rate_hz - 1e-9))
    if config.held:
        # The set-point ramps to where the hand spring pushes with push_N against the ideal wall.
        distance = config.setpoint_target_m - x0
        step = config.approach_speed_m_s * dt
        full = int(distance // step)
        setpoint_speed[start : start + full] = config.approach_speed_m_s
        if start + full < n_ticks:
            setpoint_speed[start + full] = (distance - full * step) / dt
    else:
        ramp = (np.arange(n_ticks) - start + 1) * dt / config.push_ramp
        push[:] = config.push_N * np.clip(ramp, 0.0, 1.0)
    T_f = 1.0 / config.force_rate_hz
    robot_times = config.force_offset_s % T_f + T_f * np.arange(int(math.ceil(config.duration / T_f)) + 1)
    robot_times = robot_times[robot_times < config.duration]
    fwd_arrival = _arrivals(
        np.arange(n_ticks) * dt, config.delay_s, config.jitter_s, config.loss_probability, config.seed
    )
    bwd_arrival = _arrivals(robot_times, config.delay_s, config.jitter_s, config.loss_probability, config.seed + 1)
    K = config.stiffness_N_per_m
    out = _loop_kernel(
        _MODES[config.remedy],
        dd.Ad,
        dd.Bd,
        dd.hand_work,
        dd.device_loss,
        dt,
        n_ticks,
        z0,
        setpoint_speed,
        push,
        robot_times,
        fwd_arrival,
        bwd_arrival,
        K,
        0.0,
        config.max_force_N,
        config.wave_impedance,
        config.wave_filter_coefficient,
        K * config.rate_limit_speed_m_s,
        MIN_CONTROL_SPEED_M_S,
    )
    x, v, force, ideal, env, hand, loss, channel, sample_time = out
    return LoopRun(config, np.arange(n_ticks + 1) * dt, x, v, force, ideal, env, hand, loss, channel, sample_time)


# ---------------------------------------------------------------------------
# The metric
# ---------------------------------------------------------------------------

#: Late RMS velocity above which a contact buzzes: 2 % of the 50 mm/s approach speed [m/s].
BUZZ_SPEED_M_S = 1e-3


def contact_metrics(run: LoopRun) -> dict:
    """Stability, energy and transparency of one contact (see the module docstring).

    Keys: ``contact`` (the stylus reached the wall), ``contact_time_s``, ``growth_rate_per_s`` (of the
    oscillation's amplitude), ``lost_contact_late``, ``saturated_late``, ``active``, ``late_rms_velocity_m_s``,
    ``buzzing``, ``calm`` (neither), ``wall_generated_J`` (energy the wall gave beyond an ideal spring's),
    ``device_dissipated_J``, ``min_observed_energy_J``, ``min_display_energy_J``, ``force_rms_error_N``
    (first second of contact), ``max_penetration_m``, ``final_penetration_m``, ``ideal_penetration_m``,
    ``mean_sample_age_s`` (time-average age of the sample behind the applied force, NaN if none).
    """
    c = run.config
    dt = 1.0 / c.device_rate_hz
    t, x, v = run.t, run.x, run.v
    n = len(run.force)
    in_contact = np.flatnonzero(x[:n] > 0.0)
    metrics = {"contact": bool(in_contact.size), "ideal_penetration_m": c.rest_position_m}
    if not in_contact.size:
        metrics.update(
            contact_time_s=math.nan,
            growth_rate_per_s=math.nan,
            lost_contact_late=False,
            saturated_late=False,
            active=False,
            late_rms_velocity_m_s=math.nan,
            buzzing=False,
            calm=False,
            wall_generated_J=0.0,
            device_dissipated_J=float(run.device_loss[-1]),
            min_observed_energy_J=float(run.observed_energy.min()),
            min_display_energy_J=float(run.display_energy.min()),
            force_rms_error_N=math.nan,
            max_penetration_m=0.0,
            final_penetration_m=0.0,
            mean_sample_age_s=math.nan,
        )
        return metrics
    first = int(in_contact[0])
    t_c = t[first]
    period = 2.0 * math.pi / c.contact_frequency_rad_s
    settled = max(t_c, c.motion_end_s)
    fit_from = min(settled + max(1.0, 3.0 * period), 0.5 * (settled + t[-1]))
    fit = t[:n] >= fit_from
    late = t[:n] >= t[-1] - max(0.5, 2.0 * period)
    last_third = t[:n] >= t[-1] - (t[-1] - fit_from) / 3.0
    rest = float(np.mean(x[:n][late]))
    # Amplitude growth from the peaks of |v| (both lobes of each cycle): needs no rest point, unlike
    # an energy, so a rest point estimated a little off cannot bias a slope near zero.
    speed, t_fit = np.abs(v[:n][fit]), t[:n][fit]
    peak = np.flatnonzero((speed[1:-1] >= speed[:-2]) & (speed[1:-1] > speed[2:])) + 1
    peaks, peak_times = speed[peak], t_fit[peak]
    if peaks.size:
        # Peaks that have decayed to rounding carry no slope.
        keep = peaks > 1e-9 * peaks.max()
        peaks, peak_times = peaks[keep], peak_times[keep]
    if peaks.size >= 3 and peak_times[-1] - peak_times[0] >= period:
        growth = float(np.polyfit(peak_times, np.log(peaks), 1)[0])
    else:
        growth = -math.inf  # no oscillation left to grow
    lost = bool(np.any(x[:n][last_third] <= 0.0))
    # The rendered force at the Omni's peak: the loop has left its linear range (for the passivity
    # controller: it is slamming against the peak to dissipate a deficit it cannot).
    saturated = bool(np.any(np.abs(run.force[last_third]) >= c.max_force_N))
    active = growth > 0.0 or lost or saturated
    late_rms = float(np.sqrt(np.mean(v[:n][late] ** 2)))
    buzzing = late_rms > BUZZ_SPEED_M_S
    # Ideal spring's stored energy at the end (saturated: the force-limited potential).
    pen = max(float(x[-1]), 0.0)
    knee = c.max_force_N / c.stiffness_N_per_m
    stored = 0.5 * c.stiffness_N_per_m * min(pen, knee) ** 2 + c.max_force_N * max(pen - knee, 0.0)
    window = (t[:n] >= t_c) & (t[:n] < t_c + 1.0)
    error = run.force[window] - run.ideal_force[window]
    ages = t[:n][fit] - run.sample_time[fit]
    metrics.update(
        contact_time_s=float(t_c),
        growth_rate_per_s=growth,
        lost_contact_late=lost,
        saturated_late=saturated,
        active=bool(active),
        late_rms_velocity_m_s=late_rms,
        buzzing=bool(buzzing),
        calm=bool(not active and not buzzing),
        wall_generated_J=float(stored - run.observed_energy[-1]),
        device_dissipated_J=float(run.device_loss[-1]),
        min_observed_energy_J=float(run.observed_energy.min()),
        min_display_energy_J=float(run.display_energy.min()),
        force_rms_error_N=float(np.sqrt(np.mean(error**2))),
        max_penetration_m=float(max(x.max(), 0.0)),
        final_penetration_m=max(rest, 0.0),
        mean_sample_age_s=float(np.mean(ages) + 0.5 * dt) if np.all(np.isfinite(ages)) and ages.size else math.nan,
    )
    return metrics


def is_active(config: LoopConfig) -> bool:
    """Whether the contact of ``config`` is active (:func:`contact_metrics`)."""
    return contact_metrics(simulate_loop(config))["active"]


def measured_max_stiffness(
    config: LoopConfig, guess: float, rel_tol: float = 0.005, k_min: float = 1e-3, k_max: float = 1e6
) -> float:
    """The stiffness boundary of ``config``'s loop in simulation, by bracketing and geometric bisection [N/m].

    Starts at ``guess``, halves until a stable contact and doubles until an active one (inf if still
    stable at ``k_max``, 0 if active at ``k_min``), then bisects to ``rel_tol``. Assumes one boundary:
    stable below, active above.
    """
    guess = positive_finite(guess, "guess")
    positive_finite(rel_tol, "rel_tol")

    def active(k):
        return is_active(replace(config, stiffness_N_per_m=k))

    lo = hi = guess
    if active(guess):
        while active(lo):
            hi, lo = lo, lo / 2.0
            if lo < k_min:
                return 0.0
    else:
        while not active(hi):
            lo, hi = hi, hi * 2.0
            if hi > k_max:
                return math.inf
    while hi / lo > 1.0 + rel_tol:
        mid = math.sqrt(lo * hi)
        if active(mid):
            hi = mid
        else:
            lo = mid
    return math.sqrt(lo * hi)


# ---------------------------------------------------------------------------
# The study
# ---------------------------------------------------------------------------


def _analytic_row(dev: DeviceParams, force_rate: float, delay: float, device_rate: float) -> dict:
    lags, _ = remote_wall_lags(device_rate, force_rate, delay)
    tau = effective_delay_s(device_rate, force_rate, delay)
    T_f = 1.0 / force_rate
    b = dev.damping_Ns_per_m
    closed = delayed_max_stiffness(b, T_f, tau - 0.5 * T_f)
    return {
        "effective_delay_s": tau,
        "dead_time_s": tau - 0.5 * T_f,
        "colgate_N_per_m": colgate_max_stiffness(b, T_f),
        "closed_form_N_per_m": closed,
        "delay_equation_N_per_m": delay_equation_max_stiffness(dev.mass_kg, b, dev.hand_stiffness_N_per_m, tau),
        "lifted_N_per_m": lifted_max_stiffness(dev, lags, device_rate, guess=closed),
    }


def boundary_table(
    force_rates, delays, jitter_s: float, device_rate: float = DEVICE_RATE_HZ, rel_tol: float = 0.005, progress=None
) -> list[dict]:
    """Analytic and measured boundaries per operator, force rate and delay (no remedy).

    Measured twice: on the jitter-free link (the schedule the analysis assumes) and with ``jitter_s``
    (compared with the closed form at the jittered run's own mean sample age).
    """
    rows = []
    for name in OPERATORS:
        dev = operator(name)
        for delay in delays:
            for rate in force_rates:
                row = {"operator": name, "force_rate_hz": rate, "delay_ms": 1e3 * delay}
                row.update(_analytic_row(dev, rate, delay, device_rate))
                base = LoopConfig(device=dev, force_rate_hz=rate, device_rate_hz=device_rate, delay_s=delay)
                row["measured_N_per_m"] = measured_max_stiffness(base, row["lifted_N_per_m"], rel_tol)
                row["closed_form_error"] = row["measured_N_per_m"] / row["closed_form_N_per_m"] - 1.0
                row["delay_equation_error"] = row["measured_N_per_m"] / row["delay_equation_N_per_m"] - 1.0
                row["lifted_error"] = row["measured_N_per_m"] / row["lifted_N_per_m"] - 1.0
                if jitter_s > 0.0:
                    jittered = replace(base, jitter_s=jitter_s, seed=7)
                    k_j = measured_max_stiffness(jittered, row["measured_N_per_m"], rel_tol)
                    age = contact_metrics(simulate_loop(replace(jittered, stiffness_N_per_m=0.5 * k_j)))[
                        "mean_sample_age_s"
                    ]
                    row.update(
                        jitter_ms=1e3 * jitter_s,
                        jitter_seed=jittered.seed,
                        jittered_measured_N_per_m=k_j,
                        jittered_mean_age_s=age,
                        jittered_closed_form_N_per_m=delayed_max_stiffness(
                            dev.damping_Ns_per_m, 1.0 / rate, age - 0.5 / rate
                        ),
                    )
                rows.append(row)
                if progress is not None:
                    progress.update(1)
    return rows


def colgate_table(device_rate: float = DEVICE_RATE_HZ, rel_tol: float = 0.002) -> list[dict]:
    """Colgate and Schenkel's own setting per operator: the wall computed at the Omni from the current
    sample (the local wall, no link in the force loop), held for one device tick.

    Columns: Colgate's ``2 b / T``; Gil et al.'s exact mass-damper bound (:func:`zoh_wall_max_stiffness`,
    which has no hand spring); the exact lift (with it); the measured boundary.
    """
    rows = []
    T = 1.0 / device_rate
    for name in OPERATORS:
        dev = operator(name)
        b = dev.damping_Ns_per_m
        lifted = lifted_max_stiffness(dev, [0], device_rate, guess=colgate_max_stiffness(b, T))
        base = LoopConfig(device=dev, force_rate_hz=device_rate, device_rate_hz=device_rate, remedy="local_wall")
        measured = measured_max_stiffness(base, lifted, rel_tol)
        rows.append(
            {
                "operator": name,
                "device_rate_hz": device_rate,
                "colgate_N_per_m": colgate_max_stiffness(b, T),
                "zoh_exact_N_per_m": zoh_wall_max_stiffness(dev.mass_kg, b, T),
                "lifted_N_per_m": lifted,
                "measured_N_per_m": measured,
                "colgate_error": measured / colgate_max_stiffness(b, T) - 1.0,
            }
        )
    return rows


def stiffness_map(force_rates, delays, stiffnesses, device_rate: float = DEVICE_RATE_HZ, progress=None) -> list[dict]:
    """The held stylus's verdict and growth rate on the grid stiffness x force rate x delay (no remedy)."""
    rows = []
    for delay in delays:
        for rate in force_rates:
            for k in stiffnesses:
                cfg = LoopConfig(stiffness_N_per_m=k, force_rate_hz=rate, device_rate_hz=device_rate, delay_s=delay)
                m = contact_metrics(simulate_loop(cfg))
                rows.append(
                    {
                        "force_rate_hz": rate,
                        "delay_ms": 1e3 * delay,
                        "stiffness_N_per_m": k,
                        "growth_rate_per_s": m["growth_rate_per_s"],
                        "active": m["active"],
                        "buzzing": m["buzzing"],
                        "wall_generated_J": m["wall_generated_J"],
                        "late_rms_velocity_m_s": m["late_rms_velocity_m_s"],
                    }
                )
                if progress is not None:
                    progress.update(1)
    return rows


_REMEDY_METRICS = (
    "active",
    "buzzing",
    "calm",
    "growth_rate_per_s",
    "force_rms_error_N",
    "max_penetration_m",
    "final_penetration_m",
    "ideal_penetration_m",
    "wall_generated_J",
    "min_observed_energy_J",
    "min_display_energy_J",
    "late_rms_velocity_m_s",
)


def remedy_table(
    force_rates,
    delays,
    jitter_s: float,
    stiffnesses=JUDGED_STIFFNESSES,
    device_rate: float = DEVICE_RATE_HZ,
    rel_tol: float = 0.01,
    progress=None,
    remedies=REMEDIES,
) -> list[dict]:
    """Each of ``remedies`` on the held stylus over force rate x delay, on a jittered link: its measured
    stiffness boundary, and stability and transparency at each of ``stiffnesses`` (the study's
    stiffness x force rate x delay x remedy map)."""
    rows = []
    for remedy in remedies:
        choice(remedy, REMEDIES, "remedy")
        for delay in delays:
            for rate in force_rates:
                base = LoopConfig(
                    force_rate_hz=rate,
                    device_rate_hz=device_rate,
                    delay_s=delay,
                    jitter_s=jitter_s,
                    seed=11,
                    remedy=remedy,
                )
                guess = delayed_max_stiffness(
                    base.device.damping_Ns_per_m, 1.0 / rate, effective_delay_s(device_rate, rate, delay) - 0.5 / rate
                )
                boundary = measured_max_stiffness(base, guess, rel_tol, k_max=1e5)
                for k in stiffnesses:
                    m = contact_metrics(simulate_loop(replace(base, stiffness_N_per_m=k)))
                    row = {
                        "remedy": remedy,
                        "force_rate_hz": rate,
                        "delay_ms": 1e3 * delay,
                        "jitter_ms": 1e3 * jitter_s,
                        "seed": base.seed,
                        "stiffness_N_per_m": k,
                        "measured_boundary_N_per_m": boundary,
                    }
                    row.update({key: m[key] for key in _REMEDY_METRICS})
                    rows.append(row)
                if progress is not None:
                    progress.update(1)
    return rows


def recommend_remedy(rows: list[dict]) -> str | None:
    """The rule: the remedy calm (not active, not buzzing) in the most rows, all of them if any is; then
    the smallest mean force-tracking RMS error; then the smallest mean maximum penetration. None for no
    rows."""
    by: dict[str, list[dict]] = {}
    for row in rows:
        by.setdefault(row["remedy"], []).append(row)

    def key(name):
        group = by[name]
        calm = sum(1 for r in group if r["calm"])
        err = np.mean([r["force_rms_error_N"] for r in group])
        pen = np.mean([r["max_penetration_m"] for r in group])
        return (-calm / len(group), err, pen, name)

    return min(by, key=key) if by else None


# ---------------------------------------------------------------------------
# Plots
# ---------------------------------------------------------------------------


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_boundaries(rows: list[dict], out: Path) -> Path:
    """K_max against force rate per delay: closed form, delay equation, exact lift, measured (both operators)."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, name in zip(axes, OPERATORS):
        group = [r for r in rows if r["operator"] == name]
        for i, delay in enumerate(sorted({r["delay_ms"] for r in group})):
            g = sorted((r for r in group if r["delay_ms"] == delay), key=lambda r: r["force_rate_hz"])
            f = [r["force_rate_hz"] for r in g]
            c = colors[i % len(colors)]
            ax.plot(f, [r["closed_form_N_per_m"] for r in g], "-", color=c, label=f"{delay:g} ms: b / (T/2 + t_d)")
            ax.plot(f, [r["delay_equation_N_per_m"] for r in g], ":", color=c, label=f"{delay:g} ms: delay equation")
            ax.plot(f, [r["lifted_N_per_m"] for r in g], "--", color=c, lw=0.8, label=f"{delay:g} ms: exact lift")
            ax.plot(f, [r["measured_N_per_m"] for r in g], "o", color=c, label=f"{delay:g} ms: measured")
            if "jittered_measured_N_per_m" in g[0]:
                ax.plot(
                    f,
                    [r["jittered_measured_N_per_m"] for r in g],
                    "x",
                    color=c,
                    ms=8,
                    label=f"{delay:g} ms: measured, {g[0]['jitter_ms']:g} ms jitter",
                )
        if name == "held":
            dev = operator(name)
            ax.axhline(
                colgate_max_stiffness(dev.damping_Ns_per_m, 1.0 / DEVICE_RATE_HZ),
                color="grey",
                lw=0.8,
                label="local wall at 1 kHz: Colgate 2 b / T_dev",
            )
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("force rate [Hz]")
        ax.set_ylabel("stiffness boundary K_max [N/m]")
        ax.set_title("held stylus (b = device + hand)" if name == "held" else "force-source operator (b = device)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=6, ncol=2)
    return save_figure(fig, out / "boundaries.png", dpi=120)


def plot_stiffness_map(rows: list[dict], boundaries: list[dict], out: Path) -> Path:
    """Late RMS velocity (the buzz) over force rate x stiffness, one panel per delay, with the boundaries
    (held stylus); A marks an active contact."""
    plt = _plt()
    delays = sorted({r["delay_ms"] for r in rows})
    fig, axes = plt.subplots(1, len(delays), figsize=(5 * len(delays), 4.4), squeeze=False)
    for ax, delay in zip(axes[0], delays):
        g = [r for r in rows if r["delay_ms"] == delay]
        rates, ks, grid = _log_velocity_grid(g)
        im = ax.pcolormesh(_edges(np.array(rates)), _edges(np.array(ks)), grid, cmap="magma", vmin=-6, vmax=-0.5)
        for r in g:
            if r["active"]:
                ax.text(
                    r["force_rate_hz"], r["stiffness_N_per_m"], "A", ha="center", va="center", fontsize=7, color="cyan"
                )
        b = sorted(
            (r for r in boundaries if r["operator"] == "held" and r["delay_ms"] == delay),
            key=lambda r: r["force_rate_hz"],
        )
        ax.plot([r["force_rate_hz"] for r in b], [r["closed_form_N_per_m"] for r in b], "c-", label="b / (T/2 + t_d)")
        ax.plot(
            [r["force_rate_hz"] for r in b],
            [r["measured_N_per_m"] for r in b],
            "wo",
            mfc="none",
            label="measured boundary",
        )
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("force rate [Hz]")
        ax.set_ylabel("wall stiffness K [N/m]")
        ax.set_title(f"held stylus, {delay:g} ms each way")
        ax.legend(fontsize=7, loc="lower right")
        fig.colorbar(im, ax=ax, label="log10 late RMS velocity [m/s] (A: active)")
    return save_figure(fig, out / "stiffness_map.png", dpi=120)


def plot_remedy_map(rows: list[dict], out: Path) -> Path:
    """remedy_map.png: each remedy (row) and delay (column) over force rate x stiffness, coloured by the late
    RMS velocity (the buzz), A active, B buzzing, with the remedy's measured boundary."""
    plt = _plt()
    remedies = [name for name in REMEDIES if any(r["remedy"] == name for r in rows)]
    delays = sorted({r["delay_ms"] for r in rows})
    fig, axes = plt.subplots(
        len(remedies), len(delays), figsize=(4.6 * len(delays), 3.4 * len(remedies)), squeeze=False
    )
    for (i, remedy), (j, delay) in ((a, b) for a in enumerate(remedies) for b in enumerate(delays)):
        ax, g = axes[i, j], [r for r in rows if r["remedy"] == remedy and r["delay_ms"] == delay]
        rates, ks, grid = _log_velocity_grid(g)
        for r in g:
            label = "A" if r["active"] else ("B" if r["buzzing"] else "")
            ax.text(
                r["force_rate_hz"], r["stiffness_N_per_m"], label, ha="center", va="center", fontsize=8, color="cyan"
            )
        im = ax.pcolormesh(_edges(np.array(rates)), _edges(np.array(ks)), grid, cmap="magma", vmin=-6, vmax=-0.5)
        boundary = sorted({(r["force_rate_hz"], r["measured_boundary_N_per_m"]) for r in g})
        ax.plot(
            [f for f, _ in boundary],
            [min(k, 1e5) for _, k in boundary],
            "wo--",
            mfc="none",
            lw=1,
            label="measured boundary",
        )
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_ylim(_edges(np.array(ks))[[0, -1]])
        ax.set_title(f"{remedy}, {delay:g} ms each way", fontsize=9)
        ax.set_xlabel("force rate [Hz]", fontsize=8)
        ax.set_ylabel("wall stiffness K [N/m]", fontsize=8)
        fig.colorbar(im, ax=ax, label="log10 late RMS velocity [m/s]")
    axes[0, 0].legend(fontsize=7, loc="lower right")
    fig.suptitle("held stylus on a jittered link: A active, B buzzing (> 1 mm/s late)", fontsize=10)
    return save_figure(fig, out / "remedy_map.png", dpi=100)


def _log_velocity_grid(rows: list[dict]) -> tuple[list, list, np.ndarray]:
    """(force rates, stiffnesses, log10 of the late RMS stylus velocity on that grid) of ``rows``."""
    rates = sorted({r["force_rate_hz"] for r in rows})
    ks = sorted({r["stiffness_N_per_m"] for r in rows})
    grid = np.full((len(ks), len(rates)), np.nan)
    for r in rows:
        grid[ks.index(r["stiffness_N_per_m"]), rates.index(r["force_rate_hz"])] = np.log10(
            max(r["late_rms_velocity_m_s"], 1e-6)
        )
    return rates, ks, grid


def _edges(values: np.ndarray) -> np.ndarray:
    logs = np.log(values)
    if values.size == 1:
        return np.exp(logs[0] + np.array([-0.3, 0.3]))
    mid = 0.5 * (logs[1:] + logs[:-1])
    return np.exp(np.concatenate([[2 * logs[0] - mid[0]], mid, [2 * logs[-1] - mid[-1]]]))


def plot_remedies(rows: list[dict], out: Path) -> Path:
    """Each remedy's measured boundary against force rate (per delay), and its transparency at each stiffness."""
    plt = _plt()
    delays = sorted({r["delay_ms"] for r in rows})
    ks = sorted({r["stiffness_N_per_m"] for r in rows})
    fig, axes = plt.subplots(2, max(len(delays), len(ks) * 2), figsize=(16, 8.5), squeeze=False)
    for ax, delay in zip(axes[0], delays):
        for remedy in REMEDIES:
            g = sorted(
                {
                    (r["force_rate_hz"], r["measured_boundary_N_per_m"])
                    for r in rows
                    if r["remedy"] == remedy and r["delay_ms"] == delay
                }
            )
            ax.plot([a for a, _ in g], [min(b, 1e5) for _, b in g], "o-", label=remedy)
        for k in ks:
            ax.axhline(k, color="grey", lw=0.6, ls=":")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("force rate [Hz]")
        ax.set_ylabel("measured K_max [N/m]")
        ax.set_title(f"{delay:g} ms each way, jittered (1e5: none found below)", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].legend(fontsize=7)
    for ax in axes[0][len(delays) :]:
        ax.axis("off")
    for j, k in enumerate(ks):
        for ax, key, label in (
            (axes[1][2 * j], "force_rms_error_N", "force RMS error, first 1 s [N]"),
            (axes[1][2 * j + 1], "max_penetration_m", "max penetration [mm]"),
        ):
            for i, remedy in enumerate(REMEDIES):
                g = [r for r in rows if r["remedy"] == remedy and r["stiffness_N_per_m"] == k]
                values = np.array([r[key] for r in g]) * (1e3 if key == "max_penetration_m" else 1.0)
                calm = np.array([r["calm"] for r in g])
                pos = i + np.linspace(-0.3, 0.3, len(g))
                ax.scatter(pos[calm], values[calm], s=12, marker="o")
                ax.scatter(pos[~calm], values[~calm], s=18, marker="x", color="red")
            if key == "max_penetration_m":
                ax.axhline(1e3 * g[0]["ideal_penetration_m"], color="grey", lw=0.6)
            ax.set_xticks(range(len(REMEDIES)), REMEDIES, rotation=30, fontsize=7)
            if key == "force_rms_error_N":
                ax.set_yscale("symlog", linthresh=1e-3)  # the local wall's error is exactly 0
            else:
                ax.set_yscale("log")
            ax.set_title(f"K = {k:g} N/m: {label} (x: not calm)", fontsize=9)
    for ax in axes[1][2 * len(ks) :]:
        ax.axis("off")
    return save_figure(fig, out / "remedies.png", dpi=120)


def plot_contact_examples(out: Path, force_rate: float, delay: float, stiffness: float, jitter_s: float) -> Path:
    """One contact with every remedy: penetration, and rendered against ideal force."""
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    for remedy in REMEDIES:
        cfg = LoopConfig(
            stiffness_N_per_m=stiffness,
            force_rate_hz=force_rate,
            delay_s=delay,
            jitter_s=jitter_s,
            seed=11,
            remedy=remedy,
            duration_s=2.3,
        )
        r = simulate_loop(cfg)
        # The passivity controller chatters at the force limit: drawn thin and behind.
        style = dict(lw=0.5, alpha=0.5, zorder=1) if remedy == "passivity" else dict(lw=1.0, zorder=2)
        (line,) = axes[0].plot(r.t, 1e3 * r.x, label=remedy, **style)
        axes[1].plot(r.t[:-1], -r.force, color=line.get_color(), **style)
    cfg = LoopConfig(stiffness_N_per_m=stiffness)
    axes[0].axhline(1e3 * cfg.rest_position_m, color="grey", lw=0.6, ls=":")
    axes[0].axhline(0.0, color="k", lw=0.6)
    axes[0].set_ylabel("stylus position [mm] (wall at 0)")
    axes[1].set_ylabel("force pushing the stylus out [N]")
    axes[1].set_xlabel("time [s]")
    axes[0].set_title(
        f"one contact, K = {stiffness:g} N/m, force at {force_rate:g} Hz, "
        f"{1e3 * delay:g} ms + {1e3 * jitter_s:g} ms jitter each way"
    )
    axes[0].legend(fontsize=8)
    axes[0].set_ylim(-3, max(15.0, 3e3 * cfg.rest_position_m))
    axes[1].set_ylim(-1.0, OMNI_PEAK_FORCE_N * 1.05)
    return save_figure(fig, out / "contact_examples.png", dpi=120)


# ---------------------------------------------------------------------------
# Outputs and CLI
# ---------------------------------------------------------------------------


def _json_value(value):
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return value


def write_csv(path: Path, rows: list[dict]) -> None:
    fields = list(dict.fromkeys(key for row in rows for key in row))
    with atomic_path(path) as temporary, open(temporary, "w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=fields)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _json_value(v) for k, v in row.items()})


def run_study(
    out_dir,
    force_rates=FORCE_RATES_HZ,
    delays=DELAYS_S,
    stiffnesses=None,
    jitter_s: float = 0.002,
    plots: bool = True,
    progress: bool = True,
) -> dict:
    """The whole study: boundaries, stiffness map, remedies, recommendation; writes CSV, JSON and PNGs.

    Returns the summary written to ``force_feedback_stability.json``.
    """
    from tqdm import tqdm

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    force_rates = [positive_finite(f, "force rate [Hz]", maximum=MAX_FORCE_RATE_HZ) for f in force_rates]
    delays = [nonnegative_finite(d, "delay [s]", maximum=MAX_STUDY_DELAY_S) for d in delays]
    jitter_s = nonnegative_finite(jitter_s, "jitter_s", maximum=MAX_STUDY_DELAY_S)
    if not force_rates or not delays:
        raise ConfigurationError("the study needs at least one force rate and one delay")
    if len(set(force_rates)) != len(force_rates) or len(set(delays)) != len(delays):
        raise ConfigurationError("the study's force rates and delays must each be distinct")
    if stiffnesses is None:
        stiffnesses = np.geomspace(10.0, 10000.0, 13)
    start = time.perf_counter()
    cells = len(force_rates) * len(delays)
    total = 2 * cells + cells * len(stiffnesses) + len(REMEDIES) * cells
    with tqdm(total=total, unit="cell", desc="force feedback", disable=not progress) as bar:
        colgate = colgate_table()
        boundaries = boundary_table(force_rates, delays, jitter_s, progress=bar)
        grid = stiffness_map(force_rates, delays, stiffnesses, progress=bar)
        remedies = remedy_table(force_rates, delays, jitter_s, progress=bar)
    wall_s = time.perf_counter() - start
    recommended = recommend_remedy(remedies)
    write_csv(out / "colgate.csv", colgate)
    write_csv(out / "boundaries.csv", boundaries)
    write_csv(out / "stiffness_map.csv", grid)
    write_csv(out / "remedies.csv", remedies)
    dev = held_stylus()
    summary = {
        "device": asdict(dev),
        "force_source_device": asdict(force_source_operator()),
        "force_rates_hz": force_rates,
        "delays_ms": [1e3 * d for d in delays],
        "jitter_ms": 1e3 * jitter_s,
        "judged_stiffnesses_N_per_m": list(JUDGED_STIFFNESSES),
        "recommended_remedy": recommended,
        "wall_s": wall_s,
        "colgate": [{k: _json_value(v) for k, v in r.items()} for r in colgate],
        "boundaries": [{k: _json_value(v) for k, v in r.items()} for r in boundaries],
        "remedies": [{k: _json_value(v) for k, v in r.items()} for r in remedies],
    }
    write_json(out / "force_feedback_stability.json", summary)
    if plots:
        plot_boundaries(boundaries, out)
        plot_stiffness_map(grid, boundaries, out)
        plot_remedies(remedies, out)
        plot_contact_examples(
            out,
            100.0 if 100.0 in force_rates else force_rates[0],
            0.01 if 0.01 in delays else delays[-1],
            1000.0,
            jitter_s,
        )
    return summary


def run_remedy_map(
    out_dir,
    stiffnesses,
    remedies=REMEDIES,
    force_rates=FORCE_RATES_HZ,
    delays=DELAYS_S,
    jitter_s: float = 0.002,
    plots: bool = True,
    progress: bool = True,
) -> dict:
    """The stiffness x force rate x delay x remedy map alone (:func:`remedy_table`): writes
    ``remedy_map.csv``, ``remedy_map.json`` (with the recommended remedy) and ``remedy_map.png``."""
    from tqdm import tqdm

    out = Path(out_dir)
    stiffnesses = [positive_finite(k, "stiffness") for k in stiffnesses]
    force_rates = [positive_finite(f, "force rate") for f in force_rates]
    delays = [nonnegative_finite(d, "delay") for d in delays]
    remedies = [choice(name, REMEDIES, "remedy") for name in remedies]
    if not (stiffnesses and force_rates and delays and remedies):
        raise ConfigurationError("the remedy map needs at least one stiffness, force rate, delay and remedy")
    start = time.perf_counter()
    with tqdm(
        total=len(remedies) * len(delays) * len(force_rates), unit="cell", desc="remedy map", disable=not progress
    ) as bar:
        rows = remedy_table(
            force_rates, delays, nonnegative_finite(jitter_s, "jitter_s"), stiffnesses, progress=bar, remedies=remedies
        )
    summary = {
        "device": asdict(held_stylus()),
        "recommended_remedy": recommend_remedy(rows),
        "wall_s": time.perf_counter() - start,
        "rows": [{k: _json_value(v) for k, v in r.items()} for r in rows],
    }
    write_csv(out / "remedy_map.csv", rows)
    write_json(out / "remedy_map.json", summary)
    if plots:
        plot_remedy_map(rows, out)
    return summary


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds the study's options to ``parser``."""
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="a small grid (100 and 1000 Hz, 0 and 10 ms, 7 stiffnesses) for a fast look",
    )
    parser.add_argument(
        "--force-hz",
        default=None,
        help=f"force rates [Hz], comma-separated, each in (0, {MAX_FORCE_RATE_HZ:g}] (default 50,100,200,500,1000)",
    )
    parser.add_argument(
        "--delay-ms",
        default=None,
        help=f"one-way delays, each direction [ms], comma-separated, each in [0, "
        f"{1e3 * MAX_STUDY_DELAY_S:g}] (default 0,10,50)",
    )
    parser.add_argument(
        "--jitter-ms",
        type=float,
        default=2.0,
        help="link jitter width for the jittered boundary and the remedies [ms] (default 2)",
    )
    parser.add_argument("--no-plots", action="store_true", help="write only CSV and JSON")
    parser.add_argument("--force", action="store_true", help="replace the study the output folder holds")


def _flag_values(text, flag: str, scale: float, maximum: float, positive: bool = False) -> list[float]:
    """The values of a list option (validation.parse_list: no empty list or item, no duplicate), each
    checked against (0 or [0, ``maximum`` / ``scale``] in the option's unit, named by ``flag``."""
    values = parse_list(text, flag, float)
    top = maximum / scale
    for value in values:
        if value > top or value < 0.0 or (positive and value == 0.0):
            raise ConfigurationError(f"{flag} {text}: {value:g} is outside {'(' if positive else '['}0, {top:g}]")
    return values


def run(args: argparse.Namespace) -> int:
    """Runs the study the parsed ``args`` describe and prints the headline. Returns the exit code."""
    rates = (
        _flag_values(args.force_hz, "--force-hz", 1.0, MAX_FORCE_RATE_HZ, positive=True)
        if args.force_hz is not None
        else ([100.0, 1000.0] if args.quick else list(FORCE_RATES_HZ))
    )
    delays = (
        [1e-3 * d for d in _flag_values(args.delay_ms, "--delay-ms", 1e-3, MAX_STUDY_DELAY_S)]
        if args.delay_ms is not None
        else ([0.0, 0.01] if args.quick else list(DELAYS_S))
    )
    jitter = _flag_values(str(args.jitter_ms), "--jitter-ms", 1e-3, MAX_STUDY_DELAY_S)[0]
    stiffnesses = np.geomspace(10.0, 10000.0, 7) if args.quick else None
    with RunFolder(args.out, "force-study", force=getattr(args, "force", False)) as folder:
        summary = run_study(folder.path, rates, delays, stiffnesses, 1e-3 * jitter, plots=not args.no_plots)
    print(
        f"force-feedback study -> {args.out} in {summary['wall_s']:.1f} s; "
        f"recommended remedy: {summary['recommended_remedy']}"
    )
    for r in summary["colgate"]:
        print(
            f"  {r['operator']:12s} local wall at {r['device_rate_hz']:.0f} Hz: Colgate {r['colgate_N_per_m']:9.2f}  "
            f"lift {r['lifted_N_per_m']:9.2f}  measured {r['measured_N_per_m']:9.2f} N/m "
            f"({100 * r['colgate_error']:+.1f} %)"
        )
    for r in summary["boundaries"]:
        print(
            f"  {r['operator']:12s} {r['force_rate_hz']:6.0f} Hz {r['delay_ms']:4.0f} ms: "
            f"closed form {r['closed_form_N_per_m']:9.2f}  lift {r['lifted_N_per_m']:9.2f}  "
            f"measured {r['measured_N_per_m']:9.2f} N/m ({100 * r['closed_form_error']:+.1f} %)"
        )
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m drake_baxter.analysis.force_feedback_stability", description=__doc__.splitlines()[0]
    )
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
