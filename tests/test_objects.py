"""Object sets beyond the catalog (wce_mjx.blocks.load): custom polycubes and meshes grasped in
MJX and native MuJoCo, a mixed batch in one compiled call, the novel split, and every invalid
input rejected with a message that names the object and the field."""

import json
import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

from wce_mjx import blocks, evaluate, evaluator, figures, geometry, report, stats
from wce_mjx import env as E
from wce_mjx.config import CameraConfig, ConfigError, EnvConfig, EvalConfig
from wce_mjx.lab import native

ROOT = Path(__file__).resolve().parents[1]
NOVEL = ROOT / "assets" / "novel.json"
CAM = CameraConfig(image_size=32)


def write_set(folder: Path, entries: list, **top) -> Path:
    path = folder / "set.json"
    path.write_text(json.dumps({"blocks": entries, **top}))
    return path


@pytest.fixture(scope="module")
def custom_set(tmp_path_factory) -> Path:
    """A set that includes assets/novel.json (so the catalog too) and adds a 7-cube polycube
    and a non-convex mesh (an L of 3 cubes as an STL: CoACD splits it into 2 parts)."""
    d = tmp_path_factory.mktemp("objects")
    shutil.copytree(ROOT / "assets", d / "assets")
    geometry.voxel_mesh([(0, 0, 0), (1, 0, 0), (0, 1, 0)], 0.05).export(d / "assets" / "l3.stl")
    return write_set(d / "assets", [
        {"id": 40, "name": "T7", "split": "novel",
         "cells": [[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0], [4, 0, 0], [2, 1, 0], [2, 2, 0]],
         "grasps": [[2, 1.5, 90], [0.5, 0, 0]]},
        {"id": 41, "name": "L3-mesh", "split": "novel", "mesh": "l3.stl",
         "grasps": [[0.075, 0.025, 0]]},
    ], include="novel.json")


@pytest.fixture(scope="module")
def custom_env(custom_set) -> E.GraspEnv:
    return E.GraspEnv(EnvConfig(objects=str(custom_set), camera=CAM))


def test_sets_load_with_their_splits_and_parts(custom_env):
    objs = custom_env.objects
    assert objs.ids[:18] == tuple(range(1, 19))  # the included catalog first, unchanged
    paper = blocks.paper()
    assert objs.train_ids == paper.train_ids and objs.test_ids == paper.test_ids
    assert objs.novel_ids == (*range(19, 27), 40, 41)
    assert objs.max_cubes == 7
    assert len(objs.block(25).parts) == 1  # the cylinder is convex: one part
    assert len(objs.block(41).parts) == 2  # the L mesh is not: CoACD's parts
    assert objs.max_parts == 2
    # the L mesh has the L3 polycube's mass properties (same solid)
    l3, mesh = paper.block(4), objs.block(41)
    assert mesh.mass == pytest.approx(l3.mass, rel=1e-6)
    np.testing.assert_allclose(mesh.inertia, l3.inertia, atol=1e-9)
    assert mesh.com_height == pytest.approx(l3.com_height)
    # the geom layout of a set: table, K cubes, P parts, palm, fingers
    layout = custom_env.scene.layout
    assert layout.cubes == tuple(range(1, 8))
    assert layout.parts == (8, 9)
    assert layout.fingers == (11, 12)
    m = custom_env.scene.model(41)
    assert [m.geom(g).name for g in layout.parts] == ["part0", "part1"]
    assert m.geom(layout.palm).name == "palm"


def test_mixed_batch_grasps_agree_with_native_mujoco(custom_env):
    """One compiled call over catalog, novel, custom polycube and mesh objects: every good
    grasp lifts its object, every bad one (beside it: the nearer finger clears it) does not,
    in MJX and in C MuJoCo on the object's own model."""
    env = custom_env
    cases = []  # (block id, grasp in block frame, expected success)
    for bid in (3, 13, *range(19, 27), 40, 41):  # every novel object's first grasp too
        b = env.objects.block(bid)
        cases.append((bid, b.grasps[0], 1.0))
        reach = float(np.hypot(*b.footprint.T).max())  # the nearer finger clears the object
        cases.append((bid, (0.0, reach + 0.055, 0.0), 0.0))
    pose = jnp.array([0.02, -0.03, 0.5])
    states = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[
        env.reset(jax.random.PRNGKey(0), bid, pose) for bid, _, _ in cases])
    actions = jnp.stack([E.pose_to_action(E.grasp_to_world(jnp.asarray(g), pose), env.config)
                         for _, g, _ in cases])
    reward, info = jax.jit(jax.vmap(env.grasp))(states, actions)
    expected = np.array([c[2] for c in cases])
    np.testing.assert_array_equal(np.asarray(reward), expected)
    for k, (bid, g, want) in enumerate(cases):
        st = jax.tree_util.tree_map(lambda x, k=k: x[k], states)
        r_nat, i_nat = native.grasp(env, st, np.asarray(actions[k]))
        assert r_nat == want, (bid, g)
        assert abs(i_nat["lift"] - float(info["lift"][k])) < 0.01, (bid, g)


