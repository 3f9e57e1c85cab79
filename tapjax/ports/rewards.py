"""dm_control's ``rewards.tolerance`` in JAX: the shaped rewards of the Control Suite.

Written from dm_control's documented definition (``dm_control.utils.rewards``): 1 inside
``bounds``, and outside them a sigmoid of the distance to the nearest bound in units of
``margin``, scaled so that it equals ``value_at_margin`` at distance 1. It is here and not
taken from Playground (whose JAX line has ended, tapjax/ports/base.py) so that the suite
depends on nothing of Playground's. tests/test_port_rewards.py checks every sigmoid against
dm_control's own function.
"""

from __future__ import annotations

import math

import jax.numpy as jnp

SIGMOIDS = (
  "gaussian",
  "hyperbolic",
  "long_tail",
  "reciprocal",
  "cosine",
  "linear",
  "quadratic",
  "tanh_squared",
)


def _sigmoid(x: jnp.ndarray, value_at_1: float, kind: str) -> jnp.ndarray:
  """A sigmoid of ``x >= 0`` with value 1 at 0 and ``value_at_1`` at 1."""
  bounded = kind in ("cosine", "linear", "quadratic")
  if not (0 <= value_at_1 < 1 if bounded else 0 < value_at_1 < 1):
    interval = "[0, 1)" if bounded else "(0, 1)"
    raise ValueError(f"value_at_margin must be in {interval} for sigmoid {kind!r}: {value_at_1}")
  if kind == "gaussian":
    return jnp.exp(-0.5 * (x * math.sqrt(-2 * math.log(value_at_1))) ** 2)
  if kind == "hyperbolic":
    return 1 / jnp.cosh(x * math.acosh(1 / value_at_1))
  if kind == "long_tail":
    return 1 / ((x * math.sqrt(1 / value_at_1 - 1)) ** 2 + 1)
  if kind == "reciprocal":
    return 1 / (jnp.abs(x) * (1 / value_at_1 - 1) + 1)
  if kind == "tanh_squared":
    return 1 - jnp.tanh(x * math.atanh(math.sqrt(1 - value_at_1))) ** 2
  if kind == "cosine":
    s = x * math.acos(2 * value_at_1 - 1) / math.pi
    return jnp.where(jnp.abs(s) < 1, (1 + jnp.cos(math.pi * s)) / 2, 0.0)
  if kind == "linear":
    s = x * (1 - value_at_1)
    return jnp.where(jnp.abs(s) < 1, 1 - s, 0.0)
  if kind == "quadratic":
    s = x * math.sqrt(1 - value_at_1)
    return jnp.where(jnp.abs(s) < 1, 1 - s * s, 0.0)
  raise ValueError(f"unknown sigmoid {kind!r}; valid: {', '.join(SIGMOIDS)}")


def tolerance(
  x: jnp.ndarray,
  bounds: tuple[float, float] = (0.0, 0.0),
  margin: float = 0.0,
  sigmoid: str = "gaussian",
  value_at_margin: float = 0.1,
) -> jnp.ndarray:
  """1 where ``bounds[0] <= x <= bounds[1]``; outside, ``sigmoid`` of the distance to the
  nearest bound divided by ``margin`` (0 outside if ``margin`` is 0). dm_control's
  ``rewards.tolerance``, elementwise, float32 under JAX."""
  lower, upper = bounds
  if lower > upper:
    raise ValueError(f"bounds must be (lower, upper) with lower <= upper: {bounds}")
  if margin < 0:
    raise ValueError(f"margin must be non-negative: {margin}")
  x = jnp.asarray(x)
  in_bounds = (lower <= x) & (x <= upper)
  if margin == 0:  # float32, not weakly typed: a state leaf's type must not change under jit
    return in_bounds.astype(jnp.float32)
  distance = jnp.where(x < lower, lower - x, x - upper) / margin
  return jnp.where(in_bounds, 1.0, _sigmoid(distance, value_at_margin, sigmoid))
