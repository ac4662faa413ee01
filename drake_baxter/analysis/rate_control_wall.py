"""The collision wall under rate control: where the force is computed, and how stiff it may be.

In the teleoperation diagram the Omni is a *rate* controller (thesis 5.4): the stylus displacement ``x``
from the clutch zero commands the tool's speed ``G x`` (``omni.linear_gain``, 5 /s), so the tool's
commanded position ``p`` is the integral of the stylus. A wall on the tool therefore pushes on the
integral of what the hand does. One axis along the wall normal, deviations about the resting contact:

    hand + stylus (m, b, k_h):  m x'' + b x' + k_h x = F
    planner (1 kHz):            p' = G x                       (the target pose's position)
    local wall (operator side): F = -K p                       at the Omni's rate, from the target pose
    robot path:                 p --command link d--> robot at f_f --> servo (critically damped at w_s,
                                with the guard's velocity feed-forward) --> y sampled at f_f --> F = -K y
                                --feedback link d--> held by the Omni

Continuous local wall: ``m s^3 + b s^2 + k_h s + K G = 0``, Routh-stable iff ``K < b k_h / (m G)``
(:func:`routh_max_stiffness`; 656 N/m with the held stylus of ``numerics/haptic_device.py``). Unlike the
study's position wall (``analysis/force_feedback_stability.py``), the hand's *spring* is what holds
the loop: without it (``k_h = 0``) no stiffness is stable, the integrator and the mass make a double
pole the wall cannot damp.

The exact lift (:func:`rate_control_spectral_radius`): the device and the servo are discretised exactly
per device tick (inputs held over a tick), the planner integrates ``p_{n+1} = p_n + T G x_n`` (its tick
reads the Omni's sample of the tick before), and every sampled signal keeps its history in the state.
Per device tick of a hyperperiod (:func:`robot_path_ages`, exact rational time, the project's link
without jitter: a receiver takes the newest packet that has arrived and was sent strictly before its
tick):

- the local wall applies ``-K p_{n-1}`` at tick ``n`` (the target the force update reads at ``t_n``,
  before the planner's own update there): the sample behind it is two device ticks old;
- the robot path: the robot's command tick ``r_k`` takes the newest planner output sent ``d`` before,
  the guard hands it to the servo one plant step (2 ms) later (``stations/timing.safety_latency_s``)
  with its velocity feed-forward, the command's change over the last command period
  (``systems/safety_saturation.py``; :func:`servo_step`); the servo moves, its position is sampled at
  the state ticks and sent back, and the Omni's force update at the force rate (the robot's state rate
  in the diagram, ``stations/timing.py``) takes the newest delivered sample and holds it.

The monodromy over the hyperperiod has spectral radius below one iff the loop is stable;
:func:`rate_control_max_stiffness` bisects the stiffness where it reaches one. :func:`rate_control_table`
runs the study's grid (force rates x one-way delays, and servo bandwidths for the robot path) and
:func:`choose_render_at` applies the study's rule (calm on the whole grid at the project's stiffness).

The diagram check (:func:`diagram_check`): the teleoperation diagram with ``omni.device_model`` pressing
a box (:func:`press_scenario_text`, :func:`run_press`) just below and above the lift's boundaries, judged
by the study's buzz metric (:func:`press_verdict`); and the diagram's arm against the lift's servo model
(:func:`servo_follow`, :func:`arm_response`).

Run ``python -m drake_baxter.analysis.rate_control_wall --out DIR [--diagram-check]`` for
``rate_control_wall.csv``, ``rate_control_wall.json`` and ``rate_control_wall.png`` (and
``diagram_check.csv``, ``diagram_check.png``, ``arm_response.json``); docs/force_feedback_stability.md,
"In the teleoperation diagram: rate control".
"""

from __future__ import annotations

import argparse
import math
import time
from fractions import Fraction
from pathlib import Path

import numpy as np

from drake_baxter.analysis.force_feedback_stability import BUZZ_SPEED_M_S, write_csv
from drake_baxter.errors import ConfigurationError
from drake_baxter.figures import save_figure
from drake_baxter.numerics.haptic_device import DEVICE_RATE_HZ, DeviceParams, discrete_device, expm, held_stylus
from drake_baxter.numerics.kinematics import BaxterArm
from drake_baxter.outputs import RunFolder, write_json
from drake_baxter.robot.model import READY_POSE
from drake_baxter.runs.scenario_run import run_scenario
from drake_baxter.scenario import CollisionConfig, OmniConfig, PlannerConfig, default_plant_config, load_scenario
from drake_baxter.validation import choice, nonnegative_finite, positive_finite

