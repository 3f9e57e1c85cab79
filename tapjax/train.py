"""The jitted training loop: K environment steps plus updates per call, seeds on a vmap axis.

``make_trainer`` returns pure functions of one seed's ``TrainState``; ``run`` drives them from
Python (evaluation, logging, checkpoints, plots). Seed i's computation never reads another
seed's state, so seed i inside an N-seed run matches seed i trained alone.
"""

from __future__ import annotations

import csv
import ctypes
import json
import os
import shutil
import signal
import threading
import time
from pathlib import Path
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from tapjax import replay as replay_lib
from tapjax.agents import make_agent, make_agent_networks
from tapjax.config import TrainConfig, resolve, validate
from tapjax.envs import EnvState, make_env
from tapjax.errors import Interrupted, TapjaxError
from tapjax.evaluate import make_evaluate
from tapjax.potentials import get_potential, returns_range_init, returns_range_update
from tapjax.priors import POTENTIALS_DIR, Prior, load_prior, save_potential
from tapjax.replay import CompactReplayState, ReplayState

LOOP_METRICS = ("train_return", "nan_resets")
RANGE_METRICS = ("returns_min", "returns_max")  # DPBRS: its range at the chunk's end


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
  prior: Any  # frozen potential params (TAP-Same/Cross, HuRL), DPBRS's running range of
  # completed episodes' returns [G_min, G_max] (updated as episodes end), or None
  key: chex.Array  # [2] uint32
  seed: chex.Array  # [] int32
  step: chex.Array  # [] int32, environment steps taken
  nan_resets: chex.Array  # [] int32, physics faults so far


class Trainer(NamedTuple):
  init: Any  # (seed) -> TrainState
  collect_chunk: Any  # (TrainState) -> (TrainState, metrics): random actions, no updates
  train_chunk: Any  # (TrainState) -> (TrainState, metrics)
  evaluate: Any  # (TrainState) -> returns [episodes]
  env: Any
  agent: Any
  networks: Any


