"""Writes assets/polycubes.json, issue 37's separate training preset (never the paper's):
python assets/make_polycubes.py [--count 40] [--seed 0] [--out assets/polycubes.json]

The set includes assets/blocks.json (the paper's 7 training and 11 test blocks keep their ids
and splits: Table I's test blocks stay the paper's) and adds `--count` procedurally generated
polycubes of 3 to 6 cubes, all split "train", so that the critic sees many footprints.

1. Enumerate every free polycube of 3 to 6 cubes (grown cube by cube), each once: its
   canonical form is the smallest of its 48 images under the cube's rotations AND reflections.
2. Exclude every shape congruent (the same canonical form: any orientation, mirror images
   too) to a polycube of assets/blocks.json (train and test), assets/novel.json or
   assets/validation.json: those are held out and never trained on.
3. Give each remaining shape a resting orientation (lowest layer on the table) among its 48
   images that the loader accepts (at most 2 cubes = 10 cm tall, reaching at most 16 cm from
   its centre of mass) with its centre of mass at least MARGIN inside its base's hull, at
   least one predefined top-down grasp (below) and a top view (its footprint, up to the
   square's 8 symmetries) that no held-out polycube of those files shows unless a paper
   training block shows it too: the camera looks down, so a novel pentomino with a cube on
   top would show the critic that pentomino (--allow-held-out-footprints lifts this rule).
   Preferred: flat, then the largest base, then the smallest cell list. A shape with no
   such orientation is excluded, with its reason.
4. Pick `--count` of them with a seeded generator, spread over the cell counts (as evenly as
   each count's supply allows: water-filling), ids from 100 on, names "G<cubes>-<nn>".

Grasps follow blocks.json's convention: [cx, cy, yaw_deg] in cell-index units (cell (i, j)'s
centre at (i, j)), yaw 0 closing the fingers along y, 90 along x. A candidate is a cell
centre or the seam between two cells, yaw 0 or 90, where the open fingers (scene.xml's: inner
faces 4.25 cm from the centre, 1 cm thick, 2.4 cm wide) clear every column of the block by
CLEAR and the jaw between them is one cube of material (5 cm of the 8.5 cm opening) under the
whole finger width; the GRASPS nearest the centre of mass are kept, beyond FAR only the
nearest (SL trains on them; DDPG does not need them). They are chosen geometrically, not by
simulation as novel.json's were; in C MuJoCo every grasp of the default file lifted its block
at 4 placements when it was written (tests/test_polycubes.py grasps each block's first).

Deterministic: numpy and the repo's own loader only (wce_mjx.blocks validates the written
file), no network; the same flags write the same bytes.
"""

from __future__ import annotations

import argparse
import functools
import itertools
import json
import os
import sys
from collections.abc import Collection
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from wce_mjx import blocks, geometry  # noqa: E402

CELLS = (3, 4, 5, 6)  # cubes per generated shape
HELD_OUT = ("assets/blocks.json", "assets/novel.json", "assets/validation.json")
FIRST_ID = 100  # collides with nothing in the three sets (1..26, 51..58)
MARGIN = 0.25  # cube edges: the COM lies this far inside its base's hull (1.25 cm)
MAX_LAYERS = round(blocks.MAX_HEIGHT / blocks.CUBE)  # 2: 10 cm
MAX_REACH = blocks.MAX_RADIUS / blocks.CUBE  # 3.2 cube edges from the COM in x, y
# the open gripper in cube edges (scene.xml: finger_l / finger_r; kept literal, tests check it)
OPEN_HALF = 0.0425 / blocks.CUBE  # inner finger face to the centre
FINGER_T = 0.010 / blocks.CUBE  # finger thickness along the closing axis
FINGER_W_HALF = 0.012 / blocks.CUBE  # finger half width across it
CLEAR = 0.1  # cube edges (5 mm) between an open finger and the nearest column
GRASPS = 3  # predefined grasps kept per shape (blocks.json has 1 to 4)
FAR = 1.6  # cube edges (8 cm): a grasp beyond it from the COM is kept only if it is the nearest
# (in C MuJoCo such grasps of these shapes tilted the block and failed at 3 of 9 placements)

