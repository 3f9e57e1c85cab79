"""What every agent provides, so the trainer and potentials need not know which one runs."""

from __future__ import annotations

from typing import Any, NamedTuple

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
  metric_names: every key ``update`` may return; keys returned only when ``update_actor`` is
    True (e.g. ``actor_loss``) are logged from the last update of each delayed-update period.
  """

  init: Any
  act: Any
  value: Any
  update: Any
  metric_names: tuple[str, ...]
