"""The generalized-momentum observer of an arm's external joint torques (De Luca and Mattone 2003).

With p = M(q) v the arm's generalized momentum, the rigid-body equations give

    p_dot = tau + C(q, v)^T v + tau_g(q) + tau_ext

(tau the actuation minus the joint damping, tau_g the gravity as a generalized force, using
M_dot = C + C^T), so the residual

    r = K (p - p(0) - integral(tau + C^T v + tau_g + r) dt)

obeys r_dot = K (tau_ext - r): a first-order low-pass of the external torque with time constant 1 / K,
from the measured joint state and the joint torques alone (no acceleration, no force sensor).
:func:`observer_step` is one sample of it, the integral by the trapezoidal rule on the configuration
terms (the actuation is the one applied over the sample, as a discrete plant reports it).
"""

from __future__ import annotations

import numpy as np

__all__ = ["impact_ratio", "observer_step"]


def observer_step(
    p_hat: np.ndarray,
    r: np.ndarray,
    beta_prev: np.ndarray,
    p: np.ndarray,
    tau: np.ndarray,
    beta: np.ndarray,
    gain: float,
    h: float,
) -> tuple[np.ndarray, np.ndarray]:
    """One sample of the observer: returns (p_hat, r) after it.

    Args:
        p_hat: the model's momentum, p(0) + the integral so far [N m s].
        r: the residual of the last sample [N m].
        beta_prev, beta: C^T v + tau_g at the last sample and at this one [N m].
        p: the measured momentum M(q) v at this sample [N m s].
        tau: the joint torque applied over the sample (actuation minus damping) [N m].
        gain: K [1/s], with gain * h < 2 (the discrete filter's stability).
        h: the sample period [s].
    """
    p_hat = p_hat + h * (tau + 0.5 * (beta_prev + beta) + r)
    return p_hat, gain * (p - p_hat)


def impact_ratio(r: np.ndarray, threshold: np.ndarray) -> float:
    """The largest |r_i| / threshold_i: an impact when above 1 [-]."""
    return float((np.abs(r) / threshold).max())  # the method: np.max's dispatch costs more than the max
