"""MJX ports of DeepMind Control Suite tasks (tapjax's own and Playground's), with time limits.

Two suites: a bare task name (``humanoid_walk``) is tapjax's own port (``tapjax.ports``, built
from dm_control's models and task code and checked against dm_control); ``playground/<task>``
is MuJoCo Playground's port, kept for comparison with Playground-based work (its physics and
resets differ from dm_control's: experiments/playground_vs_dmc/table.md). A run directory
saved before the faithful suite records bare names that meant Playground's ports;
``tapjax.config`` reads those as ``playground/<task>``.

Playground's own training wrapper is not used: it auto-resets to a cached first state and
overwrites the final observation. Here every reset draws a fresh random initial state, a time
limit is a truncation (the transition keeps the true last observation ``obs_t`` and bootstraps
through it), and a step whose physics went non-finite is flagged as a fault: the caller resets
that environment, counts it, and never stores the transition.
"""

from __future__ import annotations

import contextlib
import functools
import io
import sys
from collections.abc import Iterator
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
from flax import struct

from tapjax import ports
from tapjax.tasks import (  # noqa: F401  (re-exported: the task table's home is tapjax.tasks)
  PLAYGROUND_PREFIX,
  TASKS,
  TaskSpec,
  file_safe,
  task_spec,
)


def jit(task: str, fun: Any, **kwargs: Any) -> Any:
  """``jax.jit(fun, **kwargs)`` with the XLA options ``task`` needs (``TaskSpec``); every
  program that steps or resets ``task``'s environment is compiled through this."""
  options = dict(task_spec(task).compiler_options)
  return jax.jit(fun, compiler_options=options or None, **kwargs)


# What mujoco/mjx/warp/__init__.py prints (a bare print to stdout, when mujoco.mjx is first
# imported) if warp-lang is not installed; `make venv` leaves warp out, as tapjax always runs
# MJX with impl="jax". Neither logging nor warnings is involved, so stdout is filtered.
_WARP_ABSENT_LINES = frozenset(
  {
    "Failed to import warp: No module named 'warp'\n",
    "Failed to import mujoco_warp: No module named 'warp'\n",
  }
)


@contextlib.contextmanager
def _without_warp_absent_lines() -> Iterator[None]:
  """Drops exactly MJX's two "no warp" lines from what the body prints to stdout.

  Everything else is passed on unchanged, once the body has finished (a broken warp install
  still shows its error). Not jittable; Python-side only.
  """
  captured = io.StringIO()
  try:
    with contextlib.redirect_stdout(captured):
      yield
  finally:
    for line in captured.getvalue().splitlines(keepends=True):
      if line not in _WARP_ABSENT_LINES:
        sys.stdout.write(line)


@functools.cache
def load_task(task: str) -> Any:
  """Builds the task's MJX environment, always with ``impl="jax"`` (Warp is 20-80x slower on
  CPU): a tapjax port (``source == "tapjax"``, a brax ``Env``) from ``tapjax.ports``, a
  Playground task from ``mujoco_playground.dm_control_suite`` (an ``MjxEnv``). Both have
  ``reset``, ``step``, ``mj_model``, ``dt`` and ``render``; their states ``obs``, ``reward``
  and ``done``.
  """
  spec = task_spec(task)
  with _without_warp_absent_lines():
    if spec.source == "tapjax":
      env = ports.load(spec.playground_name)
    else:
      from mujoco_playground import dm_control_suite

      env = dm_control_suite.load(spec.playground_name, config_overrides={"impl": "jax"})
  if jax.process_count() > 1:
    # MJX's put_model places the model on jax.devices()[0], which in a multi-process job is
    # process 0's: put it again on this process's own (Playground keeps it in _mjx_model).
    device = jax.local_devices()[0]
    if spec.source == "tapjax":
      env.place(device)
    else:
      from mujoco import mjx

      env._mjx_model = mjx.put_model(env.mj_model, impl="jax", device=device)
  return env


