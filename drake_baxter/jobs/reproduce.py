"""Reproduction of the thesis's simulation chapter (sections 4.3 and 4.4): ``drake-baxter reproduce thesis-ch4``.

The 4.4.1 case: right arm, start pose eq. 4.1 with w0 (thesis joint 5) on its
limit, goal eq. 4.2, both in the DH frame {0} in cm. The six other start
angles are not printed: :func:`drake_baxter.jobs.move.solve_start_ik` solves them
with w0 fixed. Decisions, stated in ``results.md`` too:

* w0 starts *on the URDF limit* -3.059 rad (-175.268 deg), not at the thesis's
  -175.3 deg (0.03 deg past it); the limits stay the URDF's for every joint.
* The thesis's trajectory speed is not given, only the 21.1 s runtime: the
  speed is ``distance / 21.1 s`` (0.02333 m/s for the 0.4923 m path).
* dt = 0.01 s (Baxter's 100 Hz command rate; the thesis does not state its increment).

Each variant runs twice: with the URDF limits ("urdf"), and with w1's lower
limit widened to -180 deg ("w1_relaxed"). With our kinematics the eq. 4.2
goal is reachable inside the URDF limits only with w1 > 0, while the start
has w1 = -86 deg; on the start's wrist branch w1's -90 deg limit stops every
limit-respecting method about 3 cm short. The relaxed run is the reading
under which the thesis's own results hang together (its tests 1 and 4 reach
the goal exactly and report only joint 5 crossing a limit).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
from tqdm import tqdm

from drake_baxter.errors import ConfigurationError
from drake_baxter.jobs import reproduce_ch6
from drake_baxter.jobs.move import move_to_json, parse_pose, plan_linear_move, solve_start_ik, write_move_plots
from drake_baxter.numerics.kinematics import BaxterArm
from drake_baxter.numerics.methods import MOVE_METHODS, RECOMMENDED_MOVE_METHOD
from drake_baxter.numerics.planner import pose_error
from drake_baxter.numerics.redundancy import THESIS_K0_CM, THESIS_W0_CM, RedundancyParams
from drake_baxter.outputs import RunFolder, atomic_path, write_text
from drake_baxter.robot.model import READY_POSE

__all__ = [
    "EQ_4_1",
    "EQ_4_2",
    "THESIS_RUNTIME_S",
    "THESIS_W0_DEG",
    "THESIS_REPORTED",
    "thesis_case",
    "manipulability_study",
    "reproduce_thesis_ch4",
    "add_arguments",
    "run",
]

#: Eq. 4.1, the start pose ^0T_i, in {0} [cm]: the top three rows, row-major.
EQ_4_1 = "0.2463,-0.7990,0.5485,20.2481,-0.4242,0.4200,0.8023,-42.6812,-0.8714,-0.4303,-0.2355,3.4457"
#: Eq. 4.2, the goal pose T_g, in {0} [cm].
EQ_4_2 = "0.9361,0.3507,0.0267,30,-0.0819,0.1436,0.9862,-30,0.3420,-0.9254,0.1632,50"
#: The runtime every test of 4.4.1 reports [s].
THESIS_RUNTIME_S = 21.1
#: "the initial angle of joint (5) is set on its limit, which is -175.3 deg".
THESIS_W0_DEG = -175.3
W0_INDEX = 4

#: What the thesis reports per variant: the final pose (top rows, {0}, cm) and its words.
THESIS_REPORTED = {
    "pinv": (
        "4.3",
        EQ_4_2,
        "test 1: reaches the target; joint 5 crosses its limit in the first step, back in range at 4.2 s",
    ),
    "wln": (
        "4.4",
        "0.9344,0.3426,0.0975,29.9698,-0.0738,-0.0815,0.9939,-30.0307,0.3484,-0.9360,-0.0509,49.9841",
        "test 2: small pose error; joint 5 locked by its weight at its initial angle throughout",
    ),
    "wln_original": (
        "4.5",
        "0.9301,0.3617,0.0639,30.0002,-0.1273,0.1542,0.9798,-29.9987,0.3445,-0.9195,0.1895,49.9995",
        "test 3: pose differs from the target; joint 5 locked throughout",
    ),
    "forecast": ("4.6", EQ_4_2, "test 4: as test 1 (crosses in the first step, back at 4.2 s)"),
    "forecast_wln": (
        "4.7",
        "0.9376,0.3379,0.0821,29.9806,-0.0300,-0.1565,0.9872,-30.0208,0.3465,-0.9281,-0.1365,49.9922",
        "test 5: joint 5 not locked, back in range at 1.5 s; smaller error than test 2",
    ),
    "forecast_original": (
        "4.8",
        "0.9970,-0.0461,0.0628,29.9867,-0.0445,0.3247,0.9448,-30.0015,-0.0640,-0.9447,0.3216,50.0003",
        "4.4.2, original conditions: position close, rotation visibly off",
    ),
    "forecast_new": (
        "4.9",
        "0.9359,0.3509,0.0295,29.9993,-0.0846,0.1429,0.9861,-30.0011,0.3418,-0.9254,0.1634,49.9988",
        "4.4.2, new conditions: close; joint rates high for the platform",
    ),
    "forecast_new_safety": (
        "4.10",
        "0.9361,0.3507,0.0267,30.0001,-0.0819,0.1436,0.9861,-30.0001,0.3420,-0.9254,0.1632,50.0000",
        "4.4.2, new conditions and safety: the thesis's best",
    ),
}

_SERIES_ROWS = 250  # time series kept per variant in results.json (decimated)


@dataclasses.dataclass(frozen=True)
class ThesisCase:
    """The 4.4.1 case in SI: arm, start angles, poses in base [m], the derived speed [m/s]."""

    arm: BaxterArm
    q_start: np.ndarray
    X_start: np.ndarray
    X_goal: np.ndarray
    speed: float
    ik_residual_m: float
    ik_residual_rad: float
    notes: tuple


def thesis_case() -> ThesisCase:
    """Solves the 4.4.1 start angles (IK, w0 fixed at -175.3 deg, set on the URDF limit) and the speed."""
    arm = BaxterArm("right", tool="hand")
    X_start = parse_pose(EQ_4_1, arm=arm, frame="arm0", units="cm", what="eq. 4.1")
    X_goal = parse_pose(EQ_4_2, arm=arm, frame="arm0", units="cm", what="eq. 4.2")
    ik = solve_start_ik(arm, X_start, fixed={W0_INDEX: math.radians(THESIS_W0_DEG)})
    speed = float(np.linalg.norm(X_goal[:3, 3] - X_start[:3, 3])) / THESIS_RUNTIME_S
    return ThesisCase(arm, ik.q, X_start, X_goal, speed, ik.position_residual_m, ik.orientation_residual_rad, ik.notes)


def _reported_errors(case: ThesisCase, text: str) -> tuple[float, float]:
    """Position [m] and eq. 3.7 orientation [rad] error of a thesis-printed pose against eq. 4.2."""
    values = np.array([float(v) for v in text.split(",")]).reshape(3, 4)
    X = np.eye(4)
    X[:3, :] = values
    X[:3, 3] /= 100.0
    e = pose_error(case.arm.X_base_from_arm0(X), case.X_goal)
    return float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))


def _decimated(data: dict) -> dict:
    series = data.get("series")
    if series:
        stride = max(1, math.ceil(len(series["t"]) / _SERIES_ROWS))
        data["series"] = {key: value[::stride] for key, value in series.items()}
        data["series_stride"] = stride
    return data


def _outward_goal(arm: BaxterArm, q: np.ndarray, reach_m: float) -> np.ndarray:
    """The pose ``reach_m`` further out along the horizontal shoulder-to-tool direction, same orientation."""
    X = arm.fk(q)
    direction = X[:3, 3] - arm.X_Base0[:3, 3]
    direction[2] = 0.0
    X[:3, 3] += reach_m * direction / np.linalg.norm(direction)
    return X


def manipulability_study(
    out_dir: Path,
    *,
    dt: float = 0.01,
    speed: float = 0.1,
    reach_m: float = 1.0,
    params: RedundancyParams = RedundancyParams(),
) -> dict:
    """Section 4.3: each arm driven towards a goal ``reach_m`` out of its workspace from the ready pose.

    Plots w(t) of both arms with the threshold w0 (``manipulability.png``) and
    their joint speeds; returns per arm the minimum w, the final status, the
    largest speed ratio and the SR bound ``|twist| / (2 sqrt(k0))`` check.
    """
    import matplotlib.pyplot as plt

    results = {}
    fig, axes = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    for side, color in (("right", "tab:red"), ("left", "tab:blue")):
        arm = BaxterArm(side)
        q0 = READY_POSE[side]
        result = plan_linear_move(
            arm, q0, _outward_goal(arm, q0, reach_m), method=RECOMMENDED_MOVE_METHOD, speed=speed, dt=dt, params=params
        )
        speed_ratio = np.max(np.abs(result.qdot) / arm.limits.velocity, axis=1)
        results[side] = {
            "status": result.status,
            "min_w": float(result.w.min()),
            "final_w": float(result.w[-1]),
            "max_joint_speed_ratio": result.max_joint_speed_ratio,
            "max_joint_speed_rad_s": float(np.abs(result.qdot).max()),
            "final_position_error_m": result.position_error_m,
            "steps": result.steps,
        }
        axes[0].plot(result.t, result.w, color=color, label=f"{side} arm")
        axes[1].plot(result.t, speed_ratio, color=color, label=f"{side} arm")
    axes[0].axhline(params.w0, color="k", linestyle="--", linewidth=0.8, label=f"w0 = {params.w0:g} m^3")
    axes[0].set_ylabel("manipulability w [m^3]")
    axes[0].set_title(
        f"Goals {reach_m} m out of the workspace: w -> 0 with k0 = {params.k0:g} m^2, w0 = {params.w0:g} m^3"
    )
    axes[1].set_ylabel("max |qdot_i| / qdot_max_i")
    axes[1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    try:
        with atomic_path(Path(out_dir) / "manipulability.png") as temporary:
            fig.savefig(temporary, dpi=110)
    finally:
        plt.close(fig)
    return results


def reproduce_thesis_ch4(out_dir, *, quick: bool = False, force: bool = False) -> dict:
    """Runs the 4.4.1/4.4.2 variants, drake_qp and ours, and the 4.3 study; writes results.json, results.md, PNGs.

    Args:
        out_dir: output folder, under the output-folder rule of :mod:`drake_baxter.outputs`
            (new or empty, or a previous run replaced with ``force``); every file is written atomically.
        quick: dt = 0.05 s instead of 0.01 s for the variants, and plots for the URDF-limit runs only.

    Returns:
        The results.json content.
    """
    with RunFolder(out_dir, "reproduce", force=force) as folder:
        return _reproduce(folder.path, quick)


def _reproduce(out: Path, quick: bool) -> dict:
    dt = 0.05 if quick else 0.01
    case = thesis_case()
    arm = case.arm
    relaxed_lower = arm.limits.lower.copy()
    relaxed_lower[5] = -math.pi
    cases = {"urdf": arm.limits, "w1_relaxed": dataclasses.replace(arm.limits, lower=relaxed_lower)}
    runs = {name: {} for name in cases}
    jobs = [(c, m) for c in cases for m in MOVE_METHODS]
    for case_name, method in tqdm(jobs, desc="thesis ch. 4 variants", unit="run"):
        limits = cases[case_name]
        result = plan_linear_move(arm, case.q_start, case.X_goal, method=method, speed=case.speed, dt=dt, limits=limits)
        runs[case_name][method] = _decimated(move_to_json(result, arm=arm, frame="arm0", units="cm"))
        if case_name == "urdf" or not quick:
            folder = out if case_name == "urdf" else out / case_name
            write_move_plots(folder, result, limits=limits, prefix=f"{method}_", title=f"{method} ({case_name} limits)")
    study = manipulability_study(out)  # cheap at any dt: always 0.01 s
    w0_si, k0_si = RedundancyParams().w0, RedundancyParams().k0
    data = {
        "case": {
            "arm": "right",
            "tool": "hand",
            "start_pose_eq_4_1_cm_arm0": EQ_4_1,
            "goal_pose_eq_4_2_cm_arm0": EQ_4_2,
            "start_q": case.q_start.tolist(),
            "start_q_deg": np.degrees(case.q_start).tolist(),
            "start_ik_residual_m": case.ik_residual_m,
            "start_ik_residual_rad": case.ik_residual_rad,
            "start_notes": list(case.notes),
            "speed_m_per_s": case.speed,
            "path_length_m": case.speed * THESIS_RUNTIME_S,
            "dt_s": dt,
            "w0_m3": w0_si,
            "k0_m2": k0_si,
            "w0_thesis_cm": THESIS_W0_CM,
            "k0_thesis_cm": THESIS_K0_CM,
            "w1_relaxed_lower_rad": float(relaxed_lower[5]),
        },
        "variants": runs["urdf"],
        "variants_w1_relaxed": runs["w1_relaxed"],
        "thesis_reported": {
            m: {
                "equation": eq,
                "pose_cm_arm0": pose,
                "summary": words,
                "position_error_m": _reported_errors(case, pose)[0],
                "orientation_error_rad": _reported_errors(case, pose)[1],
            }
            for m, (eq, pose, words) in THESIS_REPORTED.items()
        },
        "manipulability_study": study,
    }
    write_text(out / "results.json", json.dumps(data, indent=1))
    write_text(out / "results.md", _markdown(data))
    return data


def _row(name: str, run: dict) -> str:
    past = run["limit_violation_s_per_joint"]
    locked = run["locked_joint_s_per_joint"]
    names = run["joint_names"]
    past_text = ", ".join(f"{names[i]} {past[i]:.2f} s" for i in range(7) if past[i] > 0) or "none"
    lock_text = ", ".join(f"{names[i]} {locked[i]:.2f} s" for i in range(7) if locked[i] > 0) or "none"
    return (
        f"| {name} | {run['status']} | {run['position_error_m']:.2e} | {run['orientation_error_rad']:.2e} | "
        f"{past_text} | {math.degrees(run['max_limit_excursion_rad']):.2f} | {lock_text} | "
        f"{run['max_joint_speed_ratio']:.2f} |"
    )


def _markdown(data: dict) -> str:
    case = data["case"]
    lines = [
        "# Thesis chapter 4 reproduction (sections 4.3, 4.4.1, 4.4.2)",
        "",
        f"Right arm, hand frame (L6 = 0.229525 m); start eq. 4.1 and goal eq. 4.2 in frame {{0}} (cm). "
        f"Start angles by IK with w0 fixed: {', '.join(f'{v:.3f}' for v in case['start_q_deg'])} deg "
        f"(residual {case['start_ik_residual_m']:.1e} m, {case['start_ik_residual_rad']:.1e} rad). "
        + " ".join(case["start_notes"])
        + ".",
        "",
        f"Decisions: w0 starts on the URDF limit (-175.268 deg), not 0.03 deg past it at the thesis's -175.3; "
        f"all limits are the URDF's. Speed {case['speed_m_per_s']:.5f} m/s = path {case['path_length_m']:.4f} m / "
        f"21.1 s (the thesis gives only the runtime). dt = {case['dt_s']} s. SR damping w0 = {case['w0_m3']:g} m^3, "
        f"k0 = {case['k0_m2']:g} m^2 (the thesis's 2e4 and 570 in cm units: w scales by 100^3, k by 100^2).",
        "",
        "## Thesis (as printed) against our runs",
        "",
        "| variant | thesis eq. | thesis pos. error [m] | thesis orient. error [rad] | thesis says |",
        "|---|---|---|---|---|",
    ]
    for name, rep in data["thesis_reported"].items():
        lines.append(
            f"| {name} | {rep['equation']} | {rep['position_error_m']:.2e} | "
            f"{rep['orientation_error_rad']:.2e} | {rep['summary']} |"
        )
    header = [
        "| variant | status | pos. error [m] | orient. error [rad] | time past a limit | max excursion [deg] | "
        "locked | max speed/limit |",
        "|---|---|---|---|---|---|---|---|",
    ]
    lines += [
        "",
        "(The printed poses have 4 digits, so about 1e-4 rad and 1e-6 m is their floor.)",
        "",
        "## Our runs, URDF limits",
        "",
    ] + header
    lines += [_row(name, run) for name, run in data["variants"].items()]
    lines += ["", "## Our runs, w1 lower limit widened to -180 deg", ""] + header
    lines += [_row(name, run) for name, run in data["variants_w1_relaxed"].items()]
    lines += [
        "",
        "## Manipulability study (4.3): goals 1 m out of the workspace, recommended method",
        "",
        "| arm | status | min w [m^3] | max speed/limit |",
        "|---|---|---|---|",
    ]
    for side, s in data["manipulability_study"].items():
        lines.append(f"| {side} | {s['status']} | {s['min_w']:.2e} | {s['max_joint_speed_ratio']:.2f} |")
    lines += [
        "",
        "Plots: `<variant>_joint_angles.png`, `<variant>_joint_velocities.png` (URDF limits), "
        "`w1_relaxed/` (widened w1), `manipulability.png`.",
        "",
    ]
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``drake-baxter reproduce thesis-ch4``."""
    parser.add_argument(
        "--out", help="output folder (default out/thesis_ch4 or out/thesis_ch6): new or empty, or see --force"
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="thesis-ch4: dt = 0.05 s and fewer plots; thesis-ch6: one seed, one condition",
    )
    parser.add_argument("--force", action="store_true", help="replace the run the output folder holds")


def run(args: argparse.Namespace) -> int:
    """``drake-baxter reproduce CASE``: writes the folder and prints the summary table."""
    chapter_6_only = [
        flag
        for flag in ("seeds", "tasks", "configs", "delay_ms", "timeout", "workers", "scheduler")
        if getattr(args, flag, None) is not None
    ]
    if getattr(args, "case", "thesis-ch4") == "thesis-ch6":
        args.out = args.out or "out/thesis_ch6"
        return reproduce_ch6.run(args)
    if chapter_6_only:
        raise ConfigurationError(f"--{chapter_6_only[0].replace('_', '-')} is a flag of reproduce thesis-ch6")
    args.out = args.out or "out/thesis_ch4"
    data = reproduce_thesis_ch4(args.out, quick=args.quick, force=getattr(args, "force", False))
    for name, run_data in data["variants"].items():
        print(
            f"{name:28s} {run_data['status']:13s} {run_data['position_error_m']:.2e} m "
            f"{run_data['orientation_error_rad']:.2e} rad past {run_data['limit_violation_s']:.2f} s "
            f"locked {run_data['locked_joint_s']:.2f} s"
        )
    print(f"wrote {Path(args.out) / 'results.json'}, results.md and the plots")
    return 0
