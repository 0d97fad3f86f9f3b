"""Object sets: the paper's 18 polycube blocks by default, or any set of polycubes and meshes.

An object set is a JSON file (`assets/blocks.json` is the catalog, the default;
docs/objects.md shows the format). Each object is either a polycube (`cells`: cube units
(i, j, k) of edge CUBE = 5 cm) or a mesh file (`mesh`: OBJ / STL / GLB / PLY read by trimesh,
`scale` to metres), with a `split` (train, test or novel) and optional predefined grasps. A
set may `include` another set file (its objects come first; the catalog's novel companion
`assets/novel.json` includes the catalog). Everything is validated on load, before any
compile, with errors that name the file, the object and the field (`ObjectSetError`).
`load(path)` gives a file's `ObjectSet` and `paper()` the catalog's, each read on first use
(nothing is read at import); ids, splits, tables and grasps are the set's.

From each object this module builds its watertight triangle mesh (`wce_mjx.geometry`; a
polycube: the exterior faces of the voxel set, vertices merged) and takes mass, centre of mass
(COM) and inertia from it with trimesh at the set's density (1000 kg/m^3: a 5 cm cube weighs
0.125 kg). For MJX collision a polycube is its cubes (box geoms); a mesh is its convex parts:
a convex mesh is one part, a non-convex one is split by CoACD (pinned in pyproject; seeded, so
deterministic).

Frames and units: metres, kilograms, radians. The block frame has its origin at the COM and
its axes along the cell grid (a mesh: along the file's axes, +z up); the object's lowest point
rests on the table at z = -com_height in that frame. A grasp is (x, y, yaw) of the gripper
centre in the block frame, yaw in [-pi/2, pi/2) (the parallel gripper is symmetric under a
half turn); at yaw 0 the fingers close along the block's y axis.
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

from wce_mjx import geometry

CUBE: float = 0.05  # cube edge, m
MAX_CUBES: int = 6  # the catalog's largest block (the box slots of its model)
MAX_CELLS: int = 12  # default cap on a polycube's cells (a set's "max_cells" changes it)
MAX_PARTS: int = 8  # convex parts of one mesh object (MJX collision cost grows with them)
MAX_HEIGHT: float = 2 * CUBE  # 0.10 m: the gripper starts 1 cm above this; its palm is 12 cm up
MAX_RADIUS: float = 0.16  # m, farthest point from the COM in x, y (in view anywhere: render.py)
HIDDEN_HALF: float = 1e-3  # m, half size of the padding boxes / parts hidden inside the object
SPLITS: tuple[str, ...] = ("train", "test", "novel")

ASSET = Path(__file__).resolve().parents[1] / "assets" / "blocks.json"


class ObjectSetError(ValueError):
    """An object set file is invalid; the message names the file, the object and the field."""


def wrap_yaw(yaw: Any) -> Any:
    """An angle (rad; a float or an array, traced or not) wrapped into [-pi/2, pi/2): the
    parallel gripper's half-turn symmetry. (`ddpg.wrap_periodic` is the same wrap in action
    units, [-1, 1).)"""
    return (yaw + math.pi / 2) % math.pi - math.pi / 2


@dataclasses.dataclass(frozen=True, eq=False)
class Block:
    """One object. Arrays are in the block frame (COM origin, grid / file axes), metres / kg."""

    id: int
    name: str
    split: str  # "train" | "test" | "novel"
    cells: tuple[tuple[int, int, int], ...]  # cube units, as in the file; () for a mesh
    cube_centres: np.ndarray  # float [n, 3], m, block frame ([0, 3] for a mesh)
    mass: float  # kg
    com_height: float  # m, COM above the lowest point (the table)
    height: float  # m, total height
    inertia: np.ndarray  # [3, 3] about the COM, block frame, kg m^2
    grasps: tuple[tuple[float, float, float], ...]  # (x m, y m, yaw rad) in block frame
    footprint: np.ndarray  # float [m, 2] convex hull of the footprint, block frame, m
    parts: tuple[np.ndarray, ...] = ()  # a mesh's convex parts: vertices float [v, 3], m
    mesh_file: str = ""  # the mesh's file ("" for a polycube)
    surface: trimesh.Trimesh | None = None  # a mesh's watertight surface, block frame
    weight: float = 1.0  # relative sampling weight among the training objects (training only)

    @property
    def n_cubes(self) -> int:
        return len(self.cells)

    @property
    def is_mesh(self) -> bool:
        return bool(self.parts)

    def anchor(self) -> np.ndarray:
        """A point inside the object (m, block frame): cube 0's centre, or part 0's centroid;
        the model's unused slots hide there, where nothing can touch them."""
        if self.is_mesh:
            return np.asarray(self.parts[0], float).mean(0)
        return np.asarray(self.cube_centres[0], float)

    def mesh(self) -> trimesh.Trimesh:
        """Watertight mesh of the object, in the block frame (m)."""
        if self.surface is not None:
            return self.surface.copy()
        return geometry.voxel_mesh(self.cells, CUBE).apply_translation(-self._com_cell_frame())

    def _com_cell_frame(self) -> np.ndarray:
        c = (np.asarray(self.cells, float) + 0.5) * CUBE
        return c.mean(0)


