"""assets/polycubes.json, issue 37's separate training preset (never the paper's): it loads, it
keeps the paper's 18 blocks and Table I's test split, none of its generated shapes is (or shows
from above) a held-out polycube, its grasps fit the open gripper and lift, and
assets/make_polycubes.py writes it again byte for byte.

The congruence check here is independent of the generator's: the 48 symmetries are generated
by closing three generators (two quarter turns and a mirror) under composition, and a shape's
key is the lexicographically smallest sorted, translated cell list over them.
"""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wce_mjx import blocks
from wce_mjx import env as E
from wce_mjx.config import CameraConfig, EnvConfig
from wce_mjx.lab import native

ROOT = Path(__file__).resolve().parents[1]
POLY = ROOT / "assets" / "polycubes.json"
HELD_OUT = [ROOT / "assets" / f for f in ("blocks.json", "novel.json", "validation.json")]
FIRST_ID = 100


def _group() -> list[np.ndarray]:
    gens = [np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]]),  # quarter turn about x
            np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]]),  # quarter turn about y
            np.diag([-1, 1, 1])]  # mirror x
    seen = {np.eye(3, dtype=int).tobytes(): np.eye(3, dtype=int)}
    todo = list(seen.values())
    while todo:
        m = todo.pop()
        for g in gens:
            n = g @ m
            if n.tobytes() not in seen:
                seen[n.tobytes()] = n
                todo.append(n)
    return list(seen.values())


GROUP = _group()


def key(cells) -> tuple:
    """The same for two polycubes iff one is a rotation and/or mirror image of the other."""
    c = np.asarray(cells, int)
    forms = []
    for m in GROUP:
        r = c @ m
        forms.append(tuple(sorted(map(tuple, (r - r.min(0)).tolist()))))
    return min(forms)


def top_view(cells) -> tuple:
    """The occupied columns of a resting polycube, up to the square's 8 symmetries."""
    cols = np.array(sorted({(i, j) for i, j, _ in cells}))
    forms = []
    for m in GROUP:
        if m[2, 2] == 1:  # keeps z up
            r = cols @ m[:2, :2]
            forms.append(tuple(sorted(map(tuple, (r - r.min(0)).tolist()))))
    return min(forms)


def entries(path: Path) -> list[dict]:
    data = json.loads(path.read_text())
    inner = entries((path.parent / data["include"]).resolve()) if "include" in data else []
    return inner + data["blocks"]


POLYSET = blocks.load(POLY)
GENERATED = json.loads(POLY.read_text())["blocks"]


def test_group_is_the_cubes_48_symmetries():
    assert len(GROUP) == 48
    assert all(abs(round(np.linalg.det(m))) == 1 for m in GROUP)


def test_the_set_validates_and_keeps_the_papers_splits():
    paper = blocks.paper()
    s = POLYSET
    assert s.ids[:18] == paper.ids  # the included catalog first, unchanged
    for a, b in zip(s.blocks, paper.blocks, strict=False):
        assert (a.name, a.split, a.cells, a.grasps) == (b.name, b.split, b.cells, b.grasps)
    assert s.test_ids == paper.test_ids and not s.novel_ids  # Table I's test column
    gen_ids = tuple(e["id"] for e in GENERATED)
    assert s.train_ids == paper.train_ids + gen_ids
    assert len(GENERATED) == 40 and min(gen_ids) >= FIRST_ID
    assert all(e["split"] == "train" and e["grasps"] for e in GENERATED)
    assert s.max_cubes == paper.max_cubes == 6 and s.max_parts == 0  # the same box slots
    for e in GENERATED:
        b = s.block(e["id"])
        assert 3 <= b.n_cubes <= 6 and b.height <= 2 * blocks.CUBE + 1e-9
        assert min(k for _, _, k in b.cells) == 0  # resting: its lowest layer on the table
    ids = {e["id"] for p in HELD_OUT for e in entries(p)}
    assert not ids & set(gen_ids)


