"""The error study's tables (docs/kinect.md) from tools/kinect_errors.py's --json files.

    PYTHONPATH=$PWD python tools/kinect_study_tables.py DIR

DIR holds the JSON files the study's commands wrote (docs/kinect.md lists them): per scene, per object over
the seeds, how often it was found and the mean (and worst) centre, footprint, height and yaw errors and
IoU; then boxes invented per frame; then the noise and mount-distance sweeps of grip-a-bottle-obstacles.
"""

import json
import sys
from pathlib import Path

import numpy as np

SCENES = [
    ("default", "default (teleop_dual)"),
    ("task_grip_bottle", "grip-a-bottle"),
    ("task_grip_bottle_obstacles", "grip-a-bottle-obstacles"),
    ("task_open_cabinet", "open-a-cabinet"),
    ("task_basket_bookshelf", "place-a-basket-on-bookshelf"),
    ("cabinet_open", "open-a-cabinet, door open"),
    ("cabinet_open_robot_mount", "open-a-cabinet, door open, mount on the robot's side"),
]


def _stat(values, digits=1):
    values = [v for v in values if v is not None]
    if not values:
        return "-"
    return f"{np.mean(values):.{digits}f} ({np.max(values):.{digits}f})"


def _object_rows(results):
    names = [row["name"] for row in results[0]["objects"]]
    for name in names:
        rows = [row for result in results for row in result["objects"] if row["name"] == name]
        found = [row for row in rows if row["found"]]
        yield (
            name,
            f"{rows[0]['distance_m']:.2f}",
            f"{len(found)} of {len(rows)}",
            _stat([r["centre_mm"] for r in found]),
            _stat([r["footprint_mm"] for r in found]),
            _stat([r["height_mm"] for r in found]),
            _stat([r["yaw_deg"] for r in found]),
            _stat([r["iou"] for r in found], 2),
        )


def main() -> int:
    folder = Path(sys.argv[1])
    print("| scene | object | distance [m] | found | centre [mm] | footprint [mm] | height [mm] | yaw [deg] | IoU |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    invented = []
    for stem, label in SCENES:
        path = folder / f"{stem}.json"
        if not path.is_file():
            continue
        results = json.loads(path.read_text())
        for row in _object_rows(results):
            print(f"| {label} | " + " | ".join(row) + " |")
        planes = sorted({round(r["plane_top_m"], 3) for r in results if r["plane_top_m"] is not None})
        invented.append(
            (
                label,
                len(results),
                [r["invented"] for r in results],
                planes,
                [b for r in results for b in r["invented_at"]],
            )
        )
    print("\n| scene | seeds | boxes invented per seed | plane top [m] | invented (centre, size) |")
    print("| --- | --- | --- | --- | --- |")
    for label, seeds, counts, planes, boxes in invented:
        shown = "; ".join(f"{c} {s}" for c, s in boxes[:3]) + (" ..." if len(boxes) > 3 else "")
        print(f"| {label} | {seeds} | {counts} | {planes} | {shown} |")
    for prefix, what in (("sigma_", "sigma_d [raw units]"), ("dist_", "mount distance [m]")):
        files = sorted(folder.glob(f"{prefix}*.json"), key=lambda p: float(p.stem[len(prefix) :]))
        baseline = folder / "task_grip_bottle_obstacles.json"
        entries = [(float(p.stem[len(prefix) :]), json.loads(p.read_text())) for p in files]
        if baseline.is_file():
            base = json.loads(baseline.read_text())[:2]
            entries.append((0.565 if prefix == "sigma_" else base[0]["mount_distance_m"], base))
        if not entries:
            continue
        print(f"\n| {what} | bottles found | centre [mm] | footprint [mm] | height [mm] | IoU | invented |")
        print("| --- | --- | --- | --- | --- | --- | --- |")
        for value, results in sorted(entries, key=lambda e: e[0]):
            rows = [row for r in results for row in r["objects"]]
            found = [row for row in rows if row["found"]]
            print(
                f"| {value:.3g} | {len(found)} of {len(rows)} | {_stat([r['centre_mm'] for r in found])} | "
                f"{_stat([r['footprint_mm'] for r in found])} | {_stat([r['height_mm'] for r in found])} | "
                f"{_stat([r['iou'] for r in found], 2)} | {sum(r['invented'] for r in results)} |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
