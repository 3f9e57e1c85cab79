"""The claims ledger: each claim of the TAP paper that tapjax tests, written down as data before
its runs (task, runs, seeds, budget, metrics, tests), and the verdicts of all of them, corrected
together in one weighted Holm family. ``tapjax report --ledger FILE [--out RESULTS.md]`` writes
its report; experiments/claims/README.md says what each field means and how to add or amend a
claim.

Each claim names its two runs, seeds, budget, metrics and tests, and its Holm weight; every
registered test that can reach 5% is corrected in one weighted Holm family (each test carries its
claim's weight), and each claim gets a verdict by the rules of ``VERDICT_RULES``; a claim whose
runs are missing or short is planned or running, and shows no result. The runs are read, and
their per-seed metrics computed, by ``tapjax.report``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import shlex
import tomllib
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from tapjax import stats
from tapjax.errors import TapjaxError
from tapjax.presets import paper_budget
from tapjax.report import (
  PAIRING_FIELDS,
  Variant,
  _est,
  _is_run,
  _k,
  _load_variant,
  _parts,
  compare,
  paired,
)
from tapjax.tasks import PLAYGROUND_PREFIX

ALPHA = 0.05
LEDGER_FORMAT = 1
CLAIM_TESTS = {"final": "wilcoxon", "auc": "wilcoxon", "steps": "wilcoxon", "above": "mcnemar"}
METRIC_NAMES = {
  "final": "final return",
  "auc": "AUC",
  "steps": "steps to T",
  "above": "seeds at or above L",
}
TEST_NAMES = {"wilcoxon": "Wilcoxon signed-rank", "mcnemar": "exact McNemar"}
_CLAIM_FIELDS: dict[str, tuple[type | tuple[type, ...], bool]] = {  # name: (type, required)
  "id": (str, True),
  "question": (str, True),
  "paper": (str, True),
  "section": (str, True),
  "registered": (str, True),
  "task": (str, True),
  "algo": (str, True),
  "treatment": (dict, True),
  "baseline": (dict, True),
  "seeds": (list, True),
  "steps": (int, True),
  "eval_every": (int, True),
  "eval_episodes": (int, True),
  "tests": (list, True),
  "threshold": ((int, float), False),
  "level": ((int, float), False),
  "reported_in": (list, False),
  "notes": (str, False),
  "weight": ((int, float), False),
}


@dataclasses.dataclass(frozen=True)
class Arm:
  """One side of a claim: a run directory (or a directory of seed parts) and its name."""

  label: str
  path: str  # relative to the ledger's root


@dataclasses.dataclass(frozen=True)
class ClaimTest:
  metric: str  # a key of CLAIM_TESTS
  alternative: str  # "two-sided", or "greater": the treatment is better

  @property
  def test(self) -> str:
    return CLAIM_TESTS[self.metric]


@dataclasses.dataclass(frozen=True)
class Claim:
  """One ledger entry; its direction is always "the treatment is better than the baseline":
  higher final return, AUC and count at or above the level, fewer steps to the threshold."""

  id: str
  question: str
  paper: str
  section: str
  registered: str
  task: str
  algo: str
  treatment: Arm
  baseline: Arm
  seeds: tuple[int, ...]
  steps: int
  eval_every: int
  eval_episodes: int
  tests: tuple[ClaimTest, ...]
  threshold: float | None = None
  level: float | None = None
  reported_in: tuple[str, ...] = ()
  notes: str = ""
  weight: float = 1.0  # the Holm weight of each of its tests (stats.holm)


@dataclasses.dataclass(frozen=True)
class Ledger:
  path: Path
  root: Path  # run paths are relative to it
  claims: tuple[Claim, ...]
  other: tuple[tuple[str, str], ...]  # (experiment folder, what it is): not claims


def _bad(path: Path, where: str, field: str, problem: str) -> TapjaxError:
  return TapjaxError(f"{path}: {where}: field {field!r}: {problem}")


def _typed(path: Path, where: str, table: dict, fields: dict) -> None:
  """Unknown, missing and mistyped fields of one TOML table, named."""
  for name in table:
    if name not in fields:
      raise _bad(path, where, name, f"unknown; valid: {', '.join(fields)}")
  for name, (kind, required) in fields.items():
    if name not in table:
      if required:
        raise _bad(path, where, name, "missing")
      continue
    value = table[name]
    if isinstance(value, bool) or not isinstance(value, kind):
      names = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
      raise _bad(path, where, name, f"must be {names}, got {value!r}")


def _claim(path: Path, i: int, c: dict, ids: set[str]) -> Claim:
  where = f"claim {c.get('id', f'#{i + 1}')!s}"
  _typed(path, where, c, _CLAIM_FIELDS)
  if c["id"] in ids:
    raise _bad(path, where, "id", "given twice")
  arms = {}
  for side in ("treatment", "baseline"):
    _typed(path, f"{where}, {side}", c[side], {"label": (str, True), "path": (str, True)})
    arms[side] = Arm(c[side]["label"], c[side]["path"])
  seeds = c["seeds"]
  if not seeds or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds):
    raise _bad(path, where, "seeds", f"must be a non-empty list of seed ids >= 0, got {seeds!r}")
  if len(set(seeds)) < len(seeds):
    raise _bad(path, where, "seeds", f"a seed is given twice: {seeds!r}")
  if c["eval_every"] <= 0 or c["steps"] <= 0 or c["steps"] % c["eval_every"]:
    raise _bad(
      path,
      where,
      "steps",
      f"{c['steps']} must be a positive multiple of eval_every {c['eval_every']}",
    )
  tests = []
  for j, t in enumerate(c["tests"]):
    twhere = f"{where}, tests[{j}]"
    if not isinstance(t, dict):
      raise _bad(path, where, "tests", f"entry {j} must be a table, got {t!r}")
    _typed(
      path, twhere, t, {"metric": (str, True), "test": (str, True), "alternative": (str, True)}
    )
    if t["metric"] not in CLAIM_TESTS:
      raise _bad(path, twhere, "metric", f"{t['metric']!r}; valid: {', '.join(CLAIM_TESTS)}")
    if t["test"] != CLAIM_TESTS[t["metric"]]:
      raise _bad(path, twhere, "test", f"{t['metric']} is tested by {CLAIM_TESTS[t['metric']]!r}")
    if t["alternative"] not in stats.ALTERNATIVES:
      raise _bad(
        path, twhere, "alternative", f"{t['alternative']!r}; valid: {', '.join(stats.ALTERNATIVES)}"
      )
    tests.append(ClaimTest(t["metric"], t["alternative"]))
  metrics = [t.metric for t in tests]
  if not tests or len(set(metrics)) < len(metrics):
    raise _bad(path, where, "tests", f"must name each metric at most once, got {metrics}")
  for metric, field in (("steps", "threshold"), ("above", "level")):
    if (metric in metrics) != (field in c):
      raise _bad(path, where, field, f"is given exactly when a test's metric is {metric!r}")
  if not all(isinstance(e, str) for e in c.get("reported_in", [])):
    raise _bad(path, where, "reported_in", "must be a list of experiment folder names")
  weight = c.get("weight", 1)
  if not math.isfinite(weight) or weight <= 0:
    raise _bad(path, where, "weight", f"must be a positive number, got {weight!r}")
  ids.add(c["id"])
  return Claim(
    c["id"], c["question"], c["paper"], c["section"], c["registered"], c["task"], c["algo"],
    arms["treatment"], arms["baseline"], tuple(seeds), c["steps"], c["eval_every"],
    c["eval_episodes"], tuple(tests), c.get("threshold"), c.get("level"),
    tuple(c.get("reported_in", ())), c.get("notes", ""), float(weight),
  )  # fmt: skip


def load_ledger(path: str | Path) -> Ledger:
  """Reads and checks a claims ledger (TOML): a malformed one is refused with one line naming
  the entry and the field."""
  path = Path(path)
  try:
    data = tomllib.loads(path.read_text())
  except (OSError, tomllib.TOMLDecodeError) as e:
    raise TapjaxError(f"{path}: not a readable TOML file: {e}") from None
  _typed(
    path, "top level", data,
    {"format": (int, True), "root": (str, True), "claim": (list, True), "other": (list, False)},
  )  # fmt: skip
  if data["format"] != LEDGER_FORMAT:
    raise _bad(path, "top level", "format", f"{data['format']}; this tapjax reads {LEDGER_FORMAT}")
  ids: set[str] = set()
  claims = []
  for i, c in enumerate(data["claim"]):
    if not isinstance(c, dict):
      raise _bad(path, "top level", "claim", f"entry {i + 1} must be a table")
    claims.append(_claim(path, i, c, ids))
  other = []
  for i, o in enumerate(data.get("other", [])):
    _typed(path, f"other #{i + 1}", o, {"folder": (str, True), "what": (str, True)})
    other.append((o["folder"], o["what"]))
  root = (path.parent / data["root"]).resolve()
  return Ledger(path, root, tuple(claims), tuple(other))


def _arm(ledger: Ledger, claim: Claim, arm: Arm) -> Variant | None:
  """An arm's runs, or None if they do not exist yet (or hold no evaluation yet)."""
  d = ledger.root / arm.path
  if not (_is_run(d) or _parts(d)):
    if d.exists() and any(_is_run(p) for p in d.iterdir() if p.is_dir()):
      raise TapjaxError(
        f"{ledger.path}: claim {claim.id}: {arm.label}'s path {arm.path} holds several runs: "
        "name one run directory (or a directory of seeds-A-B parts)"
      )
    return None
  try:
    v = _load_variant(d)
  except TapjaxError as e:
    if "holds no evaluations yet" in str(e):
      return None
    raise
  for field, want in (("task", claim.task), ("algo", claim.algo)):
    if v.config[field] != want:
      raise TapjaxError(
        f"{ledger.path}: claim {claim.id}: {arm.label}'s runs ({arm.path}) are {field} "
        f"{v.config[field]!r}, the claim says {want!r}"
      )
  return v


