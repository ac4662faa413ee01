"""Saved estimator frames: the in-process estimator's inputs, to time it and to check a change leaves its
output bit-identical (docs/kinect.md, Speed).

    PYTHONPATH=$PWD python tools/kinect_frames.py save DIR     # renders the 11 frames (23 s at a load below 2)
    PYTHONPATH=$PWD python tools/kinect_frames.py run DIR [--reference DIR/boxes.pkl] [--repeat 3]

``save`` runs the held robot station to t = 0.25 s on the scenes of the error study (the default,
grip-a-bottle-obstacles, place-a-basket-on-bookshelf with seeds 0 to 2, the cabinet with its door open
from the robot-side mount with seeds 0 and 1) and keeps the ObjectPoseEstimator's input of its third
frame (t = 0.2 s): the cloud, the robot's primitives, the seed and the frame number. ``run`` runs
:func:`estimate_boxes` on each (in one_blas_thread, as estimate_frame does), prints the best CPU time per
frame (the process's clock: BLAS's threads included) and writes DIR/boxes.pkl; with ``--reference`` it
compares every plane and box with the reference's, to the bit.
"""

from __future__ import annotations

import argparse
import math
import pickle
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator

import drake_baxter.systems.object_pose_estimator as estimator_module
from drake_baxter.perception.kinect_model import look_at_rpy
from drake_baxter.perception.object_pose import EstimatorSettings, estimate_boxes, one_blas_thread
from drake_baxter.scenario import load_scenario
from drake_baxter.stations.robot import held_robot_station

#: (label, scenario file or None, seeds, overlay of the kinect section beyond enabled, door open)
SCENES = (
    ("default", None, 3, "", False),
    ("grip-a-bottle-obstacles", "diagrams/task_grip_bottle_obstacles.yaml", 3, "", False),
    ("place-a-basket-on-bookshelf", "diagrams/task_basket_bookshelf.yaml", 3, "", False),
    (
        "cabinet-robot-mount",
        "diagrams/task_open_cabinet.yaml",
        2,
        f", X_WK: {{xyz: [0.1, -0.2, 0.75], rpy: {look_at_rpy([0.1, -0.2, 0.75], [0.74, -0.35, -0.18])}}}",
        True,
    ),
)


def save(directory: Path) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    taken = []
    original = estimator_module.estimate_frame

    def recording(state, points, settings, seed, robot=()):
        taken.append({"points": np.array(points), "robot": list(robot), "seed": seed, "count": state[1]})
        return original(state, points, settings, seed, robot)

    estimator_module.estimate_frame = recording
    try:
        for label, path, seeds, kinect, door in SCENES:
            for seed in range(seeds):
                taken.clear()
                scenario = load_scenario(path, overlay=f"{{kinect: {{enabled: true{kinect}}}, random_seed: {seed}}}")
                diagram, station, context = held_robot_station(scenario)
                if door:
                    plant = station.GetSubsystemByName("plant")
                    hinge = plant.GetJointByName("door_hinge")
                    hinge.set_angle(plant.GetMyMutableContextFromRoot(context), -math.pi / 2)
                Simulator(diagram, context).AdvanceTo(0.25)
                frame = dict(taken[2], label=label)
                with open(directory / f"{label}_{seed}.pkl", "wb") as file:
                    pickle.dump(frame, file)
                print(f"{label} seed {seed}: {frame['points'].shape[1]} points, frame {frame['count']}")
    finally:
        estimator_module.estimate_frame = original


def _same(a, b) -> bool:
    if a is None or b is None:
        return a is b
    flat = lambda value: np.concatenate([np.ravel(np.asarray(part, dtype=float)) for part in value])  # noqa: E731
    return all(
        np.array_equal(flat(getattr(a, name)), flat(getattr(b, name)))
        if name == "footprint"
        else np.array_equal(np.asarray(getattr(a, name)), np.asarray(getattr(b, name)))
        for name in a.__dataclass_fields__
    )


def run(directory: Path, reference: Path | None, repeat: int) -> int:
    frames = [pickle.loads(path.read_bytes()) for path in sorted(directory.glob("*_[0-9].pkl"))]
    settings = EstimatorSettings()
    results, times = {}, {}
    for _ in range(repeat):
        for frame in frames:
            key = (frame["label"], frame["seed"])
            rng = np.random.default_rng([frame["seed"], frame["count"]])
            start = time.process_time()
            with one_blas_thread():  # as estimate_frame runs it
                results[key] = estimate_boxes(frame["points"], settings, rng, frame["robot"])
            times.setdefault(key, []).append(time.process_time() - start)
    for key, seconds in times.items():
        plane, boxes = results[key]
        print(f"{key[0]} seed {key[1]}: {1e3 * min(seconds):.1f} ms (best of {repeat}), {len(boxes)} boxes")
    every = [min(seconds) for seconds in times.values()]
    print(f"mean of the best CPU time per frame: {1e3 * statistics.mean(every):.1f} ms over {len(every)} frames")
    (directory / "boxes.pkl").write_bytes(pickle.dumps(results))
    if reference is None:
        return 0
    expected = pickle.loads(reference.read_bytes())
    differ = [
        key
        for key in expected
        if not (
            _same(expected[key][0], results[key][0])
            and len(expected[key][1]) == len(results[key][1])
            and all(_same(a, b) for a, b in zip(expected[key][1], results[key][1]))
        )
    ]
    print(f"against {reference}: {'bit-identical' if not differ else f'different on {differ}'}")
    return 1 if differ else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("action", choices=("save", "run"))
    parser.add_argument("directory", type=Path)
    parser.add_argument("--reference", type=Path, default=None)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    if args.action == "save":
        save(args.directory)
        return 0
    return run(args.directory, args.reference, args.repeat)


if __name__ == "__main__":
    sys.exit(main())
