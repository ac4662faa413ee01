"""The two collision-feedback estimators along one run on the grip-a-bottle-with-obstacles scene
(docs/scene_feedback.md): docs/figures/scene_feedback_compare.png and .csv.

The right arm is driven by a scripted stylus down to 0.1 m above the bottles' tops and then inwards,
over the white bottle (the target) and through the red one beside it. The robot station runs the
scene_graph estimator (the real geometry: table, legs, both red bottles as they move); the thesis's
sphere-box estimator is evaluated on the same tool path against the boxes an object-pose estimator
would report at the start (each box geometry as it is, each cylinder as its bounding box), as the
Kinect did. The scripted stylus ignores the force, so both see the same motion. The sphere's radius
is 0.14 m here: centred on the gripper's base (the planner's tool frame), it then encloses the
fingertips, which otherwise touch the bottles before any 4 cm sphere could.

    python tools/plot_scene_feedback.py   # about 10 s
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from pydrake.geometry import Box, Cylinder, Role
from pydrake.systems.analysis import Simulator

from drake_baxter.analysis.run_metrics import collision_metrics
from drake_baxter.figures import plt, save_figure
from drake_baxter.numerics.collision import OrientedBox, feedback_force
from drake_baxter.scenario import SCENARIO_DIR, load_scenario
from drake_baxter.stations.teleop import build_teleop_diagram

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "figures" / "scene_feedback_compare"
# Stylus (device frame: x to the operator's right = robot -y, y up): down at 0.075 m/s for 1.2 s, then
# inwards (+y) at 0.1 m/s.
RUN = """
name: scene_feedback_compare
duration_s: 8.0
collision: {radius_m: 0.14}   # the sphere round the gripper base covers the fingertips (0.133 m below it)
arms:
  - side: right
    stylus:
      keyframes:
        - {t: 0.0, p_DS_D: [0.0, 0.0, 0.0]}
        - {t: 0.3, p_DS_D: [0.0, 0.0, 0.0]}
        - {t: 0.4, p_DS_D: [0.0, -0.015, 0.0]}
        - {t: 1.6, p_DS_D: [0.0, -0.015, 0.0]}
        - {t: 1.7, p_DS_D: [0.0, 0.0, 0.0]}
        - {t: 2.0, p_DS_D: [0.0, 0.0, 0.0]}
        - {t: 2.1, p_DS_D: [-0.02, 0.0, 0.0]}
        - {t: 7.5, p_DS_D: [-0.02, 0.0, 0.0]}
        - {t: 7.6, p_DS_D: [0.0, 0.0, 0.0]}
      buttons: [{t: 0.1, button: 1, pressed: true}]
"""


def estimated_boxes(plant, query, ignored) -> list[OrientedBox]:
    """The obstacles as boxes at the start: each Box geometry as it is, each Cylinder's bounding box."""
    inspector = query.inspector()
    boxes = []
    for geometry in inspector.GetAllGeometryIds(Role.kProximity):
        shape = inspector.GetShape(geometry)
        if geometry in ignored or not isinstance(shape, (Box, Cylinder)):
            continue
        half = (
            np.array([shape.width(), shape.depth(), shape.height()]) / 2
            if isinstance(shape, Box)
            else np.array([shape.radius(), shape.radius(), shape.length() / 2])
        )
        X_WG = query.GetPoseInWorld(geometry)
        boxes.append(OrientedBox(f"{inspector.GetName(geometry)}#{geometry.get_value()}", X_WG, half))
    return boxes


def main() -> None:
    scenario = load_scenario(SCENARIO_DIR / "task_grip_bottle_obstacles.yaml", overlay=RUN)
    collision = scenario.collision
    handles = build_teleop_diagram(scenario, log=False)
    simulator = Simulator(handles.diagram)
    handles.set_initial_state(simulator.get_mutable_context())
    robot = handles.stations["robot"]
    estimator = robot.GetSubsystemByName("right.collision")
    query = robot.GetOutputPort("query_object").Eval(robot.GetMyContextFromRoot(simulator.get_context()))
    boxes = estimated_boxes(handles.plant, query, estimator.ignored_geometries)
    rows = []
    for t in np.arange(0.0, scenario.duration_s + 1e-9, 0.01):
        simulator.AdvanceTo(t)
        own = robot.GetMyContextFromRoot(simulator.get_context())
        p = robot.GetOutputPort("right.X_WTool").Eval(own)[:3]
        box = feedback_force(
            p,
            collision.radius_m,
            boxes,
            model=collision.force_model,
            constant_force_N=collision.constant_force_N,
            stiffness_N_per_m=collision.stiffness_N_per_m,
            max_force_N=collision.max_force_N,
        )
        rows.append(
            [
                t,
                *p,
                robot.GetOutputPort("right.distance").Eval(own)[0],
                np.linalg.norm(robot.GetOutputPort("right.force_W").Eval(own)),
                box.min_signed_distance,
                np.linalg.norm(box.force_W),
            ]
        )
        if round(t * 100) % 50 == 0:
            print(f"\r{t:4.1f} / {scenario.duration_s:g} s", end="", flush=True)
    print()
    data = np.array(rows)
    header = [
        "t_s",
        "x_m",
        "y_m",
        "z_m",
        "scene_graph_distance_m",
        "scene_graph_force_N",
        "sphere_box_distance_m",
        "sphere_box_force_N",
    ]
    with open(OUT.with_suffix(".csv"), "w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(header)
        writer.writerows([[f"{value:.6g}" for value in row] for row in data])
    collisions = collision_metrics(*robot.GetSubsystemByName("contact_recorder").samples())

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    top.plot(data[:, 0], data[:, 6] * 100, label="sphere-box (start boxes, thesis 5.2.4)")
    top.plot(data[:, 0], data[:, 4] * 100, "--", label="scene_graph (real geometry)")
    top.axhline(0.0, color="k", lw=0.5)
    top.set_ylabel("distance [cm]")
    top.legend()
    bottom.plot(data[:, 0], data[:, 7], label="sphere-box")
    bottom.plot(data[:, 0], data[:, 5], "--", label="scene_graph")
    bottom.set_ylabel("|force| [N]")
    bottom.set_xlabel("t [s]")
    top.set_title(
        f"right arm over the bottles: collision episodes {collisions['collision_episodes']} "
        f"({', '.join(collisions['colliding_pairs']) or 'none'})",
        fontsize=9,
    )
    save_figure(fig, OUT.with_suffix(".png"))
    print(OUT.with_suffix(".png"), collisions)


if __name__ == "__main__":
    main()