Shape = tuple[tuple[int, int, int], ...]


# ----------------------------------------------------------------------------- symmetry
def symmetries() -> list[np.ndarray]:
    """The 48 signed permutation matrices (24 rotations and their mirror images)."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1, -1), repeat=3):
            m = np.zeros((3, 3), int)
            for r, (c, s) in enumerate(zip(perm, signs, strict=True)):
                m[r, c] = s
            out.append(m)
    return out


SYMMETRIES = symmetries()


def normalise(cells: np.ndarray) -> Shape:
    """Cells translated to start at 0 on every axis, sorted."""
    c = np.asarray(cells, int)
    return tuple(sorted(map(tuple, (c - c.min(axis=0)).tolist())))


def images(cells) -> set[Shape]:
    """Every image of the cells under the 48 symmetries (normalised)."""
    c = np.asarray(cells, int)
    return {normalise(c @ m.T) for m in SYMMETRIES}


def canonical(cells) -> Shape:
    """The shape's canonical form: the smallest of its 48 images."""
    return min(images(cells))


@functools.cache
def enumerate_free(max_cells: int) -> dict[int, list[Shape]]:
    """Every free polycube (under the 48 symmetries) of 1 .. max_cells cubes, grown cube by
    cube from the single cube: {cubes: sorted canonical forms}."""
    out = {1: [((0, 0, 0),)]}
    steps = [d for a in range(3) for d in ((a, 1), (a, -1))]
    for n in range(2, max_cells + 1):
        grown: set[Shape] = set()
        for shape in out[n - 1]:
            have = set(shape)
            for c in shape:
                for a, s in steps:
                    nb = list(c)
                    nb[a] += s
                    if tuple(nb) not in have:
                        grown.add(canonical([*shape, tuple(nb)]))
        out[n] = sorted(grown)
    return out


# ----------------------------------------------------------------------------- held-out shapes
def held_out() -> dict[Shape, list[str]]:
    """{canonical form: ["file:name", ...]} of every polycube in HELD_OUT (includes
    followed; mesh objects have no cells and are skipped)."""
    out: dict[Shape, list[str]] = {}

    def read(path: Path) -> None:
        data = json.loads(path.read_text())
        if "include" in data:
            read((path.parent / data["include"]).resolve())
        for e in data["blocks"]:
            if "cells" in e:
                tag = f"{path.name}:{e['name']}"
                out.setdefault(canonical(e["cells"]), [])
                if tag not in out[canonical(e["cells"])]:
                    out[canonical(e["cells"])].append(tag)

    for f in HELD_OUT:
        read(ROOT / f)
    return out


def held_out_footprints() -> dict[tuple[tuple[int, int], ...], list[str]]:
    """{footprint: [name, ...]} of the held-out polycubes (test and novel splits of
    HELD_OUT) as they are placed, less the footprints of the paper's training blocks (seen
    anyway)."""
    out: dict[tuple[tuple[int, int], ...], list[str]] = {}
    seen = set()
    for f in HELD_OUT:
        for e in _entries(ROOT / f):
            if "cells" not in e:
                continue
            fp = footprint_d4(normalise(e["cells"]))
            if e["split"] == "train":
                seen.add(fp)
            elif f"{e['name']}" not in out.get(fp, []):
                out.setdefault(fp, []).append(e["name"])
    return {fp: v for fp, v in out.items() if fp not in seen}


def footprint_d4(cells) -> tuple[tuple[int, int], ...]:
    """The top view of a resting orientation (its occupied columns), canonical under the 8
    symmetries of the square (rotations about z and mirror images)."""
    cols = np.array(sorted({(i, j) for i, j, _ in cells}), int)
    forms = []
    for m in SYMMETRIES:
        if m[2, 2] != 1:  # those that keep z: the 8 of the square
            continue
        c = cols @ m[:2, :2].T
        c = c - c.min(axis=0)
        forms.append(tuple(sorted((int(a), int(b)) for a, b in c)))
    return min(forms)


# ----------------------------------------------------------------------------- resting orientation
def com_xy(cells: Shape) -> np.ndarray:
    """Centre of mass in x, y (cube edges, the loader's cell frame: cell i spans [i, i+1])."""
    return np.asarray(cells, float)[:, :2].mean(axis=0) + 0.5


