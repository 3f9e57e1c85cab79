"""DPBRS (Badnava et al.), a baseline of the paper's Sec. 5, reconstructed from summaries of its
paper (the paper itself was not available to us, so details may differ).

The potential of a state is its episode's return so far G, normalised by the smallest and
largest returns of the episodes completed so far, ``phi = (G - G_min) / (G_max - G_min)``
(0 until two different returns were seen), and the shaping term is Eq. (6),
``discount_t * phi(G + r) - phi(G)``. Each seed keeps its range ``[G_min, G_max]`` as its
shaping state, widened at every time limit (``observe``; an episode cut by a physics fault has
no complete return and is skipped); the replay buffer keeps each row's G before its step
(``columns``). As phi depends on G, not on the observation, this is PBRS on the MDP whose
state is augmented with G.
"""

from __future__ import annotations

from typing import Any

import chex
import jax
import jax.numpy as jnp

from tapjax.errors import TapjaxError
from tapjax.shaping.base import Column, Entry, Method, Shaped, ShapingInput
from tapjax.shaping.pbrs import validate_scale

RETURN_SO_FAR = "g_tm1"  # the replay column: the episode's return before each row's step


def dpbrs_phi(returns_range: chex.Array, g: chex.Array) -> chex.Array:
  """DPBRS's potential of returns so far ``g`` [B]: ``(g - G_min) / (G_max - G_min)`` with
  ``returns_range = [G_min, G_max]``; 0 while G_max <= G_min (no or one distinct return)."""
  chex.assert_shape(returns_range, (2,))
  g_min, g_max = returns_range[0], returns_range[1]
  width = g_max - g_min
  return jnp.where(width > 0, (g - g_min) / jnp.where(width > 0, width, 1.0), 0.0)


def episodic_shaping(
  phi: Any,
  params: Any,
  g_tm1: chex.Array,
  r_t: chex.Array,
  discount_t: chex.Array,
) -> chex.Array:
  """Eq. (6) with a potential of the return so far: ``discount_t * phi(g_tm1 + r_t) -
  phi(g_tm1)``; ``g_tm1`` is the episode's return before the step, so ``g_tm1 + r_t`` is the
  next state's. Gradients are stopped.

  Shapes: g_tm1, r_t, discount_t [B] -> [B].
  """
  chex.assert_rank([g_tm1, r_t, discount_t], 1)
  chex.assert_equal_shape([g_tm1, r_t, discount_t])
  return jax.lax.stop_gradient(discount_t * phi(params, g_tm1 + r_t) - phi(params, g_tm1))


def returns_range_init() -> chex.Array:
  """``[G_min, G_max]`` before any episode ended: an empty range (+inf, -inf)."""
  return jnp.array([jnp.inf, -jnp.inf], jnp.float32)


def returns_range_update(
  returns_range: chex.Array, ended: chex.Array, episode_return: chex.Array
) -> chex.Array:
  """Widens ``[G_min, G_max]`` by ``episode_return`` if ``ended`` (a completed episode: a
  time limit, not a physics fault, whose return is partial). Shapes: [2], [], [] -> [2]."""
  chex.assert_shape(returns_range, (2,))
  g_min = jnp.where(ended, jnp.minimum(returns_range[0], episode_return), returns_range[0])
  g_max = jnp.where(ended, jnp.maximum(returns_range[1], episode_return), returns_range[1])
  return jnp.stack([g_min, g_max]).astype(returns_range.dtype)


def make(config: Any, prior: Any = None) -> Method:
  del config, prior

  def init(frozen: Any) -> chex.Array:
    del frozen
    return returns_range_init()

  def observe(returns_range: chex.Array, info: Any) -> chex.Array:
    # The update that follows this step already normalises with this episode's return.
    return returns_range_update(returns_range, info.truncated, info.episode_return)

  def apply(returns_range: chex.Array, x: ShapingInput) -> Shaped:
    b = x.batch
    g_tm1 = b.extras[RETURN_SO_FAR]
    eta = x.hp["shaping_scale"]
    shaping_t = eta * episodic_shaping(dpbrs_phi, returns_range, g_tm1, b.r_t, b.discount_t)
    return Shaped(shaping_t, b.discount_t, {})

  return Method(
    "dpbrs",
    apply,
    init=init,
    observe=observe,
    columns=(Column(RETURN_SO_FAR, lambda env_state: env_state.episode_return),),
    state_metrics=lambda r: {"returns_min": r[0], "returns_max": r[1]},
    state_metric_names=("returns_min", "returns_max"),
  )


def validate(config: Any) -> None:
  validate_scale(config)
  if config.n_step != 1:
    raise TapjaxError(
      f"--shaping {config.shaping} supports --n-step 1 only (its potential needs the return "
      f"so far at the window's end, which the buffer does not keep), got {config.n_step}"
    )


DPBRS = Entry(make, validate=validate)