# ----------------------------------------------------------------------------- loading
class _Where:
    """Error messages that name the file, the object and the field."""

    def __init__(self, path: Path, entry: Any = None, index: int | None = None):
        self.path = path
        if isinstance(entry, dict) and "name" in entry:
            self.obj = f"object {entry.get('id')!r} ({entry['name']!r})"
        elif isinstance(entry, dict) and "id" in entry:
            self.obj = f"object {entry['id']!r}"
        else:
            self.obj = None if index is None else f"object #{index}"

    def fail(self, field: str, msg: str) -> ObjectSetError:
        who = f"{self.obj}, " if self.obj else ""
        return ObjectSetError(f"{self.path}: {who}field {field!r}: {msg}")


def _connected(cells: set[tuple[int, int, int]]) -> bool:
    todo, seen = [next(iter(cells))], set()
    while todo:
        c = todo.pop()
        if c in seen:
            continue
        seen.add(c)
        for a in range(3):
            for s in (-1, 1):
                nb = list(c)
                nb[a] += s
                if tuple(nb) in cells and tuple(nb) not in seen:
                    todo.append(tuple(nb))
    return len(seen) == len(cells)


def _check_cells(entry: dict, where: _Where, max_cells: int) -> tuple[tuple[int, int, int], ...]:
    raw = entry["cells"]
    if not isinstance(raw, list) or not raw:
        raise where.fail("cells", "must be a non-empty list of [i, j, k] cube indices")
    cells = []
    for c in raw:
        if (not isinstance(c, list) or len(c) != 3
                or not all(isinstance(v, int) and not isinstance(v, bool) for v in c)):
            raise where.fail("cells", f"every cell must be three integers [i, j, k], got {c!r}")
        cells.append(tuple(c))
    if len(set(cells)) != len(cells):
        dup = sorted({c for c in cells if cells.count(c) > 1})
        raise where.fail("cells", f"overlapping cells (listed twice): {dup}")
    if len(cells) > max_cells:
        raise where.fail("cells", f"{len(cells)} cells, more than max_cells = {max_cells} "
                         "(raise the set's \"max_cells\")")
    if not _connected(set(cells)):
        raise where.fail("cells", "the cells are disconnected (every cell must share a face "
                         "with another)")
    return tuple(cells)


def _load_mesh(entry: dict, where: _Where, base: Path) -> trimesh.Trimesh:
    """The mesh of an entry's `mesh` file (relative to `base`) times its `scale`, in the
    file's frame (m)."""
    name = entry["mesh"]
    if not isinstance(name, str) or not name:
        raise where.fail("mesh", "must be a file name (relative to the set file)")
    path = (base / name).resolve()
    if not path.is_file():
        raise where.fail("mesh", f"no such file: {path}")
    scale = entry.get("scale", 1.0)
    if not isinstance(scale, int | float) or isinstance(scale, bool) or not scale > 0:
        raise where.fail("scale", f"must be a number > 0 (file units to metres), got {scale!r}")
    try:
        return geometry.read_mesh(path, float(scale))
    except geometry.MeshError as e:  # the cause stays trimesh's own error, if any
        raise where.fail("mesh", str(e)) from e.__cause__