def _reached(v: Variant | None, claim: Claim) -> tuple[int, int]:
  """(the last step of the claim's evaluation grid that every registered seed of the arm has
  evaluated, with all before it; how many registered seeds have any evaluation)."""
  if v is None:
    return -1, 0
  have: dict[int, set[int]] = defaultdict(set)
  for r in v.rows:
    have[int(r["seed"])].add(int(r["step"]))
  started = sum(s in have for s in claim.seeds)
  last = claim.steps
  for s in claim.seeds:
    grid = range(0, claim.steps + 1, claim.eval_every)
    done = -1
    for step in grid:
      if step not in have.get(s, ()):
        break
      done = step
    last = min(last, done)
  return last, started


def _favourable(a: np.ndarray, b: np.ndarray) -> bool:
  """Whether b's paired values lie above a's by the signed-rank statistic (its sign tells the
  direction of a two-sided Wilcoxon test)."""
  from scipy.stats import rankdata

  d = b - a
  d = d[d != 0]
  return bool(np.sum(np.sign(d) * rankdata(np.abs(d))) > 0) if len(d) else False


def _claim_result(ledger: Ledger, claim: Claim, reps: int, seed: int = 0) -> dict[str, Any]:
  t, b = (_arm(ledger, claim, arm) for arm in (claim.treatment, claim.baseline))
  (t_last, t_started), (b_last, b_started) = _reached(t, claim), _reached(b, claim)
  n, m_steps = len(claim.seeds), claim.steps
  result: dict[str, Any] = {"id": claim.id}
  if t is None and b is None:
    return result | {"status": "planned"}
  if min(t_last, b_last) < m_steps:
    done = max(0, min(t_last, b_last))
    status = f"running, {done:,} of {m_steps:,} steps"
    if min(t_started, b_started) < n:
      labels = f"{claim.treatment.label} {t_started}, {claim.baseline.label} {b_started}"
      status += f" ({labels} of {n} seeds started)"
    return result | {"status": status}
  for v, arm in ((t, claim.treatment), (b, claim.baseline)):
    if v.config["eval_episodes"] != claim.eval_episodes:
      raise TapjaxError(
        f"{ledger.path}: claim {claim.id}: {arm.label}'s runs evaluate "
        f"{v.config['eval_episodes']} episodes, the claim says {claim.eval_episodes}"
      )
  if not paired(t, b):
    diff = [k for k in PAIRING_FIELDS if t.config.get(k) != b.config.get(k)]
    raise TapjaxError(
      f"{ledger.path}: claim {claim.id}: its runs are not paired seed by seed (they differ in "
      f"{', '.join(diff)}); every ledger test pairs them"
    )
  grid = list(range(0, m_steps + 1, claim.eval_every))
  seeds = list(claim.seeds)
  arms = {}
  for side, v in (("treatment", t), ("baseline", b)):
    x = stats.per_seed(v.rows, grid, seeds)
    per = {"final": x[:, -1], "auc": stats.auc(x, grid)}
    row = {
      "final": stats.mean_iqm(per["final"], reps, seed),
      "auc": stats.mean_iqm(per["auc"], reps, seed),
      "final_per_seed": per["final"].tolist(),
    }
    if claim.threshold is not None:
      per["steps"], reached = stats.steps_to_threshold(x, grid, claim.threshold)
      row |= {"steps": stats.mean_iqm(per["steps"], reps, seed), "reached": int(reached.sum())}
    if claim.level is not None:
      per["above"] = per["final"] >= claim.level
      row["above"] = int(per["above"].sum())
    arms[side] = (per, row)
  tests = []
  for ct in claim.tests:
    a, bb = arms["baseline"][0][ct.metric], arms["treatment"][0][ct.metric]
    low = ct.metric == "steps"  # fewer steps to the threshold is better
    better = (-1.0 if low else 1.0) * (bb.astype(float) - a.astype(float))  # > 0: treatment's
    entry: dict[str, Any] = {"metric": ct.metric, "test": ct.test, "alternative": ct.alternative}
    entry["pairs"] = [int(np.sum(better > 0)), int(np.sum(better == 0)), int(np.sum(better < 0))]
    if ct.metric == "above":
      entry["p"] = stats.mcnemar(a, bb, ct.alternative)
      entry["favourable"] = bool(np.sum(bb & ~a) > np.sum(a & ~bb))
      entry |= {f"only_{k}": int(np.sum(x & ~y)) for k, x, y in (("t", bb, a), ("b", a, bb))}
      d = stats.difference(a.astype(float), bb.astype(float), True, reps, seed)
      entry |= {k: d[k] * n for k in ("diff", "lo", "hi")}  # in seeds
      entry["improvement"] = stats.paired_improvement(a.astype(float), bb.astype(float), reps, seed)
    else:
      entry |= compare(a, bb, True, reps, low, ct.alternative, seed)
      entry["favourable"] = _favourable(np.zeros_like(better), better)
    tests.append(entry)
  return result | {
    "status": "complete",
    "steps": grid,
    "treatment": arms["treatment"][1],
    "baseline": arms["baseline"][1],
    "tests": tests,
  }


