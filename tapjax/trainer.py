"""The pure training functions: K environment steps plus updates per call, seeds on a vmap axis.

``make_trainer`` returns pure functions of one member's ``TrainState`` (a member is a seed, or a
seed of one grid point of a ``--sweep``): ``update_step`` (sample a batch, bind the shaping
method, update the agent), the chunks that scan over it, and the evaluation. The trainer knows
no algorithm: it calls the agent's interface (``tapjax.agents.Agent``: how to act, explore and
warm up, update on its own schedule, summarize a chunk's metrics). The traced hyperparameters
(``TrainConfig``'s fields marked ``traced``, ``tapjax.sweep.SWEEPABLE``) enter every function
that uses them as one member's traced scalars ``hp``, swept or not; agent and method are built
once from the static config and read ``hp`` where they use it. ``tapjax.train.run`` drives
them from Python (IO, logging, checkpoints, signals); ``tapjax bench`` times the same
``update_step``. A member's computation never reads another member's state, so member i of a
batch (vmapped, and sharded over devices by ``compile_trainer``) matches the same config and
seed trained alone.
"""

from __future__ import annotations

import ctypes
import functools
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from tapjax import envs, shaping, sweep
from tapjax import replay as replay_lib
from tapjax.agents import make_agent, make_agent_networks
from tapjax.config import TrainConfig, check_resolved
from tapjax.envs import EnvState, make_env
from tapjax.evaluate import make_evaluate
from tapjax.parallel import member_sharding
from tapjax.replay import CompactReplayState, ReplayState

LOOP_METRICS = ("train_return", "nan_resets")


def all_finite(tree: Any) -> chex.Array:
  """True if every floating-point leaf of ``tree`` is finite (no NaN or inf)."""
  leaves = [x for x in jax.tree.leaves(tree) if jnp.issubdtype(x.dtype, jnp.floating)]
  return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))


@struct.dataclass
class TrainState:
  """Everything one seed's training needs. Arrays only; vmapped runs add a leading seed axis."""

  agent: Any  # agent state: params, targets, optimizer states
  replay: ReplayState | CompactReplayState
  env: EnvState
  shaping: Any  # the shaping method's state (``tapjax.shaping.Method.init``): frozen prior
  # params (TAP-Same/Cross, HuRL), DPBRS's range [G_min, G_max] of completed returns, or None
  key: chex.Array  # [2] uint32
  seed: chex.Array  # [] int32
  step: chex.Array  # [] int32, environment steps taken
  nan_resets: chex.Array  # [] int32, physics faults so far


class Trainer(NamedTuple):
  init: Any  # (seed, frozen prior params or None) -> TrainState
  collect_chunk: Any  # (TrainState) -> (TrainState, metrics): random actions, no updates
  train_chunk: Any  # (TrainState, hp) -> (TrainState, metrics)
  update_step: Any  # (TrainState, hp, buffer, Staging, k_sample, k_update, index) ->
  # (agent state, metrics); hp: {name in sweep.SWEEPABLE: []} (``sweep.hparams``); index: the
  # update's position in its chunk (``Agent.update``)
  evaluate: Any  # (TrainState) -> returns [episodes]
  env: Any
  agent: Any
  networks: Any
  method: Any  # tapjax.shaping.Method
  metric_names: tuple[str, ...]  # keys of a chunk's metrics (besides "finite")
  config: TrainConfig


