"""One axis of a Phantom Omni stylus held by an operator's hand: a mass-spring-damper with exact discretisation.

The force-feedback loop of the teleoperation renders a sampled force on the stylus; to know whether that
force makes the stylus buzz, the stylus must respond to it. Along the wall normal the stylus and the hand
holding it move together, so one axis is a single lumped mass:

    m x'' = F + f_push + k_h (x_h - x) + b_h (x_h' - x') - b_d x'

with ``m = m_d + m_h`` (device tip mass + hand mass), ``b_d`` the device's own viscous damping, ``k_h`` and
``b_h`` the hand's stiffness and damping about the point ``x_h`` where the operator wants the stylus to be
(the hand's set-point, moving at ``x_h'``), ``f_push`` a constant force the operator pushes with, and ``F``
the rendered force. Two operators bracket reality:

- :func:`held_stylus`: the hand's impedance as above (the default values below);
- :func:`force_source_operator`: no hand impedance at all, only ``f_push`` on the bare device. This is the
  operator of Colgate and Schenkel's passivity argument (the display must not generate energy whatever
  the operator does), so only the device's own damping ``b_d`` dissipates.

Parameter values (SI units) and where they come from:

- ``OMNI_TIP_MASS_KG = 0.045``: SensAble's PHANTOM Omni specification, "apparent mass at tip < 45 g".
- ``OMNI_DAMPING_NS_PER_M = 0.02``: **assumed**. SensAble publishes no viscous damping for the Omni (its
  sheet gives backdrive friction < 0.26 N, a Coulomb term not modelled here). Its amplifiers drive current,
  so there is little electrical damping; 0.02 N s/m is small against the hand's damping, so the held-stylus
  results hardly depend on it, while the force-source (passivity) results scale with it linearly.
- ``HAND_MASS_KG = 0.2``, ``HAND_DAMPING_NS_PER_M = 4.0``, ``HAND_STIFFNESS_N_PER_M = 200.0``: **assumed**,
  a relaxed pen-hold grasp. The haptics literature shows these grow with grip force and co-contraction
  (Hogan 1989, "Controlling impedance at the man/machine interface"; Kuchenbecker, Park and Niemeyer
  2003, "Characterizing the human wrist for improved haptic interaction"; Fu and Cavusoglu 2012 for a
  stylus on a PHANToM). For scale, one subject holding the handle of a HapticMaster (a whole-arm grasp,
  heavier than a pen hold) was fitted with 0.554 kg, 6.45 N s/m and 135 N/m (van Beek et al. 2015,
  Sci. Rep. 5:18004). The stability bounds are linear in the total damping, so other values rescale them.

Discretisation. Between device ticks the rendered force, the push and the set-point's velocity are held
(the Omni's servo loop applies one force per tick), so the state ``z = [x, x', x_h]`` obeys
``z' = A z + B u`` with ``u = [F, x_h', f_push]`` constant, and one tick of length ``dt`` is exactly
``z+ = Ad z + Bd u`` with ``[[Ad, Bd], [0, I]] = expm([[A, B], [0, 0]] dt)`` (:func:`expm`, numpy only).
The energy flows over a tick are quadratic forms of ``w = [z; u]`` and are integrated exactly too, by Van
Loan's block exponential (:class:`DiscreteDevice`): the work of the hand's external force on the stylus
and the device's damping loss. Together with the wall's work ``F (x+ - x)`` (exact for a held force) they
balance the kinetic and hand-spring energy to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from drake_baxter.errors import ConfigurationError
from drake_baxter.validation import finite_real, nonnegative_finite, positive_finite

__all__ = [
    "DEVICE_RATE_HZ",
    "HAND_DAMPING_NS_PER_M",
    "HAND_MASS_KG",
    "HAND_STIFFNESS_N_PER_M",
    "OMNI_DAMPING_NS_PER_M",
    "OMNI_TIP_MASS_KG",
    "DeviceParams",
    "DiscreteDevice",
    "continuous_model",
    "discrete_device",
    "expm",
    "force_source_operator",
    "free_response",
    "held_stylus",
    "simulate_held_inputs",
]

#: The Omni's servo-loop rate [Hz] (thesis and SensAble: about 1 kHz).
DEVICE_RATE_HZ = 1000.0
#: PHANTOM Omni apparent mass at the tip (SensAble specification: < 45 g) [kg].
OMNI_TIP_MASS_KG = 0.045
#: The Omni's viscous damping at the tip, assumed (not published) [N s/m].
OMNI_DAMPING_NS_PER_M = 0.02
#: Hand (and the part of the arm that moves with it) in a relaxed pen-hold grasp, assumed [kg].
HAND_MASS_KG = 0.2
#: The hand's damping, assumed [N s/m].
HAND_DAMPING_NS_PER_M = 4.0
#: The hand's stiffness about its set-point, assumed [N/m].
HAND_STIFFNESS_N_PER_M = 200.0

# State and input layout of the model.
_X, _V, _XH = range(3)
_F, _VH, _PUSH = range(3)


@dataclass(frozen=True)
class DeviceParams:
    """The lumped stylus + hand along one axis (see the module docstring for the values' sources).

    Attributes:
        device_mass_kg: the Omni's apparent mass at the tip [kg], > 0.
        device_damping_Ns_per_m: the Omni's own viscous damping [N s/m], >= 0.
        hand_mass_kg: hand mass moving with the stylus [kg], >= 0.
        hand_damping_Ns_per_m: the hand's damping [N s/m], >= 0.
        hand_stiffness_N_per_m: the hand's stiffness about its set-point [N/m], >= 0.
    """

    device_mass_kg: float = OMNI_TIP_MASS_KG
    device_damping_Ns_per_m: float = OMNI_DAMPING_NS_PER_M
    hand_mass_kg: float = HAND_MASS_KG
    hand_damping_Ns_per_m: float = HAND_DAMPING_NS_PER_M
    hand_stiffness_N_per_m: float = HAND_STIFFNESS_N_PER_M

    def __post_init__(self):
        # Frozen: store the validated floats (a numpy scalar or an int becomes a float).
        object.__setattr__(self, "device_mass_kg", positive_finite(self.device_mass_kg, "device_mass_kg"))
        for name in ("device_damping_Ns_per_m", "hand_mass_kg", "hand_damping_Ns_per_m", "hand_stiffness_N_per_m"):
            object.__setattr__(self, name, nonnegative_finite(getattr(self, name), name))

    @property
    def mass_kg(self) -> float:
        """Total moving mass, device + hand [kg]."""
        return self.device_mass_kg + self.hand_mass_kg

    @property
    def damping_Ns_per_m(self) -> float:
        """Total physical damping, device + hand [N s/m]: the b of the stability bounds."""
        return self.device_damping_Ns_per_m + self.hand_damping_Ns_per_m


def held_stylus(**overrides) -> DeviceParams:
    """The Omni held by a hand with the default (assumed) impedance; keyword overrides of any field."""
    return DeviceParams(**overrides)


def force_source_operator(
    device_mass_kg: float = OMNI_TIP_MASS_KG, device_damping_Ns_per_m: float = OMNI_DAMPING_NS_PER_M
) -> DeviceParams:
    """The bare Omni pushed by a pure force (no hand mass, damping or stiffness): Colgate's worst case."""
    return DeviceParams(device_mass_kg, device_damping_Ns_per_m, 0.0, 0.0, 0.0)


def expm(M) -> np.ndarray:
    """Matrix exponential of a square real matrix (numpy only: the project does not depend on SciPy).

    Scaling and squaring with the diagonal (6, 6) Pade approximant (Moler and Van Loan's "method 3",
    Golub and Van Loan Algorithm 11.3.1): scale by 2^-s so that the infinity norm is at most 1/2,
    where the approximant's relative error bound is 3.4e-16, then square s times.

    Raises:
        ConfigurationError: M is not a finite square matrix.
    """
    M = np.asarray(M, dtype=float)
    if M.ndim != 2 or M.shape[0] != M.shape[1] or not np.all(np.isfinite(M)):
        raise ConfigurationError(f"expm needs a finite square matrix, got shape {M.shape}")
    n = M.shape[0]
    norm = np.max(np.sum(np.abs(M), axis=1)) if n else 0.0
    s = max(0, int(np.ceil(np.log2(norm / 0.5)))) if norm > 0.5 else 0
    A = M / 2.0**s
    q = 6
    c = 1.0
    X = np.eye(n)
    N = np.eye(n)
    D = np.eye(n)
    for k in range(1, q + 1):
        c *= (q - k + 1) / (k * (2 * q - k + 1))
        X = A @ X
        N = N + c * X
        D = D + (-1) ** k * c * X
    E = np.linalg.solve(D, N)
    for _ in range(s):
        E = E @ E
    return E


def continuous_model(params: DeviceParams) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of ``z' = A z + B u``, ``z = [x, x', x_h]`` [m, m/s, m], ``u = [F, x_h', f_push]`` [N, m/s, N]."""
    m = params.mass_kg
    k_h, b_h, b_d = params.hand_stiffness_N_per_m, params.hand_damping_Ns_per_m, params.device_damping_Ns_per_m
    A = np.array([[0.0, 1.0, 0.0], [-k_h / m, -(b_h + b_d) / m, k_h / m], [0.0, 0.0, 0.0]])
    B = np.array([[0.0, 0.0, 0.0], [1.0 / m, b_h / m, 1.0 / m], [0.0, 1.0, 0.0]])
    return A, B


class DiscreteDevice(NamedTuple):
    """One device tick of length ``dt`` [s] with the inputs held, exactly.

    Attributes:
        Ad (3, 3), Bd (3, 3): ``z+ = Ad z + Bd u``.
        hand_work (6, 6): ``w^T hand_work w`` is the work [J] of the hand's external force
            ``f_push + k_h (x_h - x) + b_h (x_h' - x')`` on the moving mass over the tick, ``w = [z; u]``.
        device_loss (6, 6): ``w^T device_loss w`` is the energy [J] the device's damping dissipates.
        dt: the tick [s].
    """

    Ad: np.ndarray
    Bd: np.ndarray
    hand_work: np.ndarray
    device_loss: np.ndarray
    dt: float


def discrete_device(params: DeviceParams, dt: float = 1.0 / DEVICE_RATE_HZ) -> DiscreteDevice:
    """The exact one-tick map and energy integrals of ``params`` for a tick ``dt`` [s] (> 0)."""
    dt = positive_finite(dt, "dt")
    A, B = continuous_model(params)
    M = np.zeros((6, 6))
    M[:3, :3], M[:3, 3:] = A, B
    Phi = expm(M * dt)
    # Power of the hand's external force on the mass, p = h^T w * v, with h^T w that force.
    h = np.zeros(6)
    h[_X] = -params.hand_stiffness_N_per_m
    h[_V] = -params.hand_damping_Ns_per_m
    h[_XH] = params.hand_stiffness_N_per_m
    h[3 + _VH] = params.hand_damping_Ns_per_m
    h[3 + _PUSH] = 1.0
    e_v = np.zeros(6)
    e_v[_V] = 1.0
    Q_hand = 0.5 * (np.outer(h, e_v) + np.outer(e_v, h))
    Q_loss = params.device_damping_Ns_per_m * np.outer(e_v, e_v)
    return DiscreteDevice(
        Phi[:3, :3].copy(),
        Phi[:3, 3:].copy(),
        _integral_of_quadratic(M, Q_hand, dt),
        _integral_of_quadratic(M, Q_loss, dt),
        dt,
    )


def _integral_of_quadratic(M: np.ndarray, Q: np.ndarray, dt: float) -> np.ndarray:
    """``W = int_0^dt expm(M^T t) Q expm(M t) dt`` (Van Loan 1978): ``w0^T W w0`` integrates ``w^T Q w``."""
    n = M.shape[0]
    C = np.zeros((2 * n, 2 * n))
    C[:n, :n], C[:n, n:], C[n:, n:] = -M.T, Q, M
    F = expm(C * dt)
    W = F[n:, n:].T @ F[:n, n:]
    return 0.5 * (W + W.T)


def free_response(params: DeviceParams, t, x0: float, v0: float, hand_setpoint_m: float = 0.0):
    """Position and velocity of the unforced stylus (no rendered force, no push, set-point at rest).

    Evaluated by the matrix exponential of the model at each time, so it is the discretisation's own
    answer; the tests compare it with the closed-form mass-spring-damper response.

    Args:
        params: the device and hand.
        t: times (>= 0) [s], any shape.
        x0, v0: initial position [m] and velocity [m/s].
        hand_setpoint_m: where the hand holds the stylus [m] (ignored without hand stiffness).

    Returns:
        ``(x, v)`` arrays of t's shape [m, m/s].

    Raises:
        ConfigurationError: a time is negative or not finite, or an initial value is not finite.
    """
    t = np.asarray(t, dtype=float)
    if not np.all(np.isfinite(t)) or np.any(t < 0.0):
        raise ConfigurationError("free_response times must be finite and >= 0")
    z0 = np.array([finite_real(x0, "x0"), finite_real(v0, "v0"), finite_real(hand_setpoint_m, "hand_setpoint_m")])
    A, _ = continuous_model(params)
    x, v = np.empty(t.size), np.empty(t.size)
    for i, ti in enumerate(t.ravel()):
        z = expm(A * ti) @ z0
        x[i], v[i] = z[_X], z[_V]
    return x.reshape(t.shape), v.reshape(t.shape)


def simulate_held_inputs(device: DiscreteDevice, z0, inputs) -> tuple[np.ndarray, np.ndarray]:
    """Ticks of the device under given held inputs: the reference stepper (the loop kernel inlines it).

    Args:
        device: from :func:`discrete_device`.
        z0: initial ``[x, x', x_h]``.
        inputs: (n, 3) rows ``[F, x_h', f_push]``, one per tick.

    Returns:
        ``(z, energy)``: states (n + 1, 3); energy (n, 3) per tick: wall work ``F (x+ - x)``, hand work,
        device damping loss [J].
    """
    u = np.asarray(inputs, dtype=float)
    if u.ndim != 2 or u.shape[1] != 3 or not np.all(np.isfinite(u)):
        raise ConfigurationError(f"inputs must be finite (n, 3) rows [F, x_h', f_push], got shape {u.shape}")
    z = np.empty((len(u) + 1, 3))
    z[0] = np.asarray(z0, dtype=float)
    energy = np.empty((len(u), 3))
    for k in range(len(u)):
        w = np.concatenate([z[k], u[k]])
        z[k + 1] = device.Ad @ z[k] + device.Bd @ u[k]
        energy[k] = (u[k, _F] * (z[k + 1, _X] - z[k, _X]), w @ device.hand_work @ w, w @ device.device_loss @ w)
    return z, energy