def _verdict(result: dict[str, Any], total_weight: float) -> str:
  """The claim's verdict by the rules of ``VERDICT_RULES``; ``total_weight``: the summed Holm
  weights of the counted family (its size m when every weight is 1)."""
  if result["status"] != "complete":
    return result["status"]
  counted = [t for t in result["tests"] if t["counted"]]
  sig = [t for t in counted if t["holm_p"] < ALPHA]
  pro = [METRIC_NAMES[t["metric"]] for t in sig if t["favourable"]]
  con = [METRIC_NAMES[t["metric"]] for t in sig if not t["favourable"]]
  if con:
    return f"contradicted ({', '.join(con)})" + (f"; supported ({', '.join(pro)})" if pro else "")
  if pro:
    return f"supported ({', '.join(pro)})"
  if all(t["min_p"] * total_weight / t["weight"] >= ALPHA for t in counted):
    return "underpowered"
  return "not supported"


VERDICT_RULES = (
  "**supported**: a test of the claim has Holm p < 0.05 over the family and the difference "
  "goes the claimed way (treatment better), and none goes the other way",
  "**contradicted**: a test has Holm p < 0.05 with the difference going the other way (a claim "
  "with significant tests both ways is contradicted, both named); a one-sided test cannot "
  "contradict: its claim is at worst not supported",
  "**underpowered**: neither, and no outcome of the claim's tests could have reached Holm p < "
  "0.05 on its own: each counted test's smallest attainable p (every pair one way) times the "
  "family's total weight over the test's weight is at least 0.05, or it has no counted test",
  "**not supported**: none of these (the design could have detected the effect and did not)",
  "**planned** / **running, N of M steps**: the claim's runs do not exist yet / have not "
  "reached its budget on every registered seed: no result is shown",
)


