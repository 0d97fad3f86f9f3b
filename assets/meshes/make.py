"""Writes the novel set's mesh files (assets/novel.json): python assets/meshes/make.py

cylinder.stl: a 16-sided cylinder, 5 cm across, 8 cm tall, standing on its base.
prism.obj: an equilateral triangular prism, 6 cm edges, 5 cm tall, standing on a triangle.
Both in metres, +z up, watertight and convex (one convex part each).
"""

from pathlib import Path

import numpy as np
import trimesh

HERE = Path(__file__).resolve().parent


def prism(edge: float, height: float) -> trimesh.Trimesh:
    r = edge / np.sqrt(3)  # circumradius
    ang = np.deg2rad([90, 210, 330])
    tri = np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1)
    verts = np.concatenate([np.c_[tri, np.zeros(3)], np.c_[tri, np.full(3, height)]])
    faces = [[0, 2, 1], [3, 4, 5]]  # bottom (outward -z), top (+z)
    for i in range(3):
        j = (i + 1) % 3
        faces += [[i, j, 3 + j], [i, 3 + j, 3 + i]]
    return trimesh.Trimesh(verts, np.array(faces), process=True)


if __name__ == "__main__":
    cyl = trimesh.creation.cylinder(radius=0.025, height=0.08, sections=16)
    cyl.apply_translation([0, 0, 0.04])
    cyl.export(HERE / "cylinder.stl")
    p = prism(0.06, 0.05)
    p.export(HERE / "prism.obj")
    for name, m in (("cylinder.stl", cyl), ("prism.obj", p)):
        print(name, "watertight", m.is_watertight, "convex", m.is_convex, "volume", m.volume)