def make_trainer(config: TrainConfig, prior: Prior | None = None) -> Trainer:
  """Pure per-seed training functions for ``config`` (static: shapes, K, algo, shaping).

  ``prior`` (TAP-Same/Cross, from ``tapjax.priors.load_prior``) supplies the frozen potential's
  function; its params enter through ``init(seed, prior_params)``, one slice per seed.
  """
  config = resolve(config)
  env = make_env(config.task, config.episode_length)
  networks = make_agent_networks(config, env.obs_dim, env.action_dim)
  potential = get_potential(config.shaping)
  if potential.needs_prior:
    if prior is None:
      raise TapjaxError(f"--shaping {config.shaping} needs a prior (tapjax.priors.load_prior)")
    potential = potential._replace(phi=prior.phi)
  agent = make_agent(config, networks, potential)
  evaluate = make_evaluate(env, agent.act, config.eval_episodes)
  k = config.chunk_steps
  episodic = potential.episodic  # DPBRS: the buffer keeps each row's return so far
  metric_names = agent.metric_names + LOOP_METRICS + (RANGE_METRICS if episodic else ())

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
        episodic,
      ),
      env=env.reset(k_env),
      prior=returns_range_init() if episodic else prior_params,
      key=key,
      seed=jnp.asarray(seed, jnp.int32),
      step=jnp.zeros((), jnp.int32),
      nan_resets=jnp.zeros((), jnp.int32),
    )

  def env_step(ts: TrainState, key: chex.Array, random_actions: bool):
    """One environment step; returns the transition for the caller to store."""
    if random_actions:
      action = jax.random.uniform(key, (env.action_dim,), minval=-1.0, maxval=1.0)
    else:
      action = agent.act(ts.agent.actor_params, ts.env.pipeline.obs)
      noise = config.expl_noise * jax.random.normal(key, action.shape)
      action = jnp.clip(action + noise, -1.0, 1.0)
    env_state, transition, info = env.step(ts.env, action)
    ts = ts.replace(
      env=env_state,
      step=ts.step + 1,
      nan_resets=ts.nan_resets + info.fault.astype(jnp.int32),
    )
    if episodic:  # the update that follows already normalises with this episode's return
      ts = ts.replace(prior=returns_range_update(ts.prior, info.truncated, info.episode_return))
    return ts, transition, info

  def loop_metrics(ts: TrainState, infos) -> dict[str, chex.Array]:
    metrics = dict(train_return=episode_stats(infos), nan_resets=ts.nan_resets)
    if episodic:
      metrics.update(returns_min=ts.prior[0], returns_max=ts.prior[1])
    return metrics

  def episode_stats(infos):
    ended = jnp.sum(infos.truncated)
    return jnp.where(ended > 0, jnp.sum(infos.episode_return) / jnp.maximum(ended, 1), jnp.nan)

  def collect_chunk(ts: TrainState):
    def body(carry, _):
      ts, stage = carry
      key, k_act = jax.random.split(ts.key)
      ts, transition, info = env_step(ts.replace(key=key), k_act, random_actions=True)
      return (ts, replay_lib.stage_add(stage, transition, info.valid)), info

    buffer = ts.replay
    stage = replay_lib.stage_init(k, env.obs_dim, env.action_dim, episodic)
    (ts, stage), infos = jax.lax.scan(body, (ts.replace(replay=None), stage), None, length=k)
    ts = ts.replace(replay=replay_lib.commit(buffer, stage))
    nan = jnp.full((), jnp.nan)
    metrics = {name: nan for name in metric_names}
    metrics.update(loop_metrics(ts, infos))
    metrics["finite"] = jnp.ones((), bool)  # no updates: nothing can diverge
    return ts, metrics

  def train_chunk(ts: TrainState):
    # The replay buffer stays out of the scan carry (read-only); the chunk's transitions go to
    # a staging array that sampling also reads, committed once at the end (see replay.py).
    buffer = ts.replay
    d = config.policy_freq

    def body(carry, i):
      # One env step and one critic update; on every d-th step (TD3's d = 2) the update also
      # steps the actor and the targets. ``i`` is the scan index, not a per-seed value, so
      # under vmap the actor step stays a real branch (``lax.cond``), run only when due: the
      # scan body holds one physics step and one update, which keeps compile time down.
      ts, stage = carry
      key, k_act, k_sample, k_update = jax.random.split(ts.key, 4)
      ts, transition, info = env_step(ts.replace(key=key), k_act, random_actions=False)
      stage = replay_lib.stage_add(stage, transition, info.valid)
      batch = replay_lib.sample_n_staged(
        buffer, stage, k_sample, config.batch_size, config.n_step, config.gamma
      )
      potential_params = potential.select(ts.agent, ts.prior)
      update_actor = True if d == 1 else i % d == d - 1
      agent_state, m = agent.update(ts.agent, batch, potential_params, k_update, update_actor)
      return (ts.replace(agent=agent_state), stage), (m, info)

    stage = replay_lib.stage_init(k, env.obs_dim, env.action_dim, episodic)
    carry = (ts.replace(replay=None), stage)
    (ts, stage), (metrics, infos) = jax.lax.scan(body, carry, jnp.arange(k))
    ts = ts.replace(replay=replay_lib.commit(buffer, stage))
    actor_steps = jnp.arange(k) % d == d - 1
    metrics = {
      # The actor's loss is NaN on steps without an actor step: average the others only (a
      # NaN from a diverged actor step still shows).
      name: jnp.sum(jnp.where(actor_steps, v, 0.0)) / jnp.sum(actor_steps)
      if name == "actor_loss"
      else jnp.mean(v)
      for name, v in metrics.items()
    }
    metrics.update(loop_metrics(ts, infos))
    # Checked by the driver at the chunk boundary: a seed whose losses or params (targets and
    # optimizer states included) went non-finite must stop the run, not train on silently.
    losses = [v for name, v in metrics.items() if name in agent.metric_names]
    metrics["finite"] = all_finite((ts.agent, losses))
    return ts, metrics

  def evaluate_state(ts: TrainState):
    return evaluate(ts.agent.actor_params, ts.seed)

  return Trainer(init, collect_chunk, train_chunk, evaluate_state, env, agent, networks)


