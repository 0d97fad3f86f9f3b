"""Frozen configuration dataclasses; the defaults are the paper's values (section IV-A)
except where docs/choices.md says why not: DDPGConfig.num_envs, actor_objective and
actor_preact_l2, NetworkConfig.critic (the glimpse critic).

Every module takes its settings from one of these. The command lines (`wce_mjx.cli`) are
generated from the fields, so a field added here is a flag everywhere it is used.
Units: metres, seconds, radians, unless a field's comment says otherwise.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import numbers

from wce_mjx import blocks


class ConfigError(ValueError):
    """A configuration value is invalid; the message names the field."""


def _check(cond: bool, field: str, msg: str) -> None:
    if not cond:
        raise ConfigError(f"{field}: {msg}")


@dataclasses.dataclass(frozen=True)
class CameraConfig:
    """The overhead RGB-D camera (a pinhole looking straight down at the table centre)."""

    image_size: int = 128  # pixels, square (paper: 128 x 128)
    height: float = 1.0  # camera height above the table, m
    fovy_deg: float = 40.0  # full vertical (= horizontal) field of view, degrees
    depth_range: float = 0.15  # heights 0 .. depth_range above the table map to depth 0 .. 255

    @property
    def pixel_m(self) -> float:
        """Metres of the table plane per pixel."""
        return 2.0 * self.height * math.tan(math.radians(self.fovy_deg) / 2.0) / self.image_size

    def validate(self, prefix: str = "camera") -> None:
        _check(self.image_size >= 8, f"{prefix}.image_size", f"must be >= 8, got {self.image_size}")
        _check(self.height > 0.2, f"{prefix}.height", f"must be > 0.2 m, got {self.height}")
        _check(0 < self.fovy_deg < 170, f"{prefix}.fovy_deg",
               f"must be in (0, 170), got {self.fovy_deg}")
        _check(self.depth_range > 0, f"{prefix}.depth_range",
               f"must be > 0, got {self.depth_range}")


IMPLS = ("jax", "warp", "native")  # EnvConfig.impl
WARP_GRAPHS = ("auto", "jax", "warp", "warp_staged", "none")  # EnvConfig.warp_graph


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """The grasp world: workspace, episode timing and success criterion."""

    workspace_half: float = 0.15  # block COM and grasp x, y lie in [-0.15, 0.15] (30 x 30 cm)
    dt: float = 0.004  # physics time step, s
    t_descend: float = 0.25  # s, gripper moves down from above the tallest block
    t_close: float = 0.25  # s, fingers close on a ramped target
    t_lift: float = 0.3  # s
    t_hold: float = 0.1  # s
    lift_height: float = 0.15  # m the gripper rises during the lift phase
    success_rise: float = 0.075  # m the block's COM must have risen at the end of the hold
    grip_force: float = 15.0  # N, force limit of each finger actuator
    solver_iterations: int = 4  # Newton iterations per step
    ls_iterations: int = 6
    # MJX only: the solver gets at most this many contacts per world (the deepest ones; the
    # scene has 72 candidates, at most ~44 touch at once); -1 keeps all. Native MuJoCo ignores it.
    max_contact_points: int = -1
    # which physics simulates the grasp (wce_mjx/physics/): "jax" (MJX's JAX implementation),
    # "warp" (MuJoCo Warp through MJX; needs the `warp` extra, docs/warp.md) or "native" (C
    # MuJoCo on the host's CPU cores through a JAX callback; docs/gpu.md)
    impl: str = "jax"
    # impl="warp" only: contacts per world. A call of W worlds gets naconmax = W x this contacts
    # (one pool that all its worlds share) and njmax = 4 x this constraint rows per world (a
    # pyramidal condim-3 contact is 4 rows). Grasps touch at most ~40 (docs/warp.md).
    warp_contacts: int = 64
    # impl="warp" only: who captures the CUDA graph of MuJoCo Warp's FFI calls
    # (warp.JaxCallableGraphMode): "auto" (MJX's choice: "jax" on a CPU, "warp" on a GPU),
    # "jax", "warp", "warp_staged" (these two need a GPU) or "none" (no graph).
    warp_graph: str = "auto"
    # the object set (wce_mjx.blocks; docs/objects.md): a set file, relative to the working
    # directory or the repo root; "" = the paper's 18 blocks (assets/blocks.json)
    objects: str = ""
    camera: CameraConfig = CameraConfig()

    def with_impl(self, impl: str) -> EnvConfig:
        """The same world simulated by physics `impl` (MJX's max_contact_points dropped for C
        MuJoCo, which keeps every contact)."""
        mcp = -1 if impl == "native" else self.max_contact_points
        return dataclasses.replace(self, impl=impl, max_contact_points=mcp)

    def action_scale(self) -> tuple[float, float, float]:
        """Action [-1, 1]^3 -> gripper pose (x m, y m, yaw rad): multiply by these."""
        return (self.workspace_half, self.workspace_half, math.pi / 2)

    def validate(self, prefix: str = "env") -> None:
        _check(0 < self.workspace_half <= 0.3, f"{prefix}.workspace_half",
               f"must be in (0, 0.3] m, got {self.workspace_half}")
        _check(0 < self.dt <= 0.01, f"{prefix}.dt", f"must be in (0, 0.01] s, got {self.dt}")
        for name in ("t_descend", "t_close", "t_lift", "t_hold"):
            v = getattr(self, name)
            _check(v > 0 and v >= self.dt, f"{prefix}.{name}", f"must be >= dt > 0, got {v}")
        _check(self.lift_height > 0, f"{prefix}.lift_height",
               f"must be > 0, got {self.lift_height}")
        _check(0 < self.success_rise <= self.lift_height, f"{prefix}.success_rise",
               f"must be in (0, lift_height={self.lift_height}], got {self.success_rise}")
        _check(self.grip_force > 0, f"{prefix}.grip_force", f"must be > 0, got {self.grip_force}")
        _check(self.solver_iterations >= 1, f"{prefix}.solver_iterations", "must be >= 1")
        _check(self.ls_iterations >= 1, f"{prefix}.ls_iterations", "must be >= 1")
        _check(self.max_contact_points == -1 or self.max_contact_points >= 1,
               f"{prefix}.max_contact_points",
               f"must be -1 (all) or >= 1, got {self.max_contact_points}")
        _check(self.impl in IMPLS, f"{prefix}.impl", f"must be one of {IMPLS}, got {self.impl!r}")
        _check(self.warp_contacts >= 1, f"{prefix}.warp_contacts",
               f"must be >= 1, got {self.warp_contacts}")
        _check(self.warp_graph in WARP_GRAPHS, f"{prefix}.warp_graph",
               f"must be one of {WARP_GRAPHS}, got {self.warp_graph!r}")
        if self.impl == "warp":
            _check(self.max_contact_points == -1, f"{prefix}.max_contact_points",
                   "MuJoCo Warp ignores it: keep -1 with impl=warp")
            _check(importlib.util.find_spec("warp") is not None, f"{prefix}.impl",
                   "'warp' needs MuJoCo Warp: pip install 'wce_mjx[warp]' (warp-lang==1.18.0)")
        if self.impl == "native":
            _check(self.max_contact_points == -1, f"{prefix}.max_contact_points",
                   "C MuJoCo ignores it: keep -1 with impl=native")
        self.camera.validate(f"{prefix}.camera")
        _check(isinstance(self.objects, str), f"{prefix}.objects",
               f"must be a file name (\"\" = the catalog), got {self.objects!r}")
        try:
            blocks.load(self.objects)
        except blocks.ObjectSetError as e:
            raise ConfigError(f"{prefix}.objects: {e}") from None


CRITICS = ("paper", "glimpse", "fmap")  # NetworkConfig.critic
ACTORS = ("paper", "coord", "spatial")  # NetworkConfig.actor


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
    """Actor and critic: 4 conv layers (32 channels, stride 2, kernels 7, 5, 5, 3), FC 300, 200.

    The critic's default input is not the paper's (docs/choices.md: the paper's critic ranks
    held-out grasps at chance here); `critic="paper"` is the paper's network exactly.
    """

    channels: tuple[int, ...] = (32, 32, 32, 32)
    kernels: tuple[int, ...] = (7, 5, 5, 3)
    stride: int = 2
    hidden: tuple[int, ...] = (300, 200)
    # the critic's input (docs/choices.md): "paper" = the conv trunk on the whole image, the
    # action joined after it; "glimpse" = the same conv stack and FC layers on a crop of the
    # image centred on the grasp and turned with it (what lies between the fingers); "fmap" =
    # a conv feature map once per state, FC layers on a turned patch of it at the grasp
    critic: str = "glimpse"
    # the actor's input: "paper"; "coord": two more input channels, the (x, y) action
    # coordinates of the table point under each pixel (CoordConv); "spatial": a spatial
    # softmax over a fully convolutional map (fmap_strides), each channel read out as where
    # its feature is, in action coordinates (Levine et al., 2016)
    actor: str = "paper"
    # the actor's conv trunk ("paper" and "coord"): its stride per conv layer; () = `stride`
    # for every layer (the paper). At 32 px, 2,2,1,1 gives the 8 x 8 map that the paper's
    # strides give a 128 px image (the paper's strides leave 2 x 2 at 32 px).
    actor_strides: tuple[int, ...] = ()
    crop_m: float = 0.24  # glimpse / fmap: side of the square around the grasp, m
    crop_px: int = 40  # glimpse: samples per side (40 ~ the 128 px image's own resolution)
    crop_z: float = 0.05  # height of the plane the crop is projected from (block tops), m
    # fmap critic / spatial actor: the stride of each conv of their fully convolutional trunk
    fmap_strides: tuple[int, ...] = (1, 2, 1, 1)
    patch_px: int = 7  # fmap: samples per side of the patch of the feature map
    compute_dtype: str = "float32"  # "float32" or "bfloat16" (params stay float32)
    # how the conv layers' gradients are built: "explicit" writes both as canonical
    # convolutions (wce_mjx.layers.conv_same); "xla" leaves them to autodiff, whose
    # weight-gradient convolutions XLA:CPU runs ~8x slower inside lax.scan/while loops
    # (jax-ml/jax#12868), i.e. inside every training chunk. Same values either way.
    conv_grad: str = "explicit"
    # K critics (not in the paper: 1): independently initialised members of the chosen critic,
    # their parameters stacked on a leading [K] axis, trained on the same minibatches (each
    # member on its own `ddpg.critic_bootstrap` share of it); Q is their mean, and a search
    # can score mean - kappa * std over them (`SearchConfig.kappa`, approach DDPG-WCE-LCB)
    critic_ensemble: int = 1

    def validate(self, prefix: str = "net") -> None:
        _check(len(self.channels) == len(self.kernels) and len(self.channels) >= 1,
               f"{prefix}.channels", "channels and kernels must be non-empty and of equal length")
        _check(all(c > 0 for c in self.channels), f"{prefix}.channels", "must be positive")
        _check(all(k > 0 for k in self.kernels), f"{prefix}.kernels", "must be positive")
        _check(self.stride >= 1, f"{prefix}.stride", f"must be >= 1, got {self.stride}")
        _check(all(h > 0 for h in self.hidden), f"{prefix}.hidden", "must be positive")
        _check(self.compute_dtype in ("float32", "bfloat16"), f"{prefix}.compute_dtype",
               f"must be 'float32' or 'bfloat16', got {self.compute_dtype!r}")
        _check(self.conv_grad in ("explicit", "xla"), f"{prefix}.conv_grad",
               f"must be 'explicit' or 'xla', got {self.conv_grad!r}")
        _check(self.critic in CRITICS, f"{prefix}.critic",
               f"must be one of {', '.join(CRITICS)}, got {self.critic!r}")
        _check(self.actor in ACTORS, f"{prefix}.actor",
               f"must be one of {', '.join(ACTORS)}, got {self.actor!r}")
        _check(self.crop_m > 0 and math.isfinite(self.crop_m), f"{prefix}.crop_m",
               f"must be > 0 m, got {self.crop_m}")
        _check(self.crop_px >= 2, f"{prefix}.crop_px", f"must be >= 2, got {self.crop_px}")
        _check(self.crop_z >= 0 and math.isfinite(self.crop_z), f"{prefix}.crop_z",
               f"must be >= 0 m, got {self.crop_z}")
        _check((self.critic != "fmap" and self.actor != "spatial")
               or (len(self.fmap_strides) == len(self.channels)
                   and all(s >= 1 for s in self.fmap_strides)),
               f"{prefix}.fmap_strides",
               f"must be one stride >= 1 per conv layer ({len(self.channels)}), "
               f"got {self.fmap_strides}")
        _check(self.patch_px >= 1, f"{prefix}.patch_px", f"must be >= 1, got {self.patch_px}")
        _check(isinstance(self.critic_ensemble, int) and 1 <= self.critic_ensemble <= 32,
               f"{prefix}.critic_ensemble",
               f"must be an int in 1..32, got {self.critic_ensemble!r}")
        _check(not self.actor_strides or (len(self.actor_strides) == len(self.channels)
                                          and all(s >= 1 for s in self.actor_strides)),
               f"{prefix}.actor_strides",
               f"must be empty (stride for every layer) or one stride >= 1 per conv layer "
               f"({len(self.channels)}), got {self.actor_strides}")
        _check(not self.actor_strides or self.actor in ("paper", "coord"),
               f"{prefix}.actor_strides", f"applies to the paper and coord actors, not "
               f"{self.actor!r} (whose trunk takes fmap_strides)")


@dataclasses.dataclass(frozen=True)
class SearchConfig:
    """Algorithm 1 (CE / WCE over the critic). Defaults: the paper's DDPG-WCE."""

    iterations: int = 3  # R
    population: int = 64  # N samples per iteration (plus the current mean)
    elites: int = 6  # M
    init_var: float = 0.09  # initial sigma^2 (per action dimension)
    temperature: float = 0.2  # T of w = exp(Q / T)
    actor_init: bool = True  # start from the actor's action (else from 0)
    weighted: bool = True  # weighted elite statistics (else equal weights)
    record_best: bool = True  # return the best action seen (else the last elite mean)
    var_floor: float = 1e-6  # sigma^2 is floored at this after every update
    # not in the paper (0 = the paper's search): with an ensemble critic, every sample is
    # scored by mean - kappa * std of its members' Q (a lower confidence bound); with one
    # critic std is 0
    kappa: float = 0.0
    # not in the paper (0 = off): keep the start (the actor's action) unless the searched
    # action's mean - anchor_kappa * std beats the start's (the search must be confidently
    # better than the actor)
    anchor_kappa: float = 0.0

    def validate(self, prefix: str = "search") -> None:
        for name in ("iterations", "population", "elites"):
            v = getattr(self, name)
            _check(isinstance(v, numbers.Integral) and not isinstance(v, bool), f"{prefix}.{name}",
                   f"must be an int, got {v!r}")
        for name in ("actor_init", "weighted", "record_best"):
            v = getattr(self, name)
            _check(isinstance(v, bool), f"{prefix}.{name}", f"must be a bool, got {v!r}")
        _check(self.iterations >= 1, f"{prefix}.iterations", f"must be >= 1, got {self.iterations}")
        _check(self.population >= 1, f"{prefix}.population", f"must be >= 1, got {self.population}")
        _check(1 <= self.elites <= self.population + 1, f"{prefix}.elites",
               f"must be in [1, population + 1 = {self.population + 1}], got {self.elites}")
        _check(self.init_var > 0 and math.isfinite(self.init_var), f"{prefix}.init_var",
               f"must be > 0, got {self.init_var}")
        _check(self.temperature > 0, f"{prefix}.temperature",
               f"must be > 0, got {self.temperature}")
        _check(self.var_floor >= 0 and math.isfinite(self.var_floor), f"{prefix}.var_floor",
               f"must be finite and >= 0, got {self.var_floor}")
        for name in ("kappa", "anchor_kappa"):
            v = getattr(self, name)
            _check(v >= 0 and math.isfinite(v), f"{prefix}.{name}",
                   f"must be finite and >= 0, got {v}")


