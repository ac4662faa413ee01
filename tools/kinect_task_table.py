"""The chapter 6 tasks with and without the Kinect's boxes, as a table (docs/kinect.md).

    PYTHONPATH=$PWD python tools/kinect_task_table.py RUNS

RUNS holds ``drake-baxter task`` output folders named ``true_<task>_s<seed>`` (the task's own feedback) and
``kinect_<task>_s<seed>`` (``{kinect: {enabled: true}, collision: {estimator: sphere_box, obstacles_from:
kinect}}``), each beside the log of ``/usr/bin/time -v`` of its run (``<folder>.log``, for the CPU time).
One row per run: success, completion time, collisions, failures, drops, how far the obstacles moved.
"""

import json
import re
import sys
from pathlib import Path


def main() -> int:
    runs = Path(sys.argv[1])
    print(
        "| task | seed | feedback from | success | completion [s] | collisions | failures | drops | "
        "obstacles moved [mm] | CPU (user) [s] |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    names = sorted({re.sub(r"^(true|kinect)_", "", p.name) for p in runs.glob("*_s[0-9]*") if p.is_dir()})
    for name in names:
        task, seed = name.rsplit("_s", 1)
        for kind, label in (("true", "the real geometry"), ("kinect", "the Kinect's boxes")):
            run = runs / f"{kind}_{name}"
            if not (run / "task.json").is_file():
                continue
            result = json.loads((run / "task.json").read_text())
            log = runs / f"{kind}_{name}.log"
            cpu = (
                re.findall(r"User time \(seconds\): ([0-9.]+)", log.read_text(errors="replace"))
                if log.is_file()
                else []
            )
            moved = 1e3 * max(result.get("obstacles_moved_m", {}).values(), default=0.0)
            done = "-" if result["completion_time_s"] is None else f"{result['completion_time_s']:.1f}"
            print(
                f"| {task} | {seed} | {label} | {'yes' if result['success'] else 'no'} | {done} | "
                f"{result['collisions']} | {result['failures']} | {result['drops']} | {moved:.1g} | "
                f"{cpu[0] if cpu else '-'} |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
