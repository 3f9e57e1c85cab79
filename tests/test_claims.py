"""The claims ledger: its reader (a malformed entry is refused naming the entry and field), the
status of claims whose runs are missing or short, the one (weighted) Holm family and the verdict
rules, on ledgers and run directories written here; and the committed ledger's registrations."""

import json
from pathlib import Path

import numpy as np
import pytest

from tapjax import stats
from tapjax.claims import _verdict, ledger_markdown, ledger_report, ledger_results, load_ledger
from tapjax.errors import TapjaxError
from tapjax.presets import PAPER_BUDGETS, environment

from .helpers import STEPS, write_run

ROOT = Path(__file__).resolve().parents[1]
LEDGER = ROOT / "experiments" / "claims" / "claims.toml"

CLAIM = """
[[claim]]
id = "{id}"
question = "q"
paper = "p"
section = "s"
registered = "r"
task = "playground/cartpole_balance"
algo = "td3"
treatment = {{ label = "TAP-Self", path = "{t}" }}
baseline = {{ label = "Base", path = "{b}" }}
seeds = {seeds}
steps = 40_000
eval_every = 10_000
eval_episodes = 5
tests = [{tests}]
{extra}
"""
ONE_SIDED = '{ metric = "final", test = "wilcoxon", alternative = "greater" }'
TWO_SIDED = '{ metric = "auc", test = "wilcoxon", alternative = "two-sided" }'


def claim(id, t="t", b="b", seeds="[0, 1, 2, 3, 4, 5, 6, 7, 8, 9]", tests=TWO_SIDED, extra=""):
  return CLAIM.format(id=id, t=t, b=b, seeds=seeds, tests=tests, extra=extra)


def ledger(tmp_path, *claims, name="claims.toml"):
  path = tmp_path / name
  path.write_text('format = 1\nroot = "."\n' + "".join(claims))
  return path


@pytest.mark.parametrize(
  "text, message",
  [
    (claim("A", extra='colour = "red"'), "claim A: field 'colour': unknown; valid: id, question"),
    (claim("A").replace('section = "s"\n', ""), "claim A: field 'section': missing"),
    (claim("A").replace("steps = 40_000", 'steps = "40k"'), "claim A: field 'steps': must be int"),
    (claim("A", seeds="[0, 0]"), "claim A: field 'seeds': a seed is given twice"),
    (claim("A", seeds="[]"), "claim A: field 'seeds': must be a non-empty list"),
    (claim("A").replace("40_000", "45_000"), "field 'steps': 45000 must be a positive multiple"),
    (
      claim("A", tests='{ metric = "spread", test = "wilcoxon", alternative = "greater" }'),
      "claim A, tests[0]: field 'metric': 'spread'; valid: final, auc, steps, above",
    ),
    (
      claim("A", tests='{ metric = "above", test = "wilcoxon", alternative = "greater" }'),
      "claim A, tests[0]: field 'test': above is tested by 'mcnemar'",
    ),
    (
      claim("A", tests='{ metric = "auc", test = "wilcoxon", alternative = "less" }'),
      "claim A, tests[0]: field 'alternative': 'less'; valid: two-sided, greater",
    ),
    (claim("A", tests=f"{TWO_SIDED}, {TWO_SIDED}"), "claim A: field 'tests': must name each"),
    (
      claim("A", tests='{ metric = "steps", test = "wilcoxon", alternative = "greater" }'),
      "claim A: field 'threshold': is given exactly when a test's metric is 'steps'",
    ),
    (claim("A", extra="level = 100"), "claim A: field 'level': is given exactly when"),
    (claim("A") + claim("A"), "claim A: field 'id': given twice"),
    (
      claim("A").replace('label = "Base", ', ""),
      "claim A, baseline: field 'label': missing",
    ),
    (claim("A", extra="weight = 0"), "claim A: field 'weight': must be a positive number, got 0"),
    (claim("A", extra="weight = -2.5"), "claim A: field 'weight': must be a positive number"),
    (claim("A", extra="weight = inf"), "claim A: field 'weight': must be a positive number"),
    (claim("A", extra='weight = "10"'), "claim A: field 'weight': must be int or float"),
  ],
)
def test_a_malformed_ledger_is_refused_in_one_line_naming_the_entry_and_field(
  tmp_path, text, message
):
  path = ledger(tmp_path, text)
  with pytest.raises(TapjaxError) as e:
    load_ledger(path)
  assert message in str(e.value) and "\n" not in str(e.value)
  assert str(e.value).startswith(str(path))


def test_a_ledger_that_is_not_toml_or_of_another_format_is_refused(tmp_path):
  bad = tmp_path / "bad.toml"
  bad.write_text("format = \n")
  with pytest.raises(TapjaxError, match="not a readable TOML file"):
    load_ledger(bad)
  bad.write_text('format = 2\nroot = "."\nclaim = []\n')
  with pytest.raises(TapjaxError, match="top level: field 'format': 2; this tapjax reads 1"):
    load_ledger(bad)