def _grasps(entry: dict, where: _Where, to_block) -> tuple:
    raw = entry.get("grasps", [])
    if not isinstance(raw, list):
        raise where.fail("grasps", "must be a list of [x, y, yaw_deg]")
    out = []
    for g in raw:
        if (not isinstance(g, list) or len(g) != 3
                or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in g)
                or not all(math.isfinite(v) for v in g)):
            raise where.fail("grasps", f"every grasp must be three finite numbers "
                             f"[x, y, yaw_deg], got {g!r}")
        p = to_block(np.array(g[:2], float))
        if np.hypot(*p) > MAX_RADIUS:
            raise where.fail("grasps", f"grasp {g!r} lies {np.hypot(*p):.3f} m from the COM, "
                             f"beyond {MAX_RADIUS} m")
        out.append((float(p[0]), float(p[1]), wrap_yaw(math.radians(g[2]))))
    return tuple(out)


def _make_block(entry: dict, where: _Where, density: float, base: Path,
                max_cells: int) -> Block:
    has_cells, has_mesh = "cells" in entry, "mesh" in entry
    if has_cells == has_mesh:
        raise where.fail("cells/mesh", "give exactly one of \"cells\" (a polycube) or "
                         "\"mesh\" (a mesh file)")
    if has_cells:
        cells = _check_cells(entry, where, max_cells)
        mesh = geometry.voxel_mesh(cells, CUBE)
        parts: tuple[np.ndarray, ...] = ()
        mesh_file = ""
        unit = lambda xy: (xy + 0.5) * CUBE  # noqa: E731  cell-index units -> cell frame, m
    else:
        cells = ()
        mesh = _load_mesh(entry, where, base)
        mesh_file = str(entry["mesh"])
        mesh.apply_translation([0.0, 0.0, -mesh.bounds[0, 2]])  # lowest point on the table
        unit = lambda xy: xy  # noqa: E731  metres in the file's frame
    mesh.density = density
    com = np.asarray(mesh.center_mass, float)
    height = float(mesh.bounds[1, 2] - mesh.bounds[0, 2])
    if height > MAX_HEIGHT + 1e-9:
        raise where.fail("cells" if has_cells else "mesh",
                         f"{height * 100:.1f} cm tall: the gripper takes at most "
                         f"{MAX_HEIGHT * 100:.0f} cm (its palm is 12 cm above the table)")
    rel = np.asarray(mesh.vertices, float) - com
    radius = float(np.hypot(rel[:, 0], rel[:, 1]).max())
    if radius > MAX_RADIUS:
        raise where.fail("cells" if has_cells else "mesh",
                         f"reaches {radius:.3f} m from its COM in x, y: too large for the "
                         f"workspace and the camera (at most {MAX_RADIUS} m)")
    fp = geometry.hull2d(rel[:, :2])
    base_pts = rel[np.abs(rel[:, 2] - rel[:, 2].min()) < 1e-3][:, :2]
    if not geometry.inside2d(geometry.hull2d(base_pts), np.zeros(2), 1e-4):
        raise where.fail("cells" if has_cells else "mesh",
                         "its COM is not above its base: it would fall over on the table")
    if has_mesh:
        parts = tuple(p - com for p in geometry.convex_parts(mesh, MAX_PARTS))
        if len(parts) > MAX_PARTS:
            raise where.fail("mesh", f"{len(parts)} convex parts, more than {MAX_PARTS}")
    centres = ((np.asarray(cells, float) + 0.5) * CUBE - com) if cells else np.zeros((0, 3))
    grasps = _grasps(entry, where, lambda xy: unit(xy) - com[:2])
    surface = mesh.copy().apply_translation(-com) if has_mesh else None
    return Block(
        id=int(entry["id"]), name=str(entry["name"]), split=str(entry["split"]), cells=cells,
        cube_centres=centres, mass=float(mesh.mass), com_height=float(com[2]),
        height=height, inertia=np.asarray(mesh.moment_inertia, float), grasps=grasps,
        footprint=fp, parts=parts, mesh_file=mesh_file, surface=surface)