def ledger_results(ledger: Ledger, reps: int = stats.REPS, seed: int = 0) -> dict[str, Any]:
  """Every claim's status, estimates and tests; the one weighted Holm family over every
  registered test whose design can reach p < ALPHA (a test without results yet counts at p = 1),
  each test weighted by its claim's ``weight``; verdicts. ``seed``: the bootstraps' (0 in every
  report; others measure the resampling's own noise)."""
  results = [_claim_result(ledger, c, reps, seed) for c in ledger.claims]
  family = []
  for claim, r in zip(ledger.claims, results, strict=True):
    by_metric = {t["metric"]: t for t in r.get("tests", [])}
    for ct in claim.tests:
      min_p = stats.smallest_p(len(claim.seeds), None, ct.alternative)
      entry = by_metric.get(ct.metric)
      if entry is not None:
        entry |= {"min_p": min_p, "counted": min_p < ALPHA, "weight": claim.weight, "holm_p": None}
      if min_p < ALPHA:
        family.append((entry, 1.0 if entry is None else entry["p"], claim.weight))
  adjusted = stats.holm([p for _, p, _ in family], [w for _, _, w in family])
  for (entry, _, _), p in zip(family, adjusted, strict=True):
    if entry is not None:
      entry["holm_p"] = p
  total_weight = math.fsum(w for _, _, w in family)
  for r in results:
    r["verdict"] = _verdict(r, total_weight)
  return {
    "ledger": ledger.path.name,
    "reps": reps,
    "alpha": ALPHA,
    "family": len(family),
    "family_weight": total_weight,
    "family_with_results": sum(e is not None for e, _, _ in family),
    "claims": results,
  }


