"""Actor and twin-critic MLPs (paper Appendix B: 256-256 ReLU, tanh actor).

Weights use PyTorch's default fan-in uniform scale (the TD3 authors' code); biases start at 0.

``matmul_dtype="bfloat16"`` runs every layer's matmul on bfloat16 inputs with float32
accumulation and a float32 result (``lax.dot_general(..., preferred_element_type=float32)``);
params, biases, activations, the gradients' accumulation and everything outside the matmuls
stay float32. Flax's ``Dense(dtype=bfloat16)`` is not that: it also adds the bias and returns
the activations in bfloat16, and was slower than float32 on this CPU (issue 16).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp

from tapjax.choices import MATMUL_DTYPES

_torch_like = nn.initializers.variance_scaling(1.0 / 3.0, "fan_in", "uniform")

MIN_BF16_WIDTH = 8  # narrower outputs stay float32 (see MLP)


def _transposed(a: chex.Array) -> chex.Array:
  """``a.T`` of a 2-D array, materialised in row-major order. XLA folds a plain transpose into
  the dot that consumes it; the dot then contracts its left operand's first dimension, which
  XLA:CPU's YNNPACK path rejects (it also decides, before layouts are assigned, to upcast such
  a bfloat16 dot to float32), so the weight gradient ran as a float32 Eigen dot. Flattening
  behind an optimisation barrier makes the transpose a real copy (a few percent of the dot's
  time at 256 x 256)."""
  rows, cols = a.shape
  return jax.lax.optimization_barrier(a.T.reshape(-1)).reshape(cols, rows)


def _dot_bf16(lhs: chex.Array, rhs: chex.Array, lhs_dim: int, rhs_dim: int) -> chex.Array:
  """Contracts ``lhs``'s ``lhs_dim`` with ``rhs``'s ``rhs_dim``; bfloat16 in, float32 out."""
  dims = (((lhs_dim,), (rhs_dim,)), ((), ()))
  return jax.lax.dot_general(lhs, rhs, dims, preferred_element_type=jnp.float32)


@jax.custom_vjp
def _dense_bf16(x: chex.Array, w: chex.Array) -> chex.Array:
  """``x @ w`` (x [..., in], w [in, out], float32) on bfloat16-rounded inputs, float32
  accumulation and result; the gradient's two matmuls likewise (cotangent rounded to bf16)."""
  return _dense_bf16_fwd(x, w)[0]


def _dense_bf16_fwd(x, w):
  xb, wb = x.astype(jnp.bfloat16), w.astype(jnp.bfloat16)
  return _dot_bf16(xb, wb, x.ndim - 1, 0), (xb, wb)


def _dense_bf16_bwd(residuals, g):
  xb, wb = residuals
  gb = g.astype(jnp.bfloat16)
  dx = _dot_bf16(gb, wb, g.ndim - 1, 1)  # g @ w.T: YNNPACK takes a transposed right operand
  x2, g2 = xb.reshape(-1, xb.shape[-1]), gb.reshape(-1, gb.shape[-1])
  dw = _dot_bf16(_transposed(x2), g2, 1, 0)  # x.T @ g, with x.T row-major (see _transposed)
  return dx, dw


_dense_bf16.defvjp(_dense_bf16_fwd, _dense_bf16_bwd)


def matmul(dtype: str):
  """The ``dot_general`` a ``Dense`` layer uses for ``dtype`` (one of ``MATMUL_DTYPES``):
  None (XLA's float32 dot) or ``_dense_bf16``: bfloat16 inputs, float32 accumulation and
  result, forward and both gradient matmuls."""
  if dtype == "float32":
    return None
  if dtype != "bfloat16":
    raise ValueError(f"unknown matmul dtype {dtype!r}; valid: {', '.join(MATMUL_DTYPES)}")

  def dot_general(lhs, rhs, dimension_numbers, precision=None, preferred_element_type=None):
    (contract, batch) = dimension_numbers
    if contract != ((lhs.ndim - 1,), (0,)) or batch != ((), ()) or rhs.ndim != 2:
      raise ValueError(f"bfloat16 matmuls support Dense's x @ kernel only, got {dimension_numbers}")
    return _dense_bf16(lhs, rhs)

  return dot_general


class MLP(nn.Module):
  hidden: Sequence[int]
  out: int
  matmul_dtype: str = "float32"

  @nn.compact
  def __call__(self, x: chex.Array) -> chex.Array:
    dot = matmul(self.matmul_dtype)
    for width in self.hidden:
      x = nn.relu(nn.Dense(width, kernel_init=_torch_like, dot_general=dot)(x))
    # A 1-wide output (TD3's critics) is a matrix-vector product, which XLA:CPU runs in its own
    # float32 code whatever the input dtype: rounding its inputs would only add converts.
    head = dot if self.out >= MIN_BF16_WIDTH else None
    return nn.Dense(self.out, kernel_init=_torch_like, dot_general=head)(x)


class Actor(nn.Module):
  """Deterministic policy: obs [..., obs_dim] -> action in [-1, 1]^action_dim."""

  hidden: Sequence[int]
  action_dim: int
  matmul_dtype: str = "float32"

  @nn.compact
  def __call__(self, obs: chex.Array) -> chex.Array:
    return jnp.tanh(MLP(self.hidden, self.action_dim, self.matmul_dtype)(obs))


class Critic(nn.Module):
  """An ensemble of ``num`` critics as one vmapped module: (obs, a) -> [num, ..., out]."""

  hidden: Sequence[int]
  num: int = 2
  out: int = 1
  matmul_dtype: str = "float32"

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
    y = ensemble(self.hidden, self.out, self.matmul_dtype)(x)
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
  obs_dim: int,
  action_dim: int,
  hidden: Sequence[int],
  num_critics: int = 2,
  critic_out: int = 1,
  matmul_dtype: str = "float32",
) -> Networks:
  actor = Actor(tuple(hidden), action_dim, matmul_dtype)
  critic = Critic(tuple(hidden), num_critics, critic_out, matmul_dtype)
  member = MLP(tuple(hidden), critic_out, matmul_dtype)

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
