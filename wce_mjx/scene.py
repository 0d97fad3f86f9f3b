"""The grasp world's scene: one MuJoCo model per object of a set, built from scene.xml.

scene.xml is the scene as MuJoCo's viewer opens it (`python -m mujoco.viewer
--mjcf=wce_mjx/scene.xml`: the catalog's block 1, a 5 cm cube, on the table below the open
gripper) and holds every physics value of the world that no config sets: the contact
defaults, integrator and solver, the gripper's geometry, masses, joints and servos. Python
reads the gripper's geometry from it (OPEN_HALF, TIP_BELOW_PALM, GRIPPER_GROUP).
`object_spec` makes an object's scene from it with `mujoco.MjSpec`:

- the block body is the object's COM frame, with the object's mass and inertia given
  explicitly (blocks.py: from its watertight mesh at the set's density), its principal axes
  never the body's own (`geometry.principal`);
- the block's geoms are the set's slots (class "slot": they touch the table and the fingers
  only): K boxes, one per cube (K = the set's most cubes, the catalog's 6), then P convex
  meshes, one per part of a mesh object (P = the most parts, the catalog's 0); an object
  hides the slots it does not use as boxes / cubes of half size HIDDEN_HALF at its anchor,
  inside it, where nothing can touch them;
- EnvConfig sets the timestep (dt), the Newton solver's iterations and line-search
  iterations, the force limit of each finger servo (grip_force) and, when > 0, MJX's
  `max_contact_points` custom numeric (the solver keeps the deepest contacts; C MuJoCo
  ignores it).

Geom order (`Layout`): table, the K boxes, the P parts, palm, two fingers. State layout
(checked on every compiled model): nq = NQ, nv = NV, nu = NU; the QPOS_* and CTRL_* slices.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
from pathlib import Path

import mujoco
import numpy as np

from wce_mjx import blocks, geometry
from wce_mjx.config import EnvConfig

SCENE_XML = Path(__file__).with_name("scene.xml")

# ----------------------------------------------------------------------------- state layout
NQ, NV, NU = 13, 12, 6
QPOS_BLOCK_POS = slice(0, 3)  # block COM position (m)
QPOS_BLOCK_Z = 2  # the block COM's z within QPOS_BLOCK_POS
QPOS_BLOCK_QUAT = slice(3, 7)  # block orientation, quaternion (w, x, y, z)
QPOS_GRIPPER = slice(7, 11)  # gripper x, y, z (m, of the palm centre), yaw (rad)
QPOS_GRIPPER_Z = 9  # the gripper's z within QPOS_GRIPPER
QPOS_FINGERS = slice(11, 13)  # finger closing travel (m; 0 = open, OPEN_HALF = at the centre)
CTRL_GRIPPER = slice(0, 4)  # position targets of the gripper's x, y, z, yaw
CTRL_FINGERS = slice(4, 6)  # position targets of the left and right finger
JOINTS = ("block", "gx", "gy", "gz", "gyaw", "finger_l", "finger_r")  # in qpos order
ACTUATORS = ("gx", "gy", "gz", "gyaw", "finger_l", "finger_r")  # in ctrl order
FINGERS = ("finger_l", "finger_r")  # the joints, geoms and servos of the fingers


def _base() -> mujoco.MjSpec:
    return mujoco.MjSpec.from_file(str(SCENE_XML))


def _gripper_geometry(spec: mujoco.MjSpec) -> tuple[float, float, int]:
    """(inner finger face to the centre when open, m; fingertips below the palm centre, m;
    the gripper's geom group) as scene.xml places the fingers."""
    finger, palm = spec.geom("finger_l"), spec.geom("palm")
    return (float(finger.pos[1] - finger.size[1]), float(finger.size[2] - finger.pos[2]),
            int(palm.group))


OPEN_HALF, TIP_BELOW_PALM, GRIPPER_GROUP = _gripper_geometry(_base())


@dataclasses.dataclass(frozen=True)
class Layout:
    """Geom ids of a set's models (the same in every object's model)."""

    table: int
    cubes: tuple[int, ...]  # the K box slots
    parts: tuple[int, ...]  # the P convex-part slots
    palm: int
    fingers: tuple[int, int]

    @property
    def gripper(self) -> tuple[int, int, int]:
        """Palm and fingers."""
        return (self.palm, *self.fingers)


def object_spec(b: blocks.Block, objects: blocks.ObjectSet,
                config: EnvConfig) -> mujoco.MjSpec:
    """The scene with object `b` of the set `objects` (module docstring), as a fresh spec."""
    spec = _base()
    spec.option.timestep = config.dt
    spec.option.iterations = config.solver_iterations
    spec.option.ls_iterations = config.ls_iterations
    for name in FINGERS:
        spec.actuator(name).forcerange = [-config.grip_force, config.grip_force]
    if config.max_contact_points > 0:  # read by mjx.put_model (collision_driver), not by C
        spec.add_numeric(name="max_contact_points", data=[config.max_contact_points])
    body = spec.body("block")
    moments, iquat = geometry.principal(b.inertia)
    body.explicitinertial = True
    body.mass, body.ipos, body.iquat, body.inertia = b.mass, [0.0, 0.0, 0.0], iquat, moments
    for g in list(body.geoms):
        spec.delete(g)
    slot = spec.find_default("slot")
    for k in range(objects.max_cubes):
        used = k < b.n_cubes
        body.add_geom(default=slot, name=f"cube{k}", type=mujoco.mjtGeom.mjGEOM_BOX,
                      size=[blocks.CUBE / 2 if used else blocks.HIDDEN_HALF] * 3,
                      pos=b.cube_centres[k] if used else b.anchor())
    for j, verts in enumerate(objects.slot_parts(b)):
        spec.add_mesh(name=f"part{j}", uservert=np.ravel(np.asarray(verts, np.float64)))
        body.add_geom(default=slot, name=f"part{j}", type=mujoco.mjtGeom.mjGEOM_MESH,
                      meshname=f"part{j}")
    return spec


def _check_layout(m: mujoco.MjModel) -> None:
    """The compiled model has the state layout that QPOS_* and CTRL_* name."""
    if (m.nq, m.nv, m.nu) != (NQ, NV, NU):
        raise RuntimeError(f"scene: (nq, nv, nu) = {(m.nq, m.nv, m.nu)}, expected "
                           f"{(NQ, NV, NU)}")
    starts = (QPOS_BLOCK_POS.start, *range(QPOS_GRIPPER.start, QPOS_GRIPPER.stop),
              *range(QPOS_FINGERS.start, QPOS_FINGERS.stop))
    if [int(m.joint(j).qposadr[0]) for j in JOINTS] != list(starts):
        raise RuntimeError("scene: the joints' qpos addresses differ from QPOS_*")
    if [m.actuator(i).name for i in range(m.nu)] != list(ACTUATORS) or any(
            m.actuator(a).trnid[0] != m.joint(a).id for a in ACTUATORS):
        raise RuntimeError("scene: the actuators differ from CTRL_* (ACTUATORS order)")


@dataclasses.dataclass(frozen=True, eq=False)
class Scene:
    """The compiled models of every object of a set under one EnvConfig."""

    config: EnvConfig
    objects: blocks.ObjectSet
    models: tuple[mujoco.MjModel, ...]  # per table row (the set's order); shared: read only
    layout: Layout

    def spec(self, row: int) -> mujoco.MjSpec:
        """A fresh spec of the scene with the object of table row `row`."""
        return object_spec(self.objects.blocks[row], self.objects, self.config)

    def model(self, block_id: int) -> mujoco.MjModel:
        """A copy of the compiled model with object `block_id` (an id of the set; ValueError
        otherwise), for native MuJoCo."""
        return copy.deepcopy(self.models[self.objects.index(block_id)])


@functools.lru_cache(maxsize=16)
def _build(config: EnvConfig, objects: blocks.ObjectSet) -> Scene:
    models = []
    for b in objects.blocks:
        m = object_spec(b, objects, config).compile()
        _check_layout(m)
        models.append(m)
    m = models[0]
    geom = lambda name: int(m.geom(name).id)  # noqa: E731
    layout = Layout(table=geom("table"),
                    cubes=tuple(geom(f"cube{k}") for k in range(objects.max_cubes)),
                    parts=tuple(geom(f"part{j}") for j in range(objects.max_parts)),
                    palm=geom("palm"), fingers=(geom(FINGERS[0]), geom(FINGERS[1])))
    return Scene(config=config, objects=objects, models=tuple(models), layout=layout)


def load(config: EnvConfig) -> Scene:
    """The scene of every object of `config.objects` (cached per config and loaded set)."""
    return _build(config, blocks.load(config.objects))


__all__ = ["Scene", "Layout", "load", "object_spec", "SCENE_XML", "OPEN_HALF",
           "TIP_BELOW_PALM", "GRIPPER_GROUP", "NQ", "NV", "NU", "QPOS_BLOCK_POS",
           "QPOS_BLOCK_Z", "QPOS_BLOCK_QUAT", "QPOS_GRIPPER", "QPOS_GRIPPER_Z", "QPOS_FINGERS",
           "CTRL_GRIPPER", "CTRL_FINGERS"]
