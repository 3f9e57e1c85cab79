"""Frozen priors for TAP-Same and TAP-Cross (paper Sec. 5): another run's target networks.

A run saves its target networks (the params TAP's potential needs) under ``RUN/potentials/STEP``
every ``--potential-every`` steps and at its end. A later run restores them as a
frozen pytree and shapes with ``phi(prior_params, obs) = V_prior(obs)``, evaluated with the
prior run's own networks as its ``config.json`` records them (algo, widths, critic), so a prior
needs only the target task's observation and action sizes. Runs made before potential saves
existed are read from their full checkpoints instead.

Which prior seed shapes which target seed is explicit: by default target seed ``i`` (the i-th
seed of the run) uses prior seed ``(i + 1) mod N`` of the N prior seeds, so no seed is shaped
by its own history when a run is its own prior's continuation; ``--prior-seed k`` uses prior
seed k for every target seed.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np

from tapjax import checkpoint, rundir
from tapjax.agents import make_agent, make_agent_networks
from tapjax.config import TrainConfig, read_config, resolve
from tapjax.errors import TapjaxError
from tapjax.sweep import points
from tapjax.tasks import task_spec

TARGETS_IN_CHECKPOINT = ".agent.target_params"
"""Where a train state's target networks sit in its checkpoints (``tapjax.trainer.TrainState``)."""


class Prior(NamedTuple):
  """A restored prior: its run's config, the step it was saved at, its potential function and
  its target params per *target* seed (leading axis = the target run's seeds)."""

  config: TrainConfig
  step: int
  phi: Any  # (TargetParams, obs [B, obs_dim]) -> [B]
  params: Any  # TargetParams (HuRL-MC: the fitted heuristic's params), leaves [seeds, ...]
  prior_seeds: tuple[int, ...]  # prior seed index used by each target seed
  fit_loss: Any = None  # HuRL-MC: the final regression loss per target seed


def save_potential(run_dir: Path, step: int, target_params: Any) -> None:
  """Saves the target networks (all seeds) of a run at ``step``; all such saves are kept."""
  tree = {"actor": target_params.actor, "critic": target_params.critic}
  checkpoint.save(Path(run_dir) / rundir.POTENTIALS, step, tree, keep=None)


def seed_map(num_seeds: int, num_prior_seeds: int, prior_seed: int) -> tuple[int, ...]:
  """Prior seed index for each target seed: ``(i + 1) mod N``, or ``prior_seed`` for all."""
  if prior_seed >= 0:
    if prior_seed >= num_prior_seeds:
      raise TapjaxError(
        f"--prior-seed {prior_seed} is out of range: the prior has {num_prior_seeds} seeds "
        f"(valid: 0..{num_prior_seeds - 1}, or -1 for seed i <- (i + 1) mod {num_prior_seeds})"
      )
    return (prior_seed,) * num_seeds
  return tuple((i + 1) % num_prior_seeds for i in range(num_seeds))


def read_run_config(run_dir: Path, label: str) -> TrainConfig:
  """The resolved config of the run in ``run_dir``: one run (a sweep's grid point, not the
  sweep's top directory). Errors begin with ``label`` (``--prior D``, or ``D``)."""
  config = resolve(read_config(run_dir, label))
  if config.sweep:
    raise TapjaxError(
      f"{label} is a --sweep run; pass one of its grid points, e.g. "
      f"{run_dir / points(config)[0].name}"
    )
  return config


def prior_config(config: TrainConfig) -> tuple[Path, TrainConfig]:
  """The ``--prior`` run's directory and config."""
  run_dir = Path(config.prior)
  return run_dir, read_run_config(run_dir, f"--prior {run_dir}")


def check_compatible(config: TrainConfig, prior: TrainConfig) -> None:
  """Refuses a prior whose task differs in observation/action size (the paper's stated
  limitation). What the shaping method itself refuses (TAP-Same: another task; TAP-Cross: the
  same task) its ``Entry.check_prior`` says (``tapjax.shaping.load_prior``)."""

  want, have = task_spec(config.task), task_spec(prior.task)
  if (want.obs_dim, want.action_dim) != (have.obs_dim, have.action_dim):
    raise TapjaxError(
      f"--prior {config.prior} was trained on {prior.task} (obs {have.obs_dim}, action "
      f"{have.action_dim}) but {config.task} has obs {want.obs_dim}, action {want.action_dim}; "
      "a prior needs equal observation and action sizes"
    )


