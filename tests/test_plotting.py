import dataclasses

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pytest

from tapjax.plotting import curve, learning_curve, mean_ci


def test_mean_ci_is_the_t_interval():
  mean, half = mean_ci(np.array([1.0, 2.0, 3.0]))
  # t_{0.975, 2} = 4.3027; std = 1; n = 3
  assert mean == 2.0
  np.testing.assert_allclose(half, 4.302653 / np.sqrt(3), rtol=1e-5)
  assert mean_ci(np.array([5.0])) == (5.0, 0.0)


def test_curve_groups_by_step_and_plot_writes_png(tmp_path):
  rows = [{"step": s, "seed": i, "return": float(s + i)} for s in (0, 10) for i in range(4)]
  steps, mean, half = curve(rows)
  np.testing.assert_array_equal(steps, [0, 10])
  np.testing.assert_allclose(mean, [1.5, 11.5])
  assert (half > 0).all()
  learning_curve({"a": rows}, tmp_path / "c.png")
  assert (tmp_path / "c.png").stat().st_size > 1000


def test_summary_auc_and_steps_to_threshold():
  from tapjax.plotting import summary

  # seed 0: 0 -> 10 -> 10 over steps 0, 10, 20 (AUC 7.5); seed 1 never reaches 8 (AUC 2.5).
  rows = [
    {"step": 0, "seed": 0, "return": 0.0},
    {"step": 10, "seed": 0, "return": 10.0},
    {"step": 20, "seed": 0, "return": 10.0},
    {"step": 0, "seed": 1, "return": 0.0},
    {"step": 10, "seed": 1, "return": 5.0},
    {"step": 20, "seed": 1, "return": 0.0},
  ]
  s = summary(rows, threshold=8.0)
  assert s["auc_mean"] == 5.0 and s["seeds"] == 2
  assert s["steps_to_threshold_mean"] == 10.0 and s["seeds_not_reaching"] == 1
  # Censored: seed 1 counts at its last evaluated step, 20; t_{0.975, 1} = 12.706, std = 7.071.
  assert s["steps_to_threshold_censored_mean"] == 15.0
  np.testing.assert_allclose(s["steps_to_threshold_censored_ci"], 12.7062 * 5.0, rtol=1e-4)


@pytest.fixture
def notebook_pyplot():
  """pyplot as a notebook holds it: a backend other than Agg (svg stands in for the inline one)
  and an open figure; restored afterwards."""
  backend = matplotlib.get_backend()
  plt.switch_backend("svg")
  fig = plt.figure()
  yield lambda: (matplotlib.get_backend(), plt.get_fignums())
  plt.close(fig)
  plt.switch_backend(backend)


def test_learning_curve_leaves_the_callers_backend_and_figures(notebook_pyplot, tmp_path):
  # An earlier learning_curve called matplotlib.use("Agg"): after a train.run() in a notebook
  # every later inline plot was gone.
  before = notebook_pyplot()
  rows = [{"step": s, "seed": i, "return": float(s * i)} for s in (0, 10) for i in range(2)]
  learning_curve({"a": rows}, tmp_path / "c.png")
  assert notebook_pyplot() == before == ("svg", before[1]) and before[1]
  assert (tmp_path / "c.png").stat().st_size > 1000


def test_maze_figures_leave_the_callers_backend_and_figures(notebook_pyplot, tmp_path):
  from tapjax import maze as mz
  from tapjax import theory

  maze = mz.make_maze()
  config = dataclasses.replace(mz.MazeConfig(), seeds=2, steps=2000, stages=(1000, 2000))
  names = mz.variant_names(config)
  rng = np.random.default_rng(0)
  v, n, e, k, s, a = len(names), config.seeds, 3, 2, maze.num_states, 4
  result = mz.StudyResult(
    config=config,
    maze=maze,
    names=names,
    eval_steps=np.arange(e) * config.eval_every,
    success=rng.uniform(size=(v, n, e)),
    visits=rng.integers(1, 100, size=(v, n, s)),
    priors=rng.normal(size=(n, k, s, a)).astype(np.float32),
    prior_success=rng.uniform(size=(n, e)),
    q_star=np.asarray(theory.solve_q_star(mz.maze_mdp(maze), config.gamma)),
    wall_s={"priors": 0.0, "variants": 0.0},
  )
  before = notebook_pyplot()
  mz.write_outputs(result, tmp_path)
  assert notebook_pyplot() == before == ("svg", before[1]) and before[1]
  for name in ("fig1_maze.png", "fig1b_success.png", "fig8_random_init.png"):
    assert (tmp_path / name).stat().st_size > 1000
