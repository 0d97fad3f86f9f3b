"""Writes the validation set's mesh files (assets/validation.json):
python assets/meshes/make_validation.py

ring.stl: a 16-sided ring (annulus), 7 cm across outside, 3.6 cm inside, 3 cm tall:
    non-convex (CoACD splits it into convex parts).
star.stl: a five-pointed star prism, points 3.5 cm from the centre, notches 1.6 cm, 4 cm tall:
    non-convex.
cone.stl: a 16-sided cone, 6 cm across at its base, 6 cm tall, standing on its base: convex.
hexprism.stl: a hexagonal prism, 3 cm from the centre to each corner, 5 cm tall: convex.
All in metres, +z up, watertight, their lowest point at z = 0. Made for the issue "A search
that does not trust the critic where it has never been": shapes none of blocks.json and
novel.json has, to decide on; nothing trains on them.
"""

from pathlib import Path

import numpy as np
import trimesh

HERE = Path(__file__).resolve().parent


def fan_prism(outline: np.ndarray, height: float) -> trimesh.Trimesh:
    """A prism of a polygon outline [N, 2] (counter-clockwise) that is star-shaped about the
    origin, from z = 0 up: top and bottom are triangle fans about the origin."""
    n = len(outline)
    verts = np.concatenate([np.c_[outline, np.zeros(n)], np.c_[outline, np.full(n, height)],
                            [[0, 0, 0], [0, 0, height]]])
    c0, c1 = 2 * n, 2 * n + 1
    faces = []
    for i in range(n):
        j = (i + 1) % n
        faces += [[c0, j, i], [c1, n + i, n + j], [i, j, n + j], [i, n + j, n + i]]
    return trimesh.Trimesh(verts, np.array(faces), process=True)


def ring(r_out: float, r_in: float, height: float, sections: int = 16) -> trimesh.Trimesh:
    a = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    rings = [np.c_[r * np.cos(a), r * np.sin(a), np.full(sections, z)]
             for r, z in ((r_out, 0), (r_out, height), (r_in, 0), (r_in, height))]
    verts = np.concatenate(rings)  # outer bottom, outer top, inner bottom, inner top
    ob, ot, ib, it = (k * sections for k in range(4))
    faces = []
    for i in range(sections):
        j = (i + 1) % sections
        faces += [[ob + i, ob + j, ot + j], [ob + i, ot + j, ot + i],  # outside wall
                  [ib + i, it + j, ib + j], [ib + i, it + i, it + j],  # inside wall
                  [ot + i, ot + j, it + j], [ot + i, it + j, it + i],  # top
                  [ob + i, ib + j, ob + j], [ob + i, ib + i, ib + j]]  # bottom
    return trimesh.Trimesh(verts, np.array(faces), process=True)


def star(r_out: float, r_in: float, height: float, points: int = 5) -> trimesh.Trimesh:
    a = np.pi / 2 + np.arange(2 * points) * np.pi / points
    r = np.where(np.arange(2 * points) % 2 == 0, r_out, r_in)
    return fan_prism(np.c_[r * np.cos(a), r * np.sin(a)], height)


def hexprism(r: float, height: float) -> trimesh.Trimesh:
    a = np.arange(6) * np.pi / 3
    return fan_prism(np.c_[r * np.cos(a), r * np.sin(a)], height)


def cone(r: float, height: float, sections: int = 16) -> trimesh.Trimesh:
    a = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    pts = np.concatenate([np.c_[r * np.cos(a), r * np.sin(a), np.zeros(sections)],
                          [[0, 0, height]]])
    return trimesh.convex.convex_hull(pts)


if __name__ == "__main__":
    shapes = {"ring.stl": ring(0.035, 0.018, 0.03), "star.stl": star(0.035, 0.016, 0.04),
              "cone.stl": cone(0.03, 0.06), "hexprism.stl": hexprism(0.03, 0.05)}
    for name, m in shapes.items():
        m.apply_translation([0, 0, -m.bounds[0, 2]])
        m.export(HERE / name)
        print(name, "watertight", m.is_watertight, "convex", m.is_convex,
              f"volume {m.volume * 1e6:.1f} cm^3", "extent", np.round(m.extents, 4))