def prior_agent(prior: TrainConfig):
  """The agent (networks and value function) of the run whose config is ``prior``."""
  spec = task_spec(prior.task)
  networks = make_agent_networks(prior, spec.obs_dim, spec.action_dim)
  return make_agent(prior, networks)


def restore_targets(run_dir: Path, prior: TrainConfig, step: int) -> tuple[Any, int]:
  """Target params [prior seeds, ...] at ``step`` (0: the latest), from ``potentials/`` or,
  for runs without potential saves, from the full checkpoints."""
  agent = prior_agent(prior)
  keys = jax.random.split(jax.random.PRNGKey(0), prior.seeds)
  targets_like = jax.eval_shape(jax.vmap(agent.init), keys).target_params
  pot_dir, ckpt_dir = run_dir / rundir.POTENTIALS, run_dir / rundir.CHECKPOINTS
  saved = checkpoint.steps(pot_dir)
  if saved and (step == 0 or step in saved):
    step = step or saved[-1]
    like = {"actor": targets_like.actor, "critic": targets_like.critic}
    tree = checkpoint.restore(pot_dir, step, like)
    return type(targets_like)(actor=tree["actor"], critic=tree["critic"]), step
  in_ckpt = checkpoint.steps(ckpt_dir)
  if step == 0 and in_ckpt or step in in_ckpt:
    step = step or in_ckpt[-1]
    return checkpoint.restore_part(ckpt_dir, step, TARGETS_IN_CHECKPOINT, targets_like), step
  available = sorted(set(saved) | set(in_ckpt))
  raise TapjaxError(
    f"--prior {run_dir} has no saved potential at step {step}; available steps: "
    + (", ".join(map(str, available)) if available else "none (no potentials/ or checkpoints/)")
  )


def load_targets(run_dir: str | Path, step: int = 0) -> tuple[TrainConfig, Any, int]:
  """A run's config, its saved target networks [seeds, ...] at ``step`` (0: latest), and the
  step; for notebooks and analysis. ``value_function(config)`` evaluates them."""
  run_dir, prior = prior_config(TrainConfig(prior=str(run_dir)))
  targets, step = restore_targets(run_dir, prior, step)
  return prior, targets, step


def value_function(config: TrainConfig) -> Any:
  """(TargetParams, obs [B, obs_dim]) -> V(obs) [B] with the networks of ``config``'s run."""
  return prior_agent(config).value


def snapshot_steps(run_dir: Path, max_step: int = 0) -> list[int]:
  """The saved stages of a run (``potentials/``, else its checkpoints) up to ``max_step``
  (0: all)."""
  saved = checkpoint.steps(run_dir / rundir.POTENTIALS)
  saved = saved or checkpoint.steps(run_dir / rundir.CHECKPOINTS)
  return [s for s in saved if max_step == 0 or s <= max_step]


def open_prior(config: TrainConfig) -> tuple[Path, TrainConfig, tuple[int, ...]]:
  """The ``--prior`` run of ``config``: its directory, its config (checked against this run's
  task and method) and the prior seed of each target seed; nothing is restored yet."""
  run_dir, prior = prior_config(config)
  check_compatible(config, prior)
  return run_dir, prior, seed_map(config.seeds, prior.seeds, config.prior_seed)


def load_prior(config: TrainConfig) -> Prior:
  """Restores the frozen prior named by ``config.prior`` for each of ``config.seeds`` seeds:
  the prior run's target networks at ``--prior-step``, evaluated with its own value function
  (its networks, in this run's ``matmul_dtype``). Every check runs before anything is
  compiled. (HuRL-MC fits its heuristic on top of this
  module: ``tapjax.shaping.hurl.load_prior``.)"""
  run_dir, prior, prior_seeds = open_prior(config)
  targets, step = restore_targets(run_dir, prior, config.prior_step)
  index = np.asarray(prior_seeds)
  params = jax.tree.map(lambda x: np.asarray(x)[index], targets)
  phi = value_function(dataclasses.replace(prior, matmul_dtype=config.matmul_dtype))
  return Prior(prior, step, phi, params, prior_seeds)


def random_prior(config: TrainConfig, key: int = 0) -> Prior:
  """A stand-in prior for ``config``'s task: target networks of ``config``'s widths and algo
  at a fresh random initialisation, one per seed (for benchmarks: the same passes as a
  trained prior; its potential means nothing)."""
  prior = dataclasses.replace(config, shaping="base", prior=None)
  agent = prior_agent(prior)
  keys = jax.random.split(jax.random.PRNGKey(key), config.seeds)
  params = jax.vmap(agent.init)(keys).target_params
  return Prior(prior, 0, agent.value, params, tuple(range(config.seeds)))
