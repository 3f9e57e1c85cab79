"""tapjax report and the statistics under it, on run directories written here (no training)."""

import json

import numpy as np
import pytest

from tapjax import plotting, stats
from tapjax.errors import TapjaxError
from tapjax.report import load, report
from tapjax.tasks import return_range

from .helpers import STEPS, write_run


def test_steps_to_threshold_holds_at_the_next_evaluation_interpolates_and_censors():
  x = np.array(
    [
      [0.0, 900.0, 700.0, 900.0, 900.0],  # a crossing at 10k that does not hold; held from 30k
      [0.0, 400.0, 1000.0, 1000.0, 1000.0],  # crosses between 10k and 20k: 800 at 16.67k
      [900.0, 900.0, 0.0, 0.0, 0.0],  # at the first evaluation
      [0.0, 0.0, 0.0, 0.0, 900.0],  # only the last evaluation: nothing confirms it
    ]
  )
  at, reached = stats.steps_to_threshold(x, STEPS, 800.0)
  np.testing.assert_allclose(at, [20_000 + 0.5 * 10_000, 10_000 + 10_000 * 400 / 600, 0, 50_000])
  np.testing.assert_array_equal(reached, [True, True, True, False])


def test_common_steps_and_seeds_of_eval_rows():
  rows = [{"step": st, "seed": sd, "return": 1.0} for sd in (2, 10) for st in (0, 10_000)]
  rows.append({"step": 20_000, "seed": 10, "return": 1.0})  # seed 2 has no 20k
  assert stats.common_steps(rows) == [0, 10_000]
  assert stats.seeds_of(rows) == [2, 10]  # numeric order, not "10" < "2"
  np.testing.assert_array_equal(stats.per_seed(rows, [0, 10_000], [2, 10]), np.ones((2, 2)))


def test_holm_and_the_paired_and_unpaired_differences():
  np.testing.assert_allclose(stats.holm([0.01, 0.04, 0.03]), [0.03, 0.06, 0.06])
  rng = np.random.default_rng(0)
  a = np.arange(10.0)
  p = stats.paired(a, a + 5.0 + 0.1 * np.arange(10), rng)
  assert p["lo"] >= 5.0 and p["p"] < 0.01  # every seed better: exact Wilcoxon p = 2 / 2**10
  assert stats.paired(a, a.copy(), rng)["p"] == 1.0
  u = stats.unpaired(a, a + 20.0, rng)
  assert u["diff"] == 20.0 and u["lo"] > 0 and u["p"] < 0.001
  assert stats.unpaired(a, a[::-1].copy(), rng)["p"] == 1.0
  # The report's: bootstrap of the per-pair differences, or of each sample on its own.
  d = stats.difference(a, a + 5.0 + 0.1 * np.arange(10), True, reps=500)
  assert d["diff"] == pytest.approx(5.45) and 5.0 <= d["lo"] < 5.45 < d["hi"] <= 5.9
  d = stats.difference(a, a + 20.0, False, reps=500)
  assert d["diff"] == 20.0 and 0 < d["lo"] < 20 < d["hi"]


def test_rank_tests_smallest_p_and_mcnemar_by_hand():
  a = np.zeros(10)
  b = np.arange(1.0, 11.0)
  assert stats.rank_test(a, b, True) == pytest.approx(2 / 2**10) == stats.smallest_p(10)
  assert stats.rank_test(a, b, True, "greater") == pytest.approx(1 / 2**10)
  assert stats.smallest_p(10, None, "greater") == 1 / 2**10
  assert stats.rank_test(b, a, True, "greater") == pytest.approx(1.0)  # the other way
  assert stats.smallest_p(2) == 0.5 and stats.smallest_p(3, 3) == pytest.approx(0.1)
  # McNemar: 6 seeds only b reached, 1 only a, 3 both/neither: binomial(6 of 7, 1/2).
  b_hit = np.array([1, 1, 1, 1, 1, 1, 0, 1, 0, 0], bool)
  a_hit = np.array([0, 0, 0, 0, 0, 0, 1, 1, 0, 0], bool)
  assert stats.mcnemar(a_hit, b_hit, "greater") == pytest.approx(8 / 128)
  assert stats.mcnemar(a_hit, b_hit) == pytest.approx(16 / 128)
  assert stats.mcnemar(a_hit, a_hit) == 1.0
  with pytest.raises(ValueError, match="alternative 'less'"):
    stats.rank_test(a, b, True, "less")


