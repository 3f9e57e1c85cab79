"""What every agent provides, so the trainer and potentials need not know which one runs."""

from __future__ import annotations

from typing import Any, NamedTuple

import chex
from flax import struct


@struct.dataclass
class TargetParams:
  """The slowly-moving target networks; TAP's potential params (paper Eq. 5)."""

  actor: Any
  critic: Any


class Agent(NamedTuple):
  """Pure functions of an agent.

  init:   (key) -> agent state (has ``.target_params`` and ``.actor_params``)
  act:    (actor_params, obs [obs_dim]) -> deterministic action [action_dim]
  value:  (TargetParams, obs [B, obs_dim]) -> [B], V(s) = Q(s, pi(s)) used as TAP potential
  update: (state, batch, potential_params, key, update_actor: static bool) -> (state, metrics)
  """

  init: Any
  act: Any
  value: Any
  update: Any


def metrics_template() -> dict[str, chex.Array]:
  import jax.numpy as jnp

  keys = ("critic_loss", "actor_loss", "q_mean", "shaping_mean", "target_mean")
  return {k: jnp.zeros((), jnp.float32) for k in keys}
