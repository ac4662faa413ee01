"""The force the operator feels with the Kinect's boxes against the true geometry, on two runs of one task
(docs/kinect.md, "Chapter 6 tasks with the Kinect's boxes").

    PYTHONPATH=$PWD python tools/kinect_feedback_compare.py TRUE_RUN KINECT_RUN [TRUE_RUN KINECT_RUN ...]

Each pair: two ``drake-baxter task`` output folders of one task and seed, the first with the task's own
feedback, the second with ``collision: {estimator: sphere_box, obstacles_from: kinect}``. When their joint
trajectories are the same (the simulated operator does not react to the force), the two logs' robot-side
feedback compares sample by sample: per arm, the samples in contact in either, false contacts (Kinect only)
and missed ones (true only), the force error |F_kinect - F_true| while either is in contact (mean, max),
and the distance error where both see an obstacle nearer than 0.5 m (median, max; the IR range display).
When they differ (``omni: {device_model: true}``: the force moves the simulated operator's hand), a second
table gives per arm each run's samples in contact and peak force, and how far apart the two hands went
(the tool's position, over the samples both runs have: median, max).
"""

import json
import sys
from pathlib import Path

import numpy as np


def load(true_run: Path, kinect_run: Path) -> tuple:
    """(the true run's log, the Kinect run's log, the true run's task.json) of one pair, read once."""
    return (
        np.load(true_run / "log.npz"),
        np.load(kinect_run / "log.npz"),
        json.loads((true_run / "task.json").read_text()),
    )


def compare(a, b, task) -> list[str]:
    """The first table's rows of one pair (:func:`load`)."""
    rows = []
    for side in ("right", "left"):
        if f"{side}/state" not in a.files:
            continue
        same_motion = a[f"{side}/state"].shape == b[f"{side}/state"].shape and np.array_equal(
            a[f"{side}/state"], b[f"{side}/state"]
        )
        if not same_motion:
            rows.append(
                f"| {task['task']} | {task['seed']} | {side} | (the joint trajectories differ: not compared) | | | | |"
            )
            continue
        contact_a, contact_b = a[f"{side}/contact"][:, 0] > 0.5, b[f"{side}/contact"][:, 0] > 0.5
        either = contact_a | contact_b
        force_error = np.linalg.norm(a[f"{side}/force_W"] - b[f"{side}/force_W"], axis=1)[either]
        da, db = a[f"{side}/distance"][:, 0], b[f"{side}/distance"][:, 0]
        near = (da < 0.5) & (db < 0.5)
        distance_error = np.abs(da - db)[near] * 1e3
        force = f"{force_error.mean():.3f} / {force_error.max():.3f}" if either.any() else "-"
        distance = f"{np.median(distance_error):.1f} / {distance_error.max():.1f}" if near.any() else "-"
        rows.append(
            f"| {task['task']} | {task['seed']} | {side} | {int(contact_a.sum())} / {int(contact_b.sum())} | "
            f"{int((contact_b & ~contact_a).sum())} | {int((contact_a & ~contact_b).sum())} | {force} | "
            f"{distance} |"
        )
    return rows


def compare_moved(a, b, task) -> list[str]:
    """The rows of the second table for a pair (:func:`load`) whose joint trajectories differ (none if the same)."""
    rows = []
    for side in ("right", "left"):
        if f"{side}/state" not in a.files or np.array_equal(a[f"{side}/state"], b[f"{side}/state"]):
            continue
        n = min(len(a["t"]), len(b["t"]))
        apart = 1e3 * np.linalg.norm(a[f"{side}/ee_pose"][:n, :3] - b[f"{side}/ee_pose"][:n, :3], axis=1)
        contact = [int((log[f"{side}/contact"][:, 0] > 0.5).sum()) for log in (a, b)]
        peak = [float(np.linalg.norm(log[f"{side}/force_W"], axis=1).max()) for log in (a, b)]
        rows.append(
            f"| {task['task']} | {task['seed']} | {side} | {contact[0]} / {contact[1]} | {peak[0]:.3f} / {peak[1]:.3f} "
            f"| {np.median(apart):.2f} / {apart.max():.2f} |"
        )
    return rows


def main() -> int:
    runs = [Path(arg) for arg in sys.argv[1:]]
    try:
        pairs = [load(true_run, kinect_run) for true_run, kinect_run in zip(runs[::2], runs[1::2])]
    except (OSError, ValueError, KeyError) as error:
        print(f"kinect_feedback_compare: error: cannot read a run: {error}", file=sys.stderr)
        return 2
    print(
        "| task | seed | arm | samples in contact, true / Kinect | false | missed | force error [N], mean / max "
        "| distance error [mm], median / max |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for pair in pairs:
        for row in compare(*pair):
            print(row)
    moved = [row for pair in pairs for row in compare_moved(*pair)]
    if moved:
        print()
        print(
            "| task | seed | arm | samples in contact, true / Kinect | peak force [N], true / Kinect "
            "| hands apart [mm], median / max |"
        )
        print("| --- | --- | --- | --- | --- | --- |")
        print("\n".join(moved))
    return 0


if __name__ == "__main__":
    sys.exit(main())