def base_margin(cells: Shape) -> float:
    """How far (cube edges) the COM lies inside the hull of the lowest layer's squares
    (negative: outside)."""
    corners = [(i + dx, j + dy) for i, j, k in cells if k == 0 for dx in (0, 1) for dy in (0, 1)]
    hull = geometry.hull2d(np.array(corners, float))
    p = com_xy(cells)
    d = []
    for a, b in zip(hull, np.roll(hull, -1, axis=0), strict=True):
        e, r = b - a, p - a
        d.append((e[0] * r[1] - e[1] * r[0]) / np.linalg.norm(e))
    return float(min(d))


def reach(cells: Shape) -> float:
    """The farthest cube corner from the COM in x, y (cube edges)."""
    corners = np.array([(i + dx, j + dy) for i, j, _ in cells for dx in (0, 1) for dy in (0, 1)],
                       float)
    return float(np.hypot(*(corners - com_xy(cells)).T).max())


def grasps(cells: Shape) -> list[list[float]]:
    """Predefined top-down grasps [cx, cy, yaw_deg] (cell-index units: cell (i, j)'s centre at
    (i, j)), the GRASPS nearest the COM, of the candidates the module docstring describes."""
    cols = {(i, j) for i, j, _ in cells}
    com = com_xy(cells) - 0.5  # in cell-index units
    found = []
    for yaw, (ax_p, ax_c) in ((0, (0, 1)), (90, (1, 0))):  # yaw 0: closing along y (axis 1)
        for col in sorted(cols):
            for half in (0.0, 0.5):  # the cell's centre, or its seam with the next cell along p
                g_p, g_c = col[ax_p] + half, col[ax_c]
                # the jaw: material under the whole finger width, one cube along the closing axis
                under = [col] if half == 0 else [col, _step(col, ax_p, 1)]
                if not all(c in cols for c in under):
                    continue
                # the open fingers clear every column (by CLEAR)
                lo_c, hi_c = OPEN_HALF - CLEAR, OPEN_HALF + FINGER_T + CLEAR
                w = FINGER_W_HALF + CLEAR
                clash = False
                for c in cols:
                    dp, dc = c[ax_p] - g_p, c[ax_c] - g_c  # the column spans +-0.5 around
                    if abs(dp) < 0.5 + w and (dc + 0.5 > lo_c and dc - 0.5 < hi_c
                                              or dc - 0.5 < -lo_c and dc + 0.5 > -hi_c):
                        clash = True
                        break
                if clash:
                    continue
                xy = [g_p, g_c] if ax_p == 0 else [g_c, g_p]
                dist = float(np.hypot(xy[0] - com[0], xy[1] - com[1]))
                found.append((round(dist, 9), half, yaw, xy[0], xy[1]))
    found.sort()
    keep = found[:1] + [f for f in found[1:] if f[0] <= FAR][:GRASPS - 1]
    return [[_num(x), _num(y), yaw] for _, _, yaw, x, y in keep]


def _step(col: tuple[int, int], axis: int, s: int) -> tuple[int, int]:
    c = list(col)
    c[axis] += s
    return tuple(c)


def _num(v: float) -> int | float:
    return int(v) if float(v).is_integer() else float(v)


def resting(shape: Shape, avoid: Collection = ()) -> tuple[Shape | None, str]:
    """(the chosen resting orientation, "") or (None, why none is acceptable); orientations
    whose top view (`footprint_d4`) is in `avoid` are not acceptable."""
    why = []
    ok = []
    for img in sorted(images(shape)):
        layers = 1 + max(k for _, _, k in img)
        if layers > MAX_LAYERS:
            why.append("taller than 10 cm")
            continue
        if reach(img) > MAX_REACH:
            why.append("reaches beyond 16 cm")
            continue
        if base_margin(img) < MARGIN:
            why.append("COM not inside its base")
            continue
        gs = grasps(img)
        if not gs:
            why.append("no top-down grasp")
            continue
        base = sum(1 for *_, k in img if k == 0)
        ok.append(((layers, -base, img), img))
    if not ok:
        # the most specific reason an orientation that fits 10 cm failed
        for r in ("no top-down grasp", "COM not inside its base", "reaches beyond 16 cm",
                  "taller than 10 cm"):
            if r in why:
                return None, r
    ok = [o for o in ok if footprint_d4(o[1]) not in avoid]
    if not ok:
        return None, "only held-out top views"
    return min(ok)[1], ""


