"""TAP theory on small finite MDPs: Eq. (9), Prop. 1, Theorem 2 and the TAP-Self fixed point."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tapjax import theory

GAMMA = 0.9


def two_state_mdp(terminal=(False, False)) -> theory.FiniteMDP:
  p = jnp.array([[[0.0, 1.0]], [[0.5, 0.5]]])  # one action
  r = jnp.array([[1.0], [2.0]])
  return theory.FiniteMDP(p, r, jnp.array(terminal), jnp.ones(2, bool))


def mdps(num=4, num_states=6, num_actions=3, **kw):
  keys = jax.random.split(jax.random.PRNGKey(7), num)
  return [theory.random_mdp(k, num_states, num_actions, **kw) for k in keys]


def test_shaped_reward_matches_hand_computation():
  phi = jnp.array([1.0, 3.0])
  # s0 -> s1 surely: 1 + 0.5 * 3 - 1 = 1.5 ; s1 -> s0 or s1: 2 + 0.5 * (0.5 * 1 + 0.5 * 3) - 3 = 0
  got = theory.shaped_reward(two_state_mdp(), phi, 0.5)
  np.testing.assert_allclose(got[:, 0], [1.5, 0.0], atol=1e-6)
  # s1 terminal: entering it has no next potential. s0: 1 - 1 = 0 ; s1: 2 + 0.5 * 0.5 * 1 - 3
  got = theory.shaped_reward(two_state_mdp((False, True)), phi, 0.5)
  np.testing.assert_allclose(got[:, 0], [0.0, -0.75], atol=1e-6)


def test_value_iteration_matches_closed_form():
  # One action, s0 -> s1 -> {s0, s1}: V = r + gamma P V, solved by hand as a 2x2 linear system.
  mdp = two_state_mdp()
  q = theory.solve_q_star(mdp, 0.5)
  v = np.linalg.solve(np.eye(2) - 0.5 * np.array([[0.0, 1.0], [0.5, 0.5]]), [1.0, 2.0])
  np.testing.assert_allclose(q[:, 0], v, rtol=1e-5)
  np.testing.assert_allclose(theory.q_pi(mdp, jnp.zeros(2, jnp.int32), 0.5)[:, 0], v, rtol=1e-5)


@pytest.mark.parametrize("terminal", [False, True])
def test_policy_invariance_and_eq9_for_any_potential(terminal):
  for i, mdp in enumerate(mdps()):
    if terminal:
      mdp = mdp._replace(terminal=jnp.arange(6) == 5, mask=jnp.arange(6) != 5)
    phi = 10.0 * jax.random.normal(jax.random.PRNGKey(i), (6,))
    check = theory.policy_invariance(mdp, GAMMA, phi)
    assert bool(check.same_greedy)
    assert float(check.eq9_error) < 1e-4
    # Eq. (9) for a fixed (non-optimal) policy too: Q^pi_Phi + Phi = Q^pi.
    pi = jax.random.randint(jax.random.PRNGKey(100 + i), (6,), 0, 3)
    gap = theory.q_pi(mdp, pi, GAMMA, phi) + phi[:, None] - theory.q_pi(mdp, pi, GAMMA)
    assert float(theory.sup_norm(mdp, gap)) < 1e-3


def test_shaping_without_gamma_breaks_eq9():
  # r + Phi(s') - Phi(s) is not potential-based for gamma < 1: the check above must see it.
  mdp = mdps(1)[0]
  phi = 10.0 * jax.random.normal(jax.random.PRNGKey(0), (6,))
  wrong = mdp._replace(r=mdp.r + mdp.p @ phi - phi[:, None])
  gap = theory.solve_q_star(wrong, GAMMA) + phi[:, None] - theory.solve_q_star(mdp, GAMMA)
  assert float(theory.sup_norm(mdp, gap)) > 0.1


@pytest.mark.parametrize("scale", [0.25, 0.5, 0.9, 1.0])
def test_theorem2_bounds_hold(scale):
  eps = 1e-3
  for mdp in mdps(reward_low=0.1):  # rewards > 0, so Q* > 0 and 0 < Phi = scale * V* <= ||Q*||
    phi = scale * theory.solve_q_star(mdp, GAMMA).max(-1)
    c = theory.theorem2(mdp, GAMMA, eps, phi)
    assert c.n_ns <= math.ceil(c.bound_ns)  # part 1
    assert c.n_s <= math.ceil(c.bound_s)  # part 2
    assert c.bound_s < c.bound_ns  # part 3
    assert c.n_s <= c.n_ns


def test_theorem2_real_valued_bound_can_be_exceeded_by_rounding():
  # Q_0 = 0 and rewards > 0: the error falls at almost exactly rate gamma, so the first n with
  # error <= eps is ceil(bound), above the paper's real-valued bound (83.74 here).
  mdp = theory.random_mdp(jax.random.PRNGKey(0), 8, 3, reward_low=0.1)
  phi = 0.5 * theory.solve_q_star(mdp, GAMMA).max(-1)
  c = theory.theorem2(mdp, GAMMA, 1e-3, phi)
  assert c.bound_ns < c.n_ns <= math.ceil(c.bound_ns)


def test_theorem2_a_prior_from_iteration_k_saves_k_iterations():
  # Shaped iteration from 0 with Phi = max_a Q_k is unshaped iteration from Q_{k+1} after one
  # step, so it reaches eps exactly k iterations sooner: "a later prior learns faster".
  eps = 1e-3
  mdp = mdps(1, reward_low=0.1)[0]
  q_star = theory.solve_q_star(mdp, GAMMA)
  n_ns = int(theory.iterations_to_eps(mdp, GAMMA, eps, q_star))
  assert n_ns > 40
  for k in (1, 5, 20, 40):
    phi = theory.value_iteration(mdp, GAMMA, k).max(-1)
    assert int(theory.iterations_to_eps(mdp, GAMMA, eps, q_star, phi)) == n_ns - k


def test_theorem2_bound_formula():
  assert theory.theorem2_bound(0.1, 10.0, 0.9) == pytest.approx(math.log(0.01) / math.log(0.9))
  assert theory.theorem2_bound(1.0, 0.5, 0.9) == 0.0


@pytest.mark.parametrize("eta", [1.0, 0.0, 0.5, 2.0])
@pytest.mark.parametrize("terminal", [False, True])
def test_tap_self_fixed_point_is_the_value_over_one_plus_eta(terminal, eta):
  # eta 1 is the paper's TAP-Self (V = V*/2); others are BSRS's scale (experiments/cartpole_eta).
  for mdp in mdps(3):
    if terminal:
      mdp = mdp._replace(terminal=jnp.arange(6) == 0, mask=jnp.arange(6) != 0)
    q_star = theory.solve_q_star(mdp, GAMMA)
    v_star = q_star.max(-1)
    expected = q_star - eta * v_star[:, None] / (1 + eta)
    # Q* - eta V*/(1 + eta) is a fixed point of r + (1 + eta) gamma V(s') - eta V(s),
    # independently of any iteration ...
    residual = theory.tap_self_operator(mdp, expected, GAMMA, eta) - expected
    assert float(theory.sup_norm(mdp, residual)) < 1e-4
    # ... and the damped iteration from 0 finds it, with V = V*/(1 + eta) and the same greedy
    # policy.
    q = theory.tap_self_iteration(mdp, GAMMA, 400, eta=eta)
    assert float(theory.sup_norm(mdp, q - expected)) < 1e-4
    assert float(theory.sup_norm(mdp, q.max(-1) - v_star / (1 + eta))) < 1e-4
    keep = np.asarray(mdp.mask)
    np.testing.assert_array_equal(theory.greedy(q)[keep], theory.greedy(q_star)[keep])


def test_tap_self_undamped_iteration_diverges_on_a_cycle():
  # Deterministic 2-cycle: P has eigenvalue -1, so 2 gamma P - I has one of modulus 1 + 2 gamma.
  p = jnp.array([[[0.0, 1.0]], [[1.0, 0.0]]])
  mdp = theory.FiniteMDP(p, jnp.array([[1.0], [0.0]]), jnp.zeros(2, bool), jnp.ones(2, bool))
  assert float(jnp.abs(theory.tap_self_iteration(mdp, GAMMA, 30, lr=1.0)).max()) > 1e3
  v_star = theory.solve_q_star(mdp, GAMMA)[:, 0]
  damped = theory.tap_self_iteration(mdp, GAMMA, 400, lr=0.5)[:, 0]
  np.testing.assert_allclose(damped, v_star / 2, atol=1e-4)


def test_tap_self_hard_target_oscillates():
  mdp = mdps(1)[0]
  v_star = theory.solve_q_star(mdp, GAMMA).max(-1)
  phis = theory.tap_self_hard_target(mdp, GAMMA, 3)
  np.testing.assert_allclose(phis[1], v_star, atol=1e-4)
  np.testing.assert_allclose(phis[2], 0.0, atol=1e-4)
  np.testing.assert_allclose(phis[3], v_star, atol=1e-4)