def _setting(claim: Claim) -> str:
  suite = "Playground's port" if claim.task.startswith(PLAYGROUND_PREFIX) else "tapjax's own port"
  return f"{claim.task.removeprefix(PLAYGROUND_PREFIX)}, {claim.algo} ({suite})"


def _m(step: int) -> str:
  """Steps as the ledger prints them: 30k, 100k, 1M, 2.5M."""
  return f"{step / 1e6:g}M" if step >= 1_000_000 else _k(step)


def _budget_of(claim: Claim) -> str:
  paper = paper_budget(claim.task)
  if paper is None:
    return f"{_m(claim.steps)} steps"
  return f"{_m(claim.steps)} = {100 * claim.steps / paper.steps:.3g}% of {paper.steps:.0e}".replace(
    "e+0", "e"
  )


def _seeds(seeds: tuple[int, ...]) -> str:
  s = list(seeds)
  return (
    f"{s[0]}-{s[-1]}"
    if s == list(range(s[0], s[-1] + 1)) and len(s) > 1
    else ", ".join(map(str, s))
  )


def _ids(ids: list[str]) -> str:
  """Claim ids, each run of three or more consecutive numbers under one prefix shortened:
  R1-R11, C1-C5."""
  runs: list[list] = []  # [prefix, first number, last number], or [id, None, None]
  for i in dict.fromkeys(ids):
    head, num = re.fullmatch(r"(.*?)(\d*)", i).groups()
    if num and runs and runs[-1][0] == head and runs[-1][2] == int(num) - 1:
      runs[-1][2] = int(num)
    else:
      runs.append([head, int(num), int(num)] if num else [i, None, None])
  return ", ".join(
    h if a is None
    else f"{h}{a}-{h}{b}" if b > a + 1
    else ", ".join(f"{h}{n}" for n in range(a, b + 1))
    for h, a, b in runs
  )  # fmt: skip


def _difference(t: dict[str, Any]) -> str:
  if t["metric"] == "above":
    return f"{t['diff']:+.0f} seeds [{t['lo']:+.0f}, {t['hi']:+.0f}]"
  fmt = _k if t["metric"] == "steps" else (lambda x: f"{x:.0f}")
  return f"{fmt(t['diff'])} [{fmt(t['lo'])}, {fmt(t['hi'])}]"


