"""The Kinect's boxes against the true objects through a chapter 6 task (docs/kinect.md, "Tracking through
a task").

    PYTHONPATH=$PWD python tools/kinect_tracking.py [--task grip-a-bottle-obstacles] [--seed 0]
        [--json out.json] [--png out.png]

Runs the task with the simulated operator and the collision feedback from the Kinect's boxes (``{kinect:
{enabled: true}, collision: {estimator: sphere_box, obstacles_from: kinect}}``). At each of the task
judge's checks (every 0.1 s of simulated time) it keeps the estimator's boxes and the free objects' true
centres; each object is matched to the nearest box within 10 cm (kinect_errors.greedy_match). Per object:
the checks with a box, the identities its box had (a stable track keeps one), the centre error (median,
max) and, while the object moved (over 1 cm from where it stood), how many checks had a box. The plot
shows each object's true height and x with its box's, and which identity its box had.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from kinect_errors import greedy_match  # noqa: E402

from drake_baxter.errors import DrakeBaxterError, signals_deferred  # noqa: E402
from drake_baxter.jobs.task import run_task, task_scenario  # noqa: E402
from drake_baxter.outputs import check_output_file, write_json  # noqa: E402

KINECT = "{kinect: {enabled: true}, collision: {estimator: sphere_box, obstacles_from: kinect}}"
#: An object counts as moved once it is this far from where it stood at the start [m].
MOVED_M = 0.01


class _BoxRecorder:
    """Keeps the Kinect's boxes at each check. run_task calls a console's ``add_to`` while it builds the
    diagram and its ``watch`` after each check; this is such a watcher, drawing and serving nothing."""

    def __init__(self):
        self.samples: list[tuple[float, list]] = []

    def add_to(self, builder, stations) -> None:
        self._robot = stations["robot"]

    def watch(self, handles, context, wall_s: float) -> None:
        robot_context = self._robot.GetMyContextFromRoot(context)
        boxes = self._robot.GetOutputPort("kinect.boxes").Eval(robot_context)
        self.samples.append(
            (
                context.get_time(),
                [(b.name, b.X_WB.translation().copy(), 2 * np.asarray(b.half_extents)) for b in boxes],
            )
        )
        return None


def track_objects(trace, samples, names) -> dict:
    """Per object name: the times, true centres, matched box names (None: no box) and centres, from the
    judge's ``trace`` [(t, held, {name: p_W}, door)] and the recorder's samples [(t, [(name, p, size)])]
    taken at the same checks."""
    by_t = {round(t, 6): boxes for t, boxes in samples}
    out = {name: {"t": [], "true": [], "box": [], "box_centre": []} for name in names}
    for t, _, objects, _ in trace:
        boxes = by_t.get(round(t, 6))
        if boxes is None:
            continue
        estimates = {n: np.asarray(p, dtype=float) for n, p, _ in boxes if not n.startswith("kinect_plane")}
        match = greedy_match([objects[name] for name in names], list(estimates.items()))
        for i, name in enumerate(names):
            row = out[name]
            row["t"].append(t)
            row["true"].append(np.asarray(objects[name], dtype=float))
            row["box"].append(match.get(i))
            row["box_centre"].append(estimates.get(match.get(i)))
    return out


def summarize(tracks: dict) -> dict:
    rows = {}
    for name, row in tracks.items():
        true = np.array(row["true"])
        found = [c is not None for c in row["box_centre"]]
        errors = [np.linalg.norm(c - p) for c, p in zip(row["box_centre"], true) if c is not None]
        moved = np.linalg.norm(true - true[0], axis=1) > MOVED_M
        rows[name] = {
            "checks": len(found),
            "with_a_box": int(sum(found)),
            "identities": sorted({b for b in row["box"] if b is not None}),
            "centre_error_mm": {
                "median": 1e3 * float(np.median(errors)) if errors else None,
                "max": 1e3 * float(np.max(errors)) if errors else None,
            },
            "checks_moved": int(moved.sum()),
            "with_a_box_moved": int(np.sum(np.array(found) & moved)),
            "moved_from_s": float(np.array(row["t"])[moved][0]) if moved.any() else None,
        }
    return rows


def plot(tracks: dict, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(tracks)
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for k, name in enumerate(names):
        row, colour = tracks[name], f"C{k}"
        t, true = np.array(row["t"]), np.array(row["true"])
        box = np.array([c if c is not None else [np.nan] * 3 for c in row["box_centre"]])
        for axis, column, label in ((axes[0], 2, "z"), (axes[1], 0, "x")):
            axis.plot(t, true[:, column], color=colour, label=f"{name} (true)")
            axis.plot(t, box[:, column], ".", color=colour, markersize=3, label=f"{name}'s box")
            axis.set_ylabel(f"centre {label} in W [m]")
        ids = sorted({b for b in row["box"] if b is not None})
        y = [ids.index(b) + 0.15 * k if b is not None else np.nan for b in row["box"]]
        axes[2].plot(t, y, ".", color=colour, markersize=3, label=f"{name}: {', '.join(ids) or 'no box'}")
    axes[0].legend(fontsize=7, ncol=2)
    axes[2].legend(fontsize=7)
    axes[2].set_ylabel("its box's identity (index)")
    axes[2].set_xlabel("simulated time [s]")
    axes[0].set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="grip-a-bottle-obstacles")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path)
    parser.add_argument("--png", type=Path)
    parser.add_argument("--force", action="store_true", help="replace existing --json / --png files")
    args = parser.parse_args()
    try:
        # Checked before the run (a quarter of an hour): an unwritable path must not lose its result.
        for path, flag in ((args.json, "--json"), (args.png, "--png")):
            if path is not None:
                check_output_file(path, flag, force=args.force)
        scenario = task_scenario(args.task, overlay=KINECT, seed=args.seed)
        recorder = _BoxRecorder()
        result = run_task(args.task, scenario, seed=args.seed, console=recorder)  # Ctrl-C: the run so far
    except DrakeBaxterError as error:
        parser.exit(2, f"kinect_tracking: error: {error}\n")
    except KeyboardInterrupt:
        parser.exit(130, "kinect_tracking: interrupted before the run started; nothing written\n")
    names = [entry.name for entry in scenario.scene.objects]
    tracks = track_objects(result["judge"].trace, recorder.samples, names)
    report = {
        "task": args.task,
        "seed": args.seed,
        "success_t": result["judge"].success_t,
        "end_t": result["end_t"],
        "interrupted": result["interrupted"],  # a signal's name: the report covers the run up to end_t
        "objects": summarize(tracks) if recorder.samples else {},
    }
    with signals_deferred():  # a second Ctrl-C waits for the files
        print(json.dumps(report, indent=1))
        if args.json:
            write_json(args.json, report, indent=1)
        if args.png and recorder.samples:
            plot(tracks, args.png, f"{args.task}, seed {args.seed}: true centres and the Kinect's boxes")
    return 130 if result["interrupted"] else 0


if __name__ == "__main__":
    sys.exit(main())
