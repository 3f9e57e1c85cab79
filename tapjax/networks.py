"""Actor and twin-critic MLPs (paper Appendix B: 256-256 ReLU, tanh actor).

Weights use PyTorch's default fan-in uniform scale (the TD3 authors' code); biases start at 0.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp

_torch_like = nn.initializers.variance_scaling(1.0 / 3.0, "fan_in", "uniform")


class MLP(nn.Module):
  hidden: Sequence[int]
  out: int

  @nn.compact
  def __call__(self, x: chex.Array) -> chex.Array:
    for width in self.hidden:
      x = nn.relu(nn.Dense(width, kernel_init=_torch_like)(x))
    return nn.Dense(self.out, kernel_init=_torch_like)(x)


class Actor(nn.Module):
  """Deterministic policy: obs [..., obs_dim] -> action in [-1, 1]^action_dim."""

  hidden: Sequence[int]
  action_dim: int

  @nn.compact
  def __call__(self, obs: chex.Array) -> chex.Array:
    return jnp.tanh(MLP(self.hidden, self.action_dim)(obs))


class Critic(nn.Module):
  """An ensemble of ``num`` critics as one vmapped module: (obs, a) -> [num, ..., out]."""

  hidden: Sequence[int]
  num: int = 2
  out: int = 1

  @nn.compact
  def __call__(self, obs: chex.Array, action: chex.Array) -> chex.Array:
    ensemble = nn.vmap(
      MLP,
      variable_axes={"params": 0},
      split_rngs={"params": True},
      in_axes=None,
      out_axes=0,
      axis_size=self.num,
    )
    x = jnp.concatenate([obs, action], axis=-1)
    y = ensemble(self.hidden, self.out)(x)
    return y[..., 0] if self.out == 1 else y


class Networks(NamedTuple):
  """Pure apply functions and initialisers of an actor-critic pair."""

  actor_init: Any  # (key) -> actor params
  critic_init: Any  # (key) -> critic params
  actor: Any  # (actor params, obs [B, obs_dim]) -> [B, action_dim]
  critic: Any  # (critic params, obs [B, obs_dim], a [B, action_dim]) -> [num, B(, out)]
  critic_member: Any  # (critic params, i, obs, a) -> [B(, out)], only ensemble member i
  obs_dim: int
  action_dim: int


def make_networks(
  obs_dim: int, action_dim: int, hidden: Sequence[int], num_critics: int = 2, critic_out: int = 1
) -> Networks:
  actor = Actor(tuple(hidden), action_dim)
  critic = Critic(tuple(hidden), num_critics, critic_out)
  member = MLP(tuple(hidden), critic_out)

  def critic_member(params, i, obs, action):
    # Runs one member of the ensemble alone (half the FLOPs of evaluating both twins).
    p = jax.tree.map(lambda x: x[i], params["VmapMLP_0"])
    y = member.apply({"params": p}, jnp.concatenate([obs, action], axis=-1))
    return y[..., 0] if critic_out == 1 else y

  obs = jnp.zeros((1, obs_dim), jnp.float32)
  act = jnp.zeros((1, action_dim), jnp.float32)
  return Networks(
    actor_init=lambda key: actor.init(key, obs)["params"],
    critic_init=lambda key: critic.init(key, obs, act)["params"],
    actor=lambda p, o: actor.apply({"params": p}, o),
    critic=lambda p, o, a: critic.apply({"params": p}, o, a),
    critic_member=critic_member,
    obs_dim=obs_dim,
    action_dim=action_dim,
  )


def param_shapes(params: Any) -> dict[str, tuple[int, ...]]:
  """Flat {path: shape} of a param pytree, used to compare a prior with the target task."""
  flat = jax.tree_util.tree_flatten_with_path(params)[0]
  return {jax.tree_util.keystr(path): tuple(leaf.shape) for path, leaf in flat}
