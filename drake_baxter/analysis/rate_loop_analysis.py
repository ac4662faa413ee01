"""The thesis's planner/robot loop for one joint: an exact simulator and its stability analysis.

The wiring (thesis 5.2.5, 5.5). A planner ticks at the haptic rate ``f_h`` (period
``T_h``), a robot at its command rate ``f_r`` (period ``T_r``). Per joint, after
linearising the IK:

- Robot tick ``m`` at ``t_m = m T_r``: the robot samples the latest planner command
  ``c`` into its held command ``u`` (zero-order hold) and publishes its position
  ``y_m = q(t_m)``, which reaches the planner at ``t_m + T_d`` (return delay ``T_d``).
- Planner tick ``k`` at ``t_k = o + k T_h`` (clock offset ``o`` in ``[0, T_h)``) reads the
  newest measurement that has arrived, ``y``, and the operator's target ``r(t_k)``:

  - ``fix="none"`` (the thesis): ``c <- c + g (r - y)``: the step from the *measured*
    pose towards the target is added to the previous *command*;
  - ``fix="rate_match"``: the same, but the planner is decimated to the robot's
    command rate (its period is ``T_r``, whatever ``f_h`` is);
  - ``fix="own_command"``: ``c <- c + g (r - c) + clip(alpha T_h (y - c), +-v_c T_h)``:
    the step is taken from the planner's own last command (open loop, like Drake's
    ``DifferentialInverseKinematicsIntegrator``) with a slow, rate-bounded pull
    towards the measurement.
- Servo: ``dq/dt = clip((u - q) / tau, -v_max, v_max)``: a first-order lag [s] with a
  joint speed limit [rad/s]; integrated exactly between events.

Event ordering. Events at one instant run in the order robot tick, measurement
arrivals, planner tick. So a command is applied at robot ticks strictly after the
planner tick that computed it, and a measurement is usable from its arrival instant
on. This is the limit of an infinitesimal clock offset of either sign (a planner tick
just before ``t_m`` sees ``y_{m-1}`` but its command is sampled at ``t_m``; one just
after sees ``y_m`` but its command waits for ``t_{m+1}``; both give the same loop), so
the result does not hinge on how exactly coincident ticks are ordered. Note that
:class:`drake_baxter.systems.rate_mismatch_delay.RateMismatchDelay` never delivers a
packet at the tick it was sent: at zero delay and coincident clocks it behaves like
this model with an infinitesimal positive ``delay_s`` (one more robot period of
latency), not like ``delay_s = 0``.

Why the naive wiring vibrates. Lift the loop to the robot period with ``N = f_h/f_r``
planner ticks per robot period. Between two robot ticks the measurement the planner
sees does not change, so the ``N`` ticks add the same error ``N`` times:
``u_{m+1} = u_m + g N (r - y)``: an integrator whose gain per robot period is
``K = g N`` grows with the haptic rate. With ``a = exp(-T_r / tau)``, the servo is
``q_{m+1} = a q_m + (1 - a) u_m``. Writing the measurement age as
``s = (T_d - o) / T_r = D0 + phi`` (``D0`` integer, ``0 <= phi < 1``), the first
``n_old`` of the ``N`` ticks see ``y_{m-D0-1}`` and the other ``n_new`` see
``y_{m-D0}``, and the characteristic polynomial in the robot-period shift ``z`` is::

    z^(D0+1) (z - 1) (z - a) + g (1 - a) (n_new z + n_old)

Delay-free (``D0 = 0``, ``phi = 0``) it is ``z [z^2 - (1 + a) z + a + K (1 - a)]``, whose
Jury conditions reduce to ``a + K (1 - a) < 1``, i.e. **K = g f_h / f_r < 1, for any
servo lag**: the naive loop is stable only if the planner is slower than the robot
(``f_h < f_r / g``); at ``f_h = f_r`` with unit gain it is marginal (a pure oscillation
at ``acos((1 + a) / 2) f_r / (2 pi)`` Hz). With one robot period of delay
(``D0 = 1``) the bound is
``K < [sqrt((1 - a)^2 + 4) - (1 + a)] / (2 (1 - a))``, between 1/2 (slow servo) and
0.618 (fast servo); longer delays shrink it: ``K_max (D0 + 1)`` grows slowly from 1
towards the pure-delay limit ``K_max ~ pi / (2 D0)``. The derivation is in
``docs/rate_mismatch_theory.md``.

Non-integer ratios are worse than the average suggests. When ``f_h / f_r`` is not an
integer, the number of planner ticks per robot period alternates (e.g. 0 or 1 at
87 Hz vs 100 Hz), a gain pattern repeating at the beat frequency ``|f_h - k f_r|``.
When that is near twice the loop's lightly damped mode, it pumps the mode
(parametric resonance): at ``f_r = 100`` Hz, ``tau = 50`` ms, no delay, the exact lift
is unstable at 87 Hz although 86 and 88..99 Hz are stable and the averaged model
predicts stability up to 100 Hz. Use ``model="exact"`` for the truth at integer rates.

Non-integer ratios. :func:`characteristic_polynomial` uses the robot-period model with
the *average* tick counts ``n_old = phi N``, ``n_new = (1 - phi) N`` when ``N`` is not an
integer (also when ``N < 1``); for integer ``N`` the counts are exact
(``n_old = ceil(phi N)``) and the polynomial is exact. :func:`lifted_monodromy` is exact
for any rational rates: it composes the event maps over the hyperperiod
``lcm(T_h, T_r)`` (both rates integer in Hz: ``1 / gcd(f_h, f_r)``).

The ``own_command`` fix. Its linear part per planner tick is
``c <- p c + g r + alpha T_h y`` with ``p = 1 - g - alpha T_h``. The command recursion
amplifies the peak of ``y`` by ``alpha T_h / (1 - |p|)``. The map from commands to
measurements has a peak-norm gain ``gamma`` (the L1 norm of its impulse response): hold,
sampling, delay and the guard's following pass values on with gain 1, and the servo sets
``gamma``. This module's first-order lag has a positive impulse response: ``gamma = 1``.
The diagram's servo is a critically damped PD with the guard's velocity feed-forward,
``(2 w s + w^2) / (s + w)^2``: its impulse response ``w e^(-w t) (2 - w t)`` changes sign,
its step response overshoots by ``e^-2`` = 13.5 %, and ``gamma = 1 + 2 e^-2 = 1.271``
(:data:`FEEDFORWARD_SERVO_PEAK_GAIN`, every ``w``): it *does* raise the peak. By the
small-gain theorem in the peak norm the loop is stable for every delay, servo bandwidth and
rate pair if ``gamma alpha T_h / (1 - |p|) < 1``: at ``g = 1``, ``alpha T_h < 1 / (1 + gamma)``,
that is ``f_h > 2.27 alpha`` (1.14 Hz at the diagram's 0.5/s; ``f_h > 2 alpha`` with
``gamma = 1``). Its cost: the command trusts itself and closes at most ``alpha T_h`` of its gap
to the measurement per tick, so an arm that is held back (a joint held at its limit, a contact)
lets the command integrate away from it (docs/rate_mismatch_theory.md, "The price").

The ``measured_step`` wiring (the literal reading of thesis 4.2 and 5.2.5): ``c <- y + g (r - y)``,
command = measured + step; it does not integrate, and at ``g = 1`` the linear command is the
target itself, so no linear loop remains (only the IK's nonlinearity feeds ``y`` back).

The diagram's loop. :func:`diagram_monodromy` is the exact lift of the Drake diagram's own
loop: the link ends at the planner (a command leaves one planner tick after it is computed, a
measurement is used one tick after it is delivered), SafetySaturation's smooth following of a
slower sender and its velocity feed-forward, and a critically damped second-order servo at the
scenario's ``robot.servo_bandwidth_rad_s``. The link ends make the measured wiring unstable at
every planner rate: for a slow planner the loop is ``z^3 - z^2 + g`` (stable iff
``g < (sqrt 5 - 1) / 2``; :func:`slow_planner_polynomial`), so lowering the haptic rate, the
thesis's remedy, only slows the drift (docs/rate_mismatch.md section 8).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from fractions import Fraction

import numpy as np

from drake_baxter.errors import ConfigurationError
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.scenario import Scenario
from drake_baxter.stations.timing import safety_latency_s
from drake_baxter.validation import nonnegative_finite, positive_finite

__all__ = [
    "FEEDFORWARD_SERVO_PEAK_GAIN",
    "FIXES",
    "characteristic_polynomial",
    "diagram_boundary_hz",
    "diagram_loop_arguments",
    "diagram_monodromy",
    "diagram_spectral_radius",
    "diagram_stable",
    "is_stable_jury",
    "lifted_monodromy",
    "own_command_small_gain",
    "servo_flow",
    "simulate_one_joint",
    "slow_planner_polynomial",
    "spectral_radius",
    "stability_boundary",
]

#: The plant's joint servo bandwidth [rad/s] (the model's PD gains are set for it).
SERVO_BANDWIDTH_RAD_S = spec.SERVO_BANDWIDTH_RAD_S
#: Peak-norm gain (impulse response's L1 norm) of the diagram's servo with velocity feed-forward,
#: ``(2 w s + w^2) / (s + w)^2``, for every bandwidth w: ``1 + 2 e^-2`` (module docstring).
FEEDFORWARD_SERVO_PEAK_GAIN = 1.0 + 2.0 * math.exp(-2.0)
#: The wirings this module models.
FIXES = ("none", "rate_match", "own_command")

# Event kinds, in the order they run when they fall on the same instant.
_ROBOT, _ARRIVAL, _PLANNER, _LOG = 0, 1, 2, 3

# Denominators used to turn float rates/times into exact rationals.
_RATE_DENOMINATOR = 10**6
_TIME_DENOMINATOR = 10**9


# ---------------------------------------------------------------------------
# Validation and exact time base
# ---------------------------------------------------------------------------


def _check_fix(fix: str) -> str:
    if fix not in FIXES:
        raise ConfigurationError(f"fix must be one of {FIXES}, got {fix!r}")
    return fix


def _check_gain(gain: float) -> float:
    gain = float(gain)
    if not math.isfinite(gain) or not 0.0 < gain <= 1.0:
        raise ConfigurationError(f"gain must be in (0, 1], got {gain!r}")
    return gain


def _common_period(a: Fraction, b: Fraction) -> Fraction:
    """lcm(a, b) of two rational periods [s]."""
    return Fraction(math.lcm(a.numerator * b.denominator, b.numerator * a.denominator), a.denominator * b.denominator)


class _Clocks:
    """Exact (rational) periods, delay and offset of one configuration [s]."""

    def __init__(self, f_h, f_r, delay_s, fix, planner_offset_s):
        f_h = positive_finite(f_h, "f_h")
        f_r = positive_finite(f_r, "f_r")
        nonnegative_finite(delay_s, "delay_s")
        nonnegative_finite(planner_offset_s, "planner_offset_s")
        self.T_r = 1 / Fraction(f_r).limit_denominator(_RATE_DENOMINATOR)
        planner_rate = f_r if _check_fix(fix) == "rate_match" else f_h
        self.T_p = 1 / Fraction(planner_rate).limit_denominator(_RATE_DENOMINATOR)
        self.T_d = Fraction(delay_s).limit_denominator(_TIME_DENOMINATOR)
        self.offset = Fraction(planner_offset_s).limit_denominator(_TIME_DENOMINATOR)
        if self.offset >= self.T_p:
            raise ConfigurationError(
                f"planner_offset_s must be below the planner period {float(self.T_p)!r} s, got {planner_offset_s!r}"
            )
        # Measurements still in flight at a robot-tick instant (published, not arrived).
        self.in_flight = math.floor(self.T_d / self.T_r)

    def hyperperiod(self) -> Fraction:
        """lcm(T_p, T_r) [s]."""
        return _common_period(self.T_p, self.T_r)

    def schedule(self, t_end: Fraction, *, inclusive: bool, log_period: Fraction | None = None):
        """Sorted events (time_units, kind, index) in [0, t_end) (or [0, t_end]), and the unit.

        Times are integers in units of ``1/unit``, so coincident ticks compare equal exactly.
        """
        periods = [self.T_r, self.T_p, self.T_d, self.offset, t_end]
        if log_period is not None:
            periods.append(log_period)
        unit = math.lcm(*(p.denominator for p in periods))
        end = int(t_end * unit)
        within = (lambda x: x <= end) if inclusive else (lambda x: x < end)
        tr, tp = int(self.T_r * unit), int(self.T_p * unit)
        td, off = int(self.T_d * unit), int(self.offset * unit)
        events = [(m * tr, _ROBOT, m) for m in range(0, end // tr + 1) if within(m * tr)]
        events += [(m * tr + td, _ARRIVAL, m) for m in range(-self.in_flight, end // tr + 1) if within(m * tr + td)]
        events += [(off + k * tp, _PLANNER, k) for k in range(0, end // tp + 1) if within(off + k * tp)]
        if log_period is not None:
            tl = int(log_period * unit)
            events += [(j * tl, _LOG, j) for j in range(0, end // tl + 1) if within(j * tl)]
        events.sort()
        return events, unit


# ---------------------------------------------------------------------------
# Servo
# ---------------------------------------------------------------------------


def servo_flow(q: float, u: float, dt: float, tau: float, speed_limit: float) -> float:
    """Exact solution of dq/dt = clip((u - q)/tau, +-speed_limit) after ``dt`` [s].

    While ``|u - q| > speed_limit tau`` the joint moves at the speed limit; from then on
    the error decays as ``exp(-t / tau)``.

    Args:
        q: position at the start [rad]. u: held command [rad]. dt: duration [s] (>= 0).
        tau: servo time constant [s]. speed_limit: [rad/s] (``inf`` for a linear servo).
    Returns:
        The position after ``dt`` [rad].
    """
    error = u - q
    saturated_band = speed_limit * tau
    if abs(error) > saturated_band:
        t_sat = (abs(error) - saturated_band) / speed_limit
        if dt <= t_sat:
            return q + math.copysign(speed_limit * dt, error)
        error = math.copysign(saturated_band, error)
        dt -= t_sat
    return u - error * math.exp(-dt / tau)


def _servo_velocity(q: float, u: float, tau: float, speed_limit: float) -> float:
    return min(max((u - q) / tau, -speed_limit), speed_limit)


# ---------------------------------------------------------------------------
# Time-domain simulator
# ---------------------------------------------------------------------------


def simulate_one_joint(
    f_h: float,
    f_r: float,
    delay_s: float,
    fix: str = "none",
    *,
    tau: float = 0.05,
    speed_limit: float = 1.5,
    target: Callable[[float], float] | None = None,
    amplitude: float = 0.1,
    frequency_hz: float = 0.25,
    offset: float = 0.0,
    duration: float = 5.0,
    gain: float = 1.0,
    alpha: float = 1.0,
    max_correction_rate: float = 0.2,
    planner_offset_s: float = 0.0,
    log_rate_hz: float = 1000.0,
    q0: float | None = None,
) -> dict[str, np.ndarray]:
    """Simulates the one-joint loop exactly at its event times (see the module docstring).

    Args:
        f_h: haptic/planner rate [Hz]. f_r: robot command and measurement rate [Hz].
        delay_s: return (measurement) transport delay [s].
        fix: "none" (thesis wiring), "rate_match" or "own_command".
        tau: servo time constant [s] (default 0.05: the first-order lag of the worked examples of
            docs/rate_mismatch_theory.md, ours; the diagram's servo is 0.096 s in these terms).
            speed_limit: joint speed limit [rad/s] (may be inf).
        target: operator target r(t) [rad] as a callable of time [s]; if None, the
            sinusoid ``offset + amplitude sin(2 pi frequency_hz t)`` [rad, Hz].
        duration: simulated time [s]. gain: correction gain g in (0, 1].
        alpha: own_command pull towards the measurement [1/s] (default 1: the worked examples';
            the diagram's ``planner.correction_rate`` is 0.5).
        max_correction_rate: own_command bound on that pull [rad/s] (may be inf; default 0.2, the
            diagram's ``planner.max_correction_speed`` is 0.05).
        planner_offset_s: planner clock phase [s], in [0, planner period).
        log_rate_hz: rate of the uniform log [Hz].
        q0: initial position [rad], the loop at rest there (default ``r(0)``).
    Returns:
        ``t, q, qdot, u, c, target`` sampled at ``log_rate_hz`` on [0, duration]
        (values after the events at each instant); ``planner_t, planner_c`` at planner
        ticks; ``robot_t, robot_q`` at robot ticks (the published measurements) [s, rad,
        rad/s].
    Raises:
        ConfigurationError: a parameter is out of range or not finite.
    """
    _check_gain(gain)
    tau = positive_finite(tau, "tau")
    speed_limit = float(speed_limit)
    if not speed_limit > 0.0:
        raise ConfigurationError(f"speed_limit must be > 0 (inf allowed), got {speed_limit!r}")
    duration = positive_finite(duration, "duration")
    log_rate_hz = positive_finite(log_rate_hz, "log_rate_hz")
    nonnegative_finite(alpha, "alpha")
    if not float(max_correction_rate) >= 0.0:
        raise ConfigurationError(f"max_correction_rate must be >= 0 (inf allowed), got {max_correction_rate!r}")
    clocks = _Clocks(f_h, f_r, delay_s, fix, planner_offset_s)
    if target is None:
        for name, value in (("amplitude", amplitude), ("frequency_hz", frequency_hz), ("offset", offset)):
            if not math.isfinite(float(value)):
                raise ConfigurationError(f"{name} must be finite, got {value!r}")

        def target(t, a=float(amplitude), w=2 * math.pi * float(frequency_hz), b=float(offset)):
            return b + a * math.sin(w * t)
    elif not callable(target):
        raise ConfigurationError(f"target must be callable or None, got {target!r}")

    r0 = float(target(0.0))
    q = float(r0 if q0 is None else q0)
    if not (math.isfinite(q) and math.isfinite(r0)):
        raise ConfigurationError(f"q0 and target(0) must be finite, got {q!r}, {r0!r}")
    u = c = y_visible = q
    T_p = float(clocks.T_p)
    alpha_dt, max_step = float(alpha) * T_p, float(max_correction_rate) * T_p
    published = {m: q for m in range(-clocks.in_flight, 0)}  # at rest before t = 0

    log_period = 1 / Fraction(log_rate_hz).limit_denominator(_RATE_DENOMINATOR)
    events, unit = clocks.schedule(
        Fraction(duration).limit_denominator(_TIME_DENOMINATOR), inclusive=True, log_period=log_period
    )
    log = {key: [] for key in ("t", "q", "qdot", "u", "c", "target")}
    planner_t, planner_c, robot_t, robot_q = [], [], [], []
    now = 0
    for time, kind, index in events:
        if time != now:
            q = servo_flow(q, u, (time - now) / unit, tau, speed_limit)
            now = time
        t = time / unit
        if kind == _ROBOT:
            u = c
            published[index] = q
            robot_t.append(t)
            robot_q.append(q)
        elif kind == _ARRIVAL:
            y_visible = published.pop(index)
        elif kind == _PLANNER:
            r = float(target(t))
            if fix == "own_command":
                correction = min(max(alpha_dt * (y_visible - c), -max_step), max_step)
                c = c + gain * (r - c) + correction
            else:
                c = c + gain * (r - y_visible)
            planner_t.append(t)
            planner_c.append(c)
        else:
            qdot = _servo_velocity(q, u, tau, speed_limit)
            for key, value in (("t", t), ("q", q), ("qdot", qdot), ("u", u), ("c", c), ("target", float(target(t)))):
                log[key].append(value)
    out = {key: np.asarray(value) for key, value in log.items()}
    out.update(
        planner_t=np.asarray(planner_t),
        planner_c=np.asarray(planner_c),
        robot_t=np.asarray(robot_t),
        robot_q=np.asarray(robot_q),
    )
    return out


# ---------------------------------------------------------------------------
# Exact linear lift over the hyperperiod
# ---------------------------------------------------------------------------


def lifted_monodromy(
    f_h: float,
    f_r: float,
    delay_s: float,
    tau: float = 0.05,
    gain: float = 1.0,
    fix: str = "none",
    *,
    alpha: float = 1.0,
    planner_offset_s: float = 0.0,
    max_events: int = 200_000,
):
    """The exact linear one-period map of the loop (target 0, no speed limit, no clip).

    State ``x = [q, u, c, y_visible, y_{-L}, ..., y_{-1}]`` at the start of a hyperperiod
    ``P = lcm(T_p, T_r)``, where ``y_{-i}`` are the ``L = floor(T_d / T_r)`` measurements
    still in flight. The map is composed from the same events as
    :func:`simulate_one_joint`, so it is exact for any rational rates.

    Returns:
        ``(Phi, P, n_robot)``: the matrix with ``x(P) = Phi x(0)``, the hyperperiod [s],
        and the number of robot periods in it.
    Raises:
        ConfigurationError: bad parameters, or more than ``max_events`` events per
        hyperperiod (nearly incommensurate rates).
    """
    gain = _check_gain(gain)
    tau = positive_finite(tau, "tau")
    nonnegative_finite(alpha, "alpha")
    clocks = _Clocks(f_h, f_r, delay_s, fix, planner_offset_s)
    period = clocks.hyperperiod()
    n_robot = int(period / clocks.T_r)
    n_events = int(period / clocks.T_p) + 2 * n_robot
    if n_events > max_events:
        raise ConfigurationError(
            f"the hyperperiod {float(period)!r} s holds {n_events} events (> max_events="
            f"{max_events}); use rates with a larger common divisor or characteristic_polynomial"
        )
    events, unit = clocks.schedule(period, inclusive=False)
    n_flight = clocks.in_flight
    n_base = 4 + n_flight
    # Rows: q, u, c, y_visible, then y_m for m = -L .. n_robot - 1.
    x = np.zeros((4 + n_flight + n_robot, n_base))
    x[:n_base] = np.eye(n_base)
    slot = lambda m: 4 + n_flight + m  # noqa: E731 (index of measurement m)
    p_own = 1.0 - gain - alpha * float(clocks.T_p)
    pull = alpha * float(clocks.T_p)

    def flow(dt_units):
        a = math.exp(-dt_units / unit / tau)
        x[0] = a * x[0] + (1.0 - a) * x[1]

    now = 0
    for time, kind, index in events:
        if time != now:
            flow(time - now)
            now = time
        if kind == _ROBOT:
            x[1] = x[2]
            x[slot(index)] = x[0]
        elif kind == _ARRIVAL:
            x[3] = x[slot(index)]
        elif fix == "own_command":
            x[2] = p_own * x[2] + pull * x[3]
        else:
            x[2] = x[2] - gain * x[3]
    flow(int(period * unit) - now)
    rows = [0, 1, 2, 3] + [slot(n_robot + m) for m in range(-n_flight, 0)]
    return x[rows], float(period), n_robot


# ---------------------------------------------------------------------------
# Robot-period characteristic polynomial and Jury's test
# ---------------------------------------------------------------------------


def _tick_split(clocks: _Clocks, ticks_per_robot_period: float):
    """(D0, n_new, n_old): measurement age and how many planner ticks see each age."""
    s = (clocks.T_d - clocks.offset) / clocks.T_r
    d0 = math.floor(s)
    phi = float(s - d0)
    n = ticks_per_robot_period
    if abs(n - round(n)) < 1e-9 and round(n) >= 1:
        n_int = round(n)
        n_old = math.ceil(Fraction(s - d0) * n_int)  # ticks j < phi N see the older one
        return d0, float(n_int - n_old), float(n_old)
    return d0, (1.0 - phi) * n, phi * n


def characteristic_polynomial(
    f_h: float,
    f_r: float,
    delay_s: float,
    tau: float = 0.05,
    gain: float = 1.0,
    fix: str = "none",
    *,
    alpha: float = 1.0,
    planner_offset_s: float = 0.0,
) -> np.ndarray:
    """Characteristic polynomial of the loop lifted to the robot period ``T_r``.

    The variable ``z`` shifts by one robot period. Coefficients highest power first
    (numpy order). Exact when ``N = f_p / f_r`` is an integer (``f_p`` the planner rate);
    otherwise the tick counts are replaced by their averages (see the module docstring).

    - "none" and "rate_match" (``N = 1``):
      ``z^(D0+1) (z - 1)(z - a) + g (1 - a)(n_new z + n_old)``, ``a = exp(-T_r / tau)``.
    - "own_command": the ``N`` ticks ``c <- p c + alpha T_h y`` compose to
      ``c <- p^N c + w_new y_new + w_old y_old``, giving
      ``z^(D0+1) (z - a)(z - p^N) - (1 - a)(w_new z + w_old)``; needs integer ``N >= 1``
      (use :func:`lifted_monodromy` otherwise).
    Raises:
        ConfigurationError: bad parameters; own_command with a non-integer ``N``.
    """
    gain = _check_gain(gain)
    tau = positive_finite(tau, "tau")
    nonnegative_finite(alpha, "alpha")
    clocks = _Clocks(f_h, f_r, delay_s, fix, planner_offset_s)
    n = float(clocks.T_r / clocks.T_p)
    d0, n_new, n_old = _tick_split(clocks, n)
    a = math.exp(-float(clocks.T_r) / tau)
    lag = np.array([1.0, -a])
    shift = np.zeros(d0 + 2)
    shift[0] = 1.0  # z^(D0+1)
    if fix != "own_command":
        loop = np.polymul(shift, np.polymul([1.0, -1.0], lag))
        return np.polyadd(loop, gain * (1.0 - a) * np.array([n_new, n_old]))
    if abs(n - round(n)) > 1e-9 or round(n) < 1:
        raise ConfigurationError(f"own_command needs an integer f_h/f_r >= 1 here, got {n!r}; use lifted_monodromy")
    n_int, n_old_i = round(n), round(n_old)
    pull = alpha * float(clocks.T_p)
    p = 1.0 - gain - pull
    powers = p ** np.arange(n_int - 1, -1, -1)  # weight of tick j: p^(N-1-j)
    w_old, w_new = pull * powers[:n_old_i].sum(), pull * powers[n_old_i:].sum()
    loop = np.polymul(shift, np.polymul(lag, [1.0, -(p**n_int)]))
    return np.polysub(loop, (1.0 - a) * np.array([w_new, w_old]))


def is_stable_jury(coeffs) -> bool:
    """Jury's test: are all roots of the polynomial strictly inside the unit circle?

    Args:
        coeffs: real coefficients, highest power first (numpy order); leading zeros
            are dropped. A constant polynomial has no roots (stable).
    Returns:
        True if every root has modulus < 1; False on or outside the circle.
    Raises:
        ConfigurationError: non-finite coefficients or the zero polynomial.
    """
    a = np.trim_zeros(np.asarray(coeffs, dtype=float), "f")
    if a.ndim != 1 or a.size == 0 or not np.all(np.isfinite(a)):
        raise ConfigurationError(f"coeffs must be finite and not all zero, got {coeffs!r}")
    if a[0] < 0:
        a = -a
    n = a.size - 1
    if n == 0:
        return True
    # Necessary conditions: P(1) > 0, (-1)^n P(-1) > 0, |a_0| < a_n.
    if np.polyval(a, 1.0) <= 0 or (-1) ** n * np.polyval(a, -1.0) <= 0 or abs(a[-1]) >= a[0]:
        return False
    # Table rows in ascending powers: row[0] is the constant term.
    row = a[::-1].copy()
    while row.size > 3:
        reduced = row[0] * row[:-1] - row[-1] * row[:0:-1]  # b_k = a0 a_k - a_n a_(n-k)
        scale = np.max(np.abs(reduced))
        if scale == 0:
            return False
        row = reduced / scale  # positive scaling keeps every inequality
        if abs(row[0]) <= abs(row[-1]):
            return False
    return True


def spectral_radius(
    f_h: float,
    f_r: float,
    delay_s: float,
    tau: float = 0.05,
    gain: float = 1.0,
    fix: str = "none",
    *,
    model: str = "exact",
    alpha: float = 1.0,
    planner_offset_s: float = 0.0,
) -> float:
    """Largest pole modulus per robot period (< 1: stable, > 1: growing oscillation).

    Args:
        model: "exact" (eigenvalues of :func:`lifted_monodromy`, normalised to one
            robot period: ``rho_P^(T_r / P)``) or "polynomial" (roots of
            :func:`characteristic_polynomial`).
    """
    if model == "exact":
        phi, _, n_robot = lifted_monodromy(
            f_h, f_r, delay_s, tau, gain, fix, alpha=alpha, planner_offset_s=planner_offset_s
        )
        return float(np.max(np.abs(np.linalg.eigvals(phi)))) ** (1.0 / n_robot)
    if model == "polynomial":
        coeffs = characteristic_polynomial(
            f_h, f_r, delay_s, tau, gain, fix, alpha=alpha, planner_offset_s=planner_offset_s
        )
        roots = np.roots(coeffs)
        return float(np.max(np.abs(roots))) if roots.size else 0.0
    raise ConfigurationError(f"model must be 'exact' or 'polynomial', got {model!r}")


def own_command_small_gain(f_h: float, gain: float = 1.0, alpha: float = 1.0, servo_gain: float = 1.0) -> float:
    """Peak-norm loop gain ``servo_gain alpha T_h / (1 - |1 - g - alpha T_h|)`` of own_command.

    ``servo_gain``: the peak-norm gain of the path from commands to measurements, 1 for the
    first-order lag, :data:`FEEDFORWARD_SERVO_PEAK_GAIN` for the diagram's servo. Below 1 the
    own_command loop is stable for every robot rate and delay.
    """
    gain = _check_gain(gain)
    pull = nonnegative_finite(alpha, "alpha") / positive_finite(f_h, "f_h")
    servo_gain = positive_finite(servo_gain, "servo_gain")
    denominator = 1.0 - abs(1.0 - gain - pull)
    return math.inf if denominator <= 0 else servo_gain * pull / denominator


def _naive_gain_margin(f_r: float, delay_s: float, tau: float, gain: float) -> float:
    """Largest K = g N such that the averaged naive polynomial is stable on (0, K]."""
    clocks = _Clocks(f_r, f_r, delay_s, "none", 0.0)  # the planner rate does not enter
    s = clocks.T_d / clocks.T_r
    d0 = math.floor(s)
    phi = float(s - d0)
    a = math.exp(-float(clocks.T_r) / tau)
    base = np.zeros(d0 + 2)
    base[0] = 1.0
    base = np.polymul(base, np.polymul([1.0, -1.0], [1.0, -a]))

    def stable(k):
        return is_stable_jury(np.polyadd(base, k * (1.0 - a) * np.array([1.0 - phi, phi])))

    # Scan up from small K (the integrator pole enters the disc for K > 0), then bisect.
    step = k = 1e-3
    if not stable(k):
        return 0.0
    while stable(k + step):
        k += step
        step *= 1.5
        if k > 1e3:
            return math.inf
    lo, hi = k, k + step
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


def _first_unstable_scan(f_r, delay_s, tau, gain, f_h_step, f_h_max):
    """Largest multiple of f_h_step such that it and all smaller ones are exactly stable."""
    last_stable = 0.0
    for i in range(1, int(f_h_max / f_h_step) + 1):
        f_h = i * f_h_step
        if spectral_radius(f_h, f_r, delay_s, tau, gain, "none") >= 1.0 - 1e-12:
            return last_stable
        last_stable = f_h
    return math.inf


def stability_boundary(
    f_r_values,
    delay_s: float,
    tau: float = 0.05,
    gain: float = 1.0,
    fix: str = "none",
    *,
    model: str = "averaged",
    f_h_step: float = 1.0,
    f_h_max: float | None = None,
) -> np.ndarray:
    """Largest haptic rate f_h [Hz] for which the loop is stable, for each robot rate.

    - "none", ``model="averaged"``: ``K_max f_r / g``, with ``K_max`` the gain margin of
      the robot-period polynomial with average tick counts (it depends on ``a``, ``D0``
      and ``phi`` but not on ``N``). Exact for integer ``N``; it misses the narrow
      instability tongues of non-integer ratios (parametric resonance at the beat
      frequency ``|f_h - k f_r|``), so use it as the line on a heatmap.
    - "none", ``model="exact"``: scans ``f_h = f_h_step, 2 f_h_step, ...`` with
      :func:`lifted_monodromy` and returns the last ``f_h`` before the first one whose
      spectral radius is >= 1 (marginal counts as unstable); ``inf`` if none up to
      ``f_h_max`` (default ``2 f_r / g``). Slow: one monodromy per step.
    - "rate_match": the planner runs at ``f_r`` whatever ``f_h`` is: ``inf`` if that loop
      is strictly stable, else 0 (with ``g = 1`` and no delay it is marginal: 0).
    - "own_command": ``inf``: the small-gain certificate (:func:`own_command_small_gain`)
      holds for every ``f_h > alpha / (1 - g / 2)`` with this module's first-order lag
      (``gamma = 1``), and at ``g = 1`` for every ``f_h > (1 + gamma) alpha = 2.27 alpha`` with the
      diagram's servo (``gamma`` = :data:`FEEDFORWARD_SERVO_PEAK_GAIN`), and gets better as ``f_h`` grows.
    Returns:
        Array of f_h [Hz], one per robot rate; ``inf`` means no upper bound.
    """
    gain = _check_gain(gain)
    tau = positive_finite(tau, "tau")
    _check_fix(fix)
    if model not in ("averaged", "exact"):
        raise ConfigurationError(f"model must be 'averaged' or 'exact', got {model!r}")
    f_h_step = positive_finite(f_h_step, "f_h_step")
    f_r_values = np.atleast_1d(np.asarray(f_r_values, dtype=float))
    out = np.empty(f_r_values.shape)
    for i, f_r in enumerate(f_r_values):
        f_r = positive_finite(f_r, "f_r")
        if fix == "none" and model == "averaged":
            out[i] = _naive_gain_margin(f_r, delay_s, tau, gain) * f_r / gain
        elif fix == "none":
            top = 2.0 * f_r / gain if f_h_max is None else positive_finite(f_h_max, "f_h_max")
            out[i] = _first_unstable_scan(f_r, delay_s, tau, gain, f_h_step, top)
        elif fix == "rate_match":
            coeffs = characteristic_polynomial(f_r, f_r, delay_s, tau, gain, "rate_match")
            out[i] = math.inf if is_stable_jury(coeffs) else 0.0
        else:
            out[i] = math.inf
    return out


# ---------------------------------------------------------------------------
# The diagram's loop: its link ends, the guard's smooth following, a second-order servo
# ---------------------------------------------------------------------------

# Event kinds of the diagram's loop, in the order they run at one instant.
_CMD_ARRIVAL, _GUARD, _LATCH, _SAMPLE, _FB_ARRIVAL, _TICK = range(6)
_STATE = ("q", "v", "s", "v_ff", "c", "c_arrived", "c_delivered", "y_arrived", "y_delivered")


def _servo2_flow(x: dict, dt: float, omega: float) -> None:
    """Exact flow of q'' = omega^2 (s - q) + 2 omega (v_ff - v) over ``dt`` [s] (s, v_ff held), on rows."""
    e = math.exp(-omega * dt)
    rest = x["s"] + (2.0 / omega) * x["v_ff"]  # where q settles: v = 0
    dq, v = x["q"] - rest, x["v"]
    x["q"] = rest + e * ((1.0 + omega * dt) * dq + dt * v)
    x["v"] = e * (-omega * omega * dt * dq + (1.0 - omega * dt) * v)


def diagram_monodromy(
    f_p: float,
    f_r: float,
    command_delay_s: float,
    feedback_delay_s: float,
    guard_latency_s: float,
    omega: float = SERVO_BANDWIDTH_RAD_S,
    gain: float = 1.0,
    joint_feedback: str = "measured",
    *,
    alpha: float = 0.5,
    follow: bool = True,
    feedforward: bool = True,
    link_latency: bool = True,
    max_events: int = 200_000,
):
    """The exact linear one-period map of one joint of the *diagram's* loop (target 0, no clamps).

    What :func:`lifted_monodromy` leaves out, each of which can be switched off to see its share:

    - ``link_latency``: the link ends at the planner. A link sends what its input held before the
      tick (so the command computed at planner tick ``k`` leaves at tick ``k + 1``), and delivers
      after the receiver's tick (so the planner uses the measurement delivered at its previous
      tick): one planner period each way (off: the planner reads the newest arrived measurement
      and its command leaves at once, the thesis's read-compute-send loop);
    - ``follow``: SafetySaturation moves the fraction ``min(1, f_p / f_r)`` of the way to the
      delivered command per robot tick, ``guard_latency_s`` after the robot tick (off: the whole way);
    - ``feedforward``: the guard's velocity feed-forward ``v_ff`` (its step over one robot
      period), which the PD servo tracks;
    - the servo itself: critically damped, second order, ``q'' = omega^2 (s - q) + 2 omega (v_ff - v)``.

    The planner ticks at ``f_p`` [Hz]: "measured" ``c <- c - g y``, "own_command"
    ``c <- (1 - g - alpha/f_p) c + (alpha/f_p) y``, "measured_step" ``c <- (1 - g) y`` (the
    literal reading: measured angles + step; at ``g = 1`` the command is the target, no loop); the robot ticks at
    ``f_r`` (commands and
    measurements); each link delays by its delay [s] (a zero delay still never delivers in the
    tick it sent). The state is ``q, v, s, v_ff, c``, the link ends' held values and the packets
    in flight at the start of the hyperperiod ``P = lcm(1/f_p, 1/f_r)``.

    Returns:
        ``(Phi, P, n_robot)`` as :func:`lifted_monodromy`.
    Raises:
        ConfigurationError: bad parameters or too many events per hyperperiod.
    """
    gain = _check_gain(gain)
    omega = positive_finite(omega, "omega")
    if joint_feedback not in ("measured", "own_command", "measured_step"):
        raise ConfigurationError(
            f"joint_feedback must be 'measured', 'own_command' or 'measured_step', got {joint_feedback!r}"
        )
    nonnegative_finite(alpha, "alpha")
    T_p = 1 / Fraction(positive_finite(f_p, "f_p")).limit_denominator(_RATE_DENOMINATOR)
    T_r = 1 / Fraction(positive_finite(f_r, "f_r")).limit_denominator(_RATE_DENOMINATOR)
    if not 0.0 <= nonnegative_finite(guard_latency_s, "guard_latency_s") <= float(T_r) + 1e-12:
        raise ConfigurationError(f"guard_latency_s must be in [0, 1/f_r], got {guard_latency_s!r}")
    # A zero delay still delivers one tick later: an infinitesimal transport time.
    d_c, d_f = (
        Fraction(nonnegative_finite(d, name)).limit_denominator(_TIME_DENOMINATOR) or Fraction(1, 10**6)
        for d, name in ((command_delay_s, "command_delay_s"), (feedback_delay_s, "feedback_delay_s"))
    )
    guard = Fraction(guard_latency_s).limit_denominator(_TIME_DENOMINATOR) % T_r
    period = _common_period(T_p, T_r)
    n_robot, n_plan = int(period / T_r), int(period / T_p)
    if n_plan + 4 * n_robot > max_events:
        raise ConfigurationError(
            f"the hyperperiod {float(period)!r} s holds more than max_events={max_events} "
            "events; use rates with a larger common divisor"
        )
    # Sends (kind, index, time) whose packets arrive in [0, P); the ones sent before 0 are state.
    sends = [("c", k, k * T_p) for k in range(-math.ceil(d_c / T_p) - 1, n_plan)]
    sends += [("y", m, m * T_r) for m in range(-math.ceil(d_f / T_r) - 1, n_robot)]
    flight = [(kind, i) for kind, i, t in sends if t < 0 <= t + (d_c if kind == "c" else d_f)]
    names = list(_STATE) + [f"{kind}{i}" for kind, i in flight]
    basis = np.eye(len(names))
    x = {name: basis[j] for j, name in enumerate(names)}
    events = []
    for kind, i, t in sends:
        arrival = t + (d_c if kind == "c" else d_f)
        if 0 <= arrival < period:
            events.append((arrival, _CMD_ARRIVAL if kind == "c" else _FB_ARRIVAL, f"{kind}{i}"))
    events += [(m * T_r, _LATCH, m) for m in range(n_robot)] + [(m * T_r, _SAMPLE, f"y{m}") for m in range(n_robot)]
    events += [(m * T_r + guard, _GUARD, m) for m in range(n_robot)]
    events += [(k * T_p, _TICK, f"c{k}") for k in range(n_plan)]
    events.sort(key=lambda e: (e[0], e[1]))
    follow_fraction = min(1.0, float(T_r / T_p)) if follow else 1.0
    pull = alpha * float(T_p)
    now = Fraction(0)
    for time, kind, name in events:
        if time != now:
            _servo2_flow(x, float(time - now), omega)
            now = time
        if kind == _CMD_ARRIVAL:
            x["c_arrived"] = x[name]
        elif kind == _FB_ARRIVAL:
            x["y_arrived"] = x[name]
        elif kind == _LATCH:
            x["c_delivered"] = x["c_arrived"]
        elif kind == _SAMPLE:
            x[name] = x["q"]
        elif kind == _GUARD:
            step = follow_fraction * (x["c_delivered"] - x["s"])
            x["s"] = x["s"] + step
            x["v_ff"] = step / float(T_r) if feedforward else 0.0 * step
        else:  # planner tick
            y = x["y_delivered"] if link_latency else x["y_arrived"]
            if link_latency:
                x[name] = x["c"]  # the link sends what the planner held before this tick
            if joint_feedback == "measured":
                x["c"] = x["c"] - gain * y
            elif joint_feedback == "measured_step":
                x["c"] = (1.0 - gain) * y
            else:
                x["c"] = (1.0 - gain - pull) * x["c"] + pull * y
            if not link_latency:
                x[name] = x["c"]
            x["y_delivered"] = x["y_arrived"]
    _servo2_flow(x, float(period - now), omega)
    # Packets in flight at P play the part of those in flight at 0 (the schedule is periodic).
    shift = {"c": n_plan, "y": n_robot}
    rows = [x[name] for name in _STATE] + [x[f"{kind}{i + shift[kind]}"] for kind, i in flight]
    return np.array(rows), float(period), n_robot


def diagram_spectral_radius(*args, **kwargs) -> float:
    """Largest pole modulus per robot period of :func:`diagram_monodromy` (same arguments)."""
    phi, _, n_robot = diagram_monodromy(*args, **kwargs)
    return float(np.max(np.abs(np.linalg.eigvals(phi)))) ** (1.0 / n_robot)


def diagram_boundary_hz(
    f_r: float,
    command_delay_s: float,
    feedback_delay_s: float,
    guard_latency_s: float,
    omega: float = SERVO_BANDWIDTH_RAD_S,
    gain: float = 1.0,
    *,
    f_p_values=None,
    **switches,
) -> float:
    """The largest planner rate [Hz] of ``f_p_values`` (default 1, 2, ..., 2 f_r) below which every
    one is stable in :func:`diagram_monodromy` (measured wiring; marginal counts as unstable);
    0 if the slowest is not, ``inf`` if none fails. ``switches``: its ``follow``,
    ``feedforward``, ``link_latency``."""
    values = np.arange(1.0, 2.0 * f_r + 1.0) if f_p_values is None else np.sort(np.asarray(f_p_values, float))
    last = 0.0
    for f_p in values:
        if (
            diagram_spectral_radius(
                f_p, f_r, command_delay_s, feedback_delay_s, guard_latency_s, omega, gain, **switches
            )
            >= 1.0 - 1e-9
        ):
            return last
        last = float(f_p)
    return math.inf


def slow_planner_polynomial(gain: float = 1.0, link_latency: bool = True) -> np.ndarray:
    """The measured wiring per planner period when the planner is much slower than everything else
    (robot side followed at once, servo settled within a period, delays well under a period).

    With the diagram's link ends the planner uses the measurement of the command it computed three
    ticks earlier: ``c_k = c_(k-1) - g c_(k-3)``, i.e. ``z^3 - z^2 + g``, stable (Jury) iff
    ``g < (sqrt(5) - 1) / 2 = 0.618``; at ``g = 1`` its complex pair has modulus 1.151, at
    +-0.704 rad (a period of 8.9 planner ticks). Read-compute-send (``link_latency=False``): ``z - (1 - g)``,
    deadbeat at ``g = 1``.
    """
    gain = _check_gain(gain)
    return np.array([1.0, -1.0, 0.0, gain]) if link_latency else np.array([1.0, gain - 1.0])


def diagram_loop_arguments(scenario: Scenario) -> dict:
    """The :func:`diagram_monodromy` arguments of a scenario's first arm loop (its rates, link delays,
    guard latency and servo bandwidth; own-command wirings with their correction rate; the link ends'
    latency off for ``planner.link_phase: same_tick``, read-compute-send)."""
    return dict(
        f_p=scenario.planner_rate_hz,
        f_r=scenario.robot.command_rate_hz,
        command_delay_s=scenario.command_link.delay_s,
        feedback_delay_s=scenario.feedback_link.delay_s,
        guard_latency_s=safety_latency_s(scenario.robot, scenario.plant.time_step),
        omega=scenario.robot.servo_bandwidth_rad_s,
        gain=1.0,
        joint_feedback=scenario.planner.joint_feedback,
        alpha=scenario.planner.correction_rate,
        link_latency=scenario.planner.link_phase == "tick",
    )


def diagram_stable(scenario: Scenario) -> bool:
    """The diagram model's verdict (:func:`diagram_monodromy` with every element on) on a sweep
    scenario: stable iff the spectral radius is below 1."""
    return diagram_spectral_radius(**diagram_loop_arguments(scenario)) < 1.0 - 1e-9


# ---------------------------------------------------------------------------
# Verdicts on a scenario's wiring (the sweep's analytic columns and boundaries)
# ---------------------------------------------------------------------------

# The links never deliver in the tick they sent: an infinitesimal extra latency.
_SAME_TICK_LATENCY_S = 1e-6


def analytic_loop_delay_s(scenario: Scenario) -> float:
    """The return delay T_d [s] of the one-joint model that matches the diagram's loop.

    Both links' delays, plus the guard's latency (SafetySaturation takes the link's output
    one plant step after the link delivers it, :func:`drake_baxter.stations.timing.safety_latency_s`),
    plus an infinitesimal latency (the links never deliver at the sending tick).
    """
    return (
        scenario.command_link.delay_s
        + scenario.feedback_link.delay_s
        + safety_latency_s(scenario.robot, scenario.plant.time_step)
        + _SAME_TICK_LATENCY_S
    )


def first_order_boundary_hz(robot_hz: float, loop_delay_s: float, tau: float) -> float:
    return float(stability_boundary([robot_hz], loop_delay_s, tau, 1.0, "none", model="averaged")[0])


def second_order_gain_margin(delay_s: float, omega: float = SERVO_BANDWIDTH_RAD_S) -> float:
    """Largest integrator gain K [1/s] that keeps ``K/s * exp(-s T) * omega^2/(s + omega)^2`` stable.

    The continuous-time view of the measured wiring with the plant's actual servo (critically
    damped, bandwidth ``omega`` [rad/s]) instead of a first-order lag: the planner is an
    integrator of gain ``g f_p``, ``delay_s`` [s] the total dead time. With no delay the phase
    reaches -180 degrees at ``w = omega``, so ``K_max = 2 omega`` (Routh gives the same).
    """
    if not (math.isfinite(delay_s) and delay_s >= 0 and math.isfinite(omega) and omega > 0):
        raise ConfigurationError(f"delay_s must be >= 0 and omega > 0, got {delay_s!r}, {omega!r}")

    def excess_phase(w):  # phase of the loop + pi: positive below the crossover
        return math.pi / 2 - 2.0 * math.atan(w / omega) - w * delay_s

    lo, hi = 0.0, omega
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if excess_phase(mid) > 0 else (lo, mid)
    w = 0.5 * (lo + hi)
    return w * (1.0 + (w / omega) ** 2)


def second_order_boundary_hz(
    robot_hz: float, loop_delay_s: float, omega: float = SERVO_BANDWIDTH_RAD_S, gain: float = 1.0
) -> float:
    """The planner rate f_p [Hz] below which the measured wiring is stable, second-order servo model.

    Dead time ``loop_delay_s + T_r / 2 + T_p / 2`` (the two zero-order holds count half a
    period each), integrator gain ``gain * f_p``; solved for the f_p at which the gain
    equals :func:`second_order_gain_margin` (bisection: the margin falls as f_p grows).
    """

    def surplus(f_p):
        return second_order_gain_margin(loop_delay_s + 0.5 / robot_hz + 0.5 / f_p, omega) - gain * f_p

    lo, hi = 1e-6, 4.0 * omega / gain
    for _ in range(100):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if surplus(mid) > 0 else (lo, mid)
    return math.sqrt(lo * hi)


def analytic_stable(scenario: Scenario, tau: float) -> bool:
    """The one-joint analysis' verdict (unit gain, exact lifted model) on a sweep scenario's wiring.

    The spectral radius of :func:`drake_baxter.analysis.rate_loop_analysis.lifted_monodromy` at the
    scenario's planner rate, robot rate and :func:`analytic_loop_delay_s`, with the servo
    lag ``tau`` [s]; own-command wirings use the planner's correction rate as the pull.
    Stable iff the radius is below 1 (marginal counts as unstable). measured_step: stable (at unit
    gain its linear command is the target itself, ``c = (1 - g) y + g r = r``: no loop to lose).
    """
    if scenario.planner.joint_feedback == "measured_step":
        return True
    own = scenario.planner.joint_feedback == "own_command"
    radius = spectral_radius(
        scenario.planner_rate_hz,
        scenario.robot.command_rate_hz,
        analytic_loop_delay_s(scenario),
        tau,
        1.0,
        "own_command" if own else "none",
        model="exact",
        alpha=scenario.planner.correction_rate,
    )
    return radius < 1.0 - 1e-9


def servo2_stable(scenario: Scenario) -> bool:
    """The second-order-servo verdict: measured wiring stable iff its planner rate is below
    :func:`second_order_boundary_hz` at the scenario's servo bandwidth; own command always (the
    peak-norm small-gain certificate with the diagram's servo, :func:`own_command_small_gain` with
    ``servo_gain=FEEDFORWARD_SERVO_PEAK_GAIN``, holds for every Omni rate above 1.14 Hz at the
    diagram's alpha = 0.5/s, whatever the delay); measured_step always (its linear command is the
    target at unit gain).
    """
    if scenario.planner.joint_feedback in ("own_command", "measured_step"):
        return True
    return scenario.planner_rate_hz < second_order_boundary_hz(
        scenario.robot.command_rate_hz, analytic_loop_delay_s(scenario), scenario.robot.servo_bandwidth_rad_s
    )