def test_paired_improvement_counts_the_pairs_the_variant_wins():
  a = np.array([1.0, 2.0, 3.0, 4.0])
  b = np.array([2.0, 1.0, 3.0, 5.0])  # wins 2 pairs, ties 1, loses 1
  imp = stats.paired_improvement(a, b, reps=500)
  assert imp["paired"] and imp["p"] == pytest.approx(2.5 / 4)
  assert 0.0 <= imp["lo"] <= imp["p"] <= imp["hi"] <= 1.0 and imp["lo"] < imp["hi"]
  # Unpaired, the same samples give rliable's P(X > Y) over all 16 pairs of seeds.
  assert stats.improvement(b, a, reps=200)["p"] == pytest.approx((7 + 0.5 * 3) / 16)


def test_interval_estimates_are_rliables_draw_for_draw(monkeypatch):
  from rliable import library, metrics

  monkeypatch.setattr(stats, "BLOCK", 128)  # 300 resamples in three blocks, rliable's order

  rng = np.random.default_rng(3)
  x, y, c = rng.uniform(0, 1000, (10, 2)), rng.uniform(0, 1000, (7, 2)), rng.normal(0, 1, (6, 1, 4))
  f = lambda s: np.array([metrics.aggregate_mean(s), metrics.aggregate_iqm(s)])  # noqa: E731
  cases = [
    ({"x": x, "c": c[:, 0]}, f),  # two keys: the second continues the first's draws
    ({"p": (x, y)}, metrics.probability_of_improvement),
    ({"c": c}, lambda s: s.mean(axis=0)[0]),  # one interval per step, as the curves' bands
  ]
  for scores, func in cases:
    with stats.seeded(4):
      want = library.get_interval_estimates(
        scores, func, reps=300, random_state=np.random.RandomState(4)
      )
    got = stats.interval_estimates(scores, func, reps=300, seed=4)
    for key in scores:
      np.testing.assert_array_equal(np.ravel(got[1][key]), np.ravel(want[1][key]))
      np.testing.assert_allclose(got[0][key], want[0][key])
  # The batched statistics: the same intervals up to float summation order.
  with stats.seeded(0):
    _, want = library.get_interval_estimates({"x": x}, f, reps=300)
  e = stats.mean_iqm(x, reps=300)
  np.testing.assert_allclose(
    [e["mean_lo"], e["iqm_lo"], e["mean_hi"], e["iqm_hi"]], np.ravel(want["x"]), rtol=1e-12
  )
  with stats.seeded(0):
    _, want = library.get_interval_estimates(
      {"p": (x, y)}, metrics.probability_of_improvement, reps=300
    )
  imp = stats.improvement(x, y, reps=300)
  np.testing.assert_allclose([imp["lo"], imp["hi"]], np.ravel(want["p"]), rtol=1e-12)


def test_mean_iqm_and_probability_of_improvement_are_reproducible():
  x = np.array([0.0, 1.0, 2.0, 3.0, 100.0, 4.0, 5.0, 6.0])
  e = stats.mean_iqm(x, reps=200)
  assert e["mean"] == pytest.approx(x.mean()) and e["iqm"] == pytest.approx(3.5)
  assert e["iqm_lo"] <= e["iqm"] <= e["iqm_hi"] and e["mean_lo"] <= e["mean"] <= e["mean_hi"]
  # Reproducible, and numpy's global generator is left as it was.
  np.random.seed(5)
  before = np.random.get_state()[1].copy()
  assert stats.mean_iqm(x, reps=200) == e
  np.testing.assert_array_equal(np.random.get_state()[1], before)
  imp = stats.improvement(x + 1000.0, x, reps=200)
  assert imp["p"] == 1.0 and imp["lo"] == 1.0
  assert stats.improvement(x, x, reps=200)["p"] == 0.5


@pytest.fixture(scope="module")
def reported(tmp_path_factory):
  """Base, a variant 100 better from 20k on (same seeds: paired), one with other seeds (unpaired)
  and one that stopped at 30k; each 10 seeds."""
  root = tmp_path_factory.mktemp("report")
  rng = np.random.default_rng(1)
  base = np.clip(np.linspace(0, 800, 5) + rng.normal(0, 20, (10, 5)), 0, 1000)
  better = base + np.array([0, 0, 100, 100, 100])
  write_run(root / "exp" / "runs" / "base", base)
  write_run(root / "exp" / "runs" / "tap-self", better)
  metrics = ["step,seed,clipped_low,clipped_high", "1000,0,,", "9000,0,0.5,0.0", "10000,0,0.1,0.2"]
  (root / "exp" / "runs" / "tap-self" / "metrics.csv").write_text("\n".join(metrics) + "\n")
  write_run(root / "other" / "runs" / "base", better, seed=10)
  result = report([root / "exp", root / "other" / "runs" / "base"], root / "out", 600, reps=200)
  return root, result