@dataclasses.dataclass(frozen=True)
class DDPGConfig:
    """DDPG with prioritized replay and the paper's exploration schedule (section IV-A)."""

    iterations: int = 50_000  # updates; one new transition per iteration on average
    batch_size: int = 256
    buffer_size: int = 1024
    prefill: int = 512  # uniform-random transitions in the buffer before training starts
    # worlds collecting in parallel, every num_envs iterations (1 = paper; docs/choices.md says
    # why 200)
    num_envs: int = 200
    actor_lr: float = 1e-3
    critic_lr: float = 1e-3
    l2: float = 1e-4  # L2 regularisation coefficient (added to the gradient, as Adam + L2)
    gamma: float = 0.99  # discount; unused by one-step tasks (grasping: target = reward)
    tau: float = 0.005  # soft target-network update rate
    per_alpha: float = 0.7
    per_beta_start: float = 0.4
    per_beta_iters: int = 20_000  # beta rises linearly to 1.0 over these iterations
    per_eps: float = 1e-3  # priority = |TD error| + per_eps
    # share of each minibatch drawn from the stored successes (reward > 0), by prioritized
    # replay restricted to them; 0 = the paper (not in the paper; docs/results.md)
    positive_share: float = 0.0
    eps_start: float = 1.0  # probability of exploring
    eps_end: float = 0.05
    eps_iters: int = 20_000
    sigma_start: float = 0.5  # std of the Gaussian around the actor's action (action units)
    sigma_end: float = 0.015
    sigma_iters: int = 20_000
    # what the actor ascends: "logit" (the critic's logit) or "probability" (Q = its sigmoid,
    # plain DDPG). Same maximiser; the probability's gradient vanishes (~Q) where Q ~ 0, which
    # is where a poor actor's grasps are (docs/choices.md). A value critic has no sigmoid:
    # its actor ascends the value either way.
    actor_objective: str = "logit"
    # coefficient of mean(u^2) added to the actor's loss, u the actor's output before its
    # tanh (0 = plain DDPG). A saturated tanh passes no gradient, so an actor pushed into a
    # corner of the action box cannot come back even once the critic learns the corner fails;
    # this keeps |u| small unless the critic's gradient outweighs it (docs/choices.md).
    actor_preact_l2: float = 0.01
    # Search inside training (the paper's future work; "off" is the paper):
    # "explore": collected actions are WCE's action over the current critic, started from the
    #            actor's action, with the eps-Gaussian exploration on top;
    # "distill": the actor's loss adds distill_weight * |actor(s) - WCE(s)|^2 on replay states;
    # "both":    the two together.
    search_in_training: str = "off"
    distill_weight: float = 1.0
    train_search: SearchConfig = SearchConfig()  # the search used inside training (DDPG-WCE)
    # Shift augmentation that respects the action (`wce_mjx.augment`; not in the paper, whose
    # value is 0 = off): each sampled replay image moved by up to this many metres per axis
    # (rounded to whole pixels; the block kept in the workspace), for the actor's loss (the
    # actor and critic see the moved image), and separately for the critic's loss (the
    # stored action moved by the same metres, the reward kept). The actor's 8 cm is the CPU
    # learning check's winner (docs/results.md); tasks without an image need 0.
    actor_shift_m: float = 0.08
    critic_shift_m: float = 0.0
    # with net.critic_ensemble K > 1: the chance that a member trains on a minibatch sample
    # (a fresh Bernoulli mask per member and update; 1 = every member on every sample, the
    # members then differ by their initialisation alone)
    critic_bootstrap: float = 1.0

    def validate(self, prefix: str = "ddpg") -> None:
        _check(self.actor_objective in ("logit", "probability"), f"{prefix}.actor_objective",
               f"must be 'logit' or 'probability', got {self.actor_objective!r}")
        _check(self.search_in_training in ("off", "explore", "distill", "both"),
               f"{prefix}.search_in_training",
               f"must be off, explore, distill or both, got {self.search_in_training!r}")
        _check(self.actor_preact_l2 >= 0 and math.isfinite(self.actor_preact_l2),
               f"{prefix}.actor_preact_l2",
               f"must be finite and >= 0, got {self.actor_preact_l2}")
        _check(self.distill_weight >= 0 and math.isfinite(self.distill_weight),
               f"{prefix}.distill_weight", f"must be finite and >= 0, got {self.distill_weight}")
        self.train_search.validate(f"{prefix}.train_search")
        _check(0 < self.critic_bootstrap <= 1, f"{prefix}.critic_bootstrap",
               f"must be in (0, 1], got {self.critic_bootstrap}")
        for name in ("actor_shift_m", "critic_shift_m"):
            v = getattr(self, name)
            _check(v >= 0 and math.isfinite(v), f"{prefix}.{name}",
                   f"must be finite and >= 0 (metres), got {v}")
        for name in ("iterations", "batch_size", "buffer_size", "prefill", "num_envs",
                     "per_beta_iters", "eps_iters", "sigma_iters"):
            v = getattr(self, name)
            _check(isinstance(v, int) and v > 0, f"{prefix}.{name}",
                   f"must be a positive integer, got {v!r}")
        for name in ("actor_lr", "critic_lr", "tau", "per_eps", "sigma_start", "sigma_end"):
            v = getattr(self, name)
            _check(v > 0 and math.isfinite(v), f"{prefix}.{name}", f"must be > 0, got {v}")
        _check(self.l2 >= 0, f"{prefix}.l2", f"must be >= 0, got {self.l2}")
        _check(0 <= self.gamma <= 1, f"{prefix}.gamma", f"must be in [0, 1], got {self.gamma}")
        _check(self.tau <= 1, f"{prefix}.tau", f"must be in (0, 1], got {self.tau}")
        _check(self.per_alpha >= 0, f"{prefix}.per_alpha", f"must be >= 0, got {self.per_alpha}")
        _check(0 <= self.positive_share < 1, f"{prefix}.positive_share",
               f"must be in [0, 1), got {self.positive_share}")
        _check(0 <= self.per_beta_start <= 1, f"{prefix}.per_beta_start",
               f"must be in [0, 1], got {self.per_beta_start}")
        for name in ("eps_start", "eps_end"):
            v = getattr(self, name)
            _check(0 <= v <= 1, f"{prefix}.{name}", f"must be in [0, 1], got {v}")
        _check(self.prefill <= self.buffer_size, f"{prefix}.prefill",
               f"prefill ({self.prefill}) must not exceed buffer_size ({self.buffer_size})")
        _check(self.batch_size <= self.buffer_size, f"{prefix}.batch_size",
               f"batch_size ({self.batch_size}) must not exceed buffer_size ({self.buffer_size})")
        _check(self.num_envs <= self.buffer_size, f"{prefix}.num_envs",
               f"num_envs ({self.num_envs}) must not exceed buffer_size ({self.buffer_size})")


