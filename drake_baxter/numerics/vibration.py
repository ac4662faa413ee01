"""A vibration metric a reader can recompute from a logged joint-velocity signal.

The thesis (5.5) reports that Baxter's arms "started to vibrate" when the Omni updated
faster than Baxter. The operator commands slow motion: a hand moving a stylus has
almost all its power below a couple of hertz. Vibration is joint motion the operator
did not ask for, so the metric is the share of joint-velocity power above the
operator's command bandwidth:

- ``hf_power_ratio``: remove each joint's mean velocity, apply a Hann window, take
  the periodogram ``|FFT|^2`` (numpy only), sum it over joints, and divide the power
  at frequencies strictly above ``command_bandwidth_hz`` by the total (0 if the total
  is 0). In [0, 1]. Two sinusoids of equal amplitude, one on each side of the
  bandwidth, give 1/2.
- ``oscillation_index``: ``hf_power_ratio`` itself (one number in [0, 1]).
- ``vibrating``: ``oscillation_index > vibrating_threshold``, default 0.2: the
  high-frequency part then has at least half the RMS velocity of the commanded part
  (power ratio 0.2/0.8 = 1/4, amplitude ratio 1/2), a shaking anyone watching the arm
  would see; servo transients of a calm loop stay far below it. And that part's RMS
  velocity (``sqrt(index x the summed variance of the joints' velocities)``) must be above
  ``noise_floor``: an arm held still has only numerical noise, whose share above the
  bandwidth can be anything.
- ``sign_reversals_per_s``: per joint, how often the velocity changes sign, counted
  with hysteresis: a reversal is a swing from above ``+noise_floor`` to below
  ``-noise_floor`` or back [rad/s], so numerical noise below the floor counts 0. A
  sinusoid of frequency f and amplitude above the floor gives 2 f per second.
- ``diverged``: any non-finite ``q`` or ``qdot`` sample; or, when ``q`` and
  ``q_target`` are given, ``max |q - q_target| > tracking_error_bound`` [rad]; or, when
  ``speed_limit`` is given, some joint's ``|qdot|`` within 0.1 % of its limit in more
  than ``saturation_fraction`` of the samples (a loop that has lost linear control and
  is bang-banging against the speed limit: the bounded form of a divergence).

A log with non-finite samples is not an error (it is what a divergence looks like):
the spectral metrics are then NaN, ``vibrating`` is False and ``diverged`` is True.
Check ``diverged`` first.
"""

from __future__ import annotations

import numpy as np

from drake_baxter.errors import ConfigurationError

__all__ = ["oscillation_metrics", "power_above", "sign_reversals"]

#: Relative tolerance on the sample spacing for a log to count as uniform.
UNIFORM_SAMPLING_TOLERANCE = 1e-6


def _as_log(name: str, values, n_samples: int) -> np.ndarray:
    values = np.asarray(values, dtype=float)
    if values.ndim == 1:
        values = values[:, None]
    if values.ndim != 2 or values.shape[0] != n_samples:
        raise ConfigurationError(
            f"{name} must have shape (n_samples={n_samples},) or (n_samples, n_joints), got {values.shape}"
        )
    return values


#: Samples the metric's spectrum needs at least.
MIN_SAMPLES = 8