def test_report_compares_paired_and_unpaired_runs_against_the_baseline(reported):
  root, result = reported
  table = result["tasks"]["playground/cartpole_balance"]  # a saved bare name: Playground's port
  assert table["steps"] == STEPS and table["budget"] == "40k steps = 4% of the paper's 1e6"
  assert set(table["variants"]) == {"exp/base", "tap-self", "other/base"}
  tests = {(t["variant"], t["metric"]): t for t in table["tests"]}
  assert not tests  # no variant is named "base" once two are told apart by their folder
  assert "No run of this task is named base" in (root / "out" / "results.md").read_text()
  result = report(
    [root / "exp", root / "other" / "runs" / "base"],
    root / "out2",
    600,
    baseline="exp/base",
    reps=200,
  )
  tests = {
    (t["variant"], t["metric"]): t for t in result["tasks"]["playground/cartpole_balance"]["tests"]
  }
  final = tests[("tap-self", "final")]
  assert final["paired"] and final["diff"] == pytest.approx(100.0) and final["holm_p"] < 0.05
  assert final["improvement"] == {"p": 1.0, "lo": 1.0, "hi": 1.0, "paired": True}  # 10 of 10
  assert not tests[("other/base", "final")]["improvement"]["paired"]
  assert not tests[("other/base", "final")]["paired"]  # seeds 10-19: other initial networks
  assert tests[("other/base", "steps")]["diff"] < 0  # reaches 800 sooner
  md = (root / "out2" / "results.md").read_text()
  assert "| tap-self | final | " in md and "| 10 paired |" in md and "| 10 vs 10 |" in md
  # D4PG's support: the chunks that trained (not the random start-up one), mean and largest.
  assert "| tap-self | [-100, 100] | 3.00e-01 | 5.00e-01 | 1.00e-01 | 2.00e-01 |" in md
  assert "Regenerate: `" in md and (root / "out2" / "learning_curves.png").stat().st_size > 1000


def test_report_uses_the_steps_every_variant_has_and_spans_tasks(tmp_path):
  rng = np.random.default_rng(2)
  x = rng.uniform(0, 1000, (5, 5))
  write_run(tmp_path / "a" / "base", x)
  write_run(tmp_path / "a" / "short", x[:, :4], steps=STEPS[:4])
  write_run(tmp_path / "b" / "base", x, task="cartpole_swingup")
  write_run(tmp_path / "b" / "short", x, task="cartpole_swingup")
  result = report([tmp_path / "a", tmp_path / "b"], tmp_path / "out", reps=100)
  tasks = result["tasks"]
  assert tasks["playground/cartpole_balance"]["steps"] == STEPS[:4]  # the AUC's common range
  assert tasks["playground/cartpole_swingup"]["steps"] == STEPS
  md = (tmp_path / "out" / "results.md").read_text()
  assert "## Across 2 tasks" in md
  for name in ("learning_curves_playground-cartpole_balance.png", "performance_profile.png"):
    assert (tmp_path / "out" / name).stat().st_size > 1000


def test_across_tasks_normalises_by_each_tasks_return_range(tmp_path):
  """Meta-World's returns (500 steps of rewards up to 10) are normalised by 5000, a Control Suite
  task's by its 1000 steps: five times the returns of a cartpole task on Meta-World score as
  that cartpole task did, and the learning curve is not clipped at the episode length."""
  x = np.random.default_rng(3).uniform(0, 1000, (5, 5))
  rows = {}
  for other, returns, extra in (
    ("cartpole_swingup", x, {}),
    ("metaworld_reach", 5 * x, {"episode_length": 500}),
  ):
    root = tmp_path / other
    write_run(root / "a" / "base", x)
    write_run(root / "b" / "base", returns, task=other, **extra)
    report([root / "a", root / "b"], root / "out", reps=100)
    md = (root / "out" / "results.md").read_text().split("## Across 2 tasks")[1]
    rows[other] = [line for line in md.splitlines() if line.startswith("| base |")]
  assert rows["metaworld_reach"] == rows["cartpole_swingup"] and rows["metaworld_reach"]
  evals = [
    {"step": step, "seed": seed, "return": 5 * x[seed, i]}
    for seed in range(5)
    for i, step in enumerate(STEPS)
  ]
  _, mean, _, hi = plotting.curve(evals, return_range("metaworld_reach", 500), 100)
  np.testing.assert_allclose(mean, 5 * x.mean(0), rtol=1e-6)  # not clipped at 500
  assert hi.max() > 1000