def _read(path: Path, seen: tuple[Path, ...]) -> tuple[list[Block], float]:
    """Blocks of one set file (its includes first) and its density."""
    if path in seen:
        raise ObjectSetError(f"{path}: \"include\" loops back to {seen[-1]}")
    if not path.is_file():
        raise ObjectSetError(f"{path}: no such object set file")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ObjectSetError(f"{path}: not valid JSON: {e}") from e
    top = _Where(path)
    if not isinstance(data, dict):
        raise top.fail("blocks", "the file must hold a JSON object with a \"blocks\" list")
    known = {"description", "cube_m", "density_kg_m3", "max_cells", "include",
             "include_weight", "blocks"}
    extra = sorted(set(data) - known)
    if extra:
        raise top.fail(extra[0], f"unknown field (known: {', '.join(sorted(known))})")
    cube = data.get("cube_m", CUBE)
    if not isinstance(cube, int | float) or abs(float(cube) - CUBE) > 1e-12:
        raise top.fail("cube_m", f"must be {CUBE} (the gripper and the camera are sized for "
                       f"5 cm cubes; other sizes: use a mesh), got {cube!r}")
    density = data.get("density_kg_m3", 1000.0)
    if not isinstance(density, int | float) or isinstance(density, bool) or not density > 0:
        raise top.fail("density_kg_m3", f"must be a number > 0, got {density!r}")
    max_cells = data.get("max_cells", MAX_CELLS)
    if not isinstance(max_cells, int) or isinstance(max_cells, bool) or max_cells < 1:
        raise top.fail("max_cells", f"must be an integer >= 1, got {max_cells!r}")
    out: list[Block] = []
    if "include" in data:
        inc = data["include"]
        if not isinstance(inc, str) or not inc:
            raise top.fail("include", "must be the file name of another object set")
        inner, inner_density = _read((path.parent / inc).resolve(), (*seen, path))
        if abs(inner_density - float(density)) > 1e-9:
            raise top.fail("density_kg_m3", f"{density} differs from the included set's "
                           f"{inner_density}")
        w = data.get("include_weight", 1.0)
        if not _positive(w):
            raise top.fail("include_weight", f"must be a finite number > 0, got {w!r}")
        out += [dataclasses.replace(b, weight=b.weight * float(w)) for b in inner]
    elif "include_weight" in data:
        raise top.fail("include_weight", "needs an \"include\"")
    entries = data.get("blocks")
    if not isinstance(entries, list) or (not entries and not out):
        raise top.fail("blocks", "must be a non-empty list of objects")
    for n, e in enumerate(entries):
        where = _Where(path, e, n)
        if not isinstance(e, dict):
            raise where.fail("blocks", f"every object must be a JSON object, got {e!r}")
        allowed = {"id", "name", "split", "cells", "mesh", "scale", "grasps", "weight",
                   "description"}
        bad = sorted(set(e) - allowed)
        if bad:
            raise where.fail(bad[0], f"unknown field (known: {', '.join(sorted(allowed))})")
        for f in ("id", "name", "split"):
            if f not in e:
                raise where.fail(f, "missing")
        if not isinstance(e["id"], int) or isinstance(e["id"], bool) or e["id"] < 1:
            raise where.fail("id", f"must be an integer >= 1, got {e['id']!r}")
        if not isinstance(e["name"], str) or not e["name"]:
            raise where.fail("name", f"must be a non-empty string, got {e['name']!r}")
        if e["split"] not in SPLITS:
            raise where.fail("split", f"unknown split {e['split']!r} (known: "
                             f"{', '.join(SPLITS)})")
        if any(b.id == e["id"] for b in out):
            raise where.fail("id", f"duplicate id {e['id']} (ids must be unique in the set, "
                             "includes too)")
        if "weight" in e and not _positive(e["weight"]):
            raise where.fail("weight", f"must be a finite number > 0, got {e['weight']!r}")
        block = _make_block(e, where, float(density), path.parent, max_cells)
        out.append(dataclasses.replace(block, weight=float(e.get("weight", 1.0))))
    return out, float(density)


