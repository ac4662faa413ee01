"""Reproduces the thesis's vibration (5.5): joint velocities at a high and at lowered haptic rates.

Runs ``diagrams/rate_mismatch.yaml`` (planner at the haptic rate, measured joint
feedback, robot at 100 Hz, 10 ms each way) at haptic rates 1000, 100, 50, 20 and 10 Hz,
once with the thesis's wiring (``none``) and once with a remedy (default
``own_command``), and plots the right arm's joint velocities side by side:
``OUT/reproduce_vibration.png`` and the metrics in ``OUT/reproduce_vibration.json``.

    python tools/reproduce_vibration.py --out docs/figures/rate_mismatch
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from drake_baxter.jobs.fixes import FIXES
from drake_baxter.jobs.sweep_executor import map_jobs
from drake_baxter.jobs.sweep_grid import DEFAULT_SWEEP_SCENARIO, identify_servo_lag
from drake_baxter.outputs import atomic_path, write_json
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.scenario import load_scenario


def reproduce(
    out_dir: Path,
    *,
    scenario_path: Path = DEFAULT_SWEEP_SCENARIO,
    haptic_hz=(1000.0, 100.0, 50.0, 20.0, 10.0),
    fix: str = "own_command",
    workers: int | None = None,
) -> list[dict]:
    """Runs the wiring ``none`` and ``fix`` at each haptic rate (the scenario's robot rate and delay).

    Returns the rows (:func:`drake_baxter.jobs.sweep_grid.run_one`, without traces) and writes the PNG and JSON.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    base = load_scenario(scenario_path)
    robot_hz = base.robot.command_rate_hz
    delay_ms = base.feedback_link.delay_s * 1000.0
    tau = identify_servo_lag(base.plant.time_step)
    wirings = ["none", fix]
    jobs = [
        dict(base=base, haptic_hz=h, robot_hz=robot_hz, delay_ms=delay_ms, fix=w, duration_s=None, tau=tau, trace=True)
        for w in wirings
        for h in haptic_hz
    ]
    rows = map_jobs(jobs, workers=workers, progress=True)
    fig, axes = plt.subplots(
        len(wirings),
        len(haptic_hz),
        figsize=(3.2 * len(haptic_hz), 3.0 * len(wirings)),
        sharex=True,
        sharey=True,
        squeeze=False,
    )
    names = spec.arm_joint_names(base.arms[0].side)
    for k, row in enumerate(rows):
        ax = axes[k // len(haptic_hz), k % len(haptic_hz)]
        if row["error"]:
            ax.text(0.5, 0.5, row["error"][:80], ha="center", va="center", wrap=True, transform=ax.transAxes)
            continue
        ax.plot(row["t"], row["qdot"], lw=0.8)
        state = "diverged" if row["diverged"] else ("vibrating" if row["vibrating"] else "calm")
        ax.set_title(
            f"{row['fix']}\nhaptic {row['haptic_hz']:g} Hz, planner {row['planner_hz']:g} Hz\n"
            f"index {row['oscillation_index']:.2f}, {state}, lag {row['lag_s'] * 1000:.0f} ms",
            fontsize=8,
        )
        ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    for ax in axes[:, 0]:
        ax.set_ylabel("joint velocity [rad/s]")
    axes[0, -1].legend(names, fontsize=7, loc="upper right")
    fig.suptitle(
        f"Right arm, robot {robot_hz:g} Hz, {delay_ms:g} ms each way: thesis wiring (top) vs {fix} (bottom)",
        fontsize=10,
    )
    fig.tight_layout()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with atomic_path(out_dir / "reproduce_vibration.png") as temporary:
        fig.savefig(temporary, dpi=60)
    plt.close(fig)
    for row in rows:
        row.pop("t", None)
        row.pop("qdot", None)
    write_json(
        out_dir / "reproduce_vibration.json",
        [{k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in row.items()} for row in rows],
    )
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--scenario", type=Path, default=DEFAULT_SWEEP_SCENARIO)
    parser.add_argument("--haptic-hz", default="1000,100,50,20,10", help="comma-separated haptic rates [Hz]")
    parser.add_argument("--fix", default="own_command", choices=[f for f in FIXES if f != "none"])
    parser.add_argument("--workers", type=int, default=None)
    args = parser.parse_args(argv)
    rows = reproduce(
        args.out,
        scenario_path=args.scenario,
        haptic_hz=[float(h) for h in args.haptic_hz.split(",")],
        fix=args.fix,
        workers=args.workers,
    )
    for row in rows:
        print(
            f"{row['fix']:>24} haptic {row['haptic_hz']:>6g} Hz: index {row['oscillation_index']:.3f} "
            f"vibrating={row['vibrating']} diverged={row['diverged']} lag={row['lag_s']} {row['error']}"
        )
    return 1 if any(row["error"] for row in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
