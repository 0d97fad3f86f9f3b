"""DDPG (Lillicrap et al., 2016) with prioritized replay, as jitted pure functions.

Read top to bottom: schedules -> exploration -> losses -> one update -> one round (collect
`num_envs` transitions, then `num_envs` updates) -> a chunk of rounds under `lax.scan`.
The host (`wce_mjx.train`) only calls `make_trainer(...).chunk` in a loop, logs and saves.

The algorithm does not know about grasping: it talks to a `Task` (below), which owns the
worlds. `wce_mjx.task.GraspTask` is the grasp task (tests/pendulum.py: gymnax Pendulum-v1).

Choices where the paper is silent (docs/choices.md says why):
- Critic loss: binary cross-entropy on the critic's logit for a success-probability critic
  (`critic_output="probability"`), squared error for an unbounded value critic. Both are
  weighted by the prioritized-replay importance weights.
- The actor ascends the critic's *logit* (for probability critics) rather than the
  probability itself: same maximiser, but the gradient does not vanish where the sigmoid
  saturates near 0, which is where a fresh actor's grasps are.
- Adam with L2 regularisation: `optax.add_decayed_weights(l2)` before Adam, i.e. the
  gradient of (l2 / 2) * ||theta||^2 over all parameters is added to the loss gradient.
- TD target: y = r + discount * Q'(s', pi'(s')) with target networks (soft updates, tau);
  `discount = gamma * (1 - terminal)`. One-step tasks store no next observation, and the
  target is the reward. Probability targets are clipped to [0, 1].
- Search in training (`search_in_training`, the paper's future work; "off" is the paper and
  leaves the computation unchanged): "explore" collects WCE's action over the current critic
  (started from the actor's) with exploration on top; "distill" adds
  distill_weight * |actor(s) - WCE(s)|^2 to the actor's loss on the sampled replay states, WCE
  run over the just-updated critic from the actor's action; "both" does both.
- Shift augmentation (`actor_shift_m`, `critic_shift_m`; 0 = the paper, nothing traced):
  the critic's loss on the sampled batch moved by the task's `augment` (image and stored
  action together, reward kept), the actor's loss (and a distill target) on the batch's
  images moved by it, with independent shifts; TD targets and priorities as without.
- Exploration (paper): with probability eps, a ~ N(actor(s), sigma^2); if any
  non-periodic coordinate leaves [-1, 1] the whole action is redrawn uniformly; periodic
  coordinates (the grasp yaw) are wrapped instead, since yaw -1 and +1 are the same grasp.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any, Protocol

import chex
import flax.struct
import jax
import jax.numpy as jnp
import optax

from wce_mjx import replay as replay_lib
from wce_mjx import search
from wce_mjx.config import DDPGConfig
from wce_mjx.networks import Networks, Params
from wce_mjx.replay import Replay, Transition


class Task(Protocol):
    """What DDPG needs from an environment: batched, pure, jit-able.

    `carry` is the task's world state for `n` parallel worlds (any pytree).
    """

    obs_shape: tuple[int, ...]
    action_dim: int
    critic_output: str  # "probability" | "value"
    periodic_dims: tuple[int, ...]  # action coordinates that wrap around [-1, 1)

    def reset(self, key: chex.PRNGKey, n: int) -> Any: ...

    def observe(self, carry: Any) -> jax.Array: ...

    def step(self, carry: Any, obs: jax.Array, action: jax.Array,
             key: chex.PRNGKey) -> tuple[Any, Transition]: ...

    # optional, for DDPGConfig.actor_shift_m / critic_shift_m (`wce_mjx.augment`):
    # augment(key, obs [B, ...], action [B, d], max_m, keep_action=True) -> (obs, action)


# ----------------------------------------------------------------------------- schedules


def linear_schedule(start: float, end: float, iters: int, t: jax.Array) -> jax.Array:
    """start -> end linearly over the first `iters` iterations, then constant."""
    frac = jnp.clip(jnp.asarray(t, jnp.float32) / iters, 0.0, 1.0)
    return start + frac * (end - start)


def schedules(cfg: DDPGConfig, t: jax.Array) -> dict[str, jax.Array]:
    """eps, sigma (exploration) and beta (importance weights) at iteration t."""
    return {
        "eps": linear_schedule(cfg.eps_start, cfg.eps_end, cfg.eps_iters, t),
        "sigma": linear_schedule(cfg.sigma_start, cfg.sigma_end, cfg.sigma_iters, t),
        "beta": linear_schedule(cfg.per_beta_start, 1.0, cfg.per_beta_iters, t),
    }


# ----------------------------------------------------------------------------- exploration


def wrap_periodic(a: jax.Array, periodic_dims: tuple[int, ...]) -> jax.Array:
    """Wrap the periodic coordinates of actions [..., d] into [-1, 1)."""
    if not periodic_dims:
        return a
    mask = jnp.zeros(a.shape[-1], bool).at[jnp.asarray(periodic_dims)].set(True)
    return jnp.where(mask, jnp.mod(a + 1.0, 2.0) - 1.0, a)


def explore(key: chex.PRNGKey, actor_action: jax.Array, eps: jax.Array, sigma: jax.Array,
            periodic_dims: tuple[int, ...]) -> jax.Array:
    """The paper's eps-Gaussian exploration on actions [n, d] in [-1, 1]."""
    k_noise, k_uniform, k_coin = jax.random.split(key, 3)
    n, d = actor_action.shape
    noisy = actor_action + sigma * jax.random.normal(k_noise, (n, d))
    noisy = wrap_periodic(noisy, periodic_dims)
    bounded = jnp.ones(d, bool)
    if periodic_dims:
        bounded = bounded.at[jnp.asarray(periodic_dims)].set(False)
    outside = jnp.any((jnp.abs(noisy) > 1.0) & bounded, axis=-1, keepdims=True)
    uniform = jax.random.uniform(k_uniform, (n, d), minval=-1.0, maxval=1.0)
    noisy = jnp.where(outside, uniform, noisy)
    coin = jax.random.uniform(k_coin, (n, 1)) < eps
    return jnp.where(coin, noisy, actor_action)