def test_mesh_objects_render_their_height(custom_env):
    env = custom_env
    for bid, height in ((25, 0.08), (26, 0.05), (41, 0.05)):
        st = env.reset(jax.random.PRNGKey(1), bid, jnp.array([0.0, 0.0, 0.3]))
        obs = np.asarray(env.observe(st))
        assert obs[..., 3].max() == round(255 * height / CAM.depth_range), bid
        assert (obs[..., 3] > 0).sum() >= 3, bid  # it covers pixels, not one speck


def test_novel_set_keeps_the_catalog_placements():
    cfg = EvalConfig(episodes=2)
    cat = evaluator.make_episodes(E.GraspEnv(EnvConfig(camera=CAM)), cfg)
    nov = evaluator.make_episodes(E.GraspEnv(EnvConfig(objects=str(NOVEL), camera=CAM)), cfg)
    n = len(cat.block_ids)
    assert len(nov.block_ids) == n + 8 * 2
    np.testing.assert_array_equal(nov.block_ids[:n], cat.block_ids)
    np.testing.assert_array_equal(np.asarray(nov.states.pose[:n]), np.asarray(cat.states.pose))
    np.testing.assert_array_equal(np.asarray(nov.obs[:n]), np.asarray(cat.obs))
    assert set(nov.block_ids[n:]) == set(range(19, 27))
    # progress evaluation leaves novel objects out; Table I reports them as their own split
    mask = stats.split_mask(nov.block_ids, "novel", blocks.load(NOVEL))
    assert mask.sum() == 16 and not mask[:n].any()


def test_summaries_add_a_novel_column():
    objs = blocks.load(NOVEL)
    ids = np.repeat(np.asarray(objs.ids), 3)
    rng = np.random.default_rng(0)
    r = {"_block_ids": ids, "DDPG": rng.integers(0, 2, (1, len(ids))).astype(float),
         "DDPG-WCE": rng.integers(0, 2, (1, len(ids))).astype(float)}
    s = stats.summarise(r, objects=objs)
    assert list(s["splits"]) == ["train", "test", "novel"]
    nov = s["splits"]["novel"]["DDPG"]
    assert nov["episodes_per_seed"] == 8 * 3
    assert nov["rate"] == pytest.approx(r["DDPG"][:, -24:].mean())
    assert "paired_vs_DDPG-WCE" in nov
    md = report.table1_markdown(s, {"run": "x", "seeds": 1, "episodes": 3})
    header = next(ln for ln in md.splitlines() if ln.startswith("| Approach"))
    assert header.endswith("| Novel (ours) | Novel paired vs DDPG-WCE |")
    assert md.splitlines()[-1].count("|") == header.count("|") == 9  # 8 columns
    # the catalog alone: no novel column
    cat_ids = np.repeat(np.arange(1, 19), 3)
    s2 = stats.summarise({"_block_ids": cat_ids, "DDPG": np.ones((1, 54))}, blocks.paper())
    assert list(s2["splits"]) == ["train", "test"]


# ----------------------------------------------------------------------------- validation
CUBE_OK = {"id": 1, "name": "ok", "split": "train", "cells": [[0, 0, 0]], "grasps": [[0, 0, 0]]}


def _mesh_file(folder: Path, mesh: trimesh.Trimesh, name: str) -> str:
    mesh.export(folder / name)
    return name