def _positive(v: Any) -> bool:
    return (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            and v > 0)


@dataclasses.dataclass(frozen=True, eq=False)
class BlockTables:
    """Per-object arrays padded to the set's slots; row i is the set's i-th object (ids in
    `ObjectSet.ids`). K = box slots (cubes), P = convex-part slots (`ObjectSet.slot_parts`
    gives their vertices; the env turns them into render planes)."""

    cube_pos: np.ndarray  # float32 [N, K, 3] cube centres (unused: at the object's anchor)
    cube_half: np.ndarray  # float32 [N, K, 3] half sizes (unused: HIDDEN_HALF)
    cube_valid: np.ndarray  # bool [N, K]
    part_valid: np.ndarray  # bool [N, P]
    mass: np.ndarray  # float32 [N]
    inertia: np.ndarray  # float32 [N, 3] principal moments, kg m^2
    iquat: np.ndarray  # float32 [N, 4] principal-axes frame (w, x, y, z) in block frame
    com_height: np.ndarray  # float32 [N]
    height: np.ndarray  # float32 [N] total height, m
    n_cubes: np.ndarray  # int32 [N]


def hidden_part(anchor: np.ndarray) -> np.ndarray:
    """The vertices [8, 3] of a padding part: a cube of half size HIDDEN_HALF at anchor."""
    c = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    return np.asarray(anchor, float) + HIDDEN_HALF * c


@dataclasses.dataclass(frozen=True, eq=False)
class ObjectSet:
    """The objects one world can hold, as loaded from a set file (`load`)."""

    blocks: tuple[Block, ...]
    path: Path
    density: float

    @functools.cached_property
    def ids(self) -> tuple[int, ...]:
        return tuple(b.id for b in self.blocks)

    @property
    def train_ids(self) -> tuple[int, ...]:
        return self.split_ids("train")

    @property
    def train_weights(self) -> tuple[float, ...]:
        """The training objects' sampling weights (`Block.weight`), in `train_ids` order."""
        return tuple(b.weight for b in self.blocks if b.split == "train")

    @property
    def test_ids(self) -> tuple[int, ...]:
        return self.split_ids("test")

    @property
    def novel_ids(self) -> tuple[int, ...]:
        return self.split_ids("novel")

    def split_ids(self, split: str) -> tuple[int, ...]:
        if split not in SPLITS:
            raise ValueError(f"split: must be one of {SPLITS}, got {split!r}")
        return tuple(b.id for b in self.blocks if b.split == split)

    @property
    def splits(self) -> tuple[str, ...]:
        """The splits that hold at least one object, in SPLITS order."""
        return tuple(s for s in SPLITS if self.split_ids(s))

    @property
    def max_cubes(self) -> int:
        """Box slots of the model: the most cubes of any polycube (at least 1)."""
        return max([1] + [b.n_cubes for b in self.blocks])

    @property
    def max_parts(self) -> int:
        """Convex-part slots of the model: the most parts of any mesh (0: no mesh)."""
        return max([0] + [len(b.parts) for b in self.blocks])

    def index(self, block_id: int) -> int:
        """Row of the object with this id in the tables; ValueError if there is none."""
        if isinstance(block_id, bool) or not isinstance(block_id, int | np.integer):
            raise ValueError(f"block_id must be a Python int, one of the set's ids "
                             f"{_ids_text(self.ids)}, got {block_id!r}")
        try:
            return self.ids.index(int(block_id))
        except ValueError:
            raise ValueError(f"block_id {block_id} is not in the object set {self.path.name} "
                             f"(ids {_ids_text(self.ids)})") from None

    def block(self, block_id: int) -> Block:
        """The object with this id; ValueError otherwise."""
        return self.blocks[self.index(block_id)]

    def slot_parts(self, b: Block) -> list[np.ndarray]:
        """The object's convex parts padded to `max_parts` with hidden parts (vertices)."""
        return list(b.parts) + [hidden_part(b.anchor())] * (self.max_parts - len(b.parts))

    @functools.cached_property
    def tables(self) -> BlockTables:
        """The padded per-object tables (treat as read-only)."""
        n, k, p = len(self.blocks), self.max_cubes, self.max_parts
        pos = np.zeros((n, k, 3), np.float32)
        half = np.full((n, k, 3), HIDDEN_HALF, np.float32)
        valid = np.zeros((n, k), bool)
        part_valid = np.zeros((n, p), bool)
        inertia = np.zeros((n, 3), np.float32)
        iquat = np.zeros((n, 4), np.float32)
        for i, b in enumerate(self.blocks):
            c = b.n_cubes
            pos[i, :c] = b.cube_centres
            pos[i, c:] = b.anchor()
            half[i, :c] = CUBE / 2
            valid[i, :c] = True
            part_valid[i, :len(b.parts)] = True
            inertia[i], iquat[i] = geometry.principal(b.inertia)
        out = BlockTables(
            cube_pos=pos, cube_half=half, cube_valid=valid, part_valid=part_valid,
            mass=np.array([b.mass for b in self.blocks], np.float32),
            inertia=inertia, iquat=iquat,
            com_height=np.array([b.com_height for b in self.blocks], np.float32),
            height=np.array([b.height for b in self.blocks], np.float32),
            n_cubes=np.array([b.n_cubes for b in self.blocks], np.int32))
        for fld in dataclasses.fields(out):
            getattr(out, fld.name).setflags(write=False)
        return out

    def all_grasps(self) -> tuple[np.ndarray, np.ndarray]:
        """Every predefined grasp: (block_id int32 [G], grasp float32 [G, 3] in block frame)."""
        ids = [b.id for b in self.blocks for _ in b.grasps]
        gs = [g for b in self.blocks for g in b.grasps]
        return np.array(ids, np.int32), np.array(gs, np.float32).reshape(-1, 3)