# ----------------------------------------------------------------------------- agent


@flax.struct.dataclass
class AgentState:
    actor: Params
    critic: Params
    target_actor: Params
    target_critic: Params
    actor_opt: optax.OptState
    critic_opt: optax.OptState


@flax.struct.dataclass
class TrainState:
    """Everything a run needs to continue exactly: checkpoint this and nothing else."""

    agent: AgentState
    replay: Replay
    carry: Any  # the task's worlds (num_envs of them)
    key: jax.Array
    iteration: jax.Array  # int32 [], updates done so far


SATURATED = 0.99  # an action coordinate beyond this counts as at the edge of tanh


def saturated_share(actions: jax.Array) -> jax.Array:
    """Share of actions [..., d] with a coordinate beyond SATURATED: an actor stuck in a
    corner of the action box gives 1."""
    return jnp.mean(jnp.any(jnp.abs(actions) > SATURATED, axis=-1).astype(jnp.float32))


def adam_l2(lr: float, l2: float) -> optax.GradientTransformation:
    """Adam with (coupled) L2 regularisation of coefficient l2."""
    return optax.chain(optax.add_decayed_weights(l2), optax.adam(lr))


# ----------------------------------------------------------------------------- losses


def td_target(nets: Networks, agent: AgentState, batch: Transition) -> jax.Array:
    """y [B] = r + discount * Q'(s', pi'(s')) from the target networks, or r for one-step
    episodes (no next observation); clipped to [0, 1] for a probability critic."""
    if batch.next_obs is None:
        y = batch.reward
    else:
        a_next = nets.actor(agent.target_actor, batch.next_obs)
        q_next = nets.critic(agent.target_critic, batch.next_obs, a_next)
        y = batch.reward + batch.discount * q_next
    if nets.critic_output == "probability":
        y = jnp.clip(y, 0.0, 1.0)
    return jax.lax.stop_gradient(y)


