import dataclasses

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pytest

from tapjax.plotting import curve, learning_curve


def test_curve_is_the_mean_with_a_bootstrap_band_inside_the_return_range(tmp_path):
  rows = [{"step": s, "seed": i, "return": float(s + 100 * i)} for s in (0, 10) for i in range(4)]
  steps, mean, lo, hi = curve(rows, reps=500)
  np.testing.assert_array_equal(steps, [0, 10])
  np.testing.assert_allclose(mean, [150.0, 160.0])
  # A percentile bootstrap of the mean lies between the smallest and largest seed.
  assert (lo < mean).all() and (mean < hi).all()
  assert (lo >= steps).all() and (hi <= steps + 300).all()
  # Returns capped at 1000: the band never passes the cap (a t-interval did: 965 +- 76).
  capped = [{"step": 0, "seed": i, "return": r} for i, r in enumerate([1000.0, 1000.0, 700.0])]
  _, _, lo, hi = curve(capped, return_range=(0.0, 1000.0), reps=500)
  assert 700.0 <= lo[0] and hi[0] <= 1000.0
  learning_curve({"a": rows}, tmp_path / "c.png", reps=200)
  assert (tmp_path / "c.png").stat().st_size > 1000


def test_learning_curve_draws_each_seed_under_five_seeds(tmp_path, monkeypatch):
  from matplotlib.axes import Axes

  drawn = []
  plot = Axes.plot
  monkeypatch.setattr(Axes, "plot", lambda self, *a, **k: drawn.append(1) or plot(self, *a, **k))
  rows = lambda n: [{"step": s, "seed": i, "return": 1.0 * s} for s in (0, 10) for i in range(n)]  # noqa: E731
  learning_curve({"two": rows(2)}, tmp_path / "a.png", reps=100)
  assert len(drawn) == 1 + 2  # the mean and each seed
  drawn.clear()
  learning_curve({"five": rows(5)}, tmp_path / "b.png", reps=100)
  assert len(drawn) == 1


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
  learning_curve({"a": rows}, tmp_path / "c.png", reps=100)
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