def make_trainer(config: TrainConfig, prior: Any = None) -> Trainer:
  """Pure per-seed training functions for a resolved ``config`` (``tapjax.config.resolve``;
  static: shapes, K, algo, shaping).

  ``prior`` (a ``tapjax.shaping.priors.Prior``, for methods that need one) supplies the frozen
  potential's function; its params enter through ``init(seed, prior_params)``, one slice per
  seed.
  """
  check_resolved(config)
  env = make_env(config.task, config.episode_length)
  networks = make_agent_networks(config, env.obs_dim, env.action_dim)
  method = shaping.make_method(config, prior)
  agent = make_agent(config, networks)
  if config.chunk_steps % agent.period:  # the agent's validate says it for the CLI's flags
    raise ValueError(
      f"chunk_steps {config.chunk_steps} is not a multiple of the agent's update period "
      f"{agent.period} (its schedule must restart with every chunk)"
    )
  evaluate = make_evaluate(env, agent.act, config.eval_episodes)
  k = config.chunk_steps
  columns = tuple(c.name for c in method.columns)
  metric_names = agent.metric_names + method.metric_names + LOOP_METRICS + method.state_metric_names

  def init(seed: chex.Array, prior_params: Any = None) -> TrainState:
    key = jax.random.PRNGKey(seed)
    key, k_agent, k_env = jax.random.split(key, 3)
    return TrainState(
      agent=agent.init(k_agent),
      replay=replay_lib.init(
        config.capacity,
        env.obs_dim,
        env.action_dim,
        config.compact_replay,
        env.episode_length,
        columns,
      ),
      env=env.reset(k_env),
      shaping=method.init(prior_params),
      key=key,
      seed=jnp.asarray(seed, jnp.int32),
      step=jnp.zeros((), jnp.int32),
      nan_resets=jnp.zeros((), jnp.int32),
    )

  def env_step(ts: TrainState, key: chex.Array, hp: dict[str, chex.Array] | None):
    """One environment step (the agent's warm-up action if ``hp`` is None, else its
    exploring one); returns the transition for the caller."""
    if hp is None:
      action = agent.warmup(key)
    else:
      action = agent.explore(ts.agent, ts.env.pipeline.obs, key, hp)
    extras = {c.name: c.read(ts.env) for c in method.columns}  # before the step
    env_state, transition, info = env.step(ts.env, action)
    ts = ts.replace(
      env=env_state,
      step=ts.step + 1,
      nan_resets=ts.nan_resets + info.fault.astype(jnp.int32),
      shaping=method.observe(ts.shaping, info),
    )
    return ts, transition._replace(extras=extras), info

  def loop_metrics(ts: TrainState, infos) -> dict[str, chex.Array]:
    metrics = dict(train_return=episode_stats(infos), nan_resets=ts.nan_resets)
    if method.state_metrics is not None:
      metrics.update(method.state_metrics(ts.shaping))
    return metrics

  def episode_stats(infos):
    ended = jnp.sum(infos.truncated)
    return jnp.where(ended > 0, jnp.sum(infos.episode_return) / jnp.maximum(ended, 1), jnp.nan)

  def collect_chunk(ts: TrainState):
    def body(carry, _):
      ts, stage = carry
      key, k_act = jax.random.split(ts.key)
      ts, transition, info = env_step(ts.replace(key=key), k_act, None)
      return (ts, replay_lib.stage_add(stage, transition, info.valid)), info

    buffer = ts.replay
    stage = replay_lib.stage_init(k, env.obs_dim, env.action_dim, columns)
    (ts, stage), infos = jax.lax.scan(body, (ts.replace(replay=None), stage), None, length=k)
    ts = ts.replace(replay=replay_lib.commit(buffer, stage))
    nan = jnp.full((), jnp.nan)
    metrics = {name: nan for name in metric_names}
    metrics.update(loop_metrics(ts, infos))
    metrics["finite"] = jnp.ones((), bool)  # no updates: nothing can diverge
    return ts, metrics

  def update_step(
    ts: TrainState,
    hp: dict[str, chex.Array],
    buffer,
    stage,
    k_sample: chex.Array,
    k_update: chex.Array,
    index,
  ):
    """The agent's update number ``index`` of a chunk on a batch sampled from ``buffer`` with
    the ``stage``d rows added; the shaping method is bound to its state of this moment, so the
    shaped reward comes from the params of the moment, never stored."""
    batch = replay_lib.sample_n_staged(
      buffer, stage, k_sample, config.batch_size, config.n_step, hp["gamma"]
    )
    shaper = shaping.bind(method, ts.shaping, batch, hp)
    return agent.update(ts.agent, batch, shaper, k_update, hp, index)

  def train_chunk(ts: TrainState, hp: dict[str, chex.Array]):
    # The replay buffer stays out of the scan carry (read-only); the chunk's transitions go to
    # a staging array that sampling also reads, committed once at the end (see replay.py).
    buffer = ts.replay

    def body(carry, i):
      # One env step and one update. ``i`` is the scan index, not a per-member value, so
      # under vmap a schedule on it (TD3's actor step on every d-th update) stays a real
      # branch (``lax.cond``), run only when due: the scan body holds one physics step and one
      # update, which keeps compile time down.
      ts, stage = carry
      key, k_act, k_sample, k_update = jax.random.split(ts.key, 4)
      ts, transition, info = env_step(ts.replace(key=key), k_act, hp)
      stage = replay_lib.stage_add(stage, transition, info.valid)
      agent_state, m = update_step(ts, hp, buffer, stage, k_sample, k_update, i)
      return (ts.replace(agent=agent_state), stage), (m, info)

    stage = replay_lib.stage_init(k, env.obs_dim, env.action_dim, columns)
    carry = (ts.replace(replay=None), stage)
    index = jnp.arange(k)
    (ts, stage), (metrics, infos) = jax.lax.scan(body, carry, index)
    ts = ts.replace(replay=replay_lib.commit(buffer, stage))
    metrics = agent.summarize(metrics, index)
    metrics.update(loop_metrics(ts, infos))
    # Checked by the driver at the chunk boundary: a seed whose losses or params (targets and
    # optimizer states included) went non-finite must stop the run, not train on silently.
    losses = [v for name, v in metrics.items() if name in agent.metric_names]
    metrics["finite"] = all_finite((ts.agent, losses))
    return ts, metrics

  def evaluate_state(ts: TrainState):
    return evaluate(ts.agent.actor_params, ts.seed)

  return Trainer(
    init,
    collect_chunk,
    train_chunk,
    update_step,
    evaluate_state,
    env,
    agent,
    networks,
    method,
    metric_names,
    config,
  )