@functools.partial(jax.jit, static_argnames=("nets",))
def critic_loss(critic: Params, nets: Networks, batch: Transition, y: jax.Array,
                weights: jax.Array, mask: jax.Array | None = None
                ) -> tuple[jax.Array, tuple[jax.Array, jax.Array]]:
    """Importance-weighted BCE on the logit (probability critic) or squared error (value
    critic) against targets y [B] -> (loss, (q [B], td error y - q [B])). An ensemble's
    members each get their own loss, on the samples of its row of `mask` [K, B] (bootstrap;
    None: all), summed over members and averaged over the batch; q is the members' mean."""
    h = nets.features(critic, batch.obs)
    logit = nets.q_logit_from_features(critic, h, batch.action)  # [B] or [K, B]
    if nets.critic_output == "probability":
        per_sample = optax.sigmoid_binary_cross_entropy(logit, y)
    else:
        per_sample = jnp.square(logit - y)
    q = nets.output(logit)
    if nets.ensemble == 1:
        return jnp.mean(weights * per_sample), (q, y - q)
    w = weights if mask is None else weights * mask
    q = jnp.mean(q, axis=0)
    return jnp.sum(jnp.mean(w * per_sample, axis=-1)), (q, y - q)


def distill_loss(action: jax.Array, target: jax.Array,
                 periodic_dims: tuple[int, ...]) -> jax.Array:
    """mean over the batch of |action - target|^2 (actions [B, d]), periodic coordinates
    wrapped; no gradient flows into the target."""
    diff = wrap_periodic(action - jax.lax.stop_gradient(target), periodic_dims)
    return jnp.mean(jnp.sum(jnp.square(diff), axis=-1))


@functools.partial(jax.jit, static_argnames=("nets", "cfg", "periodic_dims"))
def actor_loss(actor: Params, critic: Params, nets: Networks, cfg: DDPGConfig, obs: jax.Array,
               target: jax.Array | None = None, periodic_dims: tuple[int, ...] = ()
               ) -> jax.Array:
    """-mean of the critic's probability (cfg.actor_objective "probability") or logit
    ("logit"), or of its value (a value critic), at the actor's action, plus
    cfg.actor_preact_l2 * mean |u|^2 (u the actor's pre-tanh output); with a `target` action
    [B, d] (search in training), plus cfg.distill_weight * distill_loss. The critic's trunk
    gets no gradient; dQ/da reaches the actor through the action alone. An ensemble's
    members are averaged (the mean over members and batch)."""
    u = nets.actor_preactivation(actor, obs)
    a = jnp.tanh(u)
    h = jax.lax.stop_gradient(nets.features(critic, obs))
    logit = nets.q_logit_from_features(critic, h, a)
    use_probability = (cfg.actor_objective == "probability"
                       and nets.critic_output == "probability")
    loss = -jnp.mean(jax.nn.sigmoid(logit) if use_probability else logit)
    if cfg.actor_preact_l2:  # a Python constant: no branch in the compiled code
        loss = loss + cfg.actor_preact_l2 * jnp.mean(jnp.sum(jnp.square(u), axis=-1))
    if target is not None:
        loss = loss + cfg.distill_weight * distill_loss(a, target, periodic_dims)
    return loss


