"""The committed results tables are what their commands print from the committed CSVs."""

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("results", ROOT / "experiments" / "results.py")
results = importlib.util.module_from_spec(spec)
spec.loader.exec_module(results)


def test_an_experiments_results_md_is_what_tapjax_report_prints(tmp_path):
  # The smallest of them (13 seeds in all); the others are made by the same call, with the
  # p-values left to the ledger (--no-holm).
  results.regenerate("d4pg_support", tmp_path)
  for name in ("results.md", "results.json"):
    committed = (ROOT / "experiments" / "d4pg_support" / name).read_text()
    assert (tmp_path / name).read_text() == committed, name


def test_results_md_is_the_ledgers_report_of_the_committed_runs(tmp_path):
  # RESULTS.md and claims/results.json: what tapjax report --ledger prints from the committed
  # CSVs and the committed ledger.
  results.results_md(tmp_path / "RESULTS.md", tmp_path / "results.json")
  committed = ROOT / "experiments"
  assert (tmp_path / "RESULTS.md").read_text() == (committed / "RESULTS.md").read_text()
  saved = json.loads((committed / "claims" / "results.json").read_text())
  assert json.loads((tmp_path / "results.json").read_text()) == saved
  assert saved["reps"] == 50_000 and saved["family"] >= saved["family_with_results"] > 0
