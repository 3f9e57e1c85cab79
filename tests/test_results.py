"""The committed results tables are what their commands print from the committed CSVs."""

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("results", ROOT / "experiments" / "results.py")
results = importlib.util.module_from_spec(spec)
spec.loader.exec_module(results)


def test_an_experiments_results_md_is_what_tapjax_report_prints(tmp_path):
  # The smallest of them (13 seeds in all); the others are made by the same call.
  results.regenerate("d4pg_support", tmp_path)
  for name in ("results.md", "results.json"):
    committed = (ROOT / "experiments" / "d4pg_support" / name).read_text()
    assert (tmp_path / name).read_text() == committed, name


def test_results_md_is_the_table_of_the_committed_reports():
  loaded = {
    name: json.loads((ROOT / "experiments" / name / "results.json").read_text())
    for name in results.EXPERIMENTS
  }
  assert results.results_md(loaded) == (ROOT / "experiments" / "RESULTS.md").read_text()