@pytest.fixture(scope="module")
def judged(tmp_path_factory):
  """Six claims: better on every seed (one-sided), worse on every seed, no difference, 2 seeds
  only, not run, and cut off at 30k of 40k."""
  root = tmp_path_factory.mktemp("ledger")
  rng = np.random.default_rng(0)
  base = np.clip(np.linspace(0, 800, 5) + rng.normal(0, 20, (10, 5)), 0, 1000)
  write_run(root / "base", base)
  write_run(root / "better", base + np.arange(1, 11)[:, None] * [0, 10, 10, 10, 10])
  write_run(root / "worse", base - np.arange(1, 11)[:, None] * [0, 10, 10, 10, 10])
  write_run(root / "same", base[::-1])  # other seeds' numbers: no consistent difference
  write_run(root / "short", base[:, :4], steps=STEPS[:4])
  path = ledger(
    root,
    claim("A", "better", "base", tests=f"{ONE_SIDED}, {TWO_SIDED}"),
    claim("B", "worse", "base"),
    claim("C", "same", "base"),
    claim("D", "better", "base", seeds="[0, 1]"),
    claim("E", "nowhere/a", "nowhere/b", tests=ONE_SIDED),
    claim("F", "short", "base"),
  )
  res = ledger_report(path, root / "RESULTS.md", reps=200)
  return root, res, {c["id"]: c for c in res["claims"]}


def test_the_family_counts_every_test_that_can_reach_5_percent_the_unrun_at_p_1(judged):
  _, res, by_id = judged
  # A's two, B's, C's, E's (not run: p = 1) and F's (running); D's 2 pairs cannot reach 0.05.
  assert res["family"] == 6 and res["family_with_results"] == 4 and res["family_weight"] == 6
  assert [t["counted"] for t in by_id["D"]["tests"]] == [False]
  assert by_id["D"]["tests"][0]["min_p"] == 0.5 and by_id["D"]["tests"][0]["holm_p"] is None
  ps = [t["p"] for c in "ABC" for t in by_id[c]["tests"]] + [1.0, 1.0]
  keys = [(c, t["metric"]) for c in "ABC" for t in by_id[c]["tests"]] + ["E", "F"]
  holm = dict(zip(keys, stats.holm(ps), strict=True))
  for c in "ABC":
    for t in by_id[c]["tests"]:
      assert t["holm_p"] == holm[(c, t["metric"])]


def test_the_verdicts_follow_the_stated_rules(judged):
  _, _, by_id = judged
  a_final = by_id["A"]["tests"][0]
  assert a_final["p"] == pytest.approx(1 / 2**10)  # every pair better, one-sided
  assert a_final["improvement"] == {"p": 1.0, "lo": 1.0, "hi": 1.0, "paired": True}
  assert by_id["A"]["verdict"] == "supported (final return, AUC)"
  assert by_id["B"]["verdict"] == "contradicted (AUC)"
  assert by_id["C"]["verdict"] == "not supported"  # 2/2**10 x 6 < 0.05: it could have been
  assert by_id["D"]["verdict"] == "underpowered"
  assert by_id["E"]["verdict"] == "planned" and "tests" not in by_id["E"]
  assert by_id["F"]["verdict"] == "running, 30,000 of 40,000 steps" and "tests" not in by_id["F"]


def test_underpowered_is_decided_by_the_smallest_attainable_p_times_the_total_over_the_weight():
  result = {"status": "complete", "tests": [{"counted": True, "holm_p": 0.09, "p": 0.00195,
                                              "min_p": stats.smallest_p(10), "favourable": True,
                                              "metric": "auc", "weight": 1.0}]}  # fmt: skip
  # Weight 1: the total weight is the family size m.
  assert _verdict(result, 25) == "not supported"  # 25 x 0.00195 = 0.049: it could have
  assert _verdict(result, 26) == "underpowered"  # 26 x 0.00195 = 0.051: no outcome could
  result["tests"][0]["holm_p"] = 0.04  # rejected after others: significance decides first
  assert _verdict(result, 26) == "supported (AUC)"
  # A one-sided test on 10 pairs (smallest p 1/1024) in the committed ledger's family (total
  # weight 143): at weight 1, 143 / 1024 = 0.14, no outcome could reach 0.05; at weight 10,
  # 14.3 / 1024 = 0.014, some could. Weight 10 stops at a total of 512: 51.2 / 1024 = 0.05.
  one_sided = result["tests"][0] | {"holm_p": 0.2, "min_p": stats.smallest_p(10, None, "greater")}
  result["tests"] = [one_sided]
  assert _verdict(result, 143) == "underpowered"
  one_sided["weight"] = 10.0
  assert _verdict(result, 143) == "not supported"
  assert _verdict(result, 511) == "not supported" and _verdict(result, 512) == "underpowered"