def _headline(r: dict[str, Any]) -> str:
  """The claim's test with the smallest Holm p (or raw p, if none is counted)."""
  if r["status"] != "complete":
    return ""
  counted = [t for t in r["tests"] if t["counted"]]
  if counted:
    t = min(counted, key=lambda t: (t["holm_p"], t["p"]))
    return f"{t['holm_p']:.3g} ({METRIC_NAMES[t['metric']]}: {_difference(t)})"
  t = min(r["tests"], key=lambda t: t["p"])
  return f"none counted (smallest p {t['p']:.3g}, {METRIC_NAMES[t['metric']]}: {_difference(t)})"


def ledger_markdown(
  ledger: Ledger, res: dict[str, Any], command: str, links_from: Path
) -> list[str]:
  """RESULTS.md's lines; its links are relative to the folder ``links_from``."""
  import os

  m, done, total = res["family"], res["family_with_results"], res["family_weight"]
  by_id = {r["id"]: r for r in res["claims"]}
  n_counted, by_weight = {}, defaultdict(list)  # by_weight: weight -> counted tests' claims
  for c in ledger.claims:
    for t in c.tests:
      p = stats.smallest_p(len(c.seeds), None, t.alternative)
      if p < ALPHA:
        n_counted[(len(c.seeds), t.alternative, c.weight)] = p
        by_weight[c.weight].append(c.id)
  weights = "; ".join(
    f"weight {w:g}: {len(ids)} test{'s' * (len(ids) != 1)} ({_ids(ids)})"
    for w, ids in sorted(by_weight.items(), reverse=True)
  )
  power = "; ".join(
    f"{'one' if alt == 'greater' else 'two'}-sided on {n} pairs at weight {w:g}, "
    f"{p:.3g} x {total:g} / {w:g} = {p * total / w:.3g}"
    for (n, alt, w), p in sorted(n_counted.items(), key=lambda kv: (-kv[0][2], kv[0][:2]))
  )
  first = ", ".join(f"{ALPHA * w / total:.2g} at weight {w:g}" for w in sorted(by_weight))

  def link(name: str) -> str:
    rel = os.path.relpath(ledger.root / "experiments" / name / "README.md", links_from)
    return f"[{name}]({rel})"

  ledger_rel = os.path.relpath(ledger.path, links_from)
  readme_rel = os.path.relpath(ledger.path.parent / "README.md", links_from)
  lines = [
    "# Every claim tapjax tests",
    "",
    f"Generated from the claims ledger [`{ledger_rel}`]({ledger_rel}) (each claim's paper words, "
    "task, runs, seeds, budget, metrics, tests and direction, as data) by "
    f"`{command}`; `PYTHONPATH=. .venv/bin/python experiments/results.py` regenerates it after "
    "every experiment's own report. Nothing here is typed by hand.",
    "",
    "## How a claim is judged",
    "",
    "- **Metrics**, per seed, over the claim's evaluations (every `eval_every` steps from 0 to "
    "its budget; 5 deterministic episodes each): *final* = the return at the budget; *AUC* = the "
    "trapezoid mean return over the range; *steps to T* = where the return first reaches the "
    "claim's threshold T and holds it at the next evaluation, interpolated; censoring: "
    f"{stats.CENSORING}; *seeds at or above L* = how many seeds' final return is at least the "
    "claim's level L.",
    f"- **Intervals**: 95% percentile bootstrap over seeds, {res['reps']:,} resamples, "
    "seed 0: rliable's stratified bootstrap, its draws (`tapjax.stats.interval_estimates`, "
    "tested equal to rliable's `get_interval_estimates`). Mean and IQM (interquartile mean) per "
    "arm; the paired difference (treatment - baseline, mean of the per-seed differences) "
    "bootstrapped over the pairs. Why this many resamples, and how far a printed endpoint is "
    f"itself bootstrap noise: [{readme_rel}]({readme_rel}).",
    "- **P(improvement) is paired**: every claim pairs seed i of the treatment with seed i of "
    "the baseline (same initial networks, start-up actions and evaluation states), and "
    "P(improvement) is the fraction of the pairs in which the treatment's seed is better (ties "
    "count half), bootstrapped over the pairs; not rliable's unpaired probability.",
    "- **Tests** as each claim registers them: Wilcoxon signed-rank on the pairs for final, AUC "
    "and steps (scipy's: exact without zeros or ties, pairs with a zero difference dropped), the "
    "exact McNemar test (binomial on the discordant pairs) for the count at or above L; "
    "two-sided, or one-sided toward the claimed direction where the claim says so before its "
    "runs. Every claim's direction is that the treatment is better.",
    f"- **One Holm family, weighted: m = {m} tests, total weight {total:g}**: every test the "
    f"ledger registers whose design can reach p < {ALPHA} at all ({done} with results; "
    f"{m - done} of claims not yet run, counted at p = 1 until they end, so finishing a claim "
    "can only lower the others' Holm p, and registering one can raise them). A test whose "
    "smallest attainable p is 0.05 or more (2 or 3 seeds) is shown but not counted: no outcome "
    "could reject it, and counting it would only weaken the rest (Tarone, 1990). Each test "
    "carries its claim's Holm weight, fixed in the ledger with the claim (the ledger's rule: 10 "
    "for a claim registered before its runs, confirmatory; 1 for the rest, exploratory); here "
    f"{weights}. Holm's weighted form (Holm, 1979) orders the tests by p / weight and compares "
    f"each in turn with {ALPHA} x its weight / the total weight of it and the tests after it: "
    "a larger weight is a fixed larger share of the 0.05, and the chance of any false "
    "rejection in the family stays at most 0.05.",
    "- **Verdicts**: " + "; ".join(VERDICT_RULES) + ".",
    "- **No claim is an equivalence claim**: *not supported* and *underpowered* say that no "
    "difference was detected, never that there is none. Equivalence would need an equivalence "
    "test (TOST) with a margin fixed before the runs; none is registered.",
    f"- **Power in this family**: a test is first compared with {ALPHA} x its weight / "
    f"{total:g}: {first}. Its smallest attainable p (every pair one way) times the family's "
    f"total weight over its weight is {power}; below {ALPHA}, some outcome of the test could "
    f"reach Holm p < {ALPHA} on its own. A two-sided exact test on 10 pairs can do so only while "
    f"the family's total weight is at most {int(ALPHA / stats.smallest_p(10))} times the test's "
    f"weight, a one-sided one {int(ALPHA / stats.smallest_p(10, None, 'greater'))} times "
    "(unless other tests reject first).",
    "",
    "## Claims",
    "",
    "Suite: *Playground's port* = MuJoCo Playground's MJX port of the dm_control task (every "
    "claim run so far); *tapjax's own port* = tapjax's port faithful to dm_control. Budget: "
    "steps per seed as a fraction of the paper's (Appendix B).",
    "",
    "| claim | question | paper (section) | task, algo (suite) | budget | seeds | "
    "smallest Holm p (its metric: paired difference [95% CI]) | verdict |",
    "|---|---|---|---|---|---|---|---|",
  ]
  for c in ledger.claims:
    r = by_id[c.id]
    lines.append(
      f"| [{c.id}](#{c.id.lower()}) | {c.question} | {c.section} | {_setting(c)} | "
      f"{_budget_of(c)} | {_seeds(c.seeds)} | {_headline(r)} | {r['verdict']} |"
    )
  for c in ledger.claims:
    r = by_id[c.id]
    where = ", ".join(link(e) for e in c.reported_in)
    lines += [
      "",
      f"## {c.id}",
      "",
      f"**{c.question}** {c.treatment.label} (`{c.treatment.path}`) against "
      f"{c.baseline.label} (`{c.baseline.path}`); {_setting(c)}; {_budget_of(c)} steps, "
      f"evaluation every {_m(c.eval_every)}, seeds {_seeds(c.seeds)}"
      + (f"; T = {c.threshold:g}" if c.threshold is not None else "")
      + (f"; L = {c.level:g}" if c.level is not None else "")
      + (f"; reported in {where}" if where else "")
      + ".",
      "",
      f'The paper ({c.section}): "{c.paper}"',
      "",
      f"Registered: {c.registered} Holm weight {c.weight:g}." + (f" {c.notes}" if c.notes else ""),
      "",
      f"**Verdict: {r['verdict']}.**",
    ]
    if r["status"] != "complete":
      tests = ", ".join(
        f"{METRIC_NAMES[t.metric]} ({TEST_NAMES[t.test]}, {t.alternative})" for t in c.tests
      )
      lines += ["", f"Registered tests: {tests}."]
      continue
    steps_cols = c.threshold is not None
    head = "| arm | final mean | final IQM | AUC mean | AUC IQM |"
    rule = "|---|---:|---:|---:|---:|"
    if steps_cols:
      head += f" steps to {c.threshold:g}, mean | reached |"
      rule += "---:|---:|"
    if c.level is not None:
      head += f" at or above {c.level:g} |"
      rule += "---:|"
    lines += ["", head, rule]
    for side, arm in (("treatment", c.treatment), ("baseline", c.baseline)):
      row = r[side]
      cells = (
        f"| {arm.label} | {_est(row['final'], 'mean')} | {_est(row['final'], 'iqm')} | "
        f"{_est(row['auc'], 'mean')} | {_est(row['auc'], 'iqm')} |"
      )
      if steps_cols:
        cells += f" {_est(row['steps'], 'mean', _k)} | {row['reached']}/{len(c.seeds)} |"
      if c.level is not None:
        cells += f" {row['above']}/{len(c.seeds)} |"
      lines.append(cells)
    lines += [
      "",
      f"| metric | test | difference, {c.treatment.label} - {c.baseline.label} | "
      "pairs better / tied / worse | P(improvement), paired | p | Holm p |",
      "|---|---|---:|---:|---:|---:|---:|",
    ]
    for t in r["tests"]:
      imp = t["improvement"]
      diff = _difference(t)
      if t["metric"] == "above":
        diff += f"; discordant {t['only_t']} : {t['only_b']}"
      holm_p = (
        f"{t['holm_p']:.3g}" if t["counted"] else f"not counted (smallest p {t['min_p']:.3g})"
      )
      lines.append(
        f"| {METRIC_NAMES[t['metric']]} | {TEST_NAMES[t['test']]}, {t['alternative']} | {diff} | "
        f"{' / '.join(map(str, t['pairs']))} | {imp['p']:.2f} [{imp['lo']:.2f}, {imp['hi']:.2f}] | "
        f"{t['p']:.3g} | {holm_p} |"
      )
  if ledger.other:
    lines += ["", "## Other experiments (their own questions; not claims of this ledger)", ""]
    lines += [f"- {link(name)}: {what}" for name, what in ledger.other]
  return lines