def test_report_refuses_to_overwrite_and_names_bad_input(tmp_path, capsys):
  from tapjax.cli import main

  write_run(tmp_path / "run", np.zeros((2, 5)))
  report([tmp_path / "run"], tmp_path / "out", reps=100)
  with pytest.raises(TapjaxError, match="already holds a report.*--overwrite"):
    report([tmp_path / "run"], tmp_path / "out", reps=100)
  with pytest.raises(TapjaxError, match="--baseline tap: no run is named so; the runs: run"):
    report([tmp_path / "run"], tmp_path / "out2", baseline="tap", reps=100)
  with pytest.raises(TapjaxError, match="holds no evals.csv"):
    load([tmp_path / "out"])
  with pytest.raises(SystemExit) as e:
    main(["report", str(tmp_path / "run"), "--reps", "5"])
  assert e.value.code == 2
  assert capsys.readouterr().err.strip().splitlines() == [
    "tapjax: error: --reps 5: use at least 100 bootstrap resamples"
  ]


def test_a_run_with_fewer_seeds_is_paired_on_the_seeds_both_have(tmp_path):
  x = np.linspace(0, 800, 5) + np.arange(10)[:, None]
  write_run(tmp_path / "base", x)
  write_run(tmp_path / "hurl", x[:3] + 50.0)  # seeds 0-2 of the same initial networks
  (t,) = [
    t
    for t in report([tmp_path / "base", tmp_path / "hurl"], tmp_path / "out", reps=100)["tasks"][
      "playground/cartpole_balance"
    ]["tests"]
    if t["metric"] == "final"
  ]
  assert t["paired"] and t["seeds"] == "3 paired" and t["diff"] == pytest.approx(50.0)
  assert t["p"] == t["min_p"] == 0.25  # every seed better, yet 3 seeds cannot reach 5%


def test_a_variant_trained_in_seed_parts_is_one_variant_paired_with_the_whole_run(tmp_path):
  x = np.linspace(0, 800, 5) + np.arange(10)[:, None]
  write_run(tmp_path / "exp" / "runs" / "base", x, seeds=10)
  parts = tmp_path / "exp" / "runs" / "tap-self"
  write_run(parts / "seeds-0-4", x[:5] + 50.0, seeds=5)
  (one,) = load([parts])  # one part so far: its metrics.csv is the part's, not the folder's
  assert one.label == "tap-self" and one.parts == [parts / "seeds-0-4"]
  write_run(parts / "seeds-5-9", x[5:] + 50.0, seed=5, seeds=5)
  (table,) = report([tmp_path / "exp"], tmp_path / "out", reps=100)["tasks"].values()
  assert table["variants"]["tap-self"]["seeds"] == 10
  (t,) = [t for t in table["tests"] if t["metric"] == "final"]
  assert t["paired"] and t["seeds"] == "10 paired" and t["diff"] == pytest.approx(50.0)
  write_run(parts / "seeds-8-9", x[8:], seed=8, seeds=2)
  with pytest.raises(TapjaxError, match="tap-self: its parts .* share seeds"):
    load([tmp_path / "exp"])
  (parts / "seeds-8-9" / "evals.csv").unlink()
  write_run(parts / "seeds-20-20", x[:1], seed=20, seeds=1, start_steps=100)
  with pytest.raises(TapjaxError, match="differ in start_steps; the parts of one variant"):
    load([tmp_path / "exp"])


def test_no_holm_leaves_the_p_values_uncorrected_and_says_where_they_are(tmp_path):
  from tapjax.cli import main

  x = np.linspace(0, 800, 5) + np.arange(10)[:, None]
  write_run(tmp_path / "exp" / "base", x)
  write_run(tmp_path / "exp" / "tap-self", x + 50.0)
  main(["report", str(tmp_path / "exp"), "--out", str(tmp_path / "out"), "--reps", "100",
        "--no-holm"])  # fmt: skip
  result = json.loads((tmp_path / "out" / "results.json").read_text())
  assert not result["holm"] and result["reps"] == 100
  assert all("holm_p" not in t for t in result["tasks"]["playground/cartpole_balance"]["tests"])
  md = (tmp_path / "out" / "results.md").read_text()
  assert "| variant | metric | P(improvement) | difference | seeds | p |\n" in md
  assert "p is not corrected here: the claims ledger" in md and "--no-holm`" in md
