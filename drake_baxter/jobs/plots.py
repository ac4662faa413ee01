"""PNG plots of a teleoperation run, in the style of the thesis's figures (angles in degrees).

A curve of more than MAX_PLOT_POINTS samples is drawn as its envelope (each bucket's minimum
and maximum, in time order), so an hour-long log plots in bounded memory and time and looks
the same: a spike or a vibration keeps its extremes. Shorter curves are drawn sample by sample.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from drake_baxter.analysis.run_metrics import commanded_path
from drake_baxter.figures import plt, save_figure
from drake_baxter.robot import baxter_spec as spec

__all__ = ["MAX_PLOT_POINTS", "envelope", "mask_envelope", "plot_joint_series", "plot_teleop_run"]

_JOINT_LABELS = [f"{i + 1} ({name})" for i, name in enumerate(spec.ARM_JOINT_SUFFIXES)]

#: Points per curve above which a plot draws the envelope: about four per pixel column of a
#: 9-inch figure at 110 dpi.
MAX_PLOT_POINTS = 4000


def _bucket_size(n: int, max_points: int) -> int:
    return int(np.ceil(n / (max_points // 2)))


def envelope(t: np.ndarray, y: np.ndarray, max_points: int = MAX_PLOT_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """One curve's samples, or for more than ``max_points`` its minimum and maximum sample in each of
    ``max_points // 2`` buckets of consecutive samples, in time order."""
    n = len(t)
    if n <= max_points:
        return t, y
    size = _bucket_size(n, max_points)
    padded = np.concatenate([y, np.full(-n % size, y[-1])]).reshape(-1, size)
    start = np.arange(len(padded))[:, None] * size
    low, high = start[:, 0] + padded.argmin(axis=1), start[:, 0] + padded.argmax(axis=1)
    index = np.minimum(np.sort(np.stack([low, high], axis=1), axis=1).reshape(-1), n - 1)
    return t[index], y[index]


