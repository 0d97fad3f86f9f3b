"""The 18 polycube blocks: catalog, watertight meshes, mass properties and padded tables.

`assets/blocks.json` is the single source of truth (id, name, split, cells, grasps). From the
cells this module builds each block's watertight triangle mesh (the exterior faces of the voxel
set, vertices merged) with trimesh, and takes mass, centre of mass (COM) and inertia from it at
the density written in the JSON (1000 kg/m^3: a 5 cm cube weighs 0.125 kg).

Frames and units: metres, kilograms, radians. The block frame has its origin at the COM and its
axes along the cell grid; the block's bottom face is at z = -com_height in that frame. A grasp
is (x, y, yaw) of the gripper centre in the block frame, yaw in [-pi/2, pi/2) (the parallel
gripper is symmetric under a half turn); at yaw 0 the fingers close along the block's y axis.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

CUBE: float = 0.05  # cube edge, m
MAX_CUBES: int = 6
NUM_BLOCKS: int = 18
HIDDEN_HALF: float = 1e-3  # m, half size of the padding cubes hidden inside cube 0

ASSET = Path(__file__).resolve().parents[1] / "assets" / "blocks.json"


def wrap_yaw(yaw: Any) -> Any:
    """An angle (rad; a float or an array, traced or not) wrapped into [-pi/2, pi/2): the
    parallel gripper's half-turn symmetry. (`ddpg.wrap_periodic` is the same wrap in action
    units, [-1, 1).)"""
    return (yaw + math.pi / 2) % math.pi - math.pi / 2


@dataclasses.dataclass(frozen=True, eq=False)
class Block:
    """One block. Arrays are in the block frame (COM origin, grid axes), metres / kg."""

    id: int
    name: str
    split: str  # "train" | "test"
    cells: tuple[tuple[int, int, int], ...]  # cube units, as in the catalog
    cube_centres: np.ndarray  # float [n, 3], m, block frame
    mass: float  # kg
    com_height: float  # m, COM above the bottom face
    height: float  # m, total height
    inertia: np.ndarray  # [3, 3] about the COM, block frame, kg m^2
    grasps: tuple[tuple[float, float, float], ...]  # (x m, y m, yaw rad) in block frame
    footprint: np.ndarray  # float [m, 2] convex hull of the footprint, block frame, m

    @property
    def n_cubes(self) -> int:
        return len(self.cells)

    def mesh(self) -> trimesh.Trimesh:
        """Watertight mesh of the union of the cubes, in the block frame (m)."""
        return voxel_mesh(self.cells, CUBE).apply_translation(-self._com_cell_frame())

    def _com_cell_frame(self) -> np.ndarray:
        c = (np.asarray(self.cells, float) + 0.5) * CUBE
        return c.mean(0)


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


def principal(inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal moments [3] and the (w, x, y, z) quaternion of the principal axes (never
    the identity: see below)."""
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


def _make_block(entry: dict, density: float) -> Block:
    cells = tuple(tuple(int(v) for v in c) for c in entry["cells"])
    mesh = voxel_mesh(cells, CUBE)
    mesh.density = density
    com = np.asarray(mesh.center_mass, float)
    centres = (np.asarray(cells, float) + 0.5) * CUBE - com
    grasps = []
    for cx, cy, yaw_deg in entry["grasps"]:
        p = (np.array([cx, cy], float) + 0.5) * CUBE - com[:2]
        grasps.append((float(p[0]), float(p[1]), wrap_yaw(math.radians(yaw_deg))))
    fp = trimesh.convex.convex_hull(mesh.vertices).vertices[:, :2] - com[:2]
    hull2 = _hull2d(fp)
    return Block(
        id=int(entry["id"]), name=str(entry["name"]), split=str(entry["split"]), cells=cells,
        cube_centres=centres, mass=float(mesh.mass), com_height=float(com[2]),
        height=float(mesh.bounds[1, 2] - mesh.bounds[0, 2]),
        inertia=np.asarray(mesh.moment_inertia, float), grasps=tuple(grasps), footprint=hull2)


