"""The paper's block catalog (`blocks.paper()`): 18 blocks, meshes, mass properties, tables,
grasp geometry.

(That every predefined grasp lifts its block in simulation is checked in test_env.py, inside
its one batched MJX call.)
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from wce_mjx import blocks

OPENING = 0.085  # m, the gripper's opening
FINGER_W_HALF, FINGER_T_HALF = 0.012, 0.005  # as scene.xml (kept independent here)
PAPER = blocks.paper()


def test_importing_the_package_reads_no_object_set():
    """The catalog is read on first use (`blocks.paper()`), not when a module is imported."""
    code = ("import importlib, pkgutil, wce_mjx\n"
            "from wce_mjx import blocks\n"
            "for m in pkgutil.walk_packages(wce_mjx.__path__, 'wce_mjx.'):\n"
            "    importlib.import_module(m.name)\n"
            "print(blocks._load_resolved.cache_info().misses)\n"
            "blocks.paper()\n"
            "print(blocks._load_resolved.cache_info().misses)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env={**os.environ, "JAX_PLATFORMS": "cpu"})
    assert out.stdout.split() == ["0", "1"], out.stderr


def test_paper_is_the_catalog_file_and_checks_it(monkeypatch):
    assert blocks.paper() is blocks.load(blocks.ASSET) is blocks.load("")
    monkeypatch.setattr(blocks, "ASSET", blocks.ASSET.parent / "novel.json")  # 18 + novel
    with pytest.raises(ValueError, match="ids 1..18"):
        blocks.paper()


def test_catalog_counts_and_split():
    cat = PAPER.blocks
    assert len(cat) == 18 and PAPER.path == blocks.ASSET
    assert [b.id for b in cat] == list(range(1, 19)) and PAPER.ids == tuple(range(1, 19))
    assert all(1 <= b.n_cubes <= blocks.MAX_CUBES for b in cat)
    assert len(PAPER.train_ids) == 7 and len(PAPER.test_ids) == 11 and not PAPER.novel_ids
    assert set(PAPER.train_ids) | set(PAPER.test_ids) == set(range(1, 19))
    assert PAPER.train_ids == (2, 3, 5, 7, 9, 13, 18)
    assert PAPER.splits == ("train", "test") and PAPER.density == 1000.0
    assert {b.n_cubes for b in cat} == {1, 2, 3, 4, 5, 6}
    # cells are distinct and face-connected
    for b in cat:
        cells = set(b.cells)
        assert len(cells) == b.n_cubes
        seen, todo = set(), [b.cells[0]]
        while todo:
            c = todo.pop()
            if c in seen:
                continue
            seen.add(c)
            for ax in range(3):
                for s in (-1, 1):
                    n = list(c)
                    n[ax] += s
                    if tuple(n) in cells:
                        todo.append(tuple(n))
        assert seen == cells, b.name


def test_json_is_the_source():
    data = json.loads(blocks.ASSET.read_text())
    assert len(data["blocks"]) == 18
    for e, b in zip(data["blocks"], PAPER.blocks, strict=True):
        assert e["name"] == b.name and e["split"] == b.split
        assert [tuple(c) for c in e["cells"]] == list(b.cells)
        assert len(e["grasps"]) == len(b.grasps)


def test_block_lookup_rejects_bad_ids():
    assert PAPER.block(18).name == "I3x2" and PAPER.index(18) == 17
    for bad in (0, 19, -1, 2.0, True, "3", None):
        with pytest.raises(ValueError, match="block_id"):
            PAPER.block(bad)


@pytest.mark.parametrize("b", PAPER.blocks, ids=lambda b: b.name)
def test_mesh_watertight_and_mass_properties(b):
    mesh = b.mesh()
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.euler_number == 2  # a polycube is a topological sphere
    np.testing.assert_allclose(mesh.volume, b.n_cubes * blocks.CUBE ** 3, rtol=1e-9)
    # independent check: sum of solid cubes with the parallel-axis theorem
    rho = PAPER.density
    m_cube = rho * blocks.CUBE ** 3
    np.testing.assert_allclose(b.mass, b.n_cubes * m_cube, rtol=1e-9)
    c = (np.asarray(b.cells, float) + 0.5) * blocks.CUBE
    com = c.mean(0)
    np.testing.assert_allclose(b.cube_centres, c - com, atol=1e-12)
    np.testing.assert_allclose(np.asarray(mesh.center_mass), 0.0, atol=1e-12)
    np.testing.assert_allclose(b.com_height, com[2], atol=1e-12)
    np.testing.assert_allclose(b.height, (max(k for _, _, k in b.cells) + 1) * blocks.CUBE)
    i_ref = np.zeros((3, 3))
    for r in b.cube_centres:
        i_ref += m_cube * blocks.CUBE ** 2 / 6 * np.eye(3)
        i_ref += m_cube * (r @ r * np.eye(3) - np.outer(r, r))
    np.testing.assert_allclose(b.inertia, i_ref, atol=1e-12)
    ev = np.linalg.eigvalsh(b.inertia)
    assert ev.min() > 0 and ev[0] + ev[1] >= ev[2] - 1e-12  # triangle inequality
    # footprint: convex hull of the bottom cells' corners contains the COM
    fp = b.footprint
    assert fp.shape[1] == 2 and len(fp) >= 4
    xs = [x * blocks.CUBE - com[0] for x, _, _ in b.cells] + \
         [(x + 1) * blocks.CUBE - com[0] for x, _, _ in b.cells]
    np.testing.assert_allclose([fp[:, 0].min(), fp[:, 0].max()], [min(xs), max(xs)], atol=1e-9)


def test_tables_match_blocks():
    t = PAPER.tables
    assert t.cube_pos.shape == (18, 6, 3) and t.cube_pos.dtype == np.float32
    assert t.cube_half.shape == (18, 6, 3) and t.cube_valid.shape == (18, 6)
    assert t.mass.shape == (18,) and t.inertia.shape == (18, 3) and t.iquat.shape == (18, 4)
    for i, b in enumerate(PAPER.blocks):
        n = b.n_cubes
        assert t.cube_valid[i].sum() == n and t.cube_valid[i, :n].all()
        np.testing.assert_allclose(t.cube_pos[i, :n], b.cube_centres, atol=1e-7)
        np.testing.assert_allclose(t.cube_half[i, :n], blocks.CUBE / 2)
        # padding cubes are tiny and inside cube 0
        pad = np.abs(t.cube_pos[i, n:] - t.cube_pos[i, 0]) + t.cube_half[i, n:]
        assert (pad <= blocks.CUBE / 2).all()
        np.testing.assert_allclose(t.mass[i], b.mass, rtol=1e-6)
        np.testing.assert_allclose(t.com_height[i], b.com_height, rtol=1e-6)
        r = np.zeros(9)
        mujoco.mju_quat2Mat(r, t.iquat[i].astype(np.float64))
        r = r.reshape(3, 3)
        np.testing.assert_allclose(r @ np.diag(t.inertia[i]) @ r.T, b.inertia, atol=1e-8)
        # never the identity (see geometry.principal): one MJX model for every block
        assert not np.allclose(t.iquat[i], [1, 0, 0, 0], atol=1e-6)


def _rect(cx, cy, yaw, hx, hy):
    c, s = math.cos(yaw), math.sin(yaw)
    pts = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    return pts @ np.array([[c, s], [-s, c]]) + [cx, cy]


def _overlap(a, b, eps=1e-9):
    """Do two convex polygons (corner arrays) overlap with positive area (SAT)?"""
    for poly in (a, b):
        for k in range(len(poly)):
            e = poly[(k + 1) % len(poly)] - poly[k]
            n = np.array([-e[1], e[0]])
            pa, pb = a @ n, b @ n
            if pa.max() <= pb.min() + eps or pb.max() <= pa.min() + eps:
                return False
    return True


@pytest.mark.parametrize("b", PAPER.blocks, ids=lambda b: b.name)
def test_grasps_fit_the_open_gripper(b):
    """Seen from above, the open fingers clear every cube (so they can descend) and the jaw
    line crosses the block within the opening (so closing meets the block)."""
    assert len(b.grasps) >= 1
    h = blocks.CUBE / 2
    cubes = [_rect(x, y, 0.0, h, h) for x, y, _ in b.cube_centres]
    for gx, gy, yaw in b.grasps:
        assert -math.pi / 2 <= yaw < math.pi / 2
        c, s = math.cos(yaw), math.sin(yaw)
        close_dir = np.array([-s, c])  # gripper local y in the block frame
        for side in (-1, 1):
            off = side * (OPENING / 2 + FINGER_T_HALF)
            finger = _rect(gx + off * close_dir[0], gy + off * close_dir[1], yaw,
                           FINGER_W_HALF, FINGER_T_HALF)
            assert not any(_overlap(finger, q) for q in cubes), (b.name, (gx, gy, yaw))
        # the swept region between the open fingers hits at least one cube
        jaw = _rect(gx, gy, yaw, FINGER_W_HALF, OPENING / 2)
        assert any(_overlap(jaw, q) for q in cubes), (b.name, (gx, gy, yaw))


def test_all_grasps_flat():
    ids, g = PAPER.all_grasps()
    assert ids.shape == (sum(len(b.grasps) for b in PAPER.blocks),)
    assert g.shape == (ids.shape[0], 3) and g.dtype == np.float32
    assert set(ids.tolist()) == set(range(1, 19))
