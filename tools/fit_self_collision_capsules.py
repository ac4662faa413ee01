"""Fits Baxter's self-collision shapes to our model's meshes: drake_baxter/robot/fitted_capsules.py and fitted_hulls.py.

Usage: python tools/fit_self_collision_capsules.py [--report]   (from the project root)

Each visual mesh of the robot (models/meshes, converted from the official STLs) is read in its
body's frame (the pose the model gives it); the broad torso and pedestal meshes are cut into
parts (PARTS: k-means clusters of the vertices) with one capsule per part, every other mesh gets one.
The body's parts (HULL_BODIES: the torso and pedestal, the head and screen) also get the convex hull
of the part's vertices and of every triangle touching the part (so the hulls together contain the
whole mesh surface), the narrow phase of the self-collision checks (the capsule their broad phase).
With --report the standoff of each capsule (robot.capsule_fit.standoff) is printed as a table, then
the body's outer-surface standoff of its hulls against its capsules.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drake_baxter.robot.capsule_fit import fit_capsule, standoff
from drake_baxter.robot.model import add_baxter

#: Meshes cut into this many parts (k-means clusters of their vertices, seeded; too broad for one capsule).
PARTS = {"base_link.obj": 12, "PEDESTAL.obj": 8, "H1.obj": 3}
OUTPUT = ROOT / "drake_baxter" / "robot" / "fitted_capsules.py"
HULLS_OUTPUT = ROOT / "drake_baxter" / "robot" / "fitted_hulls.py"
#: The bodies whose parts also get a convex hull (the robot's body: torso and pedestal, head and screen).
HULL_BODIES = ("base", "head")


def load_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) and triangles (m, 3) of a Wavefront OBJ file."""
    vertices, faces = [], []
    for line in path.read_text().splitlines():
        if line.startswith("v "):
            vertices.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("f "):
            corners = [int(x.split("/")[0]) - 1 for x in line.split()[1:]]
            faces.extend([corners[0], corners[k], corners[k + 1]] for k in range(1, len(corners) - 1))
    return np.array(vertices), np.array(faces)


def body_meshes():
    """(body name, mesh file name, vertices in the body frame, triangles) of every robot visual mesh."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    instances = add_baxter(plant, grippers=True)
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    for instance in instances.all():
        for body_index in plant.GetBodyIndices(instance):
            body = plant.get_body(body_index)
            for geometry_id in plant.GetVisualGeometriesForBody(body):
                shape, X_BG = inspector.GetShape(geometry_id), inspector.GetPoseInFrame(geometry_id)
                vertices, triangles = load_obj(Path(shape.source().path()))
                vertices = vertices * shape.scale3()
                yield body.name(), Path(shape.source().path()).name, X_BG.multiply(vertices.T).T, triangles


def fitted():
    """[(body, mesh, part, capsule, vertices, triangles)] in the model's order."""
    return [row[:6] for row in _parts()]


def _parts():
    """fitted()'s rows, each with the mesh's whole vertices and triangles and the part's vertex labels."""
    from scipy.cluster.vq import kmeans2

    rows = []
    for body, mesh, vertices, triangles in body_meshes():
        parts = PARTS.get(mesh, 1)
        labels = np.zeros(len(vertices), dtype=int) if parts == 1 else kmeans2(vertices, parts, seed=0, minit="++")[1]
        for band in range(parts):
            inside = labels == band
            keep = np.all(inside[triangles], axis=1)
            rows.append(
                (
                    body,
                    mesh,
                    band,
                    fit_capsule(vertices[inside]),
                    vertices[inside],
                    np.searchsorted(np.flatnonzero(inside), triangles[keep]),
                    vertices,
                    triangles,
                    labels,
                )
            )
    return rows


def hull_points(vertices: np.ndarray, triangles: np.ndarray, labels: np.ndarray, band: int) -> np.ndarray:
    """The vertices of the convex hull of part ``band``'s vertices and of every triangle touching it [m]."""
    from scipy.spatial import ConvexHull

    touching = np.any(labels[triangles] == band, axis=1)
    points = vertices[np.unique(np.concatenate([np.flatnonzero(labels == band), triangles[touching].ravel()]))]
    return points[ConvexHull(points).vertices]


def fitted_hulls(rows=None):
    """[(body, mesh, part, hull vertices (n, 3), the mesh's vertices, its triangles)] of HULL_BODIES, in
    fitted()'s order (a body's i-th hull is the part of its i-th capsule)."""
    return [
        (body, mesh, band, hull_points(vertices, triangles, labels, band), vertices, triangles)
        for body, mesh, band, _, _, _, vertices, triangles, labels in (rows or _parts())
        if body in HULL_BODIES
    ]


def hulls_module_text(hulls) -> str:
    lines = [
        '"""The convex hulls of Baxter\'s body parts [m], each as its vertices in its body\'s frame: generated',
        "by tools/fit_self_collision_capsules.py from models/meshes (a body's i-th hull is the part of its i-th",
        'capsule in fitted_capsules.py); do not edit."""',
        "",
        "FITTED_HULLS = {",
    ]
    bodies: dict[str, list[str]] = {}
    for body, mesh, band, points, _, _ in hulls:
        rows = " ".join(f"({x:.6f}, {y:.6f}, {z:.6f})," for x, y, z in np.round(points, 6))
        bodies.setdefault(body, []).append(f"        ({rows}),  # {mesh} {band}")
    for body, entries in bodies.items():
        lines += [f'    "{body}": (', *entries, "    ),"]
    return "\n".join(lines + ["}", ""])