BAD = [  # (entries or top-level fields, the expected message fragment)
    ([{**CUBE_OK, "cells": []}], "'cells': must be a non-empty list"),
    ([{**CUBE_OK, "cells": [[0, 0, 0], [2, 0, 0]]}], "'cells': the cells are disconnected"),
    ([{**CUBE_OK, "cells": [[0, 0, 0], [0, 0, 0]]}], "'cells': overlapping cells"),
    ([{**CUBE_OK, "cells": [[0, 0, 0], [1.5, 0, 0]]}], "'cells': every cell must be three"),
    ([{**CUBE_OK, "cells": [[i, 0, 0] for i in range(13)]}], "more than max_cells = 12"),
    ([{**CUBE_OK, "cells": [[0, 0, 0], [0, 0, 1], [0, 0, 2]]}], "15.0 cm tall"),
    ([{**CUBE_OK, "cells": [[i, 0, 0] for i in range(7)]}], "too large for the workspace"),
    ([{**CUBE_OK, "cells": [[0, 0, 0], [0, 0, 1], [1, 0, 1], [2, 0, 1], [3, 0, 1]]}],
     "COM is not above its base"),
    ([CUBE_OK, {**CUBE_OK, "name": "again"}], "'id': duplicate id 1"),
    ([{**CUBE_OK, "split": "validation"}], "'split': unknown split 'validation'"),
    ([{**CUBE_OK, "mesh": "x.stl"}], "give exactly one of"),
    ([{k: v for k, v in CUBE_OK.items() if k != "split"}], "'split': missing"),
    ([{**CUBE_OK, "id": 0}], "'id': must be an integer >= 1"),
    ([{**CUBE_OK, "colour": "red"}], "'colour': unknown field"),
    ([{**CUBE_OK, "grasps": [[0, 0]]}], "'grasps': every grasp must be three"),
    ([{**CUBE_OK, "grasps": [[10, 0, 0]]}], "'grasps': grasp [10, 0, 0] lies"),
    ([{"id": 1, "name": "m", "split": "test", "mesh": "missing.stl"}], "'mesh': no such file"),
    ([], "'blocks': must be a non-empty list"),
    ([{**CUBE_OK, "weight": 0}], "'weight': must be a finite number > 0"),
    ([{**CUBE_OK, "weight": "2"}], "'weight': must be a finite number > 0"),
]


@pytest.mark.parametrize("entries,message", BAD)
def test_invalid_sets_are_rejected_with_their_field(tmp_path, entries, message):
    path = write_set(tmp_path, entries)
    with pytest.raises(blocks.ObjectSetError, match=None) as e:
        blocks.load(path)
    assert message in str(e.value)
    assert str(path) in str(e.value)
    if entries:  # the object is named
        assert f"object {entries[-1].get('id')!r}" in str(e.value) or "object #" in str(e.value)


def test_invalid_meshes_and_top_level_fields(tmp_path):
    open_box = trimesh.creation.box((0.05, 0.05, 0.05))
    open_box.update_faces(np.arange(len(open_box.faces)) != 0)  # drop one triangle
    tall = trimesh.creation.cylinder(radius=0.02, height=0.12)
    wide = trimesh.creation.box((0.4, 0.04, 0.04))
    cases = [("open.stl", open_box, "is not watertight"), ("tall.stl", tall, "12.0 cm tall"),
             ("wide.stl", wide, "too large for the workspace")]
    for name, mesh, message in cases:
        path = write_set(tmp_path, [{"id": 7, "name": "m", "split": "test",
                                     "mesh": _mesh_file(tmp_path, mesh, name)}])
        with pytest.raises(blocks.ObjectSetError, match=message) as e:
            blocks.load(path)
        assert "object 7 ('m'), field 'mesh'" in str(e.value)
    for top, message in (({"cube_m": 0.04}, "'cube_m': must be 0.05"),
                         ({"max_cells": 0}, "'max_cells': must be an integer >= 1"),
                         ({"include": "set.json"}, "\"include\" loops back"),
                         ({"units": "cm"}, "'units': unknown field"),
                         ({"include_weight": 2}, "'include_weight': needs an \"include\""),
                         ({"include": str(NOVEL), "include_weight": -1},
                          "'include_weight': must be a finite number > 0")):
        path = write_set(tmp_path, [CUBE_OK], **top)
        with pytest.raises(blocks.ObjectSetError, match=message):
            blocks.load(path)
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(blocks.ObjectSetError, match="not valid JSON"):
        blocks.load(tmp_path / "broken.json")
    # the env config reports it under its field, before any model is built
    with pytest.raises(ConfigError, match=r"env\.objects: .*no such object set file"):
        EnvConfig(objects=str(tmp_path / "nothing.json")).validate()
    # a larger max_cells admits a larger polycube
    path = write_set(tmp_path, [{**CUBE_OK, "cells": [[i, 0, 0] for i in range(3)]
                                 + [[i, 1, 0] for i in range(3)] + [[1, 2, 0]]}], max_cells=7)
    assert blocks.load(path).block(1).n_cubes == 7