def _hull2d(pts: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull of 2-D points (monotone chain)."""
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


@functools.cache
def _load() -> tuple[tuple[Block, ...], float]:
    data = json.loads(ASSET.read_text())
    if abs(float(data["cube_m"]) - CUBE) > 1e-12:
        raise ValueError(f"{ASSET}: cube_m {data['cube_m']} != CUBE {CUBE}")
    density = float(data["density_kg_m3"])
    blocks = tuple(_make_block(e, density) for e in data["blocks"])
    ids = [b.id for b in blocks]
    if ids != list(range(1, NUM_BLOCKS + 1)):
        raise ValueError(f"{ASSET}: block ids must be 1..{NUM_BLOCKS} in order, got {ids}")
    for b in blocks:
        if not 1 <= b.n_cubes <= MAX_CUBES:
            raise ValueError(f"{ASSET}: block {b.id} has {b.n_cubes} cubes")
        if b.split not in ("train", "test"):
            raise ValueError(f"{ASSET}: block {b.id} split {b.split!r}")
        if not b.grasps:
            raise ValueError(f"{ASSET}: block {b.id} has no grasps")
    return blocks, density


def density() -> float:
    """Block density, kg/m^3 (from assets/blocks.json)."""
    return _load()[1]


def catalog() -> tuple[Block, ...]:
    """The 18 blocks; index i has id i + 1."""
    return _load()[0]


def block(block_id: int) -> Block:
    """The block with this id (1..18); ValueError otherwise."""
    if isinstance(block_id, bool) or not isinstance(block_id, int | np.integer):
        raise ValueError(f"block_id must be a Python int in 1..{NUM_BLOCKS}, got {block_id!r}")
    if not 1 <= int(block_id) <= NUM_BLOCKS:
        raise ValueError(f"block_id must be in 1..{NUM_BLOCKS}, got {block_id}")
    return catalog()[int(block_id) - 1]


TRAIN_IDS: tuple[int, ...] = tuple(b.id for b in catalog() if b.split == "train")
TEST_IDS: tuple[int, ...] = tuple(b.id for b in catalog() if b.split == "test")


@dataclasses.dataclass(frozen=True, eq=False)
class BlockTables:
    """Per-block arrays padded to MAX_CUBES; row i is block id i + 1. Block frame, m / kg."""

    cube_pos: np.ndarray  # float32 [18, 6, 3] cube centres (unused: at cube 0's centre)
    cube_half: np.ndarray  # float32 [18, 6, 3] half sizes (unused: HIDDEN_HALF, inside cube 0)
    cube_valid: np.ndarray  # bool [18, 6]
    mass: np.ndarray  # float32 [18]
    inertia: np.ndarray  # float32 [18, 3] principal moments, kg m^2
    iquat: np.ndarray  # float32 [18, 4] principal-axes frame (w, x, y, z) in block frame
    com_height: np.ndarray  # float32 [18]
    height: np.ndarray  # float32 [18] total height, m
    n_cubes: np.ndarray  # int32 [18]


@functools.cache
def tables() -> BlockTables:
    """The padded per-block tables (cached; treat as read-only)."""
    cat = catalog()
    pos = np.zeros((NUM_BLOCKS, MAX_CUBES, 3), np.float32)
    half = np.full((NUM_BLOCKS, MAX_CUBES, 3), HIDDEN_HALF, np.float32)
    valid = np.zeros((NUM_BLOCKS, MAX_CUBES), bool)
    inertia = np.zeros((NUM_BLOCKS, 3), np.float32)
    iquat = np.zeros((NUM_BLOCKS, 4), np.float32)
    for i, b in enumerate(cat):
        n = b.n_cubes
        pos[i, :n] = b.cube_centres
        pos[i, n:] = b.cube_centres[0]
        half[i, :n] = CUBE / 2
        valid[i, :n] = True
        inertia[i], iquat[i] = principal(b.inertia)
    out = BlockTables(
        cube_pos=pos, cube_half=half, cube_valid=valid,
        mass=np.array([b.mass for b in cat], np.float32), inertia=inertia, iquat=iquat,
        com_height=np.array([b.com_height for b in cat], np.float32),
        height=np.array([b.height for b in cat], np.float32),
        n_cubes=np.array([b.n_cubes for b in cat], np.int32))
    for f in dataclasses.fields(out):
        getattr(out, f.name).setflags(write=False)
    return out


def all_grasps() -> tuple[np.ndarray, np.ndarray]:
    """Every predefined grasp: (block_id int32 [G], grasp float32 [G, 3] in block frame)."""
    ids, gs = [], []
    for b in catalog():
        for g in b.grasps:
            ids.append(b.id)
            gs.append(g)
    return np.array(ids, np.int32), np.array(gs, np.float32)