class Transition(NamedTuple):
  """One environment transition, rlax-style time indices."""

  obs_tm1: chex.Array  # [obs_dim]
  a_tm1: chex.Array  # [action_dim]
  r_t: chex.Array  # []
  discount_t: chex.Array  # [] stored rows: d, 0 only if obs_t is a true terminal (DMC has
  # none), else 1; sampled batches: the bootstrap discount gamma^k d (replay.sample_n_staged)
  obs_t: chex.Array  # [obs_dim] the true next observation, also at a time limit
  extras: dict[str, chex.Array] = {}  # noqa: RUF012  columns a shaping method asked for
  # (``tapjax.shaping.Column``, e.g. DPBRS's return so far), {} for the others; never mutated


@struct.dataclass
class EnvState:
  """One environment's state. Arrays only."""

  pipeline: Any  # the task's own state (brax State for tapjax's ports, Playground's State)
  t: chex.Array  # [] int32, steps taken in the current episode
  episode_return: chex.Array  # [] float32, return of the current episode so far
  key: chex.Array  # [2] uint32, draws the next fresh initial state


class StepInfo(NamedTuple):
  valid: chex.Array  # [] bool, False when the physics went non-finite (do not store)
  fault: chex.Array  # [] bool, physics fault: the env was reset
  truncated: chex.Array  # [] bool, time limit reached: the env was reset
  episode_return: chex.Array  # [] return of the episode that just ended (else 0)
  # [] bool, the task's own success test on the stepped state (Meta-World's
  # ``metrics["success"]``); None for a task without one (the Control Suite's).
  success: chex.Array | None = None


class Env(NamedTuple):
  """Pure functions over ``EnvState`` for one environment; batch with ``vmap``."""

  reset: Any  # (key) -> EnvState
  step: Any  # (EnvState, action) -> (EnvState, Transition, StepInfo)
  obs_dim: int
  action_dim: int
  episode_length: int


def make_env(task: str, episode_length: int | None = None) -> Env:
  """Wraps a task: fresh random resets, truncation at ``episode_length`` (None: the task's own,
  ``TaskSpec.episode_length``), NaN faults."""
  spec = task_spec(task)
  if episode_length is None:
    episode_length = spec.episode_length
  inner = load_task(task)

  def reset(key: chex.Array) -> EnvState:
    key, k_reset = jax.random.split(key)
    pipeline = inner.reset(k_reset)
    return EnvState(
      pipeline=pipeline,
      t=jnp.zeros((), jnp.int32),
      episode_return=jnp.zeros((), jnp.float32),
      key=key,
    )

  def step(state: EnvState, action: chex.Array) -> tuple[EnvState, Transition, StepInfo]:
    chex.assert_shape(action, (spec.action_dim,))
    nxt = inner.step(state.pipeline, action)
    fault = (nxt.done > 0) | ~jnp.all(jnp.isfinite(nxt.obs)) | ~jnp.isfinite(nxt.reward)
    t = state.t + 1
    truncated = (t >= episode_length) & ~fault
    transition = Transition(
      obs_tm1=state.pipeline.obs,
      a_tm1=action,
      r_t=nxt.reward.astype(jnp.float32),
      discount_t=jnp.ones((), jnp.float32),
      obs_t=nxt.obs,
    )
    episode_return = state.episode_return + jnp.where(fault, 0.0, nxt.reward)
    # A fresh random initial state is drawn every step and selected where an episode ends.
    # Under vmap a lax.cond becomes this select anyway.
    fresh = reset(state.key)
    done = fault | truncated
    stepped = EnvState(pipeline=nxt, t=t, episode_return=episode_return, key=state.key)
    new_state = jax.tree.map(lambda a, b: jnp.where(done, a, b), fresh, stepped)
    info = StepInfo(
      valid=~fault,
      fault=fault,
      truncated=truncated,
      episode_return=jnp.where(truncated, episode_return, 0.0),
      success=(nxt.metrics["success"] > 0) & ~fault if "success" in nxt.metrics else None,
    )
    return new_state, transition, info

  # Jitted with inline=True: each is traced once per abstract signature and its jaxpr cached,
  # so a run's init, chunks and evaluation (each inside its own jit) reuse one trace of the
  # physics instead of tracing MJX's Python again; inlined into the caller's jaxpr, the
  # compiled programs stay the same (bit for bit: experiments/agent_interface_bit_identity).
  return Env(
    jax.jit(reset, inline=True),
    jax.jit(step, inline=True),
    spec.obs_dim,
    spec.action_dim,
    episode_length,
  )
