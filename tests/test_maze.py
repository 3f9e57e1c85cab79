"""The tabular maze: layout, transitions, the TAP-shaped Q-learning step, and a tiny study."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tapjax import maze as mz
from tapjax import theory

MAZE = mz.make_maze()
step_jit = jax.jit(mz.q_learning_step, static_argnums=0)
evaluate_jit = jax.jit(mz.evaluate, static_argnums=0)
UP, RIGHT, DOWN, LEFT = range(4)

# One xdist worker runs the whole module: its module fixture trains a run.
pytestmark = pytest.mark.xdist_group("maze")

# Every run in this file shares one shape of compiled trainer per leading [V, N].
TINY = dataclasses.replace(
  mz.MazeConfig(),
  seeds=1,
  steps=2000,
  eval_every=500,
  stages=(500, 1000),
  alpha=0.1,
  max_episode_steps=50,
)


def s(x, y):
  return MAZE.index(x, y)


def spec(q_init=None, phi=None, self_weight=0.0):
  n = MAZE.num_states
  return mz.RunSpec(
    q_init=jnp.zeros((n, 4)) if q_init is None else q_init,
    phi=jnp.zeros(n) if phi is None else phi,
    self_weight=jnp.float32(self_weight),
  )


def state_at(cell, q, t=0):
  return mz.QLearnState(
    q=q, q_target=q, s=jnp.int32(cell), t=jnp.int32(t), visits=jnp.zeros(MAZE.num_states, int)
  )


def test_layout_matches_the_paper_text():
  assert MAZE.cell(int(MAZE.trap)) == (0, 3)  # "trap state at the bottom left corner (0, 3)"
  assert MAZE.cell(int(MAZE.start)) == (0, 0)
  assert MAZE.cell(int(MAZE.goal)) == (4, 1)
  assert all(bool(MAZE.is_open[s(x, y)]) for x, y in mz.HIGH_VALUE_CELLS)
  assert int(MAZE.is_open.sum()) == 13


def test_moves_into_walls_or_off_the_grid_stay_put():
  ns = np.asarray(MAZE.next_state)
  assert ns[s(0, 0), UP] == s(0, 0) and ns[s(0, 0), LEFT] == s(0, 0)  # off the grid
  assert ns[s(1, 0), DOWN] == s(1, 0)  # wall (1, 1)
  assert ns[s(2, 1), RIGHT] == s(2, 1)  # wall (3, 1)
  assert ns[s(0, 3), RIGHT] == s(0, 3)  # the trap's only exit is up
  assert ns[s(0, 0), RIGHT] == s(1, 0) and ns[s(2, 2), DOWN] == s(2, 3)
  assert ns[s(4, 3), UP] == s(4, 2)


def test_only_entering_the_goal_is_terminal_with_reward_10():
  cells = np.asarray(MAZE.is_open) & (np.arange(MAZE.num_states) != int(MAZE.goal))
  terminal, reward = np.asarray(MAZE.terminal)[cells], np.asarray(MAZE.reward)[cells]
  assert np.asarray(MAZE.terminal)[s(4, 2), UP] and np.asarray(MAZE.reward)[s(4, 2), UP] == 10.0
  assert terminal.sum() == 1  # the goal's only open neighbour is (4, 2)
  assert set(np.unique(reward[~terminal])) == {-1.0}


def test_optimal_policy_takes_the_nine_step_path_through_the_high_value_cells():
  q_star = theory.solve_q_star(mz.maze_mdp(MAZE), 0.9)
  cell, path = int(MAZE.start), []
  for _ in range(20):
    cell = int(MAZE.next_state[cell, int(jnp.argmax(q_star[cell]))])
    path.append(MAZE.cell(cell))
    if cell == int(MAZE.goal):
      break
  assert path == [(1, 0), (2, 0), (2, 1), (2, 2), (2, 3), (3, 3), (4, 3), (4, 2), (4, 1)]
  # V* falls along the dead-end corridor to the trap.
  v = q_star.max(-1)
  assert float(v[s(0, 3)]) < float(v[s(0, 2)]) < float(v[s(0, 1)]) < float(v[s(0, 0)])


def test_tap_shaping_matches_hand_computation():
  phi = jnp.zeros(MAZE.num_states).at[s(0, 0)].set(2.0).at[s(1, 0)].set(3.0)
  # 0.9 * 3 - 2 = 0.7 ; into a terminal the next potential is dropped: 0 * 3 - 2 = -2
  got = mz.tap_shaping(phi, jnp.int32(s(0, 0)), jnp.int32(s(1, 0)), jnp.float32(0.9))
  np.testing.assert_allclose(got, 0.7, rtol=1e-6)
  got = mz.tap_shaping(phi, jnp.int32(s(0, 0)), jnp.int32(s(1, 0)), jnp.float32(0.0))
  np.testing.assert_allclose(got, -2.0, rtol=1e-6)


def test_q_learning_step_with_tap_matches_hand_computation():
  config = dataclasses.replace(TINY, epsilon=0.0, alpha=0.1)
  q = jnp.zeros((MAZE.num_states, 4)).at[s(0, 0), RIGHT].set(1.0).at[s(1, 0), UP].set(0.5)
  phi = jnp.zeros(MAZE.num_states).at[s(0, 0)].set(2.0).at[s(1, 0)].set(3.0)
  new = step_jit(config, MAZE, spec(phi=phi), state_at(s(0, 0), q), jax.random.PRNGKey(0))
  # greedy: right into (1, 0); r' = -1 + 0.9 * 3 - 2 = -0.3; target = -0.3 + 0.9 * 0.5 = 0.15
  # Q <- 1 + 0.1 * (0.15 - 1) = 0.915
  np.testing.assert_allclose(new.q[s(0, 0), RIGHT], 0.915, rtol=1e-6)
  assert int(new.s) == s(1, 0) and int(new.t) == 1 and int(new.visits[s(0, 0)]) == 1
  assert float(jnp.abs(new.q - q).sum()) == pytest.approx(0.085, rel=1e-5)


def test_goal_step_drops_bootstrap_and_next_potential_and_resets():
  config = dataclasses.replace(TINY, epsilon=0.0, alpha=1.0)
  q = jnp.zeros((MAZE.num_states, 4)).at[s(4, 2), UP].set(1.0).at[MAZE.goal].set(50.0)
  phi = jnp.zeros(MAZE.num_states).at[s(4, 2)].set(4.0).at[MAZE.goal].set(100.0)
  new = step_jit(config, MAZE, spec(q, phi), state_at(s(4, 2), q), jax.random.PRNGKey(0))
  np.testing.assert_allclose(new.q[s(4, 2), UP], 10.0 - 4.0, rtol=1e-6)  # alpha 1: Q = r'
  assert int(new.s) == int(MAZE.start) and int(new.t) == 0


def test_truncation_bootstraps_and_resets():
  config = dataclasses.replace(TINY, epsilon=0.0, alpha=1.0, max_episode_steps=5)
  q = jnp.zeros((MAZE.num_states, 4)).at[s(0, 0), DOWN].set(1.0).at[s(0, 1), DOWN].set(2.0)
  new = step_jit(config, MAZE, spec(q), state_at(s(0, 0), q, t=4), jax.random.PRNGKey(0))
  np.testing.assert_allclose(new.q[s(0, 0), DOWN], -1.0 + 0.9 * 2.0, rtol=1e-6)
  assert int(new.s) == int(MAZE.start) and int(new.t) == 0


def test_tap_self_potential_is_the_target_tables_state_value():
  q_target = jax.random.normal(jax.random.PRNGKey(1), (MAZE.num_states, 4))
  phi = jnp.arange(MAZE.num_states, dtype=jnp.float32)
  np.testing.assert_allclose(mz.potential(spec(phi=phi), q_target), phi)
  np.testing.assert_allclose(
    mz.potential(spec(phi=phi, self_weight=1.0), q_target), phi + q_target.max(-1)
  )


def test_evaluate_optimal_and_stuck_policies():
  q_star = theory.solve_q_star(mz.maze_mdp(MAZE), 0.9)
  assert float(evaluate_jit(TINY, MAZE, q_star, jax.random.PRNGKey(0))) == 1.0
  always_up = jnp.zeros((MAZE.num_states, 4)).at[:, UP].set(1.0)
  assert float(evaluate_jit(TINY, MAZE, always_up, jax.random.PRNGKey(0))) == 0.0


def test_random_argmax_breaks_ties_uniformly():
  keys = jax.random.split(jax.random.PRNGKey(0), 2000)
  picks = jax.vmap(mz.random_argmax, (0, None))(keys, jnp.array([1.0, 0.0, 1.0, 1.0]))
  counts = np.bincount(np.asarray(picks), minlength=4)
  assert counts[1] == 0 and counts.min(initial=2000, where=counts > 0) > 550


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
  out = tmp_path_factory.mktemp("maze")
  config = dataclasses.replace(TINY, out=str(out))
  return mz.run_study(config), out


def test_study_shapes_and_a_perfect_prior_learns_at_once(tiny):
  result, _ = tiny
  names = mz.variant_names(result.config)
  assert names == ["Base", "TAP-500", "TAP-1k", "TAP-Self", "Base-rand5", "TAP-rand5"]
  v, n, e = len(names), TINY.seeds, TINY.steps // TINY.eval_every + 1
  assert result.success.shape == (v, n, e)
  assert result.visits.shape == (v, n, MAZE.num_states)
  assert (result.visits.sum(-1) == TINY.steps).all()
  assert (result.visits[:, :, ~np.asarray(MAZE.is_open)] == 0).all()
  assert result.priors.shape == (n, 2, MAZE.num_states, 4)
  # With the exact V* as potential the shaped optimum is 0 on optimal actions, < 0 elsewhere.
  v_star = jnp.asarray(result.q_star).max(-1)
  specs = jax.tree.map(lambda x: x[None], mz.base_spec(MAZE, n))._replace(
    phi=jnp.broadcast_to(v_star, (1, n, MAZE.num_states))
  )
  keys = jax.random.split(jax.random.PRNGKey(3), n)[None]
  steps = result.config.prior_steps  # the prior run's shapes: no new compilation
  out = mz.run_variants_jit(result.config, MAZE, specs, keys, steps)
  assert float(out.success[0, :, 1].mean()) == 1.0  # after the first 500 steps
  base = result.success[0, :, : out.success.shape[-1]]
  assert float(out.success[0].mean()) > float(base.mean())  # beats Base over the same steps


def test_maze_main_cli_smoke(tiny, capsys):
  _, out = tiny
  mz.maze_main(
    ["--out", str(out), "--seeds", "1", "--steps", "2000", "--eval-every", "500"]
    + ["--stages", "500", "1000", "--alpha", "0.1", "--max-episode-steps", "50"]
  )
  printed = capsys.readouterr().out
  for f in ["fig1_maze.png", "fig1b_success.png", "fig8_random_init.png", "success.csv"]:
    assert (out / f).stat().st_size > 0
  summary = json.loads((out / "summary.json").read_text())
  assert summary["config"]["seeds"] == TINY.seeds
  claims = summary["claims"]
  assert set(claims) == {
    "later_prior_learns_faster",
    "last_prior_success_1_at_once",
    "better_prior_fewer_trap_visits",
  }
  # What it prints is what it saved, and each verdict follows from the numbers saved with it.
  held = {k: v["held"] for k, v in claims.items()}
  assert f"claims held: {held}" in printed
  faster = claims["later_prior_learns_faster"]
  auc = [faster["mean_success_over_run"][n] for n in ("TAP-500", "TAP-1k")]
  assert faster["held"] == (auc[0] <= auc[1] + 0.01 and auc[1] > auc[0])
  at_once = claims["last_prior_success_1_at_once"]
  assert at_once["variant"] == "TAP-1k" and at_once["first_eval_step"] == 500
  assert at_once["held"] == (at_once["success_at_first_eval"] == 1.0)
  trap = claims["better_prior_fewer_trap_visits"]["trap_visit_percent"]
  held_trap = trap["Base"] > trap["TAP-500"] > trap["TAP-1k"]
  assert claims["better_prior_fewer_trap_visits"]["held"] == held_trap
  assert all(0.0 <= x <= 100.0 for x in trap.values())
  pct = mz.visit_percent(tiny[0], "Base")
  assert pct.shape == (MAZE.height, MAZE.width) and pct.sum() == pytest.approx(100.0)


def test_maze_main_refuses_to_overwrite_a_study(tmp_path, capsys):
  from tapjax.cli import main

  (tmp_path / "summary.json").write_text("precious")
  with pytest.raises(SystemExit) as e:
    main(["maze", "--quick", "--out", str(tmp_path)])
  assert e.value.code == 2
  err = capsys.readouterr().err.strip()
  assert err == (
    f"tapjax: error: --out {tmp_path} already holds a maze study (summary.json); pass "
    "--overwrite to replace it, or another --out"
  )
  assert (tmp_path / "summary.json").read_text() == "precious"