@dataclasses.dataclass(frozen=True)
class Trainer:
    """The compiled pieces of one DDPG run, closed over static settings.

    init(key) -> TrainState         fresh agent, replay prefilled with uniform-random actions
    chunk(state, rounds) -> (state, metrics)   `rounds` x (collect num_envs, num_envs updates)
    update(agent, replay, key, t) -> (agent, replay, metrics)   one DDPG update
    All are un-jitted pure functions; `wce_mjx.train` jits and vmaps them over seeds.
    """

    cfg: DDPGConfig
    nets: Networks
    task: Task
    actor_tx: optax.GradientTransformation
    critic_tx: optax.GradientTransformation

    # --- the losses, bound to this run's networks and settings

    def td_target(self, agent: AgentState, batch: Transition) -> jax.Array:
        return td_target(self.nets, agent, batch)

    def critic_loss(self, critic: Params, batch: Transition, y: jax.Array,
                    weights: jax.Array, mask: jax.Array | None = None
                    ) -> tuple[jax.Array, tuple[jax.Array, jax.Array]]:
        return critic_loss(critic, self.nets, batch, y, weights, mask)

    def bootstrap_mask(self, key: chex.PRNGKey, batch_size: int) -> jax.Array | None:
        """Each ensemble member's minibatch samples, float [K, B] (1 = trains on it), or None
        (one critic, or critic_bootstrap 1: every member on every sample)."""
        if self.nets.ensemble == 1 or self.cfg.critic_bootstrap >= 1.0:
            return None
        return jax.random.bernoulli(key, self.cfg.critic_bootstrap,
                                    (self.nets.ensemble, batch_size)).astype(jnp.float32)

    def actor_loss(self, actor: Params, critic: Params, obs: jax.Array,
                   target: jax.Array | None = None) -> jax.Array:
        return actor_loss(actor, critic, self.nets, self.cfg, obs, target,
                          self.task.periodic_dims)

    def distill_loss(self, action: jax.Array, target: jax.Array) -> jax.Array:
        return distill_loss(action, target, self.task.periodic_dims)

    def searched(self, critic: Params, obs: jax.Array, start: jax.Array,
                 key: chex.PRNGKey) -> jax.Array:
        """WCE's actions [B, d] over `critic`, started from `start` (search in training)."""
        action, _ = search.search_critic_unchecked(critic, obs, jax.lax.stop_gradient(start),
                                                  key, networks=self.nets,
                                                  config=self.cfg.train_search)
        return action

    # --- one update

    def update(self, agent: AgentState, replay: Replay, key: chex.PRNGKey,
               t: jax.Array) -> tuple[AgentState, Replay, dict[str, jax.Array]]:
        cfg = self.cfg
        beta = schedules(cfg, t)["beta"]
        idx, batch, weights = replay_lib.sample(replay, key, cfg.batch_size, cfg.per_alpha,
                                                beta, cfg.positive_share)
        y = self.td_target(agent, batch)
        c_batch = batch
        if cfg.critic_shift_m:  # a Python constant: off traces nothing
            obs_c, act_c = self.task.augment(jax.random.fold_in(key, 2), batch.obs,
                                             batch.action, cfg.critic_shift_m)
            c_batch = batch.replace(obs=obs_c, action=act_c)
        mask = self.bootstrap_mask(jax.random.fold_in(key, 4), cfg.batch_size)
        (c_loss, (q, td)), c_grad = jax.value_and_grad(self.critic_loss, has_aux=True)(
            agent.critic, c_batch, y, weights, mask)
        c_upd, critic_opt = self.critic_tx.update(c_grad, agent.critic_opt, agent.critic)
        critic = optax.apply_updates(agent.critic, c_upd)
        obs_a = batch.obs
        if cfg.actor_shift_m:  # the actor's states moved; no stored action to keep inside
            obs_a, _ = self.task.augment(jax.random.fold_in(key, 3), batch.obs, batch.action,
                                         cfg.actor_shift_m, keep_action=False)
        target = None
        if cfg.search_in_training in ("distill", "both"):
            start = self.nets.actor(agent.actor, obs_a)
            target = self.searched(critic, obs_a, start, jax.random.fold_in(key, 1))
        a_loss, a_grad = jax.value_and_grad(self.actor_loss)(agent.actor, critic, obs_a,
                                                             target)
        a_upd, actor_opt = self.actor_tx.update(a_grad, agent.actor_opt, agent.actor)
        actor = optax.apply_updates(agent.actor, a_upd)
        soft = lambda tgt, new: optax.incremental_update(new, tgt, cfg.tau)  # noqa: E731
        agent = AgentState(actor=actor, critic=critic,
                           target_actor=soft(agent.target_actor, actor),
                           target_critic=soft(agent.target_critic, critic),
                           actor_opt=actor_opt, critic_opt=critic_opt)
        replay = replay_lib.update_priorities(replay, idx, td, cfg.per_eps)
        metrics = {"critic_loss": c_loss, "actor_loss": a_loss, "q_mean": jnp.mean(q),
                   "td_abs": jnp.mean(jnp.abs(td)), "beta": beta,
                   # mean reward of the minibatch: for grasping, its share of successes
                   "batch_reward": jnp.mean(batch.reward)}
        if target is not None:
            metrics["distill_loss"] = self.distill_loss(self.nets.actor(actor, obs_a), target)
        return agent, replay, metrics

    # --- collection

    def collect(self, state: TrainState, key: chex.PRNGKey,
                policy: Callable[[jax.Array, chex.PRNGKey], tuple[jax.Array, dict]]
                ) -> tuple[Any, Transition, dict]:
        """One step of every world with policy(obs, key) -> (actions, metrics) ->
        (carry, transitions, the policy's metrics)."""
        k_act, k_step = jax.random.split(key)
        obs = self.task.observe(state.carry)
        action, metrics = policy(obs, k_act)
        return (*self.task.step(state.carry, obs, action, k_step), metrics)

    def collect_round(self, state: TrainState
                      ) -> tuple[TrainState, chex.PRNGKey, dict[str, jax.Array]]:
        """First half of a round: collect num_envs transitions with exploration into the
        replay -> (state, the key of the round's updates, metrics)."""
        cfg = self.cfg
        key, k_collect, k_update = jax.random.split(state.key, 3)
        sched = schedules(cfg, state.iteration)

        def policy(obs: jax.Array, k: chex.PRNGKey) -> tuple[jax.Array, dict]:
            a = self.nets.actor(state.agent.actor, obs)
            metrics = {"actor_saturated": saturated_share(a)}
            if cfg.search_in_training in ("explore", "both"):
                k, k_search = jax.random.split(k)
                a = self.searched(state.agent.critic, obs, a, k_search)
            return explore(k, a, sched["eps"], sched["sigma"], self.task.periodic_dims), metrics

        with jax.named_scope("collect"):  # names the kernels in profiles (bench profile)
            carry, transitions, policy_metrics = self.collect(state, k_collect, policy)
            state = state.replace(replay=replay_lib.add(state.replay, transitions),
                                  carry=carry, key=key)
        return state, k_update, {"eps": sched["eps"], "sigma": sched["sigma"],
                                 "explore_reward": jnp.mean(transitions.reward),
                                 **policy_metrics}

    def update_round(self, state: TrainState, k_update: chex.PRNGKey
                     ) -> tuple[TrainState, dict[str, jax.Array]]:
        """Second half of a round: num_envs updates (lax.scan) -> (state, mean metrics)."""
        def one(c, i):
            agent, rb = c
            agent, rb, m = self.update(agent, rb, jax.random.fold_in(k_update, i),
                                       state.iteration + i)
            return (agent, rb), m

        with jax.named_scope("update"):
            (agent, replay), m = jax.lax.scan(one, (state.agent, state.replay),
                                              jnp.arange(self.cfg.num_envs))
        state = state.replace(agent=agent, replay=replay,
                              iteration=state.iteration + self.cfg.num_envs)
        return state, jax.tree_util.tree_map(jnp.mean, m)

    def round(self, state: TrainState, _: Any = None) -> tuple[TrainState, dict[str, jax.Array]]:
        """Collect num_envs transitions with exploration, then do num_envs updates."""
        state, k_update, collect_metrics = self.collect_round(state)
        state, metrics = self.update_round(state, k_update)
        return state, {**metrics, **collect_metrics}

    def chunk(self, state: TrainState, rounds: int) -> tuple[TrainState, dict[str, jax.Array]]:
        """`rounds` rounds under one lax.scan -> (state, per-round metrics [rounds])."""
        return jax.lax.scan(self.round, state, None, length=rounds)

    # --- initial state

    def init(self, key: chex.PRNGKey) -> TrainState:
        """Fresh networks and optimisers; replay prefilled with uniform-random actions."""
        cfg = self.cfg
        k_net, k_reset, k_fill, key = jax.random.split(key, 4)
        actor, critic = self.nets.init(k_net)
        agent = AgentState(actor=actor, critic=critic, target_actor=actor, target_critic=critic,
                           actor_opt=self.actor_tx.init(actor),
                           critic_opt=self.critic_tx.init(critic))
        carry = self.task.reset(k_reset, cfg.num_envs)
        example = self.example_transition(carry)
        state = TrainState(agent=agent, replay=replay_lib.init(example, cfg.buffer_size),
                           carry=carry, key=key, iteration=jnp.zeros((), jnp.int32))

        def uniform(obs: jax.Array, k: chex.PRNGKey) -> tuple[jax.Array, dict]:
            return jax.random.uniform(k, (obs.shape[0], self.task.action_dim), minval=-1.0,
                                      maxval=1.0), {}

        def fill(s: TrainState, k: chex.PRNGKey) -> tuple[TrainState, None]:
            carry, tr, _ = self.collect(s, k, uniform)
            return s.replace(carry=carry, replay=replay_lib.add(s.replay, tr)), None

        rounds, rest = divmod(cfg.prefill, cfg.num_envs)
        keys = jax.random.split(k_fill, rounds + 1)
        state, _ = jax.lax.scan(fill, state, keys[:rounds])
        if rest:  # a last, partial round: keep the first `rest` of num_envs grasps
            carry, tr, _ = self.collect(state, keys[rounds], uniform)
            tr = jax.tree_util.tree_map(lambda x: x[:rest], tr)
            state = state.replace(carry=carry, replay=replay_lib.add(state.replay, tr))
        return state

    def example_transition(self, carry: Any) -> Transition:
        """A transition of zeros with the shapes and dtypes the task gives the worlds `carry`
        (the replay's layout), by abstract evaluation: the task does not run."""
        def one(c):
            obs = self.task.observe(c)
            a = jnp.zeros((obs.shape[0], self.task.action_dim), jnp.float32)
            return self.task.step(c, obs, a, jax.random.PRNGKey(0))[1]
        shapes = jax.eval_shape(one, carry)
        return jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape[1:], s.dtype), shapes)


def make_trainer(cfg: DDPGConfig, nets: Networks, task: Task) -> Trainer:
    """A Trainer for `task` (`cfg` is trusted to be valid: `DDPGConfig.validate`); checks
    that the networks fit the task."""
    if tuple(nets.obs_shape) != tuple(task.obs_shape) or nets.action_dim != task.action_dim:
        raise ValueError(f"networks (obs {nets.obs_shape}, action {nets.action_dim}) do not match "
                         f"the task (obs {task.obs_shape}, action {task.action_dim})")
    if nets.critic_output != task.critic_output:
        raise ValueError(f"critic_output {nets.critic_output!r} != task's {task.critic_output!r}")
    if (cfg.actor_shift_m or cfg.critic_shift_m) and not hasattr(task, "augment"):
        raise ValueError(f"ddpg.actor_shift_m / critic_shift_m: the task "
                         f"{type(task).__name__} has no augment(key, obs, action, max_m) "
                         f"(shift augmentation needs an image task that knows its camera; "
                         f"set both to 0 for other tasks)")
    return Trainer(cfg=cfg, nets=nets, task=task, actor_tx=adam_l2(cfg.actor_lr, cfg.l2),
                   critic_tx=adam_l2(cfg.critic_lr, cfg.l2))
