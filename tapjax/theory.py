"""Exact checks of the TAP paper's theory on finite MDPs (Sec. 4, Appendix E).

All by dynamic programming with known transition tables, so the claims can be checked to
floating-point precision:

* Policy invariance (Prop. 1, Eq. 12) and the value relation Eq. (9): with shaped reward
  ``r + gamma * E[(1 - terminal') Phi(s')] - Phi(s)`` for *any* potential Phi, the shaped optimal
  values are ``Q*_Phi(s, a) = Q*(s, a) - Phi(s)``, so the greedy policies agree. Eq. (9) also
  holds for the values of any fixed policy (``q_pi``).
* Theorem 2: value iteration from Q_0 = 0 reaches ``||Q_n - Q*|| <= eps`` within
  ``ln(eps / ||Q*||) / ln(gamma)`` iterations; with a fixed prior potential Phi (shaped iteration
  from 0, error measured on ``Q_n + Phi`` as Eq. 9 says) within
  ``ln(eps / ||Phi - Q*||) / ln(gamma)``. The shaped iterates are exactly unshaped value
  iteration started from Phi, hence the bound (``iterations_to_eps``). Norms are sup norms over
  the counted states (``mask``) and all actions. The contraction gives ``n <= ceil(bound)``: the
  real-valued bound as the paper writes it can be exceeded by a fraction of an iteration (a
  random MDP where VI's error decays at almost exactly rate gamma shows it; see the tests).
* TAP-Self: with Phi the agent's *own* value V(s) = max_a Q(s, a) the target is
  ``r + 2 gamma V(s') - V(s)``, whose fixed point is ``V = V*/2`` and ``Q = Q* - V*/2``
  (same greedy policy). Plain iteration of that operator need not contract (its linearisation
  ``2 gamma P - I`` can have modulus > 1), so ``tap_self_iteration`` damps it with a step size
  (0.5 makes the contraction factor gamma). With BSRS's scale eta on the shaping term the
  target is ``r + (1 + eta) gamma V(s') - eta V(s)``: fixed point ``V = V*/(1 + eta)``,
  ``Q = Q* - eta V*/(1 + eta)``, and the step ``1/(1 + eta)`` makes the factor gamma again.
  A hard target copy -- Phi fixed until the shaped problem is solved, then refreshed -- maps
  Phi to V* - Phi and oscillates with period 2 (``tap_self_hard_target``); a Polyak target
  averages that map and converges to V*/2.

A transition into a terminal state ends the episode: no bootstrap and no next potential.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp


class FiniteMDP(NamedTuple):
  """A finite MDP with S states and A actions."""

  p: chex.Array  # [S, A, S] float32; P(s' | s, a)
  r: chex.Array  # [S, A] float32; expected reward of (s, a)
  terminal: chex.Array  # [S] bool; entering such a state ends the episode
  mask: chex.Array  # [S] bool; states counted in norms and policy comparisons


def random_mdp(
  key: chex.PRNGKey,
  num_states: int,
  num_actions: int,
  reward_low: float = 0.0,
  reward_high: float = 1.0,
  concentration: float = 0.5,
) -> FiniteMDP:
  """Dirichlet transitions and uniform rewards, no terminal states."""
  k_p, k_r = jax.random.split(key)
  alpha = jnp.full((num_states,), concentration)
  p = jax.random.dirichlet(k_p, alpha, (num_states, num_actions))
  r = jax.random.uniform(k_r, (num_states, num_actions), minval=reward_low, maxval=reward_high)
  return FiniteMDP(p=p, r=r, terminal=jnp.zeros(num_states, bool), mask=jnp.ones(num_states, bool))


def _continue(mdp: FiniteMDP) -> chex.Array:
  """[S]: 1 for non-terminal next states (bootstrap and next potential count), else 0."""
  return 1.0 - mdp.terminal.astype(jnp.float32)


def shaped_reward(mdp: FiniteMDP, phi: chex.Array, gamma: float) -> chex.Array:
  """Expected TAP-shaped reward, Eqs. (6)-(7): r + gamma E[(1 - term') Phi(s')] - Phi(s).

  phi [S] -> [S, A].
  """
  chex.assert_shape(phi, mdp.terminal.shape)
  return mdp.r + gamma * mdp.p @ (_continue(mdp) * phi) - phi[:, None]


def bellman_optimality(
  mdp: FiniteMDP, q: chex.Array, gamma: float, phi: chex.Array | None = None
) -> chex.Array:
  """One value-iteration backup (Eq. 14) of q [S, A], with the Phi-shaped reward if given."""
  chex.assert_shape(q, mdp.r.shape)
  r = mdp.r if phi is None else shaped_reward(mdp, phi, gamma)
  return r + gamma * mdp.p @ (_continue(mdp) * q.max(-1))


@jax.jit
def value_iteration(
  mdp: FiniteMDP,
  gamma: float,
  num_iters: int,
  phi: chex.Array | None = None,
  q0: chex.Array | None = None,
) -> chex.Array:
  """``num_iters`` backups from q0 (default 0). [S, A]."""
  q0 = jnp.zeros_like(mdp.r) if q0 is None else q0
  return jax.lax.fori_loop(0, num_iters, lambda _, q: bellman_optimality(mdp, q, gamma, phi), q0)


def solve_q_star(
  mdp: FiniteMDP, gamma: float, phi: chex.Array | None = None, num_iters: int | None = None
) -> chex.Array:
  """Q* (or Q*_Phi) to float32 precision: enough backups that gamma^n * ||Q*|| < 1e-7 * ||Q*||."""
  num_iters = math.ceil(math.log(1e-7) / math.log(gamma)) + 10 if num_iters is None else num_iters
  return value_iteration(mdp, gamma, num_iters, phi)


def sup_norm(mdp: FiniteMDP, x: chex.Array) -> chex.Array:
  """max over counted states and all actions of |x|; x [S, A] or [S]."""
  x = x if x.ndim == 2 else x[:, None]
  return jnp.max(jnp.where(mdp.mask[:, None], jnp.abs(x), 0.0))


def greedy(q: chex.Array) -> chex.Array:
  """argmax_a q [S, A] -> [S] int32."""
  return jnp.argmax(q, axis=-1).astype(jnp.int32)


@jax.jit
def q_pi(mdp: FiniteMDP, pi: chex.Array, gamma: float, phi: chex.Array | None = None) -> chex.Array:
  """Exact Q^pi (shaped with Phi if given) of a deterministic policy pi [S], by a linear solve
  of Q = r + gamma P [(1 - term') Q(s', pi(s'))]. [S, A]."""
  s, a = mdp.r.shape
  r = mdp.r if phi is None else shaped_reward(mdp, phi, gamma)
  next_pi = jax.nn.one_hot(pi, a) * _continue(mdp)[:, None]  # [S', A']
  transition = (mdp.p[:, :, :, None] * next_pi[None, None]).reshape(s * a, s * a)
  q = jnp.linalg.solve(jnp.eye(s * a) - gamma * transition, r.reshape(-1))
  return q.reshape(s, a)


class InvarianceCheck(NamedTuple):
  same_greedy: chex.Array  # [] bool; over counted states
  eq9_error: chex.Array  # [] float32; ||Q*_Phi + Phi - Q*||


def policy_invariance(mdp: FiniteMDP, gamma: float, phi: chex.Array) -> InvarianceCheck:
  """Prop. 1 and Eq. (9) at the optimum, for a potential phi [S]."""
  q_star = solve_q_star(mdp, gamma)
  q_shaped = solve_q_star(mdp, gamma, phi)
  same = jnp.all(jnp.where(mdp.mask, greedy(q_star) == greedy(q_shaped), True))
  return InvarianceCheck(same, sup_norm(mdp, q_shaped + phi[:, None] - q_star))


@jax.jit
def iterations_to_eps(
  mdp: FiniteMDP,
  gamma: float,
  eps: float,
  q_star: chex.Array,
  phi: chex.Array | None = None,
  max_iters: int = 100_000,
) -> chex.Array:
  """Theorem 2's n: first n with ||Q_n - Q*|| <= eps, for value iteration from Q_0 = 0; with a
  potential, Q_n = Qshaped_n + Phi (Eq. 9). Returns max_iters if never reached. [] int32."""
  phi_sa = jnp.zeros_like(mdp.r) if phi is None else jnp.broadcast_to(phi[:, None], mdp.r.shape)
  error = lambda q: sup_norm(mdp, q + phi_sa - q_star)

  def cond(carry):
    n, q = carry
    return (error(q) > eps) & (n < max_iters)

  def body(carry):
    n, q = carry
    return n + 1, bellman_optimality(mdp, q, gamma, phi)

  n, _ = jax.lax.while_loop(cond, body, (jnp.int32(0), jnp.zeros_like(mdp.r)))
  return n


def theorem2_bound(eps: float, initial_error: float, gamma: float) -> float:
  """ln(eps / ||Q_0 - Q*||) / ln(gamma): Theorem 2's bound (parts 1 and 2); 0 if already
  within eps."""
  return max(0.0, math.log(eps / initial_error) / math.log(gamma))


class Theorem2Check(NamedTuple):
  n_ns: int  # iterations without shaping
  n_s: int  # iterations with the prior potential
  bound_ns: float  # ln(eps / ||Q*||) / ln(gamma)
  bound_s: float  # ln(eps / ||Phi - Q*||) / ln(gamma)


def theorem2(mdp: FiniteMDP, gamma: float, eps: float, phi: chex.Array) -> Theorem2Check:
  """Counts and bounds of Theorem 2 for one potential. Python-side (returns floats)."""
  q_star = solve_q_star(mdp, gamma)
  n_ns = int(iterations_to_eps(mdp, gamma, eps, q_star))
  n_s = int(iterations_to_eps(mdp, gamma, eps, q_star, phi))
  bound_ns = theorem2_bound(eps, float(sup_norm(mdp, q_star)), gamma)
  bound_s = theorem2_bound(eps, float(sup_norm(mdp, phi[:, None] - q_star)), gamma)
  return Theorem2Check(n_ns, n_s, bound_ns, bound_s)


def tap_self_operator(mdp: FiniteMDP, q: chex.Array, gamma: float, eta: float = 1.0) -> chex.Array:
  """TAP-Self target with Phi = V = max_a q, shaping scaled by eta:
  r + (1 + eta) gamma E[(1 - term') V(s')] - eta V(s). [S, A]."""
  chex.assert_shape(q, mdp.r.shape)
  v = q.max(-1)
  return mdp.r + (1.0 + eta) * gamma * mdp.p @ (_continue(mdp) * v) - eta * v[:, None]


@jax.jit
def tap_self_iteration(
  mdp: FiniteMDP,
  gamma: float,
  num_iters: int,
  lr: float | None = None,
  q0: chex.Array | None = None,
  eta: float = 1.0,
) -> chex.Array:
  """Damped iteration q <- q + lr (T_self q - q), lr 1/(1 + eta) unless given; its fixed point
  is Q* - eta V*/(1 + eta) (Q* - V*/2 at eta 1). [S, A]."""
  q0 = jnp.zeros_like(mdp.r) if q0 is None else q0
  lr = 1.0 / (1.0 + eta) if lr is None else lr
  step = lambda _, q: q + lr * (tap_self_operator(mdp, q, gamma, eta) - q)
  return jax.lax.fori_loop(0, num_iters, step, q0)


@functools.partial(jax.jit, static_argnames=("gamma", "num_refresh"))
def tap_self_hard_target(mdp: FiniteMDP, gamma: float, num_refresh: int) -> chex.Array:
  """Potentials of TAP-Self with a hard target refreshed only after the shaped problem is solved:
  Phi_0 = 0, Phi_{k+1} = max_a Q*_{Phi_k} = V* - Phi_k. Returns [num_refresh + 1, S]."""

  def refresh(phi, _):
    phi_next = solve_q_star(mdp, gamma, phi).max(-1)
    return phi_next, phi_next

  phi0 = jnp.zeros(mdp.terminal.shape)
  _, phis = jax.lax.scan(refresh, phi0, None, length=num_refresh)
  return jnp.concatenate([phi0[None], phis])
