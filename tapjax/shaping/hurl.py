"""HuRL (Cheng et al., 2021), the paper's shaping baseline (Sec. 5), as in the authors' code.

Not PBRS: the critic learns the reshaped problem with reward ``r + (1 - lam) * gamma * d * h(s')``
and discount ``lam * gamma * d``, lam annealed from ``--hurl-lambda0`` to 1 over training
(``hurl_lambda``), where HuRL is the base algorithm exactly. The heuristic h is frozen: a value
net fit to Monte-Carlo returns of the prior run's saved snapshots rolled out on the target task
(``--hurl-heuristic mc``, HuRL-MC as the paper; ``tapjax.shaping.heuristics``) or the prior's own
V_prior (``critic``).
"""

from __future__ import annotations

import math
from typing import Any

import chex
import jax
import jax.numpy as jnp
import numpy as np

from tapjax.envs import make_env
from tapjax.errors import TapjaxError
from tapjax.shaping import priors
from tapjax.shaping.base import Entry, Method, Shaped, ShapingInput
from tapjax.shaping.heuristics import fit_mc_heuristic

_ARTANH_099 = math.atanh(0.99)
HEURISTICS = ("mc", "critic")
"""``--hurl-heuristic`` values: a value net fit to Monte-Carlo returns, or the prior's critic
(``load_prior``; ``tapjax.choices.HURL_HEURISTICS`` names them for the config)."""


def hurl_lambda(
  updates: chex.Array, lambda0: float, epoch_updates: int, n_epochs: float
) -> chex.Array:
  """HuRL's mixing coefficient after ``updates`` critic updates, as in the authors' code:

      lam_k = lam0 + (1 - lam0) * min(1, tanh(k / (N - 1) * artanh(0.99)) / 0.99)

  clipped to [0, 1], with epoch k = updates // epoch_updates (it changes once per epoch) and
  N = ls_rate * (training epochs) passed as ``n_epochs``; lam reaches 1 at epoch N - 1.
  """
  k = (updates // epoch_updates).astype(jnp.float32)
  ramp = jnp.tanh(k / max(n_epochs - 1.0, 1.0) * _ARTANH_099) / 0.99
  return jnp.clip(lambda0 + (1.0 - lambda0) * jnp.minimum(1.0, ramp), 0.0, 1.0)


def heuristic_terms(
  h: Any, params: Any, obs_t: chex.Array, discount_t: chex.Array, lam: chex.Array
) -> tuple[chex.Array, chex.Array]:
  """HuRL's reshaped problem on a batch: the extra reward ``(1 - lam) * discount_t * h(obs_t)``
  and the new discount ``lam * discount_t`` (``discount_t`` includes gamma and is 0 at a true
  terminal, which also masks h). The target is then ``r + extra + discount * Q'``.

  Shapes: obs_t [B, obs_dim]; discount_t [B]; lam [] -> ([B], [B]).
  """
  chex.assert_rank([obs_t, discount_t, lam], [2, 1, 0])
  h_t = h(params, obs_t)
  chex.assert_equal_shape([h_t, discount_t])
  extra = jax.lax.stop_gradient((1.0 - lam) * discount_t * h_t)
  return extra, lam * discount_t


def schedule(config: Any) -> tuple[float, int, float]:
  """``hurl_lambda``'s (lambda0, epoch_updates, n_epochs) for a run: an epoch is
  ``chunk_steps`` updates, and the run trains (steps - start_steps) / chunk_steps epochs,
  times ``hurl_ls_rate``."""
  epochs = (config.steps - config.start_steps) // config.chunk_steps
  return config.hurl_lambda0, config.chunk_steps, config.hurl_ls_rate * epochs


def make(config: Any, prior: Any) -> Method:
  _, epoch_updates, n_epochs = schedule(config)  # lambda0 is traced: x.hp["hurl_lambda0"]

  def init(frozen: Any) -> Any:
    return frozen  # h's params, never updated

  def apply(frozen: Any, x: ShapingInput) -> Shaped:
    lam = hurl_lambda(x.updates, x.hp["hurl_lambda0"], epoch_updates, n_epochs)
    extra, discount = heuristic_terms(prior.phi, frozen, x.batch.obs_t, x.batch.discount_t, lam)
    return Shaped(extra, discount, {"hurl_lambda": lam})

  return Method("hurl", apply, init=init, metric_names=("hurl_lambda",))


def validate(config: Any) -> None:
  if not 0.0 <= config.hurl_lambda0 <= 1.0:
    raise TapjaxError(f"--hurl-lambda0 must be in [0, 1], got {config.hurl_lambda0}")
  if not config.hurl_ls_rate > 0.0:
    raise TapjaxError(f"--hurl-ls-rate must be > 0, got {config.hurl_ls_rate}")
  if config.hurl_heuristic not in HEURISTICS:
    raise TapjaxError(f"--hurl-heuristic must be 'mc' or 'critic', got {config.hurl_heuristic!r}")
  for name in ("hurl_mc_episodes", "hurl_mc_fit_steps"):
    value = getattr(config, name)
    if not isinstance(value, int) or value <= 0:
      raise TapjaxError(f"--{name.replace('_', '-')} must be a positive integer, got {value!r}")
  if config.shaping_scale != 1.0:
    raise TapjaxError(
      f"--shaping-scale scales PBRS methods (tap-self, tap-same, tap-cross, dpbrs); HuRL is not "
      f"PBRS and has --hurl-lambda0 instead, got --shaping-scale {config.shaping_scale}"
    )
  if config.n_step != 1:
    raise TapjaxError(
      f"--shaping {config.shaping} supports --n-step 1 only (HuRL's discount changes every "
      f"step), got {config.n_step}"
    )


def load_prior(config: Any):
  """``--hurl-heuristic critic``: the prior's V_prior as ``priors.load_prior`` restores it;
  ``mc``: every saved snapshot of each target seed's prior seed (up to ``--prior-step``) is
  rolled out on the target task and a value net is fit to their returns (HuRL-MC)."""
  if config.hurl_heuristic == "critic":
    return priors.load_prior(config)
  run_dir, prior, prior_seeds = priors.open_prior(config)
  steps = priors.snapshot_steps(run_dir, config.prior_step)
  if not steps:
    priors.restore_targets(run_dir, prior, config.prior_step)  # raises, listing saved steps
  actors = [priors.restore_targets(run_dir, prior, s)[0].actor for s in steps]
  index = np.asarray(prior_seeds)
  # [target seeds, snapshots, ...]: target seed i rolls out every stage of its prior seed.
  snapshots = jax.tree.map(lambda *xs: np.stack([np.asarray(x)[index] for x in xs], 1), *actors)
  env = make_env(config.task, config.episode_length)
  h, params, loss = fit_mc_heuristic(config, env, priors.prior_agent(prior).act, snapshots)
  return priors.Prior(prior, steps[-1], h, params, tuple(prior_seeds), loss)


HURL = Entry(
  make,
  validate=validate,
  needs_prior=True,
  load_prior=load_prior,
  budget_bound="HuRL's lambda anneals from --hurl-lambda0 to 1 over the run's --steps "
  "(tapjax.shaping.hurl.schedule): under a longer budget lambda would drop back below 1, and "
  "the steps trained so far followed another schedule",
)
