"""A uniform FIFO replay buffer for one seed, as arrays; batch over seeds with ``vmap``.

Only environment data is stored. Shaped rewards are computed from the params of the moment a
batch is used (TAP paper Eqs. 6-7), so nothing derived from a network ever enters the buffer.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
from flax import struct

from tapjax.envs import Transition


@struct.dataclass
class ReplayState:
  obs_tm1: chex.Array  # [capacity, obs_dim]
  a_tm1: chex.Array  # [capacity, action_dim]
  r_t: chex.Array  # [capacity]
  discount_t: chex.Array  # [capacity]
  obs_t: chex.Array  # [capacity, obs_dim]
  pos: chex.Array  # [] int32, next write index
  size: chex.Array  # [] int32, number of stored transitions


def init(capacity: int, obs_dim: int, action_dim: int) -> ReplayState:
  z = lambda *shape: jnp.zeros(shape, jnp.float32)  # noqa: E731
  return ReplayState(
    obs_tm1=z(capacity, obs_dim),
    a_tm1=z(capacity, action_dim),
    r_t=z(capacity),
    discount_t=z(capacity),
    obs_t=z(capacity, obs_dim),
    pos=jnp.zeros((), jnp.int32),
    size=jnp.zeros((), jnp.int32),
  )


def add(state: ReplayState, transition: Transition, valid: chex.Array) -> ReplayState:
  """Writes one transition at ``pos`` if ``valid``; an invalid one leaves the buffer unchanged."""
  capacity = state.r_t.shape[0]

  def put(buf, x):
    return buf.at[state.pos].set(jnp.where(valid, x, buf[state.pos]))

  inc = valid.astype(jnp.int32)
  return ReplayState(
    obs_tm1=put(state.obs_tm1, transition.obs_tm1),
    a_tm1=put(state.a_tm1, transition.a_tm1),
    r_t=put(state.r_t, transition.r_t),
    discount_t=put(state.discount_t, transition.discount_t),
    obs_t=put(state.obs_t, transition.obs_t),
    pos=(state.pos + inc) % capacity,
    size=jnp.minimum(state.size + inc, capacity),
  )


def sample(state: ReplayState, key: chex.Array, batch_size: int) -> Transition:
  """Uniform sample with replacement from the stored transitions (as the TD3 authors' code)."""
  idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(state.size, 1))
  return Transition(
    obs_tm1=state.obs_tm1[idx],
    a_tm1=state.a_tm1[idx],
    r_t=state.r_t[idx],
    discount_t=state.discount_t[idx],
    obs_t=state.obs_t[idx],
  )


# ---------------------------------------------------------------- chunk-local staging
#
# Inside a jitted chunk the replay buffer is read (sampled) and written (one transition) every
# step. With the buffer in the scan carry, XLA copies the whole buffer before each write: the
# sample's gather is fused into a consumer scheduled after the write, so the write cannot be in
# place (measured: humanoid, 1e6 transitions, 2 seeds, 128 -> 17.5 seed-steps/s). A chunk
# therefore leaves the big buffer untouched (read-only, outside the carry), writes its K new
# transitions to a small staging array, samples from the logical buffer "big buffer with the
# staged rows written at pos, pos+1, ...", and ``commit`` writes the staged rows once at the end.
# Samples are bit-identical to adding and sampling step by step: the same index draws the
# same row.


@struct.dataclass
class Staging:
  """Up to K transitions of the current chunk, not yet in the buffer."""

  data: Transition  # leaves [K, ...]
  count: chex.Array  # [] int32, rows written


def stage_init(k: int, obs_dim: int, action_dim: int) -> Staging:
  z = lambda *shape: jnp.zeros(shape, jnp.float32)  # noqa: E731
  data = Transition(z(k, obs_dim), z(k, action_dim), z(k), z(k), z(k, obs_dim))
  return Staging(data=data, count=jnp.zeros((), jnp.int32))


def stage_add(stage: Staging, transition: Transition, valid: chex.Array) -> Staging:
  """Appends ``transition`` if ``valid`` (as ``add`` would write it)."""
  k = stage.data.r_t.shape[0]
  i = jnp.where(valid, stage.count, k)  # an invalid row goes out of bounds: dropped
  data = jax.tree.map(lambda buf, x: buf.at[i].set(x, mode="drop"), stage.data, transition)
  return Staging(data=data, count=stage.count + valid.astype(jnp.int32))


def sample_staged(
  state: ReplayState, stage: Staging, key: chex.Array, batch_size: int
) -> Transition:
  """``sample`` of the buffer as it would be after adding the staged rows; ``state`` is only
  read. Needs K <= capacity (``TrainConfig`` checks chunk_steps against the capacity)."""
  capacity = state.r_t.shape[0]
  size = jnp.minimum(state.size + stage.count, capacity)
  idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(size, 1))
  offset = (idx - state.pos) % capacity  # rows pos, pos+1, ... (mod capacity) are staged
  staged = offset < stage.count
  j = jnp.where(staged, offset, 0)

  def read(buf, st):
    mask = staged.reshape((-1,) + (1,) * (buf.ndim - 1))
    return jnp.where(mask, st[j], buf[idx])

  big = Transition(state.obs_tm1, state.a_tm1, state.r_t, state.discount_t, state.obs_t)
  return jax.tree.map(read, big, stage.data)


def commit(state: ReplayState, stage: Staging) -> ReplayState:
  """Writes the staged rows at pos, pos+1, ... (mod capacity) in one scatter per array."""
  capacity = state.r_t.shape[0]
  k = stage.data.r_t.shape[0]
  j = jnp.arange(k)
  idx = jnp.where(j < stage.count, (state.pos + j) % capacity, capacity)  # unused: dropped

  def put(buf, rows):
    return buf.at[idx].set(rows, mode="drop")

  return ReplayState(
    obs_tm1=put(state.obs_tm1, stage.data.obs_tm1),
    a_tm1=put(state.a_tm1, stage.data.a_tm1),
    r_t=put(state.r_t, stage.data.r_t),
    discount_t=put(state.discount_t, stage.data.discount_t),
    obs_t=put(state.obs_t, stage.data.obs_t),
    pos=(state.pos + stage.count) % capacity,
    size=jnp.minimum(state.size + stage.count, capacity),
  )