class CompiledTrainer(NamedTuple):
  """``Trainer`` functions vmapped over members and jitted (states are donated); with a
  ``mesh``, every input and output is sharded over its devices along the member axis."""

  init: Any
  collect_chunk: Any
  train_chunk: Any  # (states, hp [members]) -> (states, metrics)
  evaluate: Any
  trainer: Trainer
  mesh: Any = None  # jax.sharding.Mesh with axis MEMBERS, or None: one device


def compile_trainer(trainer: Trainer, mesh: Any = None) -> CompiledTrainer:
  """Jits the vmapped functions; with ``mesh`` (``tapjax.parallel.make_mesh``) each device
  runs its slice of the members: no member reads another's, so XLA's partitioner splits the
  batch without communication."""
  task = trainer.config.task
  if mesh is None:
    jit = functools.partial(envs.jit, task)
  else:
    sharded = member_sharding(mesh)

    def jit(f, **kwargs):
      return envs.jit(task, f, in_shardings=sharded, out_shardings=sharded, **kwargs)

  return CompiledTrainer(
    init=jit(jax.vmap(trainer.init)),
    collect_chunk=jit(jax.vmap(trainer.collect_chunk), donate_argnums=0),
    train_chunk=jit(jax.vmap(trainer.train_chunk), donate_argnums=0),
    evaluate=jit(jax.vmap(trainer.evaluate)),
    trainer=trainer,
    mesh=mesh,
  )


def precompile(
  compiled: CompiledTrainer,
  seeds: np.ndarray,
  prior_params: Any = None,
  collect: bool = True,
  hp: dict[str, np.ndarray] | None = None,
) -> CompiledTrainer:
  """Compiles ``init``, the chunk and the evaluation functions ahead of time for ``seeds``
  (one per member) and the members' ``hp`` (default: the config's values), before ``init``
  runs and allocates the replay buffers, so compile memory and buffer memory do not add up in
  the peak RSS. Returns the trainer with those functions replaced by their executables (same
  calls, same donation); ``collect=False`` leaves collection to compile on first use."""
  if hp is None:
    hp = sweep.hparams(compiled.trainer.config, len(seeds))
  abstract = jax.eval_shape(compiled.init, seeds, prior_params)
  compiled = compiled._replace(
    init=compiled.init.lower(seeds, prior_params).compile(),
    collect_chunk=compiled.collect_chunk.lower(abstract).compile()
    if collect
    else compiled.collect_chunk,
    train_chunk=compiled.train_chunk.lower(abstract, hp).compile(),
    evaluate=compiled.evaluate.lower(abstract).compile(),
  )
  release_freed_memory()
  return compiled


def release_freed_memory() -> None:
  """Returns the heap that compilation freed to the OS (glibc ``malloc_trim``; a no-op
  elsewhere). Measured at humanoid sizes, 10 seeds: 2.13 -> 0.99 GiB RSS after compiling, which
  the replay buffers allocated next would otherwise sit on top of."""
  try:
    ctypes.CDLL("libc.so.6").malloc_trim(0)
  except (OSError, AttributeError):
    pass


def advance(
  compiled: CompiledTrainer,
  config: TrainConfig,
  states: TrainState,
  step: int,
  refill_until: int = 0,
  hp: dict[str, Any] | None = None,
):
  """Runs one chunk starting at env step ``step`` (a Python int): random-action collection
  before ``start_steps`` (and before ``refill_until``, after a buffer-less resume), else
  training with the members' ``hp`` (default ``sweep.hparams(config, members)``)."""
  if step < max(config.start_steps, refill_until):
    return compiled.collect_chunk(states)
  if hp is None:
    hp = sweep.hparams(config, states.seed.shape[0])
  return compiled.train_chunk(states, hp)
