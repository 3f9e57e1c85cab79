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
