"""Estimated against true boxes on a scene through the rendered Kinect (docs/kinect.md, "The error study").

    PYTHONPATH=$PWD python tools/kinect_errors.py [--seeds 3] [--scenario diagrams/task_grip_bottle_obstacles.yaml]
        [--sigma 0.565] [--mount-distance 1.6] [--mount X Y Z --look-at X Y Z] [--open-door] [--json out.json]

Holds the arms at their q0, lets the estimator take three frames (0.25 s) and matches each true object to
the nearest estimated box whose centre is within 10 cm (greedy, nearest first). The true objects: the
scenario's obstacle boxes except the table, the scene's free objects (bottles, basket) at their poses then,
and the static scene models' bounding boxes (bookshelf, cabinet; the table and the floor are the plane and
what lies under it). Per object: found or missed, its distance from the Kinect, centre error, the largest
footprint side error, height error, yaw error (modulo the box's symmetry; none for a round bottle) and the
intersection over union of the upright boxes (footprint polygons intersected, times the height overlap).
Estimated boxes matched to nothing are "invented". ``--sigma`` changes the disparity noise (raw units),
``--mount-distance`` moves the Kinect along its line of sight to that distance [m] from the point it looks
at, ``--open-door`` opens the cabinet's door (90 degrees) before the frames are taken.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator

from drake_baxter.robot.scene import scene_object_bodies
from drake_baxter.scenario import KINECT_TARGET_W, load_scenario, oriented_boxes
from drake_baxter.stations.robot import held_robot_station

#: The free objects' bounding boxes [m] in their frames: (centre, size) (models/scenes/*.sdf: the bottles are
#: 0.02 m radius, 0.2 m long, centred; the basket 0.25 x 0.35, its handles up to 0.222 m above its floor).
OBJECT_BOXES = {
    "bottle_white.sdf": ((0, 0, 0), (0.04, 0.04, 0.2)),
    "bottle_red.sdf": ((0, 0, 0), (0.04, 0.04, 0.2)),
    "basket.sdf": ((0, 0, 0.111), (0.25, 0.35, 0.222)),
}
#: The static models' bounding boxes in their model frames (bookshelf.sdf, cabinet.sdf with its door shut).
MODEL_BOXES = {
    "bookshelf.sdf": ((0.15, 0.0, 0.10), (0.30, 0.90, 0.20)),
    "cabinet.sdf": ((0.19, 0.0, 0.635), (0.42, 0.34, 1.27)),
}


def _polygon(centre, yaw, size):
    c, s = math.cos(yaw), math.sin(yaw)
    local = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * np.asarray(size[:2]) / 2.0
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(centre[:2])


def _clip(subject, clip):
    """Sutherland-Hodgman: the convex polygon ``subject`` clipped by the convex ``clip`` (both counter-clockwise)."""
    output = list(subject)
    for i in range(len(clip)):
        a, b = clip[i], clip[(i + 1) % len(clip)]
        inside = lambda p: (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) >= 0  # noqa: E731
        points, output = output, []
        for j in range(len(points)):
            p, q = points[j], points[(j + 1) % len(points)]
            if inside(q):
                if not inside(p):
                    output.append(_cross(p, q, a, b))
                output.append(q)
            elif inside(p):
                output.append(_cross(p, q, a, b))
        if not output:
            return []
    return output


def _cross(p, q, a, b):
    d1, d2 = np.subtract(q, p), np.subtract(b, a)
    t = ((a[0] - p[0]) * d2[1] - (a[1] - p[1]) * d2[0]) / (d1[0] * d2[1] - d1[1] * d2[0])
    return np.asarray(p) + t * d1


def _area(polygon):
    if len(polygon) < 3:
        return 0.0
    x, y = np.asarray(polygon).T
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def upright_iou(centre_a, yaw_a, size_a, centre_b, yaw_b, size_b) -> float:
    """Intersection over union of two upright boxes (centre (3), yaw [rad], size (3))."""
    overlap = _area(_clip(_polygon(centre_a, yaw_a, size_a), _polygon(centre_b, yaw_b, size_b)))
    low = max(centre_a[2] - size_a[2] / 2, centre_b[2] - size_b[2] / 2)
    high = min(centre_a[2] + size_a[2] / 2, centre_b[2] + size_b[2] / 2)
    intersection = overlap * max(high - low, 0.0)
    union = float(np.prod(size_a)) + float(np.prod(size_b)) - intersection
    return intersection / union if union > 0 else 0.0


def greedy_match(centres, boxes, within_m: float = 0.1) -> dict[int, str]:
    """Each true centre's index -> the name of the nearest box whose centre is within ``within_m`` [m],
    nearest pairs first, each box given once; ``boxes``: (name, centre) pairs."""
    pairs = sorted(
        (
            (float(np.linalg.norm(np.asarray(q) - np.asarray(p))), i, name)
            for i, p in enumerate(centres)
            for name, q in boxes
        ),
        key=lambda pair: pair[0],
    )
    match, used = {}, set()
    for distance, i, name in pairs:
        if distance < within_m and i not in match and name not in used:
            match[i] = name
            used.add(name)
    return match


def _overlay(seed, sigma, mount_distance, mount=None, look_at=None):
    parts = ["enabled: true"]
    if mount is not None:
        from drake_baxter.perception.kinect_model import look_at_rpy

        parts.append(f"X_WK: {{xyz: {list(mount)}, rpy: {list(look_at_rpy(list(mount), list(look_at)))}}}")
    if sigma is not None:
        parts.append(f"sigma_disparity: {sigma}")
    if mount_distance is not None:
        from drake_baxter.perception.kinect_model import look_at_rpy
        from drake_baxter.scenario import KINECT_P_WK

        target, mount = np.asarray(KINECT_TARGET_W), np.asarray(KINECT_P_WK)
        p = target + (mount - target) / np.linalg.norm(mount - target) * mount_distance
        parts.append(f"X_WK: {{xyz: {p.round(4).tolist()}, rpy: {list(look_at_rpy(p.tolist(), list(target)))}}}")
    return f"{{kinect: {{{', '.join(parts)}}}, random_seed: {seed}}}"


def _truth(scenario, plant, plant_context):
    truth = [
        (b.name, b.X_WB.translation(), RollPitchYaw(b.X_WB.rotation()).yaw_angle(), 2 * b.half_extents)
        for b in oriented_boxes(scenario)
        if b.name != "table"
    ]
    bodies = scene_object_bodies(plant, scenario.scene)
    for entry in scenario.scene.objects:
        X = plant.EvalBodyPoseInWorld(plant_context, bodies[entry.name])
        centre, size = OBJECT_BOXES[entry.file]
        round_ = entry.file.startswith("bottle")
        truth.append(
            (
                entry.name,
                X @ np.asarray(centre, dtype=float),
                None if round_ else RollPitchYaw(X.rotation()).yaw_angle(),
                np.asarray(size),
            )
        )
    for entry in scenario.scene.models:
        if entry.file in MODEL_BOXES:
            centre, size = MODEL_BOXES[entry.file]
            X = RigidTransform(RollPitchYaw(entry.X_WM.rpy), entry.X_WM.xyz)
            truth.append(
                (
                    entry.name,
                    X @ np.asarray(centre, dtype=float),
                    RollPitchYaw(X.rotation()).yaw_angle(),
                    np.asarray(size),
                )
            )
    return truth


def measure(
    scenario_path, seed: int, sigma=None, mount_distance=None, open_door=False, mount=None, look_at=None
) -> dict:
    scenario = load_scenario(scenario_path, overlay=_overlay(seed, sigma, mount_distance, mount, look_at))
    diagram, station, context = held_robot_station(scenario)
    plant = station.GetSubsystemByName("plant")
    plant_context = plant.GetMyMutableContextFromRoot(context)
    if open_door:
        plant.GetJointByName("door_hinge").set_angle(plant_context, -math.pi / 2)
    Simulator(diagram, context).AdvanceTo(2.5 / scenario.kinect.estimator_rate_hz)
    boxes = station.GetOutputPort("kinect.boxes").Eval(station.GetMyContextFromRoot(context))
    estimates = [b for b in boxes if not b.name.startswith("kinect_plane")]  # the planes are no objects
    p_WK = np.asarray(scenario.kinect.X_WK.xyz, dtype=float)
    rows = []
    truth = _truth(scenario, plant, plant_context)
    match = greedy_match([p for _, p, _, _ in truth], [(b.name, b.X_WB.translation()) for b in estimates])
    used = set(match.values())
    by_name = {b.name: b for b in estimates}
    for i, (name, p, yaw, size) in enumerate(truth):
        row = {"name": name, "distance_m": float(np.linalg.norm(p - p_WK)), "found": i in match}
        if i in match:
            box = by_name[match[i]]
            size_estimate = 2 * np.asarray(box.half_extents)
            yaw_estimate = RollPitchYaw(box.X_WB.rotation()).yaw_angle()
            yaw_error = None
            if yaw is not None:  # the estimate's x is along its longer side
                turn = yaw_estimate - yaw - (math.pi / 2 if size[1] > size[0] else 0.0)
                yaw_error = (
                    abs((turn + math.pi / 4) % (math.pi / 2) - math.pi / 4)
                    if abs(size[0] - size[1]) < 1e-9
                    else abs((turn + math.pi / 2) % math.pi - math.pi / 2)
                )
            row.update(
                {
                    "centre_mm": 1e3 * float(np.linalg.norm(box.X_WB.translation() - p)),
                    "footprint_mm": 1e3 * float(np.max(np.abs(np.sort(size_estimate[:2]) - np.sort(size[:2])))),
                    "height_mm": 1e3 * float(size_estimate[2] - size[2]),
                    "yaw_deg": None if yaw_error is None else math.degrees(yaw_error),
                    "iou": upright_iou(
                        box.X_WB.translation(), yaw_estimate, size_estimate, p, 0.0 if yaw is None else yaw, size
                    ),
                }
            )
        rows.append(row)
    plane = [b for b in boxes if b.name == "kinect_plane"]
    invented = [b for b in estimates if b.name not in used]
    return {
        "scenario": scenario.name,
        "seed": seed,
        "sigma": scenario.kinect.sigma_disparity,
        "mount_distance_m": float(np.linalg.norm(p_WK - np.asarray(KINECT_TARGET_W))),
        "objects": rows,
        "invented": len(invented),
        "invented_at": [
            (np.round(b.X_WB.translation(), 3).tolist(), np.round(2 * b.half_extents, 3).tolist()) for b in invented
        ],
        "plane_top_m": float(plane[0].X_WB.translation()[2] + plane[0].half_extents[2]) if plane else None,
        "further_planes": [  # (name, top [m], size [m]) of each further plane's box offered to the feedback
            (
                b.name,
                round(float(b.X_WB.translation()[2] + b.half_extents[2]), 4),
                np.round(2 * b.half_extents, 3).tolist(),
            )
            for b in boxes
            if b.name.startswith("kinect_plane_")
        ],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=None)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--sigma", type=float, default=None, help="kinect.sigma_disparity [raw units]")
    parser.add_argument(
        "--mount-distance",
        type=float,
        default=None,
        help="the Kinect this far [m] from the point it looks at, on the default line of sight",
    )
    parser.add_argument(
        "--mount",
        type=float,
        nargs=3,
        default=None,
        metavar=("X", "Y", "Z"),
        help="the Kinect at this point [m] (with --look-at)",
    )
    parser.add_argument("--look-at", type=float, nargs=3, default=list(KINECT_TARGET_W), metavar=("X", "Y", "Z"))
    parser.add_argument("--open-door", action="store_true", help="the cabinet's door open (90 degrees)")
    parser.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = parser.parse_args()
    results = [
        measure(args.scenario, seed, args.sigma, args.mount_distance, args.open_door, args.mount, args.look_at)
        for seed in range(args.seeds)
    ]
    print("| seed | object | distance [m] | found | centre [mm] | footprint [mm] | height [mm] | yaw [deg] | IoU |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for result in results:
        for row in result["objects"]:
            if row["found"]:
                yaw = "-" if row["yaw_deg"] is None else f"{row['yaw_deg']:.1f}"
                print(
                    f"| {result['seed']} | {row['name']} | {row['distance_m']:.2f} | yes | {row['centre_mm']:.1f} | "
                    f"{row['footprint_mm']:.1f} | {row['height_mm']:+.1f} | {yaw} | {row['iou']:.2f} |"
                )
            else:
                print(f"| {result['seed']} | {row['name']} | {row['distance_m']:.2f} | no | | | | | |")
        plane = "none" if result["plane_top_m"] is None else f"z = {result['plane_top_m']:.4f} m"
        print(
            f"| {result['seed']} | (invented: {result['invented']} {result['invented_at']}; plane top {plane}; "
            f"further planes {result['further_planes']}) "
            "| | | | | | | |"
        )
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