def outer_standoff(shapes, mesh_points, rng, samples: int = 20000) -> np.ndarray:
    """Distances [m] from points spread over each shape's surface that lie outside every other shape
    (the union's outer surface) to the nearest of ``mesh_points``. ``shapes``: (surface sampler, inside test)."""
    from scipy.spatial import cKDTree

    tree, gaps = cKDTree(mesh_points), []
    for i, (sample, _) in enumerate(shapes):
        points = sample(samples, rng)
        outside = np.ones(len(points), dtype=bool)
        for j, (_, inside) in enumerate(shapes):
            if j != i:
                outside &= ~inside(points)
        gaps.append(tree.query(points[outside])[0])
    return np.concatenate(gaps)


def body_standoff_report(rows, hulls) -> list[str]:
    """Per body of HULL_BODIES, the outer-surface standoff of its capsules and of its hulls [mm] against its
    meshes' surfaces (20 000 samples of each shape, 40 000 of the meshes, seed 0)."""
    from scipy.spatial import ConvexHull

    from drake_baxter.robot.capsule_fit import _sample_capsule_surface, _sample_triangles, segment_distances

    lines = [
        "| body | shapes | outer-surface gap to the mesh: mean | p95 | max [mm] |",
        "| --- | --- | --- | --- | --- |",
    ]
    for body in HULL_BODIES:
        meshes = {mesh: (v, t) for b, mesh, _, _, _, _, v, t, _ in rows if b == body}
        points = [v for v, _ in meshes.values()]
        points += [_sample_triangles(v, t, 40000, np.random.default_rng(0)) for v, t in meshes.values()]
        mesh_points = np.vstack(points)
        capsules = [
            (
                lambda n, rng, c=c: _sample_capsule_surface(c, n, rng),
                lambda x, c=c: segment_distances(x, np.asarray(c.p_start), np.asarray(c.p_end)) < c.radius - 1e-6,
            )
            for b, _, _, c, *_ in rows
            if b == body
        ]
        convex = []
        for b, _, _, hull_vertices, _, _ in hulls:
            if b == body:
                hull = ConvexHull(hull_vertices)
                convex.append(
                    (
                        lambda n, rng, h=hull: _sample_triangles(h.points, h.simplices, n, rng),
                        lambda x, h=hull: np.all(x @ h.equations[:, :3].T + h.equations[:, 3] < -1e-6, axis=1),
                    )
                )
        for name, shapes in (("capsules", capsules), ("hulls", convex)):
            gaps = outer_standoff(shapes, mesh_points, np.random.default_rng(0)) * 1e3
            p95 = np.percentile(gaps, 95)
            lines.append(f"| {body} | {len(shapes)} {name} | {gaps.mean():.1f} | {p95:.1f} | {gaps.max():.1f} |")
    return lines


def module_text(rows) -> str:
    lines = [
        '"""Baxter\'s self-collision capsules [m], in each body\'s frame: generated by',
        'tools/fit_self_collision_capsules.py from models/meshes; do not edit."""',
        "",
        "from drake_baxter.robot.capsule_fit import Capsule",
        "",
        "FITTED_CAPSULES = {",
    ]
    bodies: dict[str, list[str]] = {}
    for body, mesh, band, capsule, _, _ in rows:
        a = ", ".join(f"{x:.6f}" for x in capsule.p_start)
        b = ", ".join(f"{x:.6f}" for x in capsule.p_end)
        bodies.setdefault(body, []).append(f"        Capsule(({a}), ({b}), {capsule.radius:.6f}),  # {mesh} {band}")
    for body, entries in bodies.items():
        lines += [f'    "{body}": (', *entries, "    ),"]
    return "\n".join(lines + ["}", ""])


def main(argv) -> None:
    parts = _parts()
    rows = [row[:6] for row in parts]
    OUTPUT.write_text(module_text(rows))
    print(f"wrote {OUTPUT.relative_to(ROOT)} ({len(rows)} capsules)")
    hulls = fitted_hulls(parts)
    HULLS_OUTPUT.write_text(hulls_module_text(hulls))
    print(f"wrote {HULLS_OUTPUT.relative_to(ROOT)} ({len(hulls)} hulls, {sum(len(h[3]) for h in hulls)} vertices)")
    if "--report" in argv:
        print("| body | mesh | part | radius [mm] | length [mm] | vertices outside max | gap to mesh mean | max [mm] |")
        print("| --- | --- | --- | --- | --- | --- | --- | --- |")
        for body, mesh, band, capsule, vertices, triangles in rows:
            s = standoff(capsule, vertices, triangles)
            print(
                f"| {body} | {mesh} | {band} | {capsule.radius * 1e3:.0f} | {capsule.length * 1e3:.0f} | "
                f"{s['vertex_outside_max'] * 1e3:.1f} | {s['surface_gap_mean'] * 1e3:.1f} | "
                f"{s['surface_gap_max'] * 1e3:.1f} |"
            )

        print("\n".join(["", *body_standoff_report(parts, hulls)]))


if __name__ == "__main__":
    main(sys.argv[1:])