def test_no_generated_shape_is_a_held_out_one_or_shows_its_top_view():
    held = {key(e["cells"]): e["name"] for p in HELD_OUT for e in entries(p) if "cells" in e}
    gen = [key(e["cells"]) for e in GENERATED]
    assert len(set(gen)) == len(gen)  # each shape once, mirror images included
    hits = [(e["name"], held[k]) for e, k in zip(GENERATED, gen, strict=True) if k in held]
    assert not hits
    # the top view of a held-out (test / novel) polycube, unless a paper training block has it
    seen = {top_view(e["cells"]) for p in HELD_OUT for e in entries(p)
            if "cells" in e and e["split"] == "train"}
    views = {top_view(e["cells"]): e["name"] for p in HELD_OUT for e in entries(p)
             if "cells" in e and e["split"] != "train"}
    shows = [(e["name"], views[top_view(e["cells"])]) for e in GENERATED
             if top_view(e["cells"]) in views and top_view(e["cells"]) not in seen]
    assert not shows
    assert key([(0, 0, 0), (1, 0, 0), (1, 1, 0), (2, 1, 0), (3, 1, 0)]) == key(  # N5 mirrored,
        [(0, 0, 1), (0, 1, 1), (1, 1, 1), (1, 2, 1), (1, 3, 1)][::-1])  # turned, shuffled
    screws = ([(0, 0, 0), (1, 0, 0), (1, 1, 0), (1, 1, 1)],  # mirror images of each
              [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 0, 1)])  # other: one shape here
    assert key(screws[0]) == key(screws[1]) != key([(0, 0, 0), (1, 0, 0), (1, 1, 0),
                                                      (1, 0, 1)])  # the tripod


@pytest.mark.parametrize("e", GENERATED, ids=lambda e: e["name"])
def test_grasps_fit_the_open_gripper(e):
    """Seen from above, the open fingers (scene.xml's) clear every cube and the jaw line
    crosses the block, as tests/test_blocks.py checks the catalog's."""
    from tests.test_blocks import FINGER_T_HALF, FINGER_W_HALF, OPENING, _overlap, _rect
    b = POLYSET.block(e["id"])
    h = blocks.CUBE / 2
    cubes = [_rect(x, y, 0.0, h, h) for x, y, _ in b.cube_centres]
    for gx, gy, yaw in b.grasps:
        c, s = math.cos(yaw), math.sin(yaw)
        close = np.array([-s, c])
        for side in (-1, 1):
            off = side * (OPENING / 2 + FINGER_T_HALF)
            finger = _rect(gx + off * close[0], gy + off * close[1], yaw, FINGER_W_HALF,
                           FINGER_T_HALF)
            assert not any(_overlap(finger, q) for q in cubes), (gx, gy, yaw)
        assert any(_overlap(_rect(gx, gy, yaw, FINGER_W_HALF, OPENING / 2), q) for q in cubes)


def test_each_generated_block_is_lifted_by_its_first_grasp():
    """In C MuJoCo, on the block's own model (the world it trains in)."""
    env = E.GraspEnv(EnvConfig(objects=str(POLY), impl="native",
                               camera=CameraConfig(image_size=32)))
    pose = jnp.array([0.02, -0.03, 0.5])
    failed = []
    for e in GENERATED:
        b = env.objects.block(e["id"])
        st = env.reset(jax.random.PRNGKey(0), b.id, pose)
        a = E.pose_to_action(E.grasp_to_world(jnp.asarray(b.grasps[0]), pose), env.config)
        r, info = native.grasp(env, st, np.asarray(a))
        if r != 1.0:
            failed.append((b.name, round(info["lift"], 3)))
    assert not failed


def test_the_generator_writes_the_file_again():
    spec = importlib.util.spec_from_file_location("make_polycubes",
                                                  ROOT / "assets" / "make_polycubes.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    data, lines = gen.build(40, 0, out=POLY)
    assert gen.render(data) == POLY.read_text()
    assert len(gen.SYMMETRIES) == 48
    free = gen.enumerate_free(6)  # the known counts of free polycubes (mirror images merged)
    assert [len(free[n]) for n in range(1, 7)] == [1, 1, 2, 7, 23, 112]
    assert "40 (seed 0): 0 of 3 cubes, 1 of 4 cubes, 4 of 5 cubes, 35 of 6 cubes" in lines[-2]


def test_the_half_share_file_is_the_same_set_with_the_papers_blocks_weighted():
    """assets/polycubes-half.json: the same objects as polycubes.json, and training draws half
    of its episodes from the paper's 7 training blocks (their include_weight)."""
    half, full = blocks.load(ROOT / "assets" / "polycubes-half.json"), blocks.load(POLY)
    assert half.ids == full.ids and half.train_ids == full.train_ids
    for a, b in zip(half.blocks, full.blocks, strict=True):
        assert a.cells == b.cells and a.grasps == b.grasps and a.split == b.split
    paper = set(blocks.paper().train_ids)
    w = dict(zip(half.train_ids, half.train_weights, strict=True))
    share = sum(v for k, v in w.items() if k in paper) / sum(w.values())
    assert math.isclose(share, 0.5, rel_tol=1e-12)
    assert {v for k, v in w.items() if k not in paper} == {1.0}
    assert set(full.train_weights) == {1.0}
    spec = importlib.util.spec_from_file_location("make_polycubes",
                                                  ROOT / "assets" / "make_polycubes.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    path = ROOT / "assets" / "polycubes-half.json"
    data, _ = gen.build(40, 0, out=path, paper_share=0.5)
    assert gen.render(data) == path.read_text()
