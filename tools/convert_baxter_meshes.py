"""Converts the official Baxter STL meshes into the OBJ visual meshes under ``models/meshes/``.

The STL files are Rethink Robotics' (baxter_common 1.2.0, BSD 3-clause; see
models/meshes/LICENSE and README.md). Each mesh is decimated by vertex clustering
(vertices snapped to a cubic grid of ``cell`` metres and merged, collapsed and repeated
triangles dropped), so the committed files stay small, and written as an OBJ in the
mesh's own frame (metres, as the STL) with one flat normal per face (``f a//n b//n c//n``):
Drake's RenderEngineVtk refuses an OBJ without normals, and flat shading keeps the decimated
parts' edges sharp. Equal normals (to the 3 written decimals) are written once. The link
frames they attach to, and their visual origins, are set by tools/make_baxter_models.py from
the official URDF's visual origins.

Run from the project root (the reference folder is the default source):

    python tools/convert_baxter_meshes.py [--reference ../shared/reference/baxter_common]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "models" / "meshes"

# OBJ name -> (STL path in baxter_common, clustering cell [m]); the cell is coarser for big, far parts.
MESHES = {
    "S0": ("baxter_description/meshes/upper_shoulder/S0.STL", 0.004),
    "S1": ("baxter_description/meshes/lower_shoulder/S1.STL", 0.003),
    "E0": ("baxter_description/meshes/upper_elbow/E0.STL", 0.003),
    "E1": ("baxter_description/meshes/lower_elbow/E1.STL", 0.003),
    "W0": ("baxter_description/meshes/upper_forearm/W0.STL", 0.003),
    "W1": ("baxter_description/meshes/lower_forearm/W1.STL", 0.003),
    "W2": ("baxter_description/meshes/wrist/W2.STL", 0.003),
    "H0": ("baxter_description/meshes/head/H0.STL", 0.003),
    "H1": ("baxter_description/meshes/head/H1.STL", 0.003),
    "base_link": ("baxter_description/meshes/torso/base_link.STL", 0.008),
    "PEDESTAL": ("baxter_description/meshes/base/PEDESTAL.STL", 0.012),
    "electric_gripper_base": ("rethink_ee_description/meshes/electric_gripper/electric_gripper_base.STL", 0.002),
    "extended_narrow": ("rethink_ee_description/meshes/electric_gripper/fingers/extended_narrow.STL", 0.001),
    "half_round_tip": ("rethink_ee_description/meshes/electric_gripper/fingers/half_round_tip.STL", 0.001),
}


def read_stl(path: Path) -> np.ndarray:
    """The triangles of a binary STL, as an (n, 3, 3) float64 array [m]."""
    data = path.read_bytes()
    if len(data) < 84:
        raise SystemExit(f"{path}: not a binary STL (too short)")
    count = int(np.frombuffer(data, "<u4", count=1, offset=80)[0])
    if len(data) != 84 + 50 * count:
        raise SystemExit(f"{path}: not a binary STL ({len(data)} bytes for {count} triangles)")
    record = np.dtype([("normal", "<f4", 3), ("vertices", "<f4", (3, 3)), ("attribute", "<u2")])
    return np.frombuffer(data, record, count=count, offset=84)["vertices"].astype(float)


def cluster(triangles: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertex-clustering decimation: (vertices (m, 3), faces (k, 3) indices), each cluster at its mean."""
    points = triangles.reshape(-1, 3)
    keys = np.floor(points / cell).astype(np.int64)
    _, cluster_of, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    cluster_of = cluster_of.reshape(-1)
    vertices = np.zeros((counts.size, 3))
    np.add.at(vertices, cluster_of, points)
    vertices /= counts[:, None]
    faces = cluster_of.reshape(-1, 3)
    faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])]
    # The same triangle twice (any rotation of its corners, same winding) is kept once.
    order = np.argmin(faces, axis=1)
    rolled = np.stack([faces[np.arange(len(faces)), (order + k) % 3] for k in range(3)], axis=1)
    _, first = np.unique(rolled, axis=0, return_index=True)
    faces = faces[np.sort(first)]
    used, faces = np.unique(faces, return_inverse=True)
    return vertices[used], faces.reshape(-1, 3)


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The outward unit normal of each face (k, 3), by its corners' winding (right hand, as the STL's)."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    # A sliver whose cross product underflows keeps a unit normal (it has no area to shade).
    return np.where(length > 0, n / np.where(length > 0, length, 1.0), [0.0, 0.0, 1.0])


def write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray, source: str) -> None:
    text = np.char.mod("%.3f", face_normals(vertices, faces)).astype(str)
    text = np.where(text == "-0.000", "0.000", text)  # one spelling of zero, so equal normals merge
    normals, normal_of = np.unique(text, axis=0, return_inverse=True)
    normal_of = normal_of.reshape(-1)
    lines = [
        f"# {path.name}: decimated from baxter_common {source} by tools/convert_baxter_meshes.py\n",
        "# Copyright (c) 2013-2015, Rethink Robotics. BSD 3-clause licence: see LICENSE in this folder.\n",
    ]
    lines += [f"v {x:.5f} {y:.5f} {z:.5f}\n" for x, y, z in vertices]
    lines += [f"vn {x} {y} {z}\n" for x, y, z in normals]
    lines += [f"f {a + 1}//{n + 1} {b + 1}//{n + 1} {c + 1}//{n + 1}\n" for (a, b, c), n in zip(faces, normal_of)]
    path.write_text("".join(lines))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--reference",
        type=Path,
        default=ROOT / ".." / "shared" / "reference" / "baxter_common",
        help="the baxter_common folder holding the official STL meshes",
    )
    args = parser.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    total = 0
    for name, (relative, cell) in MESHES.items():
        triangles = read_stl(args.reference / relative)
        vertices, faces = cluster(triangles, cell)
        path = OUT / f"{name}.obj"
        write_obj(path, vertices, faces, relative)
        total += path.stat().st_size
        print(f"{name}: {len(triangles)} -> {len(faces)} triangles, {path.stat().st_size / 1e3:.0f} kB")
    license_text = (args.reference / "LICENSE").read_text()
    (OUT / "LICENSE").write_text(license_text)
    print(f"total {total / 1e6:.2f} MB in {OUT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