class CompiledTrainer(NamedTuple):
  """``Trainer`` functions vmapped over seeds and jitted (states are donated)."""

  init: Any
  collect_chunk: Any
  train_chunk: Any
  evaluate: Any
  trainer: Trainer


def compile_trainer(trainer: Trainer) -> CompiledTrainer:
  return CompiledTrainer(
    init=jax.jit(jax.vmap(trainer.init)),
    collect_chunk=jax.jit(jax.vmap(trainer.collect_chunk), donate_argnums=0),
    train_chunk=jax.jit(jax.vmap(trainer.train_chunk), donate_argnums=0),
    evaluate=jax.jit(jax.vmap(trainer.evaluate)),
    trainer=trainer,
  )


def precompile(
  compiled: CompiledTrainer,
  seeds: np.ndarray,
  prior_params: Any = None,
  collect: bool = True,
) -> CompiledTrainer:
  """Compiles ``init``, the chunk and the evaluation functions ahead of time for ``seeds``,
  before ``init`` runs and allocates the replay buffers, so compile memory and buffer memory do
  not add up in the peak RSS. Returns the trainer with those functions replaced by their
  executables (same calls, same donation); ``collect=False`` leaves collection to compile on
  first use."""
  abstract = jax.eval_shape(compiled.init, seeds, prior_params)
  compiled = compiled._replace(
    init=compiled.init.lower(seeds, prior_params).compile(),
    collect_chunk=compiled.collect_chunk.lower(abstract).compile()
    if collect
    else compiled.collect_chunk,
    train_chunk=compiled.train_chunk.lower(abstract).compile(),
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
):
  """Runs one chunk starting at env step ``step`` (a Python int): random-action collection
  before ``start_steps`` (and before ``refill_until``, after a buffer-less resume), else
  training."""
  if step < max(config.start_steps, refill_until):
    return compiled.collect_chunk(states)
  return compiled.train_chunk(states)


# ----------------------------------------------------------------------------- the driver


class RunResult(NamedTuple):
  config: TrainConfig
  states: TrainState
  evals: list[dict[str, Any]]  # rows: step, seed, return, wall_time
  metrics: list[dict[str, Any]]
  out: Path | None


