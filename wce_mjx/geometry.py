"""Object geometry on the host (numpy, trimesh): the watertight mesh of a voxel set, a mesh
file read and checked, convex parts for MJX collision, principal axes of an inertia tensor,
and 2-D convex hulls of footprints. Metres throughout; nothing here knows object sets
(`wce_mjx.blocks` builds its objects from these).
"""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import trimesh


class MeshError(ValueError):
    """A mesh file cannot be an object: unreadable, empty, open or inside out."""


def voxel_mesh(cells, edge: float) -> trimesh.Trimesh:
    """Watertight mesh of a voxel set: its exterior unit faces, vertices merged.

    cells: iterable of integer (i, j, k); cell (i, j, k) occupies [i, i+1] x ... times `edge`.
    Returns a mesh in the cell frame (m) with outward (counter-clockwise) faces.
    """
    occ = {tuple(int(v) for v in c) for c in cells}
    verts: dict[tuple[int, int, int], int] = {}
    faces: list[tuple[int, int, int]] = []

    def vid(p: tuple[int, int, int]) -> int:
        return verts.setdefault(p, len(verts))

    for c in sorted(occ):
        for axis in range(3):
            u, v = (axis + 1) % 3, (axis + 2) % 3  # e_u x e_v = e_axis
            for sign in (1, -1):
                nb = list(c)
                nb[axis] += sign
                if tuple(nb) in occ:
                    continue
                base = list(c)
                if sign > 0:
                    base[axis] += 1
                corners = []
                for du, dv in ((0, 0), (1, 0), (1, 1), (0, 1)):
                    p = list(base)
                    p[u] += du
                    p[v] += dv
                    corners.append(vid(tuple(p)))
                a, b, cc, d = corners if sign > 0 else corners[::-1]
                faces += [(a, b, cc), (a, cc, d)]
    vs = np.array(sorted(verts, key=verts.get), float) * edge
    return trimesh.Trimesh(vertices=vs, faces=np.array(faces), process=True)


def read_mesh(path: Path, scale: float) -> trimesh.Trimesh:
    """The triangle mesh in `path` (any format trimesh reads) times `scale` (file units to
    metres), vertices merged; MeshError (its message names the file) unless it is readable,
    non-empty, watertight and wound outwards."""
    try:
        mesh = trimesh.load(path, force="mesh", process=True)
    except Exception as e:  # trimesh raises many types for unreadable files
        raise MeshError(f"cannot read {path.name}: {e}") from e
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise MeshError(f"{path.name} holds no triangles")
    mesh = mesh.copy()
    mesh.apply_scale(float(scale))
    mesh.merge_vertices()
    if not mesh.is_watertight:
        raise MeshError(f"{path.name} is not watertight (mass properties and the convex "
                        "decomposition need a closed surface)")
    if not mesh.is_winding_consistent or mesh.volume <= 0:
        raise MeshError(f"{path.name} has inconsistent or inward face winding")
    return mesh


@functools.lru_cache(maxsize=64)
def _decompose(vertices: bytes, faces: bytes, n_vert: int, max_parts: int
               ) -> tuple[np.ndarray, ...]:
    """CoACD's convex parts of a non-convex watertight mesh (cached: it takes ~0.5 s)."""
    import coacd  # only sets with non-convex meshes need it

    v = np.frombuffer(vertices, np.float64).reshape(n_vert, 3)
    f = np.frombuffer(faces, np.int64).reshape(-1, 3)
    coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(v, f), threshold=0.05, seed=0,
                            max_convex_hull=max_parts, preprocess_mode="off")
    return tuple(np.asarray(p[0], float) for p in parts)


def convex_parts(mesh: trimesh.Trimesh, max_parts: int) -> tuple[np.ndarray, ...]:
    """Convex parts (vertex arrays float [v, 3], m, the mesh's frame): the mesh itself when it
    is convex, else CoACD's decomposition (seeded, so deterministic), asked for at most
    `max_parts` parts."""
    if mesh.is_convex:
        return (np.asarray(mesh.convex_hull.vertices, float),)
    v = np.ascontiguousarray(mesh.vertices, np.float64)
    f = np.ascontiguousarray(mesh.faces, np.int64)
    return _decompose(v.tobytes(), f.tobytes(), len(v), max_parts)


def principal(inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal moments [3] (kg m^2) of an inertia tensor [3, 3] and the (w, x, y, z)
    quaternion [4] of the principal axes in its frame (never the identity: see below)."""
    w, v = np.linalg.eigh(inertia)
    if np.linalg.det(v) < 0:
        v[:, 2] = -v[:, 2]
    # rotation matrix -> quaternion (w, x, y, z), numerically stable branch
    r = v
    t = np.trace(r)
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = math.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k]) * 2
        q = [0.0] * 4
        q[0] = (r[k, j] - r[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + k] = (r[k, i] + r[i, k]) / s
    q = np.array(q)
    q = q / np.linalg.norm(q)
    q = q * (1 if q[0] >= 0 else -1)
    if np.allclose(q, [1, 0, 0, 0], atol=1e-6):
        # Principal axes = block axes. Express the same inertia in axes turned 90 deg about z
        # (moments x, y swapped) so that no block's inertial frame equals its body frame:
        # MuJoCo would then mark the body "simple" and change the mass matrix's sparsity,
        # and one MJX model could not serve every block.
        w = w[[1, 0, 2]]
        q = np.array([math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)])
    return w, q


def hull2d(pts: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull [m, 2] of 2-D points [n, 2] (monotone chain; fewer than
    3 distinct points come back as they are, sorted)."""
    p = sorted({(round(float(x), 9), round(float(y), 9)) for x, y in pts})
    if len(p) < 3:
        return np.array(p)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for q in p:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], q) <= 0:
            lower.pop()
        lower.append(q)
    for q in reversed(p):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], q) <= 0:
            upper.pop()
        upper.append(q)
    return np.array(lower[:-1] + upper[:-1])


def inside2d(hull: np.ndarray, p: np.ndarray, tol: float) -> bool:
    """Whether the 2-D point p [2] lies in the counter-clockwise convex polygon `hull` [m, 2]
    (`hull2d`'s), within tol (m); False for a hull of fewer than 3 points."""
    if len(hull) < 3:
        return False
    for a, b in zip(hull, np.roll(hull, -1, axis=0), strict=True):
        edge, rel = b - a, p - a
        if (edge[0] * rel[1] - edge[1] * rel[0]) / np.linalg.norm(edge) < -tol:
            return False
    return True