def ledger_report(
  ledger_path: str | Path,
  out: str | Path | None = None,
  reps: int = stats.REPS,
  overwrite: bool = False,
  command: str = "",
  data: str | Path | None = None,
  links_from: str | Path | None = None,
) -> dict[str, Any]:
  """Writes the ledger's Markdown report to ``out`` (default: RESULTS.md beside the ledger) and
  its numbers to ``data`` (default: results.json beside the ledger); returns what that holds.
  ``links_from``: the folder its links are relative to (default: ``out``'s)."""
  ledger = load_ledger(ledger_path)
  out = Path(out) if out is not None else ledger.path.parent / "RESULTS.md"
  data = Path(data) if data is not None else ledger.path.parent / "results.json"
  existing = [str(f) for f in (out, data) if f.exists()]
  if existing and not overwrite:
    raise TapjaxError(
      f"{', '.join(existing)} already exist; pass --overwrite to replace them, or another --out"
    )
  if not command:
    command = shlex.join(["tapjax", "report", "--ledger", str(ledger_path), "--out", str(out)])
  res = ledger_results(ledger, reps) | {"command": command}
  lines = ledger_markdown(ledger, res, command, Path(links_from or out.parent).resolve())
  out.parent.mkdir(parents=True, exist_ok=True)
  out.write_text("\n".join(lines) + "\n")
  data.write_text(json.dumps(res, indent=1) + "\n")
  print("\n".join(lines))
  return res