def _prepare_out(config: TrainConfig) -> Path | None:
  if config.out is None:
    return None
  out = Path(config.out)
  if out.exists() and any(out.iterdir()):
    if not config.overwrite:
      raise TapjaxError(
        f"--out {out} already exists and is not empty; pass --overwrite to replace it, "
        "or --resume to continue it"
      )
    shutil.rmtree(out)
  out.mkdir(parents=True, exist_ok=True)
  (out / "config.json").write_text(config.to_json())
  return out


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
  if not rows:
    return
  tmp = path.with_suffix(".tmp")
  with tmp.open("w", newline="") as f:
    writer = csv.DictWriter(f, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
  os.replace(tmp, path)


def _read_csv(path: Path) -> list[dict[str, Any]]:
  if not path.exists():
    return []
  with path.open() as f:
    rows = list(csv.DictReader(f))
  conv = lambda v: float(v) if v not in ("", "nan") else float("nan")  # noqa: E731
  return [{k: (int(v) if k in ("step", "seed") else conv(v)) for k, v in r.items()} for r in rows]


class _StopOnSignal:
  """Turns the first SIGINT/SIGTERM into a flag the loop reads at the next chunk boundary (a
  jitted chunk cannot be cut short); a second signal interrupts at once."""

  def __init__(self):
    self.signum: int | None = None
    self._old = {}
    if threading.current_thread() is threading.main_thread():
      for sig in (signal.SIGINT, signal.SIGTERM):
        self._old[sig] = signal.signal(sig, self._handle)

  def _handle(self, signum, frame):
    if self.signum is not None:
      self.restore()
      raise KeyboardInterrupt
    self.signum = signum

  def restore(self):
    for sig, handler in self._old.items():
      signal.signal(sig, handler)
    self._old = {}


def _interrupt(out, step, states, evals, metrics_rows, config, signum) -> Interrupted:
  """Saves everything at ``step`` so ``--resume`` continues exactly, and says how."""
  from tapjax import checkpoint

  name = signal.Signals(signum).name
  if out is None:
    return Interrupted(f"stopped by {name} at step {step}; no --out, nothing saved", signum)
  _write_csv(out / "evals.csv", evals)
  _write_csv(out / "metrics.csv", metrics_rows)
  checkpoint.save(
    out / "checkpoints", step, states, config.keep_checkpoints, config.checkpoint_buffers
  )
  return Interrupted(
    f"stopped by {name} at step {step}; checkpoint saved, continue with: "
    f"tapjax train --resume {out}",
    signum,
  )


def _nonfinite_error(out, step, bad_seeds) -> TapjaxError:
  from tapjax import checkpoint

  saved = checkpoint.steps(out / "checkpoints") if out is not None else []
  last = f"step {saved[-1]} in {out / 'checkpoints'}" if saved else "none saved"
  return TapjaxError(
    f"non-finite loss or params (NaN/inf) at step {step} in seed(s) "
    f"{', '.join(map(str, bad_seeds.tolist()))}; stopped without saving this state; last good "
    f"checkpoint: {last} (lower the learning rates, or --resume from it)"
  )


def run(config: TrainConfig, resume: bool = False, without_buffers: bool = False) -> RunResult:
  """Trains ``config.seeds`` seeds in one process; writes the run directory if ``config.out``.

  ``resume`` continues from the latest checkpoint; ``without_buffers`` accepts one saved with
  ``checkpoint_buffers=False``: the buffers restart empty and the next ``start_steps`` (at
  least one chunk) are collected with random actions, without updates, as at a run's start.
  """
  from tapjax import checkpoint, plotting

  config = resolve(config)
  validate(config)
  prior = load_prior(config) if get_potential(config.shaping).needs_prior else None
  out = Path(config.out) if resume else _prepare_out(config)
  seeds = np.arange(config.seed, config.seed + config.seeds, dtype=np.int32)
  trainer = make_trainer(config, prior)
  prior_params = None if prior is None else prior.params
  saved = checkpoint.steps(out / "checkpoints") if resume else []
  collect = not saved or saved[-1] < config.start_steps or without_buffers
  t_start = time.perf_counter()
  compiled = precompile(compile_trainer(trainer), seeds, prior_params, collect)
  states = compiled.init(seeds, prior_params)
  evals: list[dict[str, Any]] = []
  metrics_rows: list[dict[str, Any]] = []
  wall_offset = 0.0
  step = 0
  refill_until = 0  # random-action collection (no updates) up to here, after a buffer-less resume
  if resume:
    states, step = checkpoint.restore_latest(out / "checkpoints", states, without_buffers)
    if step and int(np.max(jax.device_get(states.replay.size))) == 0:  # buffers were left out
      refill_until = step + max(config.start_steps, config.chunk_steps)
    evals = [r for r in _read_csv(out / "evals.csv") if r["step"] <= step]
    metrics_rows = [r for r in _read_csv(out / "metrics.csv") if r["step"] <= step]
    wall_offset = max([r["wall_time"] for r in evals], default=0.0)

  def wall():
    return wall_offset + time.perf_counter() - t_start

  def do_eval(states, step):
    returns = np.asarray(jax.device_get(compiled.evaluate(states)))  # [seeds, episodes]
    w = wall()
    for s, r in zip(seeds, returns.mean(axis=1), strict=True):
      evals.append({"step": step, "seed": int(s), "return": float(r), "wall_time": round(w, 2)})
    return float(returns.mean())

  last_eval = do_eval(states, 0) if step == 0 else evals[-1]["return"] if evals else float("nan")
  if out is not None:
    _write_csv(out / "evals.csv", evals)

  bar = None
  if config.progress:
    from tqdm.auto import tqdm

    bar = tqdm(total=config.steps, initial=step, unit="step", desc=config.task, dynamic_ncols=True)
    bar.set_postfix(eval=f"{last_eval:.1f}")
  stop = _StopOnSignal()
  try:
    while step < config.steps:
      states, m = advance(compiled, config, states, step, refill_until)
      step += config.chunk_steps
      m = jax.device_get(m)
      finite = np.asarray(m.pop("finite"))
      for i, s in enumerate(seeds):
        metrics_rows.append(
          {"step": step, "seed": int(s), **{k: float(np.asarray(v)[i]) for k, v in m.items()}}
        )
      if not finite.all():
        if out is not None:
          _write_csv(out / "metrics.csv", metrics_rows)
        raise _nonfinite_error(out, step, seeds[~finite])
      if isinstance(states.replay, CompactReplayState):
        overflow = np.asarray(jax.device_get(states.replay.overflow))
        if overflow.any():
          raise TapjaxError(
            f"replay buffer of seed(s) {', '.join(map(str, seeds[overflow].tolist()))} lost "
            f"episode boundaries at step {step}: more than {replay_lib.FAULT_SLACK} physics "
            "faults within its window; rerun with --no-compact-replay"
          )
      if step % config.eval_every == 0 or step == config.steps:
        last_eval = do_eval(states, step)
        if bar is None:
          print(f"step {step}: eval mean {last_eval:.1f}, wall {wall():.0f}s", flush=True)
        if out is not None:
          _write_csv(out / "evals.csv", evals)
          _write_csv(out / "metrics.csv", metrics_rows)
      if out is not None and config.checkpoint_every and step % config.checkpoint_every == 0:
        _write_csv(out / "metrics.csv", metrics_rows)
        checkpoint.save(
          out / "checkpoints", step, states, config.keep_checkpoints, config.checkpoint_buffers
        )
      if out is not None and config.potential_every and step % config.potential_every == 0:
        save_potential(out, step, states.agent.target_params)
      if bar is not None:
        bar.update(config.chunk_steps)
        bar.set_postfix(eval=f"{last_eval:.1f}")
      if stop.signum is not None and step < config.steps:
        raise _interrupt(out, step, states, evals, metrics_rows, config, stop.signum)
  finally:
    stop.restore()
    if bar is not None:
      bar.close()

  if out is not None:
    _write_csv(out / "evals.csv", evals)
    _write_csv(out / "metrics.csv", metrics_rows)
    if step not in checkpoint.steps(out / "checkpoints"):
      checkpoint.save(
        out / "checkpoints", step, states, config.keep_checkpoints, config.checkpoint_buffers
      )
    if step not in checkpoint.steps(out / POTENTIALS_DIR):
      save_potential(out, step, states.agent.target_params)
    plotting.learning_curve(
      {config.shaping: evals},
      out / "learning_curve.png",
      title=f"{config.algo} {config.task}, {config.seeds} seeds",
    )
    summary = {
      "steps": step,
      "seeds": config.seeds,
      "wall_time_s": round(wall(), 1),
      "final_eval_mean": float(np.mean([r["return"] for r in evals if r["step"] == step])),
    }
    if prior is not None:  # which prior stage and seeds shaped this run
      summary |= {"prior_step": prior.step, "prior_seeds": list(prior.prior_seeds)}
      if prior.fit_loss is not None:  # HuRL-MC: final regression MSE of h per seed
        summary["heuristic_fit_mse"] = [round(float(x), 6) for x in prior.fit_loss]
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
  return RunResult(config, states, evals, metrics_rows, out)