def _ids_text(ids: tuple[int, ...]) -> str:
    if ids == tuple(range(ids[0], ids[0] + len(ids))):
        return f"{ids[0]}..{ids[-1]}"
    return ", ".join(map(str, ids))


def resolve(path: str | Path | None) -> Path:
    """The set file a name means: "" / None = the catalog; else as given (relative to the
    working directory, else to the repo root)."""
    if path is None or str(path) == "":
        return ASSET
    p = Path(path).expanduser()
    if not p.is_absolute() and not p.exists():
        p = ASSET.parents[1] / p
    return p.resolve()


@functools.lru_cache(maxsize=16)
def _load_resolved(path: Path, mtime_ns: int) -> ObjectSet:
    blks, dens = _read(path, ())
    return ObjectSet(blocks=tuple(blks), path=path, density=dens)


def load(path: str | Path | None = None) -> ObjectSet:
    """The object set in this file ("" / None: the catalog), validated (ObjectSetError) and
    cached per file and modification time."""
    p = resolve(path)
    if not p.is_file():
        raise ObjectSetError(f"{p}: no such object set file")
    return _load_resolved(p, p.stat().st_mtime_ns)


# ----------------------------------------------------------------------------- the catalog
_PAPER_IDS: tuple[int, ...] = tuple(range(1, 19))  # the paper's 18 blocks


def paper() -> ObjectSet:
    """The paper's 18 polycube blocks (assets/blocks.json, ids 1..18, each with predefined
    grasps for SL), loaded on first use (and cached, as `load`); ValueError if the file
    breaks those promises."""
    s = load(ASSET)
    if s.ids != _PAPER_IDS or s.max_parts or s.max_cubes != MAX_CUBES:
        raise ValueError(f"{ASSET}: the catalog must be polycubes with ids 1..{len(_PAPER_IDS)} "
                         f"and at most {MAX_CUBES} cubes")
    if not all(b.grasps for b in s.blocks):
        raise ValueError(f"{ASSET}: every catalog block needs predefined grasps (SL)")
    return s