# ----------------------------------------------------------------------------- the set
def pick(pool: dict[int, list[Shape]], count: int, seed: int) -> dict[int, list[Shape]]:
    """`count` shapes spread over the cell counts (water-filling: equal shares, a count with
    fewer shapes gives its rest to the others), each count's drawn by a seeded generator."""
    total = sum(len(v) for v in pool.values())
    if count > total:
        raise SystemExit(f"--count {count}: only {total} shapes are left after the exclusions")
    share = {n: 0 for n in pool}
    left = count
    while left:
        open_ = [n for n in sorted(pool) if share[n] < len(pool[n])]
        for n in open_:
            if left:
                share[n] += 1
                left -= 1
    rng = np.random.default_rng(seed)
    out = {}
    for n in sorted(pool):
        idx = rng.permutation(len(pool[n]))[:share[n]]
        out[n] = [pool[n][i] for i in sorted(idx)]
    return out


def build(count: int = 40, seed: int = 0, held_out_footprints_ok: bool = False,
          out: Path = ROOT / "assets" / "polycubes.json",
          paper_share: float | None = None) -> tuple[dict, list[str]]:
    """(the set file's JSON object, the report lines) of the file to write at `out` (its
    include of blocks.json is relative to it). paper_share: the share of training episodes
    on the paper's training blocks (their `include_weight`); None: every training object
    alike."""
    free = enumerate_free(max(CELLS))
    held = held_out()
    held_fp = held_out_footprints()
    lines, pool, placed = [], {}, {}
    for n in CELLS:
        congruent, invalid = [], {}
        pool[n] = []
        for shape in free[n]:
            if shape in held:
                congruent.append("=".join(held[shape]))
                continue
            rest, why = resting(shape, () if held_out_footprints_ok else held_fp)
            if rest is None:
                invalid[why] = invalid.get(why, 0) + 1
                continue
            placed[shape] = rest
            pool[n].append(shape)
        lines.append(
            f"{n} cubes: {len(free[n])} free polycubes; excluded {len(congruent)} congruent "
            f"to a held-out polycube ({', '.join(congruent) or '-'}), "
            f"{sum(invalid.values())} with no acceptable resting orientation "
            f"({', '.join(f'{v} {k}' for k, v in sorted(invalid.items())) or '-'})"
            + f"; {len(pool[n])} left")
    chosen = pick(pool, count, seed)
    entries, overlap = [], []
    for n in CELLS:
        for k, shape in enumerate(chosen.get(n, []), start=1):
            rest = placed[shape]
            name = f"G{n}-{k:02d}"
            fp = footprint_d4(rest)
            if fp in held_fp:
                overlap.append(f"{name} ({'/'.join(held_fp[fp])})")
            entries.append({"id": FIRST_ID + len(entries), "name": name, "split": "train",
                            "cells": [list(c) for c in rest], "grasps": grasps(rest)})
    per_n = {n: len(chosen.get(n, [])) for n in CELLS}
    lines.append(f"picked {count} (seed {seed}): "
                 + ", ".join(f"{v} of {n} cubes" for n, v in per_n.items()))
    lines.append(f"picked shapes whose top view (resting footprint, up to the square's 8 "
                 f"symmetries) is that of a held-out polycube and of no paper training "
                 f"block: {len(overlap)}"
                 + (f" ({', '.join(overlap)})" if overlap else ""))
    desc = (
        "Issue 37's separate training preset, not the paper's: the paper's 18 blocks "
        "(included from blocks.json with their ids and splits, so Table I's 7 training and 11 "
        f"test blocks are the paper's) plus {count} procedurally generated polycubes of 3 to "
        "6 cubes, all split train (assets/make_polycubes.py writes this file: python "
        f"assets/make_polycubes.py --count {count} --seed {seed}"
        + (" --allow-held-out-footprints" if held_out_footprints_ok else "") + "). "
        "Every free polycube of 3 to 6 cubes was enumerated once (canonical under the 48 "
        "rotations and reflections of the cube); every shape congruent to a polycube of "
        "blocks.json (train and test), novel.json or validation.json, in any orientation or "
        "mirrored, was excluded, and so were shapes with no resting orientation at most 10 cm "
        "tall, within 16 cm of the COM, with the COM 1.25 cm inside the base, a top-down "
        "grasp" + ("" if held_out_footprints_ok else
                   " and a top view (footprint) that no held-out polycube shows unless a paper "
                   "training block shows it too (a novel pentomino with a cube on top would "
                   "show the camera that pentomino)") + ". "
        + " ".join(f"{ln}." for ln in lines) + " Each generated block rests in its chosen "
        "orientation (lowest layer on the table); its grasps are [cx, cy, yaw_deg] in "
        "cell-index units as in blocks.json, chosen geometrically (the open fingers clear the "
        "block with one cube between them, nearest the COM), not by simulation "
        "(tests/test_polycubes.py lifts each block by its first grasp in C MuJoCo).")
    include = os.path.relpath(ROOT / "assets" / "blocks.json", Path(out).resolve().parent)
    data = {"description": desc, "include": include, "cube_m": blocks.CUBE,
            "density_kg_m3": 1000.0, "blocks": entries}
    if paper_share is not None:
        n_paper = len(blocks.paper().train_ids)
        w = paper_share / (1 - paper_share) * len(entries) / n_paper
        data["include_weight"] = w
        data["description"] = desc.replace(
            "all split train (", f"all split train, and training draws {paper_share:g} of its "
            f"episodes from the paper's {n_paper} training blocks (include_weight {w:.6g}: "
            f"each of them {w:.6g} times as often as a generated block) (", 1).replace(
            f"--count {count} --seed {seed}",
            f"--count {count} --seed {seed} --paper-share {paper_share:g} --out {Path(out).name}"
            if Path(out).name != "polycubes.json" else
            f"--count {count} --seed {seed} --paper-share {paper_share:g}", 1)
    return data, lines