def _holm_bonferroni(ps):
  """Holm-Bonferroni as stats.holm computed it before its weights: (m - rank) p, running max."""
  order = np.argsort(ps, kind="stable")
  adjusted, running = np.empty(len(ps)), 0.0
  for rank, i in enumerate(order):
    running = max(running, min(1.0, (len(ps) - rank) * ps[i]))
    adjusted[i] = running
  return adjusted.tolist()


def test_weighted_holm_with_equal_weights_is_holm_bonferroni_exactly():
  rng = np.random.default_rng(0)
  for m in (1, 2, 5, 44):
    ps = rng.uniform(0, 0.1, m).tolist()
    ps[: m // 2] = [round(p, 3) for p in ps[: m // 2]]  # some ties, where the order is stable
    ps += [ps[0], 1.0]
    want = _holm_bonferroni(ps)
    assert stats.holm(ps) == want
    for w in (1, 0.1, 7, 10.0):
      assert stats.holm(ps, [w] * len(ps)) == want
  assert stats.holm([]) == [] and stats.holm([], []) == []


def test_weighted_holm_by_hand():
  # p = (0.01, 0.04, 0.03), weights (1, 3, 1), total 5. Ordered by p / w: H1 (0.01), H2
  # (0.0133), H3 (0.03), not by p (H1, H3, H2). H1: 0.01 x 5 / 1 = 0.05; H2: 0.04 x (3 + 1) / 3
  # = 0.0533; H3: 0.03 x 1 / 1 = 0.03, raised to the running maximum 0.0533.
  assert stats.holm([0.01, 0.04, 0.03], [1, 3, 1]) == pytest.approx([0.05, 0.16 / 3, 0.16 / 3])
  # Unweighted: H1 0.01 x 3 = 0.03, H3 0.03 x 2 = 0.06, H2 0.04 x 1, raised to 0.06.
  assert stats.holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
  # Capped at 1: p = (0.8, 0.9), weights (1, 2): H2 (0.45) first, 0.9 x 3 / 2 = 1.35, so 1;
  # H1 0.8 x 1 / 1, raised to 1.
  assert stats.holm([0.8, 0.9], [1, 2]) == [1.0, 1.0]


@pytest.mark.parametrize(
  "weights, message",
  [
    ([1, 1], "2 weights for 3 p-values"),
    ([1, 0, 1], "must be positive finite"),
    ([1, -1, 1], "must be positive finite"),
    ([1, float("inf"), 1], "must be positive finite"),
    ([1, float("nan"), 1], "must be positive finite"),
    ([0, 0, 0], "must be positive finite"),
  ],
)
def test_weighted_holm_refuses_bad_weights_in_one_line(weights, message):
  with pytest.raises(ValueError, match=message) as e:
    stats.holm([0.01, 0.02, 0.03], weights)
  assert "\n" not in str(e.value)


def test_a_claims_weight_is_the_holm_weight_of_each_of_its_tests(judged):
  # A: every pair better, one-sided (p 1/1024), weight 10; C: no consistent difference,
  # two-sided, weight 1; E (weight 10) and U1-U60 (weight 1): not run, p = 1. m = 63, total
  # weight 81. Unweighted, A could not reach 0.05 (63 / 1024 = 0.062); at weight 10 its Holm p
  # is 81 / 10240 = 0.0079. C, at weight 1, could not (0.00195 x 81 = 0.16).
  root, _, _ = judged
  unrun = [claim(f"U{i}", "nowhere/a", "nowhere/b") for i in range(1, 61)]
  path = ledger(
    root,
    claim("A", "better", "base", tests=ONE_SIDED, extra="weight = 10"),
    claim("C", "same", "base"),
    claim("E", "nowhere/a", "nowhere/b", tests=ONE_SIDED, extra="weight = 10.0"),
    *unrun,
    name="weighted.toml",
  )
  led = load_ledger(path)
  assert [c.weight for c in led.claims[:3]] == [10.0, 1.0, 10.0] and led.claims[3].weight == 1.0
  res = ledger_results(led, reps=100)
  by_id = {c["id"]: c for c in res["claims"]}
  assert (res["family"], res["family_weight"]) == (63, 81)
  a, c = by_id["A"]["tests"][0], by_id["C"]["tests"][0]
  assert (a["weight"], c["weight"]) == (10.0, 1.0)
  want = stats.holm([a["p"], c["p"]] + [1.0] * 61, [10, 1, 10] + [1] * 60)
  assert [a["holm_p"], c["holm_p"]] == want[:2] and a["holm_p"] == pytest.approx(81 / 10240)
  assert by_id["A"]["verdict"] == "supported (final return)"
  assert by_id["C"]["verdict"] == "underpowered"
  md = "\n".join(ledger_markdown(led, res | {"command": "c"}, "c", root))
  assert "One Holm family, weighted: m = 63 tests, total weight 81" in md
  assert "weight 10: 2 tests (A, E); weight 1: 61 tests (C, U1-U60)" in md
  assert "one-sided on 10 pairs at weight 10, 0.000977 x 81 / 10 = 0.00791" in md
  assert "Registered: r Holm weight 10." in md


def test_the_markdown_shows_no_result_for_a_claim_not_run_or_running(judged):
  root, _, _ = judged
  md = (root / "RESULTS.md").read_text()
  section = {s.split("\n", 1)[0]: s for s in md.split("\n## ")}
  assert "**Verdict: planned.**" in section["E"] and "| arm |" not in section["E"]
  assert "running, 30,000 of 40,000 steps" in section["F"] and "| arm |" not in section["F"]
  assert "| TAP-Self | " in section["A"] and "| final return | Wilcoxon signed-rank, greater" in md
  assert "One Holm family, weighted: m = 6 tests, total weight 6" in md
  assert "not counted (smallest p 0.5)" in section["D"]
  saved = json.loads((root / "results.json").read_text())
  assert saved["family"] == 6 and [c["id"] for c in saved["claims"]] == list("ABCDEF")


def test_runs_that_do_not_match_their_claim_are_refused(tmp_path, capsys):
  from tapjax.cli import main

  write_run(tmp_path / "base", np.zeros((10, 5)))
  write_run(tmp_path / "d4pg", np.zeros((10, 5)), algo="d4pg")
  write_run(tmp_path / "other", np.zeros((10, 5)), start_steps=100)
  path = ledger(tmp_path, claim("A", "d4pg", "base"))
  with pytest.raises(TapjaxError, match="claim A: TAP-Self's runs \\(d4pg\\) are algo 'd4pg'"):
    ledger_report(path, tmp_path / "R.md", reps=100)
  path = ledger(tmp_path, claim("A", "other", "base"), name="other.toml")
  with pytest.raises(TapjaxError, match="claim A: its runs are not paired .* start_steps"):
    ledger_report(path, tmp_path / "R.md", reps=100)
  path = ledger(tmp_path, claim("A", "base", "base"), name="ok.toml")
  args = ["report", "--ledger", str(path), "--out", str(tmp_path / "R.md"), "--reps", "100"]
  main(args)
  assert (tmp_path / "R.md").exists() and (tmp_path / "results.json").exists()
  capsys.readouterr()
  for argv, message in [
    (args, "already exist; pass --overwrite"),
    (["report", "--ledger", str(path), str(tmp_path / "base")], "give RUN_DIRs or --ledger FILE"),
  ]:
    with pytest.raises(SystemExit) as e:
      main(argv)
    assert e.value.code == 2 and message in capsys.readouterr().err


def test_the_committed_ledger_registers_c1_and_the_fig3_pairs_before_their_runs():
  led = load_ledger(LEDGER)
  by_id = {c.id: c for c in led.claims}
  c1 = by_id["C1"]
  assert (c1.task, c1.algo, c1.seeds, c1.steps, c1.eval_every, c1.eval_episodes, c1.level) == (
    "humanoid_walk", "td3", tuple(range(10)), 1_000_000, 20_000, 5, 100
  )  # fmt: skip
  assert [(t.metric, t.test, t.alternative) for t in c1.tests] == [
    ("final", "wilcoxon", "greater"),
    ("auc", "wilcoxon", "greater"),
    ("above", "mcnemar", "greater"),
  ]
  assert c1.steps / PAPER_BUDGETS["humanoid"].steps == 0.2
  pairs = {"C2": "finger_turn_hard", "C3": "quadruped_run", "C4": "humanoid_walk"}
  for cid, task in (pairs | {"C5": "humanoid_run"}).items():
    c = by_id[cid]
    budget = PAPER_BUDGETS[environment(task)]
    assert (c.task, c.steps, c.eval_every, c.treatment.label) == (
      task, budget.steps, budget.eval_every, "TAP-Cross"
    )  # fmt: skip
  # Every claim run so far names committed runs on Playground's ports; the campaign's are on
  # tapjax's own (bare names).
  for c in led.claims:
    runs = [led.root / arm.path for arm in (c.treatment, c.baseline)]
    if c.id.startswith("R"):
      assert c.task.startswith("playground/") and all(r.is_dir() for r in runs), c.id
      assert c.weight == 1, c.id  # registered after its runs: exploratory
    else:
      assert "/" not in c.task and c.weight == 10, c.id  # before its runs: confirmatory