def _sample_period(t) -> float:
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < MIN_SAMPLES:
        raise ConfigurationError(f"t must be 1-D with at least {MIN_SAMPLES} samples, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ConfigurationError("t must be finite")
    steps = np.diff(t)
    dt = float(np.mean(steps))
    if not dt > 0 or np.max(np.abs(steps - dt)) > UNIFORM_SAMPLING_TOLERANCE * dt:
        raise ConfigurationError(
            f"t must be uniformly sampled and increasing (spacing from {steps.min()!r} to {steps.max()!r} s)"
        )
    return dt


def power_above(qdot, sample_period: float, cutoff_hz: float) -> float:
    """Share of the Hann-windowed periodogram power above ``cutoff_hz`` [Hz].

    Args:
        qdot: (n_samples, n_joints) finite velocities [rad/s], uniformly sampled.
        sample_period: [s].
    Returns:
        Power at frequencies > cutoff over all power, summed over joints (0 for a
        constant signal).
    """
    qdot = np.asarray(qdot, dtype=float)
    centred = qdot - qdot.mean(axis=0)
    if np.max(np.abs(centred)) <= 1e-12 * max(np.max(np.abs(qdot)), 1e-300):
        return 0.0  # constant signal: what is left is rounding
    window = np.hanning(centred.shape[0])[:, None]
    power = np.sum(np.abs(np.fft.rfft(centred * window, axis=0)) ** 2, axis=1)
    freqs = np.fft.rfftfreq(centred.shape[0], d=sample_period)
    total = float(power.sum())
    return 0.0 if total == 0.0 else float(power[freqs > cutoff_hz].sum()) / total


def sign_reversals(qdot, noise_floor: float) -> np.ndarray:
    """Per joint, the number of swings from > +noise_floor to < -noise_floor or back.

    Args:
        qdot: (n_samples, n_joints) velocities [rad/s]. noise_floor: [rad/s] (>= 0).
    """
    qdot = np.asarray(qdot, dtype=float)
    counts = np.zeros(qdot.shape[1], dtype=int)
    for j in range(qdot.shape[1]):
        # Sign of each sample that clears the floor; samples inside it keep the last state.
        states = np.sign(qdot[:, j]) * (np.abs(qdot[:, j]) > noise_floor)
        states = states[states != 0]
        counts[j] = int(np.count_nonzero(np.diff(states)))
    return counts


def oscillation_metrics(
    t,
    qdot,
    *,
    command_bandwidth_hz: float = 2.0,
    noise_floor: float = 0.01,
    vibrating_threshold: float = 0.2,
    q=None,
    q_target=None,
    tracking_error_bound: float = 0.5,
    speed_limit=None,
    saturation_fraction: float = 0.2,
) -> dict:
    """Vibration metrics of a joint-velocity log (definitions in the module docstring).

    Args:
        t: (n_samples,) uniformly spaced sample times [s].
        qdot: (n_samples,) or (n_samples, n_joints) joint velocities [rad/s].
        command_bandwidth_hz: the operator's command bandwidth [Hz].
        noise_floor: hysteresis band for sign reversals [rad/s].
        vibrating_threshold: oscillation_index above which the log counts as vibrating.
        q, q_target: optional positions and targets [rad], same shape as ``qdot``.
        tracking_error_bound: [rad], used with ``q`` and ``q_target``.
        speed_limit: optional speed limit per joint (scalar or (n_joints,)) [rad/s].
        saturation_fraction: share of samples at the speed limit that counts as diverged.
    Returns:
        dict with ``hf_power_ratio``, ``oscillation_index`` (floats),
        ``sign_reversals_per_s`` ((n_joints,) array), ``vibrating``, ``diverged``
        (bools), and ``saturated_fraction`` and ``max_tracking_error`` (NaN when not
        computed).
    Raises:
        ConfigurationError: non-uniform or non-finite ``t``, wrong shapes, bad parameters.
    """
    dt = _sample_period(t)
    duration = float(t[-1] - t[0])
    qdot = _as_log("qdot", qdot, len(t))
    for name, value in (("command_bandwidth_hz", command_bandwidth_hz), ("tracking_error_bound", tracking_error_bound)):
        if not np.isfinite(value) or value <= 0:
            raise ConfigurationError(f"{name} must be finite and > 0, got {value!r}")
    if not np.isfinite(noise_floor) or noise_floor < 0:
        raise ConfigurationError(f"noise_floor must be finite and >= 0, got {noise_floor!r}")
    for name, value in (("vibrating_threshold", vibrating_threshold), ("saturation_fraction", saturation_fraction)):
        if not 0.0 <= value <= 1.0:
            raise ConfigurationError(f"{name} must be in [0, 1], got {value!r}")
    if command_bandwidth_hz >= 0.5 / dt:
        raise ConfigurationError(
            f"command_bandwidth_hz={command_bandwidth_hz!r} must be below the Nyquist "
            f"frequency {0.5 / dt!r} Hz of the log"
        )

    finite = bool(np.all(np.isfinite(qdot)))
    max_tracking_error = float("nan")
    if (q is None) != (q_target is None):
        raise ConfigurationError("q and q_target must be given together")
    if q is not None:
        q = _as_log("q", q, len(t))
        q_target = _as_log("q_target", q_target, len(t))
        if q.shape != qdot.shape or q_target.shape != qdot.shape:
            raise ConfigurationError(f"q {q.shape} and q_target {q_target.shape} must match qdot {qdot.shape}")
        finite = finite and bool(np.all(np.isfinite(q)))
        if finite:
            max_tracking_error = float(np.max(np.abs(q - q_target)))
    saturated = float("nan")
    if speed_limit is not None:
        limit = np.broadcast_to(np.asarray(speed_limit, dtype=float), (qdot.shape[1],))
        if not np.all(limit > 0):
            raise ConfigurationError(f"speed_limit must be > 0, got {speed_limit!r}")
        if finite:
            saturated = float(np.mean(np.any(np.abs(qdot) >= (1 - 1e-3) * limit, axis=1)))

    if not finite:
        nan = float("nan")
        return dict(
            hf_power_ratio=nan,
            oscillation_index=nan,
            sign_reversals_per_s=np.full(qdot.shape[1], nan),
            vibrating=False,
            diverged=True,
            saturated_fraction=saturated,
            max_tracking_error=max_tracking_error,
        )
    ratio = power_above(qdot, dt, command_bandwidth_hz)
    high_rms = float(np.sqrt(ratio * np.sum(np.var(qdot, axis=0))))
    diverged = bool(max_tracking_error > tracking_error_bound or saturated > saturation_fraction)
    return dict(
        hf_power_ratio=ratio,
        oscillation_index=ratio,
        sign_reversals_per_s=sign_reversals(qdot, noise_floor) / duration,
        vibrating=bool(ratio > vibrating_threshold and high_rms > noise_floor),
        diverged=diverged,
        saturated_fraction=saturated,
        max_tracking_error=max_tracking_error,
    )