def _entries(path: Path) -> list[dict]:
    data = json.loads(path.read_text())
    inner = _entries((path.parent / data["include"]).resolve()) if "include" in data else []
    return inner + data["blocks"]


def render(data: dict) -> str:
    """The file's text: one object per line, as blocks.json."""
    head = {k: v for k, v in data.items() if k != "blocks"}
    body = ",\n".join("    " + json.dumps(e) for e in data["blocks"])
    top = json.dumps(head, indent=2)[:-2]  # without the closing brace
    return top + ',\n  "blocks": [\n' + body + "\n  ]\n}\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--count", type=int, default=40, help="generated shapes (default 40)")
    p.add_argument("--seed", type=int, default=0, help="which shapes are picked (default 0)")
    p.add_argument("--allow-held-out-footprints", action="store_true",
                   help="exclude only congruent shapes: let a generated block rest showing a "
                        "held-out polycube's top view (e.g. a novel pentomino with a cube on "
                        "top), which the default forbids")
    p.add_argument("--paper-share", type=float, default=None,
                   help="the share of training episodes drawn from the paper's 7 training "
                        "blocks (0 < share < 1; default: every training object alike)")
    p.add_argument("--out", default=str(ROOT / "assets" / "polycubes.json"))
    args = p.parse_args(argv)
    if args.count < 1:
        p.error(f"--count: must be >= 1, got {args.count}")
    if args.paper_share is not None and not 0 < args.paper_share < 1:
        p.error(f"--paper-share: must be in (0, 1), got {args.paper_share}")
    out = Path(args.out)
    data, lines = build(args.count, args.seed, args.allow_held_out_footprints, out,
                        args.paper_share)
    out.write_text(render(data))
    s = blocks.load(out)  # the repo's loader validates what was written
    print("\n".join(lines))
    print(f"wrote {out}: {len(s.blocks)} objects ({len(s.train_ids)} train, "
          f"{len(s.test_ids)} test), at most {s.max_cubes} cubes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
