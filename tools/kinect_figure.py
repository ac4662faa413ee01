"""The Kinect's view of a scene and the estimator's boxes on it (docs/figures/kinect/).

    PYTHONPATH=$PWD python tools/kinect_figure.py [--scenario diagrams/task_grip_bottle_obstacles.yaml] --out PNG

Three panels: the colour image, the Kinect depth (0: no measurement, black), and the cloud from above with
the true objects (their footprints, black) and the estimated boxes (green), the arms at their q0.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from pydrake.systems.analysis import Simulator  # noqa: E402
from pydrake.systems.framework import DiagramBuilder  # noqa: E402
from pydrake.systems.primitives import ConstantVectorSource  # noqa: E402

from drake_baxter.robot.scene import scene_object_bodies  # noqa: E402
from drake_baxter.scenario import (
    load_scenario,  # noqa: E402
    oriented_boxes,
)
from drake_baxter.stations.robot import make_robot_station  # noqa: E402
from drake_baxter.stations.timing import plan_timing  # noqa: E402


def _corners(X, half):
    local = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1], [1, 1]]) * half[:2]
    return (X.rotation().matrix()[:2, :2] @ local.T).T + X.translation()[:2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=Path("diagrams/task_grip_bottle_obstacles.yaml"))
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    scenario = load_scenario(args.scenario, overlay="kinect: {enabled: true}")
    station, plant, instances = make_robot_station(scenario, plan_timing(scenario))
    builder = DiagramBuilder()
    builder.AddSystem(station)
    for arm in scenario.arms:
        builder.Connect(
            builder.AddSystem(ConstantVectorSource(np.asarray(arm.q0, float))).get_output_port(),
            station.GetInputPort(f"{arm.side}.q_command"),
        )
        builder.Connect(
            builder.AddSystem(ConstantVectorSource(np.zeros(1))).get_output_port(),
            station.GetInputPort(f"{arm.side}.command_age"),
        )
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    for arm in scenario.arms:
        plant.SetPositions(plant_context, instances.arms[arm.side], np.asarray(arm.q0, float))
    Simulator(diagram, context).AdvanceTo(0.25)
    station_context = station.GetMyContextFromRoot(context)
    sensor = station.GetSubsystemByName("kinect.sensor")
    colour = np.asarray(
        sensor.color_image_output_port().Eval(station.GetSubsystemContext(sensor, station_context)).data
    )
    depth = np.asarray(station.GetOutputPort("kinect.depth_image").Eval(station_context).data)[:, :, 0]
    xyz = station.GetOutputPort("kinect.point_cloud").Eval(station_context).xyzs().T
    boxes = station.GetOutputPort("kinect.boxes").Eval(station_context)

    fig, axes = plt.subplots(1, 3, figsize=(16, 4.6))
    axes[0].imshow(colour[:, :, :3])
    axes[0].set_title("colour (640 x 480)")
    shown = axes[1].imshow(np.where(depth > 0, depth, np.nan), cmap="viridis")
    axes[1].set_facecolor("black")
    axes[1].set_title(f"Kinect depth [m] ({100 * np.mean(depth > 0):.0f} % of pixels valid)")
    fig.colorbar(shown, ax=axes[1], fraction=0.035)
    for ax in axes[:2]:
        ax.set_xticks([]), ax.set_yticks([])
    ax = axes[2]
    near = np.isfinite(xyz[:, 0]) & (xyz[:, 2] > -0.5) & (xyz[:, 0] > 0.2) & (xyz[:, 0] < 1.4)
    ax.scatter(xyz[near, 1], xyz[near, 0], s=0.05, c=xyz[near, 2], cmap="gray")
    truths = [(b.X_WB, b.half_extents) for b in oriented_boxes(scenario) if b.name != "table"]
    bodies = scene_object_bodies(plant, scenario.scene)
    for entry in scenario.scene.objects:
        X = plant.EvalBodyPoseInWorld(plant_context, bodies[entry.name])
        truths.append((X, np.array([0.02, 0.02, 0.1])))
    for X, half in truths:
        c = _corners(X, half)
        ax.plot(c[:, 1], c[:, 0], "k-", lw=1.5)
    for box in boxes:
        c = _corners(box.X_WB, box.half_extents)
        ax.plot(c[:, 1], c[:, 0], "-", color="tab:green", lw=1.2)
        if box.name != "kinect_plane":
            ax.annotate(
                box.name, (box.X_WB.translation()[1], box.X_WB.translation()[0] + 0.03), fontsize=7, color="tab:green"
            )
    ax.set_xlabel("y [m]")
    ax.set_ylabel("x [m]")
    ax.invert_xaxis()
    ax.set_aspect("equal")
    ax.set_title("from above: truth (black), estimate (green)")
    fig.suptitle(
        f"{scenario.name}: the Kinect at {scenario.kinect.X_WK.xyz} m, arms at q0, seed {scenario.random_seed}"
    )
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=90)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