__all__ = [
    "DEFAULT_GAIN_PER_S",
    "PATHS",
    "SERVO_BANDWIDTHS_RAD_S",
    "arm_response",
    "choose_render_at",
    "diagram_check",
    "main",
    "press_scenario_text",
    "press_verdict",
    "rate_control_max_stiffness",
    "rate_control_spectral_radius",
    "rate_control_table",
    "robot_path_ages",
    "run_press",
    "routh_max_stiffness",
    "servo_follow",
    "servo_step",
]

#: Where the wall force is computed (scenario collision.render_at).
PATHS = ("operator", "robot")
#: omni.linear_gain's default [1/s].
DEFAULT_GAIN_PER_S = OmniConfig().linear_gain
#: The servo bandwidths of the study's servo axis (issue 14, part 2) [rad/s].
SERVO_BANDWIDTHS_RAD_S = (10.0, 25.0, 50.0)
#: The plant step the guard waits after the command link delivers (scenario plant.time_step) [s].
GUARD_LATENCY_S = default_plant_config().time_step
#: The project's wall stiffness (CollisionConfig.stiffness_N_per_m) [N/m]: the stiffness the rule judges at.
PROJECT_STIFFNESS_N_PER_M = CollisionConfig().stiffness_N_per_m


def routh_max_stiffness(device: DeviceParams, gain_per_s: float = DEFAULT_GAIN_PER_S) -> float:
    """The continuous local wall's bound: ``m s^3 + b s^2 + k_h s + K G`` is Hurwitz iff ``K < b k_h / (m G)`` [N/m]."""
    G = positive_finite(gain_per_s, "gain_per_s")
    return device.damping_Ns_per_m * device.hand_stiffness_N_per_m / (device.mass_kg * G)


