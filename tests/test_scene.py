"""wce_mjx.scene: scene.xml opens as it is, and the models built from it with MjSpec are the
models the world simulated before they were (digests recorded at 231fb97, whose models came
from a str.format MJCF template)."""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

with contextlib.redirect_stdout(io.StringIO()):
    from mujoco import mjx

from wce_mjx import blocks, scene
from wce_mjx.config import EnvConfig

DATA = Path(__file__).resolve().parent / "data"
# the object sets and options of experiments/refactor_check.py (its SETS)
SETS = {
    "catalog": EnvConfig(),
    "custom": EnvConfig(max_contact_points=12, dt=0.002, solver_iterations=6, ls_iterations=8,
                        grip_force=20.0),
    "novel": EnvConfig(objects="assets/novel.json"),
    "meshes": EnvConfig(objects=str(DATA / "meshes" / "set.json")),
}
# per set and field, sha256 (16 hex digits) over the set's objects in id order: of the float32
# cast of a float field, of the bytes (with dtype and shape) of any other
RECORDED = json.loads((DATA / "scene_digests.json").read_text())


def leaves(m: mujoco.MjModel) -> dict[str, np.ndarray]:
    """Every array and size of the model and of its option and statistic structs."""
    out = {}
    for prefix, obj in (("", m), ("opt.", m.opt), ("stat.", m.stat)):
        for name in dir(obj):
            v = getattr(obj, name)
            if not name.startswith("_") and (isinstance(v, np.ndarray) or (
                    isinstance(v, int | float) and not isinstance(v, bool))):
                out[prefix + name] = np.ascontiguousarray(v)
    return out


def world_fields(m: mujoco.MjModel) -> list[str]:
    """The fields the world's physics reads: those mjx.Model carries, its options and
    statistics (but stat.center, the viewer's centre of the model)."""
    mx = mjx.put_model(m, impl="jax")
    return sorted(k for k in leaves(m) if k.startswith("opt.") or (
        k.startswith("stat.") and k != "stat.center") or hasattr(mx, k))


def digests(models: tuple[mujoco.MjModel, ...], fields: list[str]) -> dict[str, str]:
    per = [leaves(m) for m in models]
    out = {}
    for name in fields:
        h = hashlib.sha256()
        for lv in per:
            v = lv[name]
            if np.issubdtype(v.dtype, np.floating):
                h.update(v.astype(np.float32).tobytes())
            else:
                h.update(repr((v.dtype.str, v.shape)).encode() + v.tobytes())
        out[name] = h.hexdigest()[:16]
    return out


@pytest.mark.parametrize("name", SETS)
def test_models_are_the_recorded_ones(name):
    """Every field the world reads, of every object's model, as at 231fb97 (float fields as
    MJX and MuJoCo Warp hold them, float32: the old template wrote 12 significant digits, so
    float64 values differ from the exact ones by up to 3e-12 relative)."""
    sc = scene.load(SETS[name])
    want = RECORDED[name]
    got = digests(sc.models, world_fields(sc.models[0]))
    assert sorted(got) == sorted(want), "the fields the world reads changed"
    bad = sorted(k for k in want if got[k] != want[k])
    assert not bad, f"{name}: fields differ from the recorded models: {bad}"


def test_scene_xml_opens_as_it_is():
    m = mujoco.MjModel.from_xml_path(str(scene.SCENE_XML))  # what mujoco.viewer --mjcf does
    assert (m.nq, m.nv, m.nu) == (scene.NQ, scene.NV, scene.NU)
    assert [m.geom(i).name for i in range(m.ngeom)] == [
        "table", "cube0", "palm", "finger_l", "finger_r"]
    scene._check_layout(m)
    d = mujoco.MjData(m)
    mujoco.mj_step(m, d, 100)  # the cube rests on the table
    assert abs(d.qpos[scene.QPOS_BLOCK_Z] - blocks.CUBE / 2) < 1e-3


def test_gripper_geometry_is_read_from_the_scene():
    spec = mujoco.MjSpec.from_file(str(scene.SCENE_XML))
    spec.geom("finger_l").pos[1] += 0.01
    assert scene._gripper_geometry(spec)[0] == pytest.approx(scene.OPEN_HALF + 0.01)
    assert 2 * scene.OPEN_HALF == pytest.approx(0.085)  # docs/choices.md: an 8.5 cm opening
    assert scene.TIP_BELOW_PALM == pytest.approx(0.12)  # the palm clears 10 cm blocks
    assert scene.GRIPPER_GROUP == 3


def test_layout_and_config_values_of_a_set():
    cfg = SETS["custom"]
    sc = scene.load(EnvConfig(objects=str(DATA / "meshes" / "set.json"), dt=cfg.dt,
                              grip_force=cfg.grip_force, max_contact_points=9))
    assert sc.layout == scene.Layout(table=0, cubes=(1,), parts=(2, 3), palm=4, fingers=(5, 6))
    assert sc.layout.gripper == (4, 5, 6)
    for m in sc.models:
        assert m.opt.timestep == cfg.dt
        np.testing.assert_array_equal(m.actuator_forcerange[scene.CTRL_FINGERS],
                                      [[-20.0, 20.0]] * 2)
        assert m.numeric("max_contact_points").data.tolist() == [9.0]
    assert scene.load(SETS["meshes"]).models[0].nnumeric == 0
    assert scene.load(SETS["meshes"]) is scene.load(SETS["meshes"])  # cached
    copy = sc.model(3)
    copy.geom_size[:] = 0
    assert sc.models[2].geom_size.any()  # a copy: the shared models stay as built
    with pytest.raises(ValueError, match="block_id 4 is not in the object set"):
        sc.model(4)


def test_a_model_with_another_state_layout_is_refused():
    spec = scene.object_spec(blocks.load().block(1), blocks.load(), EnvConfig())
    spec.delete(spec.actuator("gx"))
    spec.add_actuator(name="gx", target="gx", trntype=mujoco.mjtTrn.mjTRN_JOINT)
    with pytest.raises(RuntimeError, match="actuators differ"):
        scene._check_layout(spec.compile())
    spec = scene.object_spec(blocks.load().block(1), blocks.load(), EnvConfig())
    spec.body("gripper").add_joint(name="extra", type=mujoco.mjtJoint.mjJNT_SLIDE, armature=0.01)
    with pytest.raises(RuntimeError, match=r"\(nq, nv, nu\)"):
        scene._check_layout(spec.compile())