@dataclasses.dataclass(frozen=True)
class SLConfig:
    """The supervised baseline: the actor's architecture regressed onto predefined grasps."""

    iterations: int = 50_000  # same as DDPG (paper)
    batch_size: int = 256  # same as DDPG (paper)
    lr: float = 1e-3
    l2: float = 1e-4

    def validate(self, prefix: str = "sl") -> None:
        _check(self.iterations > 0, f"{prefix}.iterations", f"must be > 0, got {self.iterations}")
        _check(self.batch_size > 0, f"{prefix}.batch_size", f"must be > 0, got {self.batch_size}")
        _check(self.lr > 0, f"{prefix}.lr", f"must be > 0, got {self.lr}")
        _check(self.l2 >= 0, f"{prefix}.l2", f"must be >= 0, got {self.l2}")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """`python -m wce_mjx.train`: DDPG (all seeds, one program) and the SL baseline."""

    preset: str = "paper"
    seed: int = 0  # seeds run are seed, seed + 1, ..., seed + seeds - 1
    seeds: int = 1
    # SL's seeds: seed, ..., seed + sl_seeds - 1, the first of DDPG's (0 = as many as DDPG).
    # The paper's SL is one baseline agent; `wce_mjx.reproduce` trains DDPG with 5 seeds, SL
    # with 1.
    sl_seeds: int = 0
    run_name: str = ""  # folder under experiments/runs/ ("" = preset + timestamp)
    chunk: int = 1_000  # iterations per compiled chunk (one lax.scan); logs once per chunk
    # seeds whose network updates run side by side with vmap (0 = all of them); the groups
    # run one after another inside the same compiled program (lax.map). The simulation is
    # batched over all seeds either way. vmap over parameters turns every convolution into a
    # grouped one, which may run slower per seed than one seed's: `python -m wce_mjx.lab.bench
    # train` measures both. Results agree either way (up to float rounding).
    seed_vmap: int = 0
    checkpoint_every: int = 5_000  # iterations; also at the end and on Ctrl-C
    train_sl: bool = True
    # progress evaluation during DDPG: every eval_every iterations (0 = never), the success of
    # the actor alone and of DDPG-WCE on eval_episodes held-out placements of each training
    # block (placements never used for training or for the final evaluation); logged as
    # phase "eval" in metrics.jsonl (sample-efficiency curves)
    eval_every: int = 0
    eval_episodes: int = 20
    # with eval_every: also the critic's ROC AUC on this many uniform random grasps of the
    # training blocks at other held-out placements (0 = off)
    eval_auc_grasps: int = 0
    # the physics the progress evaluations simulate their grasps in (EnvConfig.impl; "" = the
    # world's own, env.impl). The `cpu` preset's is "native", at a 20th of MJX's CPU time: the
    # evaluations do not feed back into training, the critic's AUC and DDPG-WCE come out the
    # same, an MJX actor ~3 points lower on unseen blocks (docs/results.md)
    eval_physics: str = ""
    env: EnvConfig = EnvConfig()
    net: NetworkConfig = NetworkConfig()
    ddpg: DDPGConfig = DDPGConfig()
    sl: SLConfig = SLConfig()

    def phase_seeds(self, phase: str) -> int:
        """How many seeds phase "ddpg" or "sl" trains."""
        return self.sl_seeds or self.seeds if phase == "sl" else self.seeds

    def validate(self, prefix: str = "") -> None:
        p = (prefix + ".") if prefix else ""
        self.env.validate(f"{p}env")
        self.net.validate(f"{p}net")
        _check(self.net.crop_z < self.env.camera.height, f"{p}net.crop_z",
               f"must lie below the camera ({self.env.camera.height} m), got {self.net.crop_z}")
        self.ddpg.validate(f"{p}ddpg")
        self.sl.validate(f"{p}sl")
        _check(self.seeds >= 1, f"{p}seeds", f"must be >= 1, got {self.seeds}")
        _check(self.seed >= 0, f"{p}seed", f"must be >= 0, got {self.seed}")
        _check(0 <= self.sl_seeds <= self.seeds, f"{p}sl_seeds",
               f"must be 0 (as many as seeds) or 1 .. seeds ({self.seeds}), got {self.sl_seeds}")
        _check(self.chunk >= 1, f"{p}chunk", f"must be >= 1, got {self.chunk}")
        _check(0 <= self.seed_vmap <= self.seeds and (self.seed_vmap == 0
                                                      or self.seeds % self.seed_vmap == 0),
               f"{p}seed_vmap", f"must be 0 (all) or a divisor of seeds ({self.seeds}), "
               f"got {self.seed_vmap}")
        _check(self.chunk % self.ddpg.num_envs == 0, f"{p}chunk",
               f"must be a multiple of ddpg.num_envs ({self.ddpg.num_envs}), got {self.chunk}")
        _check(self.ddpg.iterations % self.chunk == 0, f"{p}ddpg.iterations",
               f"must be a multiple of chunk ({self.chunk}), got {self.ddpg.iterations}")
        _check(self.checkpoint_every >= 1 and self.checkpoint_every % self.chunk == 0,
               f"{p}checkpoint_every",
               f"must be a positive multiple of chunk ({self.chunk}), got {self.checkpoint_every}")
        _check(self.eval_every >= 0 and self.eval_every % self.chunk == 0, f"{p}eval_every",
               f"must be 0 or a positive multiple of chunk ({self.chunk}), got {self.eval_every}")
        _check(self.eval_episodes >= 1, f"{p}eval_episodes",
               f"must be >= 1, got {self.eval_episodes}")
        _check(self.eval_auc_grasps >= 0, f"{p}eval_auc_grasps",
               f"must be >= 0, got {self.eval_auc_grasps}")
        _check(self.eval_physics in ("", *IMPLS), f"{p}eval_physics",
               f"must be '' (the world's own) or one of {IMPLS}, got {self.eval_physics!r}")
        for name in ("actor_shift_m", "critic_shift_m"):
            v = getattr(self.ddpg, name)
            px = self.env.camera.pixel_m
            _check(v == 0 or round(v / px) >= 1, f"{p}ddpg.{name}",
                   f"must be 0 or at least half a pixel ({px / 2:.4f} m at this camera), got {v}")
        _check(self.sl.iterations % self.chunk == 0, f"{p}sl.iterations",
               f"must be a multiple of chunk ({self.chunk}), got {self.sl.iterations}")
        objects = blocks.load(self.env.objects)
        _check(bool(objects.train_ids), f"{p}env.objects",
               f"{objects.path.name} has no training objects (split \"train\")")
        if self.train_sl:
            bare = [b.name for b in objects.blocks if b.split == "train" and not b.grasps]
            _check(not bare, f"{p}train_sl", f"SL trains on predefined grasps and training "
                   f"objects {', '.join(bare)} of {objects.path.name} have none (add "
                   f"\"grasps\", or --train_sl false)")


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    """`python -m wce_mjx.evaluate` / `wce_mjx.ablate`: episodes per block, placements, search."""

    episodes: int = 100  # per block (paper: 100)
    placement_seed: int = 2024  # block placements: the same for every approach and seed
    search_seed: int = 7  # search noise: the same for every approach and seed
    search_chunk: int = 2048  # states per search call (bounds device memory)
    grasp_chunk: int = 16_384  # worlds per grasp call
    search: SearchConfig = SearchConfig()  # R, N, M, sigma^2, T shared by CE / DDPG-CE / WCE
    # approach DDPG-WCE-LCB (not in the paper; its own row): DDPG-WCE scoring samples by
    # mean - lcb_kappa * std over an ensemble critic's members, and keeping the actor's action
    # unless the searched one's mean - lcb_anchor * std beats it (0 = no such gate)
    lcb_kappa: float = 1.0
    lcb_anchor: float = 0.0

    def validate(self, prefix: str = "") -> None:
        p = (prefix + ".") if prefix else ""
        _check(self.episodes >= 1, f"{p}episodes", f"must be >= 1, got {self.episodes}")
        _check(self.search_chunk >= 1, f"{p}search_chunk", "must be >= 1")
        _check(self.grasp_chunk >= 1, f"{p}grasp_chunk", "must be >= 1")
        self.search.validate(f"{p}search")
        for name in ("lcb_kappa", "lcb_anchor"):
            v = getattr(self, name)
            _check(v >= 0 and math.isfinite(v), f"{p}{name}", f"must be finite and >= 0, got {v}")