def test_command_lines_reject_a_bad_set_before_compiling(tmp_path, capsys):
    from wce_mjx import demo, train

    def err(main, argv):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2, argv
        return capsys.readouterr().err

    bad = write_set(tmp_path, [{**CUBE_OK, "cells": [[0, 0, 0], [3, 0, 0]]}])
    for main, extra in ((train.main, ["--preset", "smoke"]),
                        (evaluate.main, ["--run", "no-such-run"]),
                        (demo.main, ["--world-only"])):
        msg = err(main, ["--blocks", str(bad), *extra])
        assert "the cells are disconnected" in msg, (main.__module__, msg)
    # a set without training objects cannot be trained on
    only_test = write_set(tmp_path, [{**CUBE_OK, "split": "test"}])
    assert "has no training objects" in err(train.main, ["--blocks", str(only_test),
                                                         "--preset", "smoke"])


def test_evaluate_and_ablate_write_the_novel_column(finished_run, tmp_path):
    """The done-when of object sets: `evaluate --blocks assets/novel.json` on a run trained on
    the catalog writes Table I with a novel column."""
    out = tmp_path / "res"
    rc = evaluate.main(["--run", str(finished_run), "--blocks", str(NOVEL), "--episodes", "1",
                        "--approaches", "DDPG,DDPG-WCE", "--out", str(out)])
    assert rc == 0
    table = json.loads((out / "table1.json").read_text())
    assert list(table["splits"]) == ["train", "test", "novel"]
    assert table["splits"]["novel"]["DDPG"]["episodes_per_seed"] == 8
    assert table["splits"]["train"]["DDPG"]["episodes_per_seed"] == 7
    names = {r["name"] for r in table["per_block"] if r["split"] == "novel"}
    assert names == {"N5", "W5", "Y5", "Z5", "F5", "L4-standing", "cylinder", "prism"}
    assert "Novel (ours)" in (out / "table1.md").read_text()


def test_ablation_reports_the_novel_split(tmp_path):
    """ablate's table and figures per split of the set (its CLI shares evaluate's --blocks)."""
    from wce_mjx import ablate

    objs = blocks.load(NOVEL)
    ids = np.repeat(np.asarray(objs.ids), 2)
    rng = np.random.default_rng(3)
    r = {"_block_ids": ids, **{v: rng.integers(0, 2, (1, len(ids))).astype(float)
                                for v in ablate.VARIANTS}}
    s = stats.summarise(r, objects=objs)
    meta = {"run": "x", "seeds": 1, "episodes": 2, "card": "cpu", "commit": "c",
            "eval_config": {"search": {"iterations": 3}}}
    md = report.ablation_markdown(s, meta)
    assert "| Variant | Train | Test | Novel |" in md
    rates = stats.per_block_rates(r, objs)
    assert set(rates["CE"]) == set(objs.ids)
    assert rates["CE"][25] == pytest.approx(r["CE"][0, ids == 25].mean())
    figures.ablation_bars(rates, "novel", tmp_path / "novel.png", "novel", objs)
    assert (tmp_path / "novel.png").stat().st_size > 1000


def test_training_draws_objects_by_their_weights(tmp_path):
    """`weight` and `include_weight` set how often training draws each training object;
    without them it draws uniformly (the catalog), with the same draws as before weights."""
    from wce_mjx.task import GraspTask

    top = {"include": str(ROOT / "assets" / "blocks.json"), "include_weight": 3}
    path = write_set(tmp_path, [{**CUBE_OK, "id": 40, "split": "train", "weight": 2}], **top)
    s = blocks.load(path)
    paper = blocks.paper()
    assert s.train_ids == (*paper.train_ids, 40)
    assert s.train_weights == (3.0,) * len(paper.train_ids) + (2.0,)
    assert set(paper.train_weights) == {1.0}
    env = E.GraspEnv(EnvConfig(objects=str(path), camera=CAM))
    task = GraspTask(env)
    assert task.block_weights == s.train_weights
    n = 40_000
    ids = np.asarray(jax.jit(lambda k: task.reset(k, n).block_id)(jax.random.PRNGKey(0)))
    share = float(np.mean(ids == 40))
    assert abs(share - 2 / (3 * len(paper.train_ids) + 2)) < 0.01, share  # 0.087
    # explicit ids are drawn uniformly; weights must match the ids
    assert GraspTask(env, block_ids=(1, 40)).block_weights == ()
    with pytest.raises(ValueError, match="block_weights: 2 numbers > 0"):
        GraspTask(env, block_ids=(1, 40), block_weights=(1.0,))
    # equal weights take the uniform draw (the catalog's training draws are unchanged)
    cat = GraspTask(E.GraspEnv(EnvConfig(camera=CAM)))
    key = jax.random.PRNGKey(1)
    uniform = jax.random.choice(jax.random.split(key)[0],
                                jnp.asarray(paper.train_ids, jnp.int32), (64,))
    np.testing.assert_array_equal(np.asarray(cat.reset(key, 64).block_id), np.asarray(uniform))
