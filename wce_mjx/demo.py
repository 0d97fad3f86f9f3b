"""`make demo`: the whole pipeline, small, on a laptop CPU (about 5 minutes on 2 cores).

1. The world: overhead RGB-D observations of every object (the paper's 18 blocks, or the set
   of `--blocks`) (`observations.png`); each object's first predefined grasp (where it has
   one) and a random grasp simulated in MJX in one batch (`grasps.md`);
   a grasp as an animated GIF of the camera's view with the fingers drawn and the depth
   channel, plus the block's height over time (`grasp.gif`, `grasp_height.png`).
2. The pipeline on the `smoke` preset: train DDPG + SL, evaluate the five approaches,
   ablate the search, draw the figures (into experiments/results/<smoke run>/).
Outputs of step 1 go to experiments/results/demo/. `--world-only` stops after step 1.
"""

from __future__ import annotations

import argparse
import datetime
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from wce_mjx import ablate, blocks, cli, evaluate, figures, render, train
from wce_mjx import env as E
from wce_mjx.config import CameraConfig, EnvConfig
from wce_mjx.runs import RESULTS

OUT = RESULTS / "demo"


def world_demo(out: Path, image_size: int = 128, objects: str = "") -> dict:
    plt = figures.pyplot()
    out.mkdir(parents=True, exist_ok=True)
    env = E.GraspEnv(EnvConfig(camera=CameraConfig(image_size=image_size), objects=objects))
    objs = env.objects.blocks
    n = len(objs)
    ids = jnp.asarray(env.block_ids, jnp.int32)
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    states = E.batch_reset(env, keys, ids)
    obs = np.asarray(E.batch_observe(env, states))
    cols = 6
    rows = -(-2 * n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(12, 2 * rows), squeeze=False)
    for i, b in enumerate(objs):
        ax_rgb, ax_d = axes.ravel()[2 * i], axes.ravel()[2 * i + 1]
        ax_rgb.imshow(obs[i, ..., :3])
        ax_d.imshow(obs[i, ..., 3], cmap="gray", vmin=0, vmax=255)
        ax_rgb.set_title(f"{b.id} {b.name} ({b.split})", fontsize=8)
        ax_d.set_title("depth", fontsize=8)
    for ax in axes.ravel():
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(out / "observations.png", dpi=80)
    plt.close(fig)

    # one batch: every object's first predefined grasp (none: at its COM), then a random one
    grasps = jnp.asarray([b.grasps[0] if b.grasps else (0.0, 0.0, 0.0) for b in objs],
                         jnp.float32)
    planned = E.pose_to_action(E.grasp_to_world(grasps, states.pose), env.config)
    rand = jax.random.uniform(jax.random.PRNGKey(1), planned.shape, minval=-1, maxval=1)
    both = jax.tree_util.tree_map(lambda x: jnp.concatenate([x, x]), states)
    t0 = time.time()
    reward, info = E.batch_grasp(env, both, jnp.concatenate([planned, rand]))
    reward = np.asarray(reward)
    sim_s = time.time() - t0
    lines = ["| block | name | split | predefined grasp | lift (m) | random grasp | lift (m) |",
             "|---|---|---|---|---|---|---|"]
    lift = np.asarray(info["lift"])
    for i, b in enumerate(objs):
        planned_txt = ("success" if reward[i] else "fail") if b.grasps else "(none: at COM)"
        lines.append(f"| {b.id} | {b.name} | {b.split} | {planned_txt} | "
                     f"{lift[i]:.3f} | {'success' if reward[n + i] else 'fail'} | "
                     f"{lift[n + i]:.3f} |")
    (out / "grasps.md").write_text("\n".join(lines) + "\n")

    # a grasp as frames: block 3 (I3; else the set's first polycube with a grasp: the frames
    # draw boxes), its predefined grasp
    has = np.array([bool(b.grasps) for b in objs])
    summary = {"predefined_success": float(reward[:n][has].mean()) if has.any()
               else float("nan"), "random_success": float(reward[n:].mean()), "batch_s": sim_s}
    shown_objs = [i for i, b in enumerate(objs) if b.cells and b.grasps]
    if not shown_objs:
        return summary
    g = env.block_ids.index(3) if 3 in env.block_ids and objs[env.block_ids.index(3)].cells \
        else shown_objs[0]
    st = jax.tree_util.tree_map(lambda x: x[g], states)
    fr = env.grasp_frames(st, planned[g], every=8)
    valid = np.asarray(fr["box_valid"]).copy()
    valid[len(env.scene.layout.cubes)] = False  # hide the palm: it would cover the block from above
    half, shown, cam = fr["box_half"], jnp.asarray(valid), env.config.camera

    def frame(pos: jax.Array, mat: jax.Array) -> jax.Array:
        r = render.render_boxes(pos, mat, half, shown, cam)
        return render.observation(r["rgb"], r["depth"], cam)

    draw = jax.jit(jax.vmap(frame))
    frames = np.asarray(draw(fr["box_pos"], fr["box_mat"]))
    from PIL import Image

    imgs = [Image.fromarray(np.concatenate([f[..., :3], np.repeat(f[..., 3:], 3, -1)], 1))
            for f in frames]
    imgs[0].save(out / "grasp.gif", save_all=True, append_images=imgs[1:], duration=60, loop=0)
    z = np.asarray(fr["box_pos"])[:, 0, 2]
    fig, ax = plt.subplots(figsize=(5, 3))
    ax.plot(np.asarray(fr["t"]), z)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("cube 0 height (m)")
    ax.set_title(f"grasp of {objs[g].name}: reward {float(fr['reward']):.0f}")
    fig.tight_layout()
    fig.savefig(out / "grasp_height.png", dpi=100)
    plt.close(fig)
    return summary


def main(argv: list[str] | None = None) -> int:
    cmd = cli.Command(prog="python -m wce_mjx.demo", description=__doc__,
                      formatter_class=argparse.RawDescriptionHelpFormatter)
    cmd.add("--world-only", action="store_true", help="only step 1 (the world)")
    cmd.add("--out", default=str(OUT), help="folder for step 1's files")
    cmd.add_blocks()
    return cmd.run(_main, argv)


def _main(args: argparse.Namespace) -> int:
    args.blocks = args.blocks or ""
    blocks.load(args.blocks)  # a bad set file fails here, before any compile
    out = Path(args.out)
    print("1/2 the world: observations, grasps, a grasp video ...", flush=True)
    w = world_demo(out, objects=args.blocks)
    print(f"    predefined grasps lifted {100 * w['predefined_success']:.0f}% of the blocks, "
          f"random grasps {100 * w['random_success']:.0f}%; wrote {out}/observations.png, "
          f"grasps.md, grasp.gif, grasp_height.png")
    if args.world_only:
        return 0
    name = f"demo-smoke-{datetime.datetime.now():%Y%m%d-%H%M%S}"
    print(f"2/2 the pipeline on the smoke preset (run {name}) ...", flush=True)
    set_args = ["--blocks", args.blocks] if args.blocks else []
    steps = [("train", lambda: train.main(["--preset", "smoke", "--run_name", name,
                                           *set_args])),
             ("evaluate", lambda: evaluate.main(["--run", name, "--episodes", "2"])),
             ("ablate", lambda: ablate.main(["--run", name, "--episodes", "2"])),
             ("figures", lambda: figures.main(["--run", name]))]
    for label, step in steps:
        rc = step()
        if rc != 0:
            print(f"demo: {label} failed (exit {rc})", file=sys.stderr)
            return rc
    print(f"demo done: experiments/runs/{name}, experiments/results/{name}, {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
