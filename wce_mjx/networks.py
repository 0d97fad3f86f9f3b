"""Actor and critic networks by name, built from the flax modules of `wce_mjx.layers`, with
plain-pytree parameters.

Paper (section IV-A): 4 conv layers (32 channels, stride 2, kernels 7, 5, 5, 3), flatten,
FC 300, FC 200, then 3 outputs (actor) or 1 (critic); the critic's action joins the
flattened conv output. Each network has its own trunk (the paper does not share them).

Networks come by name: `ACTORS` and `CRITICS` map NetworkConfig.actor / .critic to
constructors registered with `@actor(name)` / `@critic(name)` (as Brax's `make_*_networks`):
keyword-only functions whose arguments are the NetworkConfig fields they read and any of
obs_shape, action_dim, dtype, env, returning `Parts` (trunk, head); `make_networks` builds the
chosen pair. A new network: such a function, and its name in config.ACTORS / CRITICS.

Every critic is split into `features(s)` (its trunk, run once per state) and
`q_from_features(h, a)` (its head), and the head again into `pre(h)` (once per state) and
`post(z, a)` (once per action), so a search over actions (`wce_mjx.search`) runs per
sampled action only what depends on the action. The critics (`NetworkConfig.critic`):
- "paper": features = the conv trunk on the whole image [F]; the head's first layer acts
  on [h; a] (`CriticHead`).
- "glimpse": features = the image itself; the head resamples a crop_px x crop_px square of
  crop_m metres centred on the grasp point and turned by the grasp yaw (`glimpse`, bilinear,
  differentiable in the action), then the paper's conv stack and FC layers on it
  (`GlimpseHead`). Q depends only on what lies between the fingers, as the physics does.
- "fmap": features = a conv feature map [H, W, C] (`MapTrunk`, strides fmap_strides); the
  head samples a turned patch_px x patch_px patch of it at the grasp, then FC (`PatchHead`).
The actor is the paper's (`actor="paper"`; `actor_strides` sets its trunk's stride per
layer, e.g. 2,2,1,1 keeps a 32 px image's 8 x 8 map, the map the paper's 128 px image
gives its actor), the paper's with two CoordConv channels
(`actor="coord"`: the action coordinates (x, y) of the table point under each pixel), or a
spatial-softmax actor (`actor="spatial"`: a fully convolutional map, each channel's expected
position in action coordinates, then the FC layers).

Critic output kinds:
- "probability" (grasping): the head returns a logit; Q = sigmoid(logit) is the predicted
  success probability in [0, 1], trained with binary cross-entropy against the TD target
  (the reward, in one-step episodes). BCE is the proper loss for a Bernoulli outcome and its
  gradient does not vanish when the sigmoid saturates, unlike squared error on sigmoid(logit).
- "value" (generic returns, e.g. Pendulum): Q = the head's output, trained with squared error.

Parameters: `{"trunk": ..., "head": ...}` dicts of arrays (the glimpse critic has no
"trunk"), so `jax.vmap` over a leading seed axis works on them directly.

An ensemble critic (`NetworkConfig.critic_ensemble` K > 1, not in the paper): K independently
initialised members of the chosen critic, their parameters stacked on a leading [K] axis.
`critic` is the members' mean Q and `critic_members` their Q [K, ...]; the split functions
(features, head_pre, q_from_pre, q_logit_from_features, q_from_features) then return a
leading [K] axis, one row per member (features without parameters, the glimpse critic's
image, are shared and have none). With K = 1 nothing is stacked and every function is the
single critic's.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
from collections.abc import Callable, Sequence
from typing import Any

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp

from wce_mjx.config import EnvConfig, NetworkConfig
from wce_mjx.layers import (
    ConvTrunk,
    CriticHead,
    FlatTrunk,
    GlimpseHead,
    ImageInput,
    KeypointTrunk,
    MapTrunk,
    MLPHead,
    PatchHead,
)

Params = Any  # a pytree of arrays


def _one_program(method: Callable[..., Any]) -> Callable[..., Any]:
    """A Networks method as one jitted program (the networks static): called eagerly (tests,
    figures, a CLI's single call) it compiles once instead of op by op; inside a jitted
    caller it is inlined."""
    return functools.partial(jax.jit, static_argnums=0)(method)


@dataclasses.dataclass(frozen=True)
class Networks:
    """The actor and critic as pure functions of (params, inputs).

    actor(params, obs[..., *obs_shape]) -> action float32[..., action_dim] in [-1, 1]
    features(params, obs) -> h [..., *feature_shape]        (critic trunk, once per state)
    q_logit_from_features(params, h, a) -> float32[...]  (critic head, before the output map)
    q_from_features(params, h, a) -> float32[...]        (probability or value)
    critic(params, obs, a) -> float32[...]
    head_pre(params, h) -> z; q_from_pre(params, z, a) -> q: the head split where the action
    enters, q_from_pre(p, head_pre(p, h), a) == q_from_features(p, h, a); one state's z
    serves K actions a [K, d].
    """

    config: NetworkConfig
    obs_shape: tuple[int, ...]
    action_dim: int
    critic_output: str  # "probability" | "value"
    trunk: nn.Module  # the actor's
    actor_head: nn.Module
    critic_trunk: nn.Module
    critic_head: nn.Module  # with methods pre(h) and post(z, a)
    feature_ndim: int = 1  # trailing axes of one state's features (1: [F]; 3: image or map)
    ensemble: int = 1  # K critic members (NetworkConfig.critic_ensemble), stacked if K > 1

    @_one_program
    def init(self, key: chex.PRNGKey) -> tuple[Params, Params]:
        """Fresh (actor_params, critic_params) for one agent (an ensemble's members from
        K splits of the critic's keys)."""
        ka, kb, kc, kd = jax.random.split(key, 4)
        obs = jnp.zeros((1, *self.obs_shape), jnp.uint8 if len(self.obs_shape) == 3
                        else jnp.float32)
        actor_trunk = self.trunk.init(ka, obs)
        h_actor = self.trunk.apply(actor_trunk, obs)
        actor = {"trunk": actor_trunk, "head": self.actor_head.init(kb, h_actor)}

        def one_critic(kc: chex.PRNGKey, kd: chex.PRNGKey) -> Params:
            critic_trunk = self.critic_trunk.init(kc, obs)
            h = self.critic_trunk.apply(critic_trunk, obs)
            a = jnp.zeros((1, self.action_dim), jnp.float32)
            critic = {"head": self.critic_head.init(kd, h, a)}
            if jax.tree_util.tree_leaves(critic_trunk):  # the glimpse critic has no trunk
                critic = {"trunk": critic_trunk, **critic}
            return critic

        if self.ensemble == 1:
            return actor, one_critic(kc, kd)
        return actor, jax.vmap(one_critic)(jax.random.split(kc, self.ensemble),
                                           jax.random.split(kd, self.ensemble))

    def _members(self, fn: Callable[..., jax.Array], params: Params, *args: jax.Array,
                 mapped: tuple[bool, ...]) -> jax.Array:
        """fn(params, *args) for one critic; for an ensemble, vmapped over the members'
        params and the args marked `mapped` (those with a leading member axis)."""
        if self.ensemble == 1:
            return fn(params, *args)
        return jax.vmap(fn, in_axes=(0, *(0 if m else None for m in mapped)))(params, *args)

    def member_features(self, params: Params) -> bool:
        """Whether an ensemble's features carry a member axis (its trunk has parameters)."""
        return self.ensemble > 1 and "trunk" in params

    def check_params(self, params: Params, which: str) -> None:
        """ValueError naming `which` ('actor_params'/'critic_params') unless `params` has the
        structure and shapes these networks make (checked by abstract evaluation, no compile)."""
        want = abstract_params(self)[0 if which.startswith("actor") else 1]
        ok = jax.tree_util.tree_structure(want) == jax.tree_util.tree_structure(params) and all(
            tuple(jnp.shape(g)) == w.shape for g, w in zip(
                jax.tree_util.tree_leaves(params), jax.tree_util.tree_leaves(want), strict=True))
        if not ok:
            raise ValueError(f"{which}: does not match these networks' parameters "
                             f"(obs {self.obs_shape}, action {self.action_dim}, "
                             f"critic {self.config.critic!r}, actor {self.config.actor!r})")

    def actor_preactivation(self, params: Params, obs: jax.Array) -> jax.Array:
        """The actor's output before its tanh, [B, action_dim] (unbounded)."""
        h = self.trunk.apply(params["trunk"], obs)
        return self.actor_head.apply(params["head"], h)

    @_one_program
    def actor(self, params: Params, obs: jax.Array) -> jax.Array:
        """Actions [B, action_dim] in [-1, 1] (tanh of the preactivation)."""
        return jnp.tanh(self.actor_preactivation(params, obs))

    def features(self, params: Params, obs: jax.Array) -> jax.Array:
        if self.member_features(params):
            return jax.vmap(lambda p: self.critic_trunk.apply(p["trunk"], obs))(params)
        return self.critic_trunk.apply(params.get("trunk", {}), obs)

    def q_logit_from_features(self, params: Params, h: jax.Array, a: jax.Array) -> jax.Array:
        def one(p: Params, h: jax.Array) -> jax.Array:
            chex.assert_equal(h.shape[:h.ndim - self.feature_ndim], a.shape[:-1])
            return self.critic_head.apply(p["head"], h, a)[..., 0]
        return self._members(one, params, h, mapped=(self.member_features(params),))

    def output(self, logit: jax.Array) -> jax.Array:
        """Map the head's raw output to Q (sigmoid for probabilities, identity for values)."""
        return jax.nn.sigmoid(logit) if self.critic_output == "probability" else logit

    def q_from_features(self, params: Params, h: jax.Array, a: jax.Array) -> jax.Array:
        return self.output(self.q_logit_from_features(params, h, a))

    @_one_program
    def critic_members(self, params: Params, obs: jax.Array, a: jax.Array) -> jax.Array:
        """Q of every member, [K, ...] (K = 1 for a single critic)."""
        q = self.q_from_features(params, self.features(params, obs), a)
        return q[None] if self.ensemble == 1 else q

    @_one_program
    def critic(self, params: Params, obs: jax.Array, a: jax.Array) -> jax.Array:
        """Q [...]: the critic's, or an ensemble's mean over its members."""
        q = self.q_from_features(params, self.features(params, obs), a)
        return q if self.ensemble == 1 else jnp.mean(q, axis=0)

    def head_pre(self, params: Params, h: jax.Array) -> jax.Array:
        def one(p: Params, h: jax.Array) -> jax.Array:
            return self.critic_head.apply(p["head"], h, method=type(self.critic_head).pre)
        return self._members(one, params, h, mapped=(self.member_features(params),))

    def q_from_pre(self, params: Params, z: jax.Array, a: jax.Array) -> jax.Array:
        """z broadcasts against a [..., d] (one state's z for K actions); an ensemble's z has
        its member axis first (`head_pre`)."""
        def one(p: Params, z: jax.Array) -> jax.Array:
            logit = self.critic_head.apply(p["head"], z, a, method=type(self.critic_head).post)
            return self.output(logit[..., 0])
        return self._members(one, params, z, mapped=(True,))

    def q_per_state(self, params: Params, obs: jax.Array, actions: jax.Array) -> jax.Array:
        """Q [B, K'] of states obs [B, ...] at their own actions [B, K', d], as the search
        evaluates them (trunk and head_pre once per state, the rest per action); an
        ensemble's members averaged."""
        z = self.head_pre(params, self.features(params, obs))
        if self.ensemble == 1:
            return jax.vmap(lambda zi, ai: self.q_from_pre(params, zi, ai))(z, actions)
        return jax.vmap(lambda zi, ai: jnp.mean(self.q_from_pre(params, zi, ai), axis=0))(
            jnp.moveaxis(z, 0, 1), actions)


@functools.lru_cache(maxsize=64)
def abstract_params(nets: Networks) -> tuple[Any, Any]:
    """Shapes of one agent's (actor, critic) params, jax.ShapeDtypeStruct pytrees, by abstract
    evaluation of `Networks.init` (nothing runs; cached per Networks)."""
    return jax.eval_shape(nets.init, jax.random.PRNGKey(0))


# ----------------------------------------------------------------------------- by name
@dataclasses.dataclass(frozen=True)
class Parts:
    """What an actor or critic constructor returns: its trunk (features of a state, once per
    state) and its head (an actor's: features -> action preactivation; a critic's: with
    methods pre(h) and post(z, a)); feature_ndim = trailing axes of one state's features."""

    trunk: nn.Module
    head: nn.Module
    feature_ndim: int = 1


ACTORS: dict[str, Callable[..., Parts]] = {}  # NetworkConfig.actor -> constructor
CRITICS: dict[str, Callable[..., Parts]] = {}  # NetworkConfig.critic -> constructor
# what a constructor may ask for besides NetworkConfig's fields (make_networks supplies them)
CONTEXT = ("obs_shape", "action_dim", "dtype", "env")


def _register(table: dict[str, Callable[..., Parts]], name: str):
    def add(fn: Callable[..., Parts]) -> Callable[..., Parts]:
        known = {f.name for f in dataclasses.fields(NetworkConfig)} | set(CONTEXT)
        params = inspect.signature(fn).parameters.values()
        bad = [p.name for p in params if p.kind is not p.KEYWORD_ONLY or p.name not in known]
        if bad:
            raise TypeError(f"{fn.__name__}: every argument must be keyword-only and a "
                            f"NetworkConfig field or one of {CONTEXT}, got {bad}")
        table[name] = fn
        return fn
    return add


def actor(name: str):
    """Register an actor constructor under NetworkConfig.actor = name (also add the name to
    config.ACTORS, which validates configs before anything is built)."""
    return _register(ACTORS, name)


def critic(name: str):
    """Register a critic constructor under NetworkConfig.critic = name (and config.CRITICS)."""
    return _register(CRITICS, name)


def _per_layer(stride: int, strides: Sequence[int], channels: Sequence[int]) -> tuple[int, ...]:
    """Strides of each conv layer: `strides` if given, else `stride` for every layer."""
    return tuple(strides) or (int(stride),) * len(channels)


@actor("paper")
def paper_actor(*, obs_shape: tuple[int, ...], action_dim: int, channels: Sequence[int],
                kernels: Sequence[int], stride: int, actor_strides: Sequence[int],
                hidden: Sequence[int], dtype: Any, conv_grad: str) -> Parts:
    """The paper's actor: conv trunk (strides `actor_strides`, () = `stride` per layer), FC
    hidden..., action_dim outputs; on vector observations [D] the FC layers alone."""
    if len(obs_shape) == 1:
        trunk: nn.Module = FlatTrunk()
    else:
        trunk = ConvTrunk(tuple(channels), tuple(kernels),
                          _per_layer(stride, actor_strides, channels), dtype, conv_grad)
    return Parts(trunk, MLPHead(tuple(hidden), action_dim, dtype))


@actor("coord")
def coord_actor(*, env: EnvConfig, action_dim: int, channels: Sequence[int],
                kernels: Sequence[int], stride: int, actor_strides: Sequence[int],
                hidden: Sequence[int], dtype: Any, conv_grad: str) -> Parts:
    """The paper's actor with two CoordConv input channels (`action_coords`)."""
    trunk = ConvTrunk(tuple(channels), tuple(kernels), _per_layer(stride, actor_strides, channels),
                      dtype, conv_grad, env)
    return Parts(trunk, MLPHead(tuple(hidden), action_dim, dtype))


@actor("spatial")
def spatial_actor(*, env: EnvConfig, action_dim: int, channels: Sequence[int],
                  kernels: Sequence[int], fmap_strides: Sequence[int], hidden: Sequence[int],
                  dtype: Any) -> Parts:
    """Spatial-softmax keypoints (`KeypointTrunk`, strides fmap_strides), then FC layers."""
    trunk = KeypointTrunk(env, tuple(channels), tuple(kernels), tuple(fmap_strides), dtype)
    return Parts(trunk, MLPHead(tuple(hidden), action_dim, dtype))


@critic("paper")
def paper_critic(*, obs_shape: tuple[int, ...], action_dim: int, channels: Sequence[int],
                 kernels: Sequence[int], stride: int, hidden: Sequence[int], dtype: Any,
                 conv_grad: str) -> Parts:
    """The paper's critic: conv trunk (`stride` per layer) on the whole image [F] (vector
    observations: as they are), the action joined at the first FC layer (`CriticHead`)."""
    if len(obs_shape) == 1:
        trunk: nn.Module = FlatTrunk()
    else:
        trunk = ConvTrunk(tuple(channels), tuple(kernels), _per_layer(stride, (), channels),
                          dtype, conv_grad)
    example = jnp.zeros((1, *obs_shape), jnp.uint8 if len(obs_shape) == 3 else jnp.float32)
    feature_dim = int(jax.eval_shape(lambda: trunk.init_with_output(
        jax.random.PRNGKey(0), example)[0]).shape[-1])
    return Parts(trunk, CriticHead(tuple(hidden), feature_dim, action_dim, dtype))


@critic("glimpse")
def glimpse_critic(*, env: EnvConfig, crop_px: int, crop_m: float, crop_z: float,
                   channels: Sequence[int], kernels: Sequence[int], stride: int,
                   hidden: Sequence[int], dtype: Any) -> Parts:
    """The image as features; the paper's conv stack and FC layers on the grasp's crop."""
    head = GlimpseHead(env, crop_px, crop_m, crop_z, tuple(channels), tuple(kernels), stride,
                       tuple(hidden), dtype)
    return Parts(ImageInput(), head, feature_ndim=3)


@critic("fmap")
def fmap_critic(*, env: EnvConfig, channels: Sequence[int], kernels: Sequence[int],
                fmap_strides: Sequence[int], patch_px: int, crop_m: float, crop_z: float,
                hidden: Sequence[int], dtype: Any) -> Parts:
    """A conv feature map once per state (`MapTrunk`); FC layers on its patch at the grasp."""
    trunk = MapTrunk(tuple(channels), tuple(kernels), tuple(fmap_strides), dtype)
    head = PatchHead(env, patch_px, crop_m, crop_z, math.prod(fmap_strides), tuple(hidden),
                     dtype)
    return Parts(trunk, head, feature_ndim=3)


def _build(kind: str, config: NetworkConfig, **context: Any) -> Parts:
    """The `kind` ("actor" / "critic") of `config`: its constructor called with the keywords
    it names, from `context` and `config`'s fields. A constructor that names `env` looks at
    an image through the env's camera: ValueError unless obs_shape is that camera's image
    (and, where it names crop_z, the crop plane lies below the camera)."""
    name = getattr(config, kind)
    table = ACTORS if kind == "actor" else CRITICS
    if name not in table:
        raise ValueError(f"net.{kind}: unknown {name!r} (known: {', '.join(table)})")
    fn = table[name]
    names = inspect.signature(fn).parameters
    if "env" in names:
        obs_shape, env = context["obs_shape"], context["env"]
        if len(obs_shape) != 3:
            raise ValueError(f"net.{kind} {name!r} looks at an image; obs_shape {obs_shape} "
                             "is not [S, S, C] (use 'paper')")
        if env is None:
            raise ValueError(f"net.{kind} {name!r}: need the env config (camera and action "
                             "scale) to place grasps in the image: pass env=")
        if env.camera.image_size != obs_shape[0]:
            raise ValueError(f"env.camera.image_size {env.camera.image_size} != obs_shape "
                             f"{obs_shape}")
        if "crop_z" in names and config.crop_z >= env.camera.height:
            raise ValueError(f"net.crop_z: must lie below the camera ({env.camera.height} m), "
                             f"got {config.crop_z}")
    return fn(**{n: context[n] if n in context else getattr(config, n) for n in names})


def make_networks(config: NetworkConfig, obs_shape: Sequence[int], action_dim: int,
                  critic_output: str = "probability", env: EnvConfig | None = None) -> Networks:
    """The actor ACTORS[config.actor] and the critic CRITICS[config.critic] for images
    [S, S, C] or vectors [D] (the paper's networks only). Networks that look through the
    camera (every one but the paper's) need `env` (the camera and the action scale) to know
    where a grasp lies in the image. `config` is trusted to be valid
    (`NetworkConfig.validate`)."""
    if critic_output not in ("probability", "value"):
        raise ValueError(f"critic_output must be 'probability' or 'value', got {critic_output!r}")
    if action_dim < 1:
        raise ValueError(f"action_dim must be >= 1, got {action_dim}")
    obs_shape = tuple(int(s) for s in obs_shape)
    if len(obs_shape) not in (1, 3):
        raise ValueError(f"obs_shape must be [S, S, C] or [D], got {obs_shape}")
    context = dict(obs_shape=obs_shape, action_dim=action_dim, env=env,
                   dtype=jnp.bfloat16 if config.compute_dtype == "bfloat16" else jnp.float32)
    crit = _build("critic", config, **context)
    act = _build("actor", config, **context)
    return Networks(config=config, obs_shape=obs_shape, action_dim=action_dim,
                    critic_output=critic_output, trunk=act.trunk, actor_head=act.head,
                    critic_trunk=crit.trunk, critic_head=crit.head,
                    feature_ndim=crit.feature_ndim, ensemble=config.critic_ensemble)


def param_count(params: Params) -> int:
    """Number of scalars in a parameter pytree."""
    return sum(int(x.size) for x in jax.tree_util.tree_leaves(params))