def mask_envelope(t: np.ndarray, mask: np.ndarray, max_points: int = MAX_PLOT_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """A boolean series (a shaded ``where``), or for more than ``max_points`` samples: true over a
    bucket's span if any of its samples is."""
    n = len(t)
    if n <= max_points:
        return t, mask
    size = _bucket_size(n, max_points)
    padded = np.concatenate([mask, np.zeros(-n % size, dtype=bool)]).reshape(-1, size).any(axis=1)
    first, last = np.arange(0, n, size), np.minimum(np.arange(0, n, size) + size - 1, n - 1)
    return np.stack([t[first], t[last]], axis=1).reshape(-1), np.repeat(padded, 2)


def plot_joint_series(
    path: Path,
    t: np.ndarray,
    values: np.ndarray,
    *,
    title: str,
    ylabel: str,
    limits: tuple[np.ndarray, np.ndarray] | None = None,
    command: np.ndarray | None = None,
) -> Path:
    """Seven joint curves against time [s], optional dashed command curves and dotted limits."""
    fig, ax = plt.subplots(figsize=(9, 4.8))
    colors = plt.cm.tab10(np.arange(7))
    for j in range(7):
        ax.plot(*envelope(t, values[:, j]), color=colors[j], label=f"joint {_JOINT_LABELS[j]}")
        if command is not None:
            ax.plot(*envelope(t, command[:, j]), color=colors[j], linestyle="--", linewidth=0.8)
        if limits is not None:
            for bound in (limits[0][j], limits[1][j]):
                if np.min(values[:, j]) - 0.15 * np.ptp(values) < bound < np.max(values[:, j]) + 0.15 * np.ptp(values):
                    ax.axhline(bound, color=colors[j], linestyle=":", linewidth=0.8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="best")
    return save_figure(fig, path)


def _plot_path(path: Path, side: str, t, p_ee, p_cmd, clutch) -> Path:
    fig, axes = plt.subplots(4, 1, figsize=(9, 8), sharex=True)
    for i, axis_name in enumerate("xyz"):
        axes[i].plot(*envelope(t, p_cmd[:, i]), "--", color="k", label="commanded (integrated twist)")
        axes[i].plot(*envelope(t, p_ee[:, i]), color="tab:red", label="end effector (measured)")
        axes[i].set_ylabel(f"{axis_name} [m]")
        axes[i].grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[0].set_title(f"{side} arm: end-effector path against the operator's command (base frame)")
    error_mm = 1000 * np.linalg.norm(p_ee - p_cmd, axis=1)
    axes[3].plot(*envelope(t, error_mm), color="tab:purple", label="|error|")
    t_clutch, clutch = mask_envelope(t, clutch)
    axes[3].fill_between(
        t_clutch,
        0,
        error_mm.max() if error_mm.size else 1,
        where=clutch,
        color="tab:green",
        alpha=0.12,
        label="clutch held",
    )
    axes[3].set_ylabel("error [mm]")
    axes[3].set_xlabel("time [s]")
    axes[3].legend(fontsize=8)
    axes[3].grid(True, alpha=0.3)
    return save_figure(fig, path)


def _plot_force(path: Path, side: str, t, force, rendered, distance, contact) -> Path:
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    for i, axis_name in enumerate("xyz"):
        axes[0].plot(*envelope(t, force[:, i]), label=f"F_{axis_name} (base)")
    axes[0].plot(*envelope(t, np.linalg.norm(rendered, axis=1)), "k--", label="|F| rendered on the Omni")
    axes[0].set_ylabel("force [N]")
    axes[0].legend(fontsize=8, ncol=2)
    axes[0].grid(True, alpha=0.3)
    axes[0].set_title(f"{side} arm: collision force feedback and distance to the nearest obstacle")
    axes[1].plot(*envelope(t, 1000 * distance), color="tab:blue", label="sphere-to-box distance (IR range bar)")
    t_contact, contact = mask_envelope(t, contact)
    axes[1].fill_between(
        t_contact,
        min(0.0, 1000 * distance.min()),
        1000 * distance.max(),
        where=contact,
        color="tab:red",
        alpha=0.15,
        label="contact",
    )
    axes[1].axhline(0.0, color="k", linewidth=0.6)
    axes[1].set_ylabel("distance [mm]")
    axes[1].set_xlabel("time [s]")
    axes[1].legend(fontsize=8)
    axes[1].grid(True, alpha=0.3)
    return save_figure(fig, path)


def plot_teleop_run(out_dir: Path, scenario, logs) -> list[Path]:
    """The four figures per arm: joint angles, joint velocities, end-effector path, force and distance."""

    limits = spec.arm_limits()
    paths = []
    for side, log in logs.items():
        t = log.t
        command = log.signals["desired_state"][:, :7]
        paths.append(
            plot_joint_series(
                out_dir / f"{side}_joint_angles.png",
                t,
                np.degrees(log.q),
                command=np.degrees(command),
                limits=(np.degrees(limits.lower), np.degrees(limits.upper)),
                title=f"{side} arm: joint angles (solid measured, dashed commanded, dotted limits)",
                ylabel="angle [deg]",
            )
        )
        paths.append(
            plot_joint_series(
                out_dir / f"{side}_joint_velocities.png",
                t,
                np.degrees(log.qdot),
                title=f"{side} arm: joint velocities (measured)",
                ylabel="velocity [deg/s]",
            )
        )
        clutch = log.signals["clutch"][:, 0] > 0.5
        paths.append(
            _plot_path(
                out_dir / f"{side}_ee_path.png",
                side,
                t,
                log.p_ee,
                commanded_path(log, scenario.omni.control_frame),
                clutch,
            )
        )
        paths.append(
            _plot_force(
                out_dir / f"{side}_force_distance.png",
                side,
                t,
                log.signals["force_W"],
                log.signals["rendered_force"],
                log.signals["distance"][:, 0],
                log.signals["contact"][:, 0] > 0.5,
            )
        )
    return paths