def servo_step(bandwidth_rad_s: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Ad, Bd)`` of the critically damped servo ``y'' = w^2 (u - y) + 2 w (v - y')`` over ``dt``, inputs
    ``[u, v]`` (the position command and its velocity feed-forward) held.

    State ``[y, y']``; exact (matrix exponential of the augmented system). With ``v = 0`` it is the plain
    critically damped lag; the diagram's guard sends ``v``, the command's own rate over its last tick
    (``systems/safety_saturation.py``), to the plant's PD (``robot/model.py:set_servo_bandwidth``).
    """
    w = positive_finite(bandwidth_rad_s, "bandwidth_rad_s")
    M = np.zeros((4, 4))
    M[:2, :2] = [[0.0, 1.0], [-w * w, -2.0 * w]]
    M[1, 2:] = [w * w, 2.0 * w]
    Phi = expm(M * positive_finite(dt, "dt"))
    return Phi[:2, :2], Phi[:2, 2:]


def _rational_period(rate_hz: float, name: str) -> Fraction:
    return 1 / Fraction(positive_finite(rate_hz, name)).limit_denominator(10**6)


def robot_path_ages(
    device_rate_hz: float, robot_rate_hz: float, delay_s: float, guard_latency_s: float = GUARD_LATENCY_S
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per device tick ``n`` of one hyperperiod (steady state): ``(command_age, previous_age, force_age)`` in
    device ticks.

    ``p_{n - command_age[i]}`` is the target the servo holds over ``[t_n, t_n+1]`` and ``p_{n -
    previous_age[i]}`` the command before it (their difference over a command period is the guard's
    velocity feed-forward), ``y_{n - force_age[i]}`` the robot position behind the force the Omni applies
    then. The robot's command, state and force ticks share ``robot_rate_hz`` (a divisor of the device
    rate) at phase 0; the guard's latency is the plant step, or the command period if that is shorter
    (``safety_latency_s``).
    """
    T_d = _rational_period(device_rate_hz, "device_rate_hz")
    T_f = _rational_period(robot_rate_hz, "robot_rate_hz")
    if (T_f / T_d).denominator != 1:
        raise ConfigurationError(f"robot_rate_hz = {robot_rate_hz} must divide device_rate_hz = {device_rate_hz}")
    d = Fraction(nonnegative_finite(delay_s, "delay_s")).limit_denominator(10**9)
    g = min(Fraction(nonnegative_finite(guard_latency_s, "guard_latency_s")).limit_denominator(10**9), T_f)
    ticks = int(T_f / T_d)
    n0 = ticks * (4 + math.ceil((2 * d + g) / T_f))
    command_age, previous_age, force_age = (np.empty(ticks, dtype=int) for _ in range(3))

    def sent(r):  # the planner tick before the newest send m T_d with m T_d + d <= r and m T_d < r
        return min(math.floor((r - d) / T_d), math.ceil(r / T_d) - 1) - 1

    for i in range(ticks):
        n = n0 + i
        t_n = n * T_d
        # Servo input: the latest command tick r_k with r_k + g <= t_n; it took the newest send before it,
        # whose value is the planner's output before that tick.
        r_k = math.floor((t_n - g) / T_f) * T_f
        command_age[i], previous_age[i] = n - sent(r_k), n - sent(r_k - T_f)
        # Force: the latest force update u_i <= t_n; it took the newest state sample s_j with
        # s_j + d <= u_i and s_j < u_i.
        u_i = math.floor(t_n / T_f) * T_f
        s_j = min(math.floor((u_i - d) / T_f), math.ceil(u_i / T_f) - 1) * T_f
        force_age[i] = n - int(s_j / T_d)
    return command_age, previous_age, force_age


def _monodromy_radius(steps: list[np.ndarray]) -> float:
    M = np.eye(steps[0].shape[0])
    for step in steps:
        M = step @ M
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def rate_control_spectral_radius(
    device: DeviceParams,
    stiffness: float,
    path: str,
    *,
    gain_per_s: float = DEFAULT_GAIN_PER_S,
    robot_rate_hz: float = 100.0,
    delay_s: float = 0.0,
    servo_bandwidth_rad_s: float = 25.0,
    device_rate_hz: float = DEVICE_RATE_HZ,
    guard_latency_s: float = GUARD_LATENCY_S,
    feedforward: bool = True,
) -> float:
    """Spectral radius of the in-contact rate-control loop over one hyperperiod (< 1: stable).

    ``path``: "operator" (the local wall: only the device's sampling) or "robot" (the command link, the
    servo, the state sampling, the feedback link and the force rate; see the module docstring).
    ``feedforward``: the servo gets the guard's velocity feed-forward (the diagram's); False: a plain
    critically damped lag.
    """
    K = nonnegative_finite(stiffness, "stiffness")
    path = choice(path, PATHS, "path")
    G = positive_finite(gain_per_s, "gain_per_s")
    T = 1.0 / positive_finite(device_rate_hz, "device_rate_hz")
    dd = discrete_device(device, T)
    Ad, Bd = dd.Ad[:2, :2], dd.Bd[:2, 0]
    if path == "operator":
        # State [x, v, p_n, p_{n-1}]: F_n = -K p_{n-1}, p_{n+1} = p_n + T G x_n.
        step = np.zeros((4, 4))
        step[:2, :2] = Ad
        step[:2, 3] = -K * Bd
        step[2, 2], step[2, 0] = 1.0, T * G
        step[3, 2] = 1.0
        return _monodromy_radius([step])
    command_age, previous_age, force_age = robot_path_ages(device_rate_hz, robot_rate_hz, delay_s, guard_latency_s)
    As, Bs = servo_step(servo_bandwidth_rad_s, T)
    gain_ff = (robot_rate_hz if feedforward else 0.0) * Bs[:, 1]  # v = (p_now - p_before) / T_f
    Lp, Ly = int(previous_age.max()), int(force_age.max())
    # State [x, v, y, y', p_n .. p_{n-Lp}, y_{n-1} .. y_{n-Ly}].
    P, Y = 4, 5 + Lp
    dim = Y + Ly
    steps = []
    for a, a_prev, b in zip(command_age, previous_age, force_age):
        step = np.zeros((dim, dim))
        step[:2, :2] = Ad
        step[:2, Y + b - 1] += -K * Bd  # F = -K y_{n-b}, b >= 1
        step[2:4, 2:4] = As
        step[2:4, P + a] += Bs[:, 0] + gain_ff  # u = p_{n-a}, and v's share
        step[2:4, P + a_prev] -= gain_ff
        step[P, P], step[P, 0] = 1.0, T * G  # p_{n+1} = p_n + T G x_n
        for i in range(1, Lp + 1):
            step[P + i, P + i - 1] = 1.0
        step[Y, 2] = 1.0  # y_n moves into the history
        for i in range(1, Ly):
            step[Y + i, Y + i - 1] = 1.0
        steps.append(step)
    return _monodromy_radius(steps)


def rate_control_max_stiffness(device: DeviceParams, path: str, rel_tol: float = 1e-4, **loop) -> float:
    """The smallest stiffness at which :func:`rate_control_spectral_radius` reaches 1 [N/m] (inf above 1e3 times
    the Routh bound).

    Scans up by doublings from 1/64 of the continuous local wall's bound (:func:`routh_max_stiffness`, the
    loop's own scale), then bisects geometrically to ``rel_tol``.
    """

    def stable(K):
        return rate_control_spectral_radius(device, K, path, **loop) < 1.0

    routh = routh_max_stiffness(device, loop.get("gain_per_s", DEFAULT_GAIN_PER_S))
    lo = routh / 64.0
    if not stable(lo):
        raise ConfigurationError(f"the {path} loop is unstable already at {lo:g} N/m")
    hi = 2.0 * lo
    while stable(hi):
        lo, hi = hi, 2.0 * hi
        if hi > 1e3 * routh:
            return math.inf
    while hi / lo > 1.0 + rel_tol:
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return math.sqrt(lo * hi)


def rate_control_table(
    force_rates=(50.0, 100.0, 200.0, 500.0, 1000.0),
    delays=(0.0, 0.01, 0.05),
    bandwidths=SERVO_BANDWIDTHS_RAD_S,
    device: DeviceParams | None = None,
    gain_per_s: float = DEFAULT_GAIN_PER_S,
) -> list[dict]:
    """One row per (path, force rate, one-way delay, servo bandwidth): the lift's K_max [N/m].

    The local wall's rows repeat its one bound in every cell (nothing of the grid is in its loop).
    """
    device = held_stylus() if device is None else device
    routh = routh_max_stiffness(device, gain_per_s)
    local = rate_control_max_stiffness(device, "operator", gain_per_s=gain_per_s)
    rows = []
    for f in force_rates:
        for d in delays:
            for w in bandwidths:
                robot = rate_control_max_stiffness(
                    device, "robot", gain_per_s=gain_per_s, robot_rate_hz=f, delay_s=d, servo_bandwidth_rad_s=w
                )
                for path, k_max in (("operator", local), ("robot", robot)):
                    rows.append(
                        {
                            "path": path,
                            "force_rate_hz": f,
                            "delay_ms": 1e3 * d,
                            "servo_rad_s": w,
                            "max_stiffness_N_per_m": k_max,
                            "routh_N_per_m": routh,
                            "stable_at_project_stiffness": k_max > PROJECT_STIFFNESS_N_PER_M,
                        }
                    )
    return rows


def choose_render_at(rows: list[dict], stiffness: float = PROJECT_STIFFNESS_N_PER_M) -> str:
    """The study's rule on the integrated loop: the local wall ("operator") if it is stable in every cell at
    ``stiffness``, else the robot path."""
    local = [r for r in rows if r["path"] == "operator"]
    return "operator" if local and all(r["max_stiffness_N_per_m"] > stiffness for r in local) else "robot"


def press_scenario_text(
    render_at: str,
    stiffness: float,
    *,
    robot_rate_hz: float = 100.0,
    delay_s: float = 0.01,
    servo_bandwidth_rad_s: float = 25.0,
    duration_s: float = 4.0,
) -> str:
    """A small scenario (YAML): the right arm's held stylus (``omni.device_model``) presses its tool down onto
    a box 3 mm below the collision sphere, the hand pushing with 0.5 N (2.5 mm on its 200 N/m spring).

    The sphere's radius is 0.1 m so that only the virtual wall touches the box, never the robot's own
    geometry. SI units.
    """
    x, y, z = BaxterArm("right", tool=PlannerConfig().tool).fk(READY_POSE["right"])[:3, 3]  # the tool at q0
    radius = 0.1
    top = z - radius - 0.003
    return f"""
name: press_{render_at}
duration_s: {duration_s}
omni: {{device_model: true}}
planner: {{rate_hz: null}}
robot: {{command_rate_hz: {robot_rate_hz}, state_rate_hz: {robot_rate_hz},
        servo_bandwidth_rad_s: {servo_bandwidth_rad_s}}}
command_link: {{delay_s: {delay_s}}}
feedback_link: {{delay_s: {delay_s}}}
collision: {{render_at: {render_at}, stiffness_N_per_m: {stiffness}, radius_m: {radius}}}
obstacles:
  - {{name: block, p_WBo_W: [{x}, {y}, {top - 0.05}], half_extents: [0.05, 0.05, 0.05]}}
arms:
  - side: right
    stylus:
      keyframes:
        - {{t: 0.0, p_DS_D: [0.0, 0.0, 0.0]}}
        - {{t: 0.2, p_DS_D: [0.0, 0.0, 0.0]}}
        - {{t: 0.4, p_DS_D: [0.0, -0.0025, 0.0]}}
        - {{t: {duration_s + 1.0}, p_DS_D: [0.0, -0.0025, 0.0]}}
      buttons:
        - {{t: 0.1, button: 1, pressed: true}}
"""


def press_verdict(t: np.ndarray, stylus_m: np.ndarray, force_N: np.ndarray, settled_s: float = 1.5) -> dict:
    """The study's buzz metric (``force_feedback_stability.contact_metrics``) on a stylus trace and the
    rendered force's norm: the growth rate of the peaks of ``|v|`` after ``settled_s``, the RMS velocity of
    the last 0.5 s (buzzing over BUZZ_SPEED_M_S); active if the peaks grow or the contact is lost (no
    force) in the last third, the bounded form of the same growth."""
    v, tv = np.diff(stylus_m) / np.diff(t), t[1:]
    fit = tv >= settled_s
    speed, t_fit = np.abs(v[fit]), tv[fit]
    peak = np.flatnonzero((speed[1:-1] >= speed[:-2]) & (speed[1:-1] > speed[2:])) + 1
    growth = float(np.polyfit(t_fit[peak], np.log(speed[peak]), 1)[0]) if peak.size >= 3 else -math.inf
    late_rms = float(np.sqrt(np.mean(v[tv >= tv[-1] - 0.5] ** 2)))
    lost = bool(np.any(force_N[t >= t[-1] - (t[-1] - settled_s) / 3.0] <= 0.0))
    return {
        "growth_rate_per_s": growth,
        "lost_contact_late": lost,
        "late_rms_velocity_m_s": late_rms,
        "active": growth > 0.0 or lost,
        "buzzing": late_rms > BUZZ_SPEED_M_S,
    }


def run_press(render_at: str, stiffness: float, **cell) -> dict:
    """Runs :func:`press_scenario_text` in the teleoperation diagram; the stylus along the wall normal is the
    commanded tool speed over the gain (``twist_command`` z / G). Returns :func:`press_verdict` and the log."""
    scenario = load_scenario(data=press_scenario_text(render_at, stiffness, **cell))
    logs, wall_s = run_scenario(scenario, progress=False)
    log = logs["right"]
    stylus = -log.signals["twist_command"][:, 2] / scenario.omni.linear_gain  # + into the wall (down)
    force = np.linalg.norm(log.signals["rendered_force"], axis=1)
    return {**press_verdict(log.t, stylus, force), "wall_s": wall_s, "log": log}


def plot_table(rows: list[dict], out: Path) -> Path:
    """K_max against force rate, one panel per delay: the robot path per servo bandwidth, the local wall,
    the continuous Routh bound and the project's stiffness."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    delays = sorted({r["delay_ms"] for r in rows})
    fig, axes = plt.subplots(1, len(delays), figsize=(4.8 * len(delays), 4.0), squeeze=False, sharey=True)
    for ax, delay in zip(axes[0], delays):
        cell = [r for r in rows if r["delay_ms"] == delay]
        for w in sorted({r["servo_rad_s"] for r in cell}):
            g = sorted(
                (r["force_rate_hz"], r["max_stiffness_N_per_m"])
                for r in cell
                if r["path"] == "robot" and r["servo_rad_s"] == w
            )
            ax.plot([f for f, _ in g], [k for _, k in g], "o-", label=f"robot path, servo {w:g} rad/s")
        local = sorted({(r["force_rate_hz"], r["max_stiffness_N_per_m"]) for r in cell if r["path"] == "operator"})
        ax.plot([f for f, _ in local], [k for _, k in local], "k^-", label="local wall (lift, 1 kHz)")
        ax.axhline(cell[0]["routh_N_per_m"], color="k", ls="--", lw=0.8, label="local wall, continuous (Routh)")
        ax.axhline(PROJECT_STIFFNESS_N_PER_M, color="red", ls=":", lw=1.0, label="project's stiffness")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("robot state / force rate [Hz]")
        ax.set_title(f"{delay:g} ms each way", fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("max stable wall stiffness K [N/m]")
    axes[0][0].legend(fontsize=7)
    fig.suptitle("collision wall under rate control (G = 5 /s, held stylus): exact lift", fontsize=10)
    return save_figure(fig, Path(out) / "rate_control_wall.png", dpi=110)


#: The diagram check's cells: (path, fraction of the lift's boundary); the robot path at the default
#: scenario's cell (100 Hz, 10 ms each way, 25 rad/s).
DIAGRAM_CHECK = (("operator", 0.9), ("operator", 1.1), ("robot", 0.8), ("robot", 0.9), ("robot", 1.1))
_DEFAULT_CELL = {"robot_rate_hz": 100.0, "delay_s": 0.01, "servo_bandwidth_rad_s": 25.0}


def diagram_check(duration_s: float = 5.0, progress: bool = True) -> tuple[list[dict], dict]:
    """Runs :func:`run_press` at :data:`DIAGRAM_CHECK`'s cells. Returns (rows, label -> (t, rendered force norm))."""
    from tqdm import tqdm

    device = held_stylus()
    boundary = {
        path: rate_control_max_stiffness(device, path, **({} if path == "operator" else _DEFAULT_CELL))
        for path in PATHS
    }
    rows, traces = [], {}
    for path, fraction in tqdm(DIAGRAM_CHECK, desc="diagram check", unit="run", disable=not progress):
        K = fraction * boundary[path]
        cell = {} if path == "operator" else _DEFAULT_CELL
        result = run_press(path, K, duration_s=duration_s, **cell)
        log = result.pop("log")
        predicted = math.log(rate_control_spectral_radius(device, K, path, **cell)) / (
            1.0 / DEVICE_RATE_HZ if path == "operator" else 1.0 / _DEFAULT_CELL["robot_rate_hz"]
        )
        rows.append(
            {
                "path": path,
                "fraction_of_lift_boundary": fraction,
                "stiffness_N_per_m": K,
                "lift_boundary_N_per_m": boundary[path],
                "lift_growth_rate_per_s": predicted,
                **result,
            }
        )
        traces[f"{path}, {fraction:g} x {boundary[path]:.0f} N/m"] = (
            log.t,
            np.linalg.norm(log.signals["rendered_force"], axis=1),
        )
    return rows, traces


def servo_follow(
    t: np.ndarray,
    target: np.ndarray,
    robot_rate_hz: float = 100.0,
    delay_s: float = 0.01,
    servo_bandwidth_rad_s: float = 25.0,
    device_rate_hz: float = DEVICE_RATE_HZ,
) -> np.ndarray:
    """The lift's robot path in open loop: where its servo puts the tool for the planner's ``target``
    (sampled at times ``t``, interpolated to device ticks), with the command path's ages and the feed-forward."""
    T = 1.0 / device_rate_hz
    ticks = np.arange(0.0, t[-1], T)
    p = np.interp(ticks, t, target)
    command, previous, _ = robot_path_ages(device_rate_hz, robot_rate_hz, delay_s)
    As, Bs = servo_step(servo_bandwidth_rad_s, T)
    y, out = np.array([p[0], 0.0]), np.empty(len(ticks))
    for n in range(len(ticks)):
        i = n % len(command)
        u, before = p[max(n - command[i], 0)], p[max(n - previous[i], 0)]
        out[n] = y[0]
        y = As @ y + Bs @ np.array([u, (u - before) * robot_rate_hz])
    return np.interp(t, ticks, out)


def arm_response(frequency_rad_s: float = 15.0, amplitude_m: float = 0.002, duration_s: float = 4.0) -> dict:
    """The diagram's arm against the lift's servo model at one frequency: a scripted stylus (no device
    model) swings ``amplitude_m`` up and down, and the tool's height is compared with the planner's target.
    Returns the gain and phase [deg] of tool over target, for the diagram and for :func:`servo_follow`."""
    w = positive_finite(frequency_rad_s, "frequency_rad_s")
    times = np.arange(0.0, duration_s + 0.01, 0.005)
    heights = np.where(times >= 0.5, amplitude_m * np.sin(w * (times - 0.5)), 0.0)
    keys = "\n".join(f"        - {{t: {t:.3f}, p_DS_D: [0.0, {h:.7f}, 0.0]}}" for t, h in zip(times, heights))
    scenario = load_scenario(
        data=f"""
name: arm_response
duration_s: {duration_s}
planner: {{rate_hz: null}}
command_link: {{delay_s: 0.01}}
feedback_link: {{delay_s: 0.01}}
arms:
  - side: right
    stylus:
      keyframes:
{keys}
      buttons:
        - {{t: 0.1, button: 1, pressed: true}}
"""
    )
    logs, _ = run_scenario(scenario, progress=False)
    log = logs["right"]
    t, target, tool = log.t, log.signals["target_pose"][:, 2], log.p_ee[:, 2]
    settled = t > 1.5

    def phasor(signal):
        return np.mean((signal[settled] - signal[settled].mean()) * np.exp(-1j * w * t[settled]))

    diagram = phasor(tool) / phasor(target)
    model = phasor(servo_follow(t, target)) / phasor(target)
    return {
        "frequency_rad_s": w,
        "diagram_gain": float(abs(diagram)),
        "diagram_phase_deg": math.degrees(float(np.angle(diagram))),
        "model_gain": float(abs(model)),
        "model_phase_deg": math.degrees(float(np.angle(model))),
    }


def plot_diagram_check(traces: dict, out: Path) -> Path:
    """The rendered force of each diagram-check run against time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(traces), 1, figsize=(9, 1.7 * len(traces)), sharex=True, squeeze=False)
    for ax, (label, (t, force)) in zip(axes[:, 0], traces.items()):
        ax.plot(t, force, lw=0.8)
        ax.set_ylabel("|F| [N]")
        ax.set_title(label, fontsize=9)
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(
        "held stylus pressing a box in the teleoperation diagram (omni.device_model): rendered force", fontsize=10
    )
    return save_figure(fig, Path(out) / "diagram_check.png", dpi=110)


def main(argv: list[str] | None = None) -> int:
    """Writes the grid's table (CSV, JSON) and its figure to ``--out``, and with ``--diagram-check`` the
    teleoperation diagram's press at the boundary; prints the choice."""
    parser = argparse.ArgumentParser(
        prog="python -m drake_baxter.analysis.rate_control_wall", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument("--force", action="store_true", help="replace what the output folder holds")
    parser.add_argument(
        "--diagram-check", action="store_true", help="also run the diagram at the boundary (5 runs of 5 s, about 30 s)"
    )
    args = parser.parse_args(argv)
    start = time.perf_counter()
    with RunFolder(args.out, "rate-control-wall", force=args.force) as folder:
        rows = rate_control_table()
        choice_ = choose_render_at(rows)
        write_csv(folder.path / "rate_control_wall.csv", rows)
        write_json(
            folder.path / "rate_control_wall.json",
            {"render_at": choice_, "wall_s": time.perf_counter() - start, "rows": rows},
        )
        plot_table(rows, folder.path)
        if args.diagram_check:
            checks, traces = diagram_check()
            write_csv(folder.path / "diagram_check.csv", checks)
            plot_diagram_check(traces, folder.path)
            response = arm_response()
            write_json(folder.path / "arm_response.json", response)
            print(
                f"  the arm at {response['frequency_rad_s']:g} rad/s: diagram gain {response['diagram_gain']:.2f}, "
                f"phase {response['diagram_phase_deg']:.0f} deg; servo model {response['model_gain']:.2f}, "
                f"{response['model_phase_deg']:.0f} deg"
            )
            for r in checks:
                print(
                    f"  diagram, {r['path']:8s} at {r['stiffness_N_per_m']:6.1f} N/m "
                    f"({r['fraction_of_lift_boundary']:g} x lift): growth {r['growth_rate_per_s']:+.3f} /s "
                    f"(lift {r['lift_growth_rate_per_s']:+.3f}), "
                    f"late {1e3 * r['late_rms_velocity_m_s']:.2f} mm/s, {'active' if r['active'] else 'not active'}"
                )
    local = next(r for r in rows if r["path"] == "operator")
    robot = [r for r in rows if r["path"] == "robot"]
    print(
        f"rate-control wall -> {args.out}: local wall {local['max_stiffness_N_per_m']:.1f} N/m "
        f"(Routh {local['routh_N_per_m']:.1f}); robot path {min(r['max_stiffness_N_per_m'] for r in robot):.1f}"
        f"-{max(r['max_stiffness_N_per_m'] for r in robot):.1f} N/m; render_at: {choice_}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
