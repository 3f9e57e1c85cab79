"""Bad input and damaged files, as a new user meets them: each is one line (``tapjax: error:``)
naming the file and what is valid, given before any work; a damaged latest checkpoint names
itself, and a resume continues from the older one kept, saying so; a resume may extend a run's
--steps where nothing depends on the total budget."""

import csv
import json
import os
import shutil

import pytest

import tapjax.bench
import tapjax.maze
import tapjax.report
import tapjax.train
from tapjax import checkpoint
from tapjax.cli import main

from .helpers import tiny_flags

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("faults")]

FLAGS = [
  *tiny_flags(hidden=(8,)),
  *("--checkpoint-every", "40", "--keep-checkpoints", "2", "--no-tensorboard"),
]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
  """One finished tiny run (checkpoints 40 and 80 kept), shared: tests work on copies."""
  out = tmp_path_factory.mktemp("faults") / "run"
  main(["train", *FLAGS, "--out", str(out)])
  return out


@pytest.fixture
def no_work(monkeypatch):
  """Makes the first piece of work of each command fail the test: a refusal must come first."""

  def work(*args, **kwargs):
    raise AssertionError("work started before the input was refused")

  monkeypatch.setattr(tapjax.train, "make_trainer", work)  # train: before the compile
  monkeypatch.setattr(tapjax.maze, "run_study", work)
  monkeypatch.setattr(tapjax.bench, "plan", work)
  monkeypatch.setattr(tapjax.report, "load", work)


def _one_line_error(argv, capsys) -> str:
  with pytest.raises(SystemExit) as e:
    main(argv)
  assert e.value.code == 2
  err = capsys.readouterr().err.strip()
  assert len(err.splitlines()) == 1 and err.startswith("tapjax: error: "), err
  return err


def _copy(run, tmp_path, name="copy"):
  return shutil.copytree(run, tmp_path / name)


def _damage(run, step):
  """Cuts every data file of checkpoint ``step`` (its OCDBT tree and values) to half its size,
  as a full disk or a copy cut short leaves them."""
  item = run / "checkpoints" / str(step) / "default"
  for f in [*(item / "d").iterdir(), *(item / "ocdbt.process_0" / "d").iterdir()]:
    os.truncate(f, f.stat().st_size // 2)


def _evals(run):
  with (run / "evals.csv").open() as f:
    return [(r["step"], r["seed"], r["return"]) for r in csv.DictReader(f)]


OUT_IS_A_FILE = [
  (["maze", "--quick", "--out", "notes.md"], "--out notes.md is a file, not a directory"),
  (["maze", "--out", "notes.md/sub"], "--out notes.md/sub: notes.md is a file, not a directory"),
  (["train", *FLAGS, "--out", "notes.md"], "--out notes.md is a file, not a directory"),
  (["bench", "--task", "cartpole_balance", "--out", "notes.md"], "--out notes.md is a file"),
  (["bench", "--suites", "--out", "notes.md"], "--out notes.md is a file"),
  (["report", "some_run", "--out", "notes.md"], "--out notes.md is a file, not a directory"),
]


@pytest.mark.parametrize("argv,message", OUT_IS_A_FILE)
def test_out_that_is_a_file_is_refused_first(argv, message, tmp_path, monkeypatch, capsys, no_work):
  monkeypatch.chdir(tmp_path)
  (tmp_path / "notes.md").write_text("# notes\n")
  err = _one_line_error(argv, capsys)
  assert message in err and "give a directory for the outputs" in err
  assert (tmp_path / "notes.md").read_text() == "# notes\n"
  assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.md"]  # nothing else was written


@pytest.mark.parametrize("text", ['{"task": "cartpole_balance",', "[1, 2]", ""])
def test_resume_with_a_malformed_config_is_one_line(text, tmp_path, capsys, no_work):
  run = tmp_path / "run"
  run.mkdir()
  (run / "config.json").write_text(text)
  err = _one_line_error(["train", "--resume", str(run)], capsys)
  assert f"--resume {run}: {run / 'config.json'} is unreadable (" in err
  assert "it should be the JSON object of TrainConfig's fields that tapjax train writes" in err
  eval_err = _one_line_error(["eval", str(run)], capsys)  # the same reader, the same words
  assert eval_err.replace(f"{run}: ", "", 1) == err.replace(f"--resume {run}: ", "", 1)
  assert sorted(p.name for p in run.iterdir()) == ["config.json"]


def test_eval_of_a_damaged_checkpoint_names_it_and_the_older_one(trained, tmp_path, capsys):
  run = _copy(trained, tmp_path)
  _damage(run, 80)
  err = _one_line_error(["eval", str(run)], capsys)
  assert f"checkpoint 80 in {run / 'checkpoints'} is damaged (" in err
  assert "checkpoints/80/default/d/" in err  # the file that does not read
  assert f"the older kept checkpoint 40 reads: tapjax eval {run} --step 40" in err
  main(["eval", str(run), "--step", "40"])  # and that one does
  assert "step 40, online actor of checkpoints/40" in capsys.readouterr().out
  _damage(run, 40)
  err = _one_line_error(["eval", str(run), "--step", "80"], capsys)
  assert err.endswith("; no older checkpoint is kept that reads")


def test_resume_sets_a_damaged_checkpoint_aside_and_continues_from_the_older(
  trained, tmp_path, capsys
):
  run = _copy(trained, tmp_path)
  _damage(run, 80)
  main(["train", "--resume", str(run), "--no-progress"])
  err = capsys.readouterr().err
  ckpts = run / "checkpoints"
  assert (
    f"tapjax: checkpoint 80 in {ckpts} is damaged (" in err
    and f"); set aside as {ckpts / '80.damaged'}, resuming from the older kept checkpoint 40\n"
    in err
  )
  assert "Traceback" not in err
  assert checkpoint.steps(ckpts) == [40, 80] and (ckpts / "80.damaged").is_dir()
  assert _evals(run) == _evals(trained)  # steps 40 -> 80 retrained exactly


def test_resume_without_an_intact_checkpoint_is_refused_before_compiling(
  trained, tmp_path, capsys, no_work
):
  run = _copy(trained, tmp_path)
  _damage(run, 80)
  _damage(run, 40)
  err = _one_line_error(["train", "--resume", str(run)], capsys)
  assert f"checkpoint 80 in {run / 'checkpoints'} is damaged (" in err
  assert "the older kept checkpoints (40) are damaged too)" in err
  assert err.endswith(
    f"--resume {run} has no checkpoint to continue from; train the run again with --overwrite"
  )
  assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["40", "80"]  # untouched


def test_resume_extends_steps_and_records_it(trained, tmp_path, capsys):
  run = _copy(trained, tmp_path)
  main(["train", "--resume", str(run), "--steps", "120", "--no-progress"])
  err = capsys.readouterr().err
  assert (
    "tapjax: extending the run from --steps 80 to 120 (config.json: steps 120, extended_from "
    "[80]); the replay buffer keeps its 80 transitions per seed (buffer_size 80, was 1000), "
    "the oldest overwritten from then on\n" in err
  )
  saved = json.loads((run / "config.json").read_text())
  assert (saved["steps"], saved["buffer_size"], saved["extended_from"]) == (120, 80, [80])
  assert checkpoint.steps(run / "checkpoints") == [80, 120]
  assert _evals(run)[:3] == _evals(trained)
  # The config now says what was trained: a run started with it trains the same.
  fresh = tmp_path / "fresh"
  given = ["--steps", "120", "--buffer-size", "80", "--out", str(fresh)]
  main(["train", *FLAGS, *given])
  assert _evals(fresh) == _evals(run)


def test_resume_refuses_a_shorter_budget_and_extending_hurl(trained, tmp_path, capsys, no_work):
  run = _copy(trained, tmp_path)
  err = _one_line_error(["train", "--resume", str(run), "--steps", "60"], capsys)
  assert "--steps 60 is below the run's --steps 80: --resume continues a run to its budget" in err
  config = json.loads((run / "config.json").read_text())
  (run / "config.json").write_text(json.dumps(config | {"shaping": "hurl", "prior": str(trained)}))
  err = _one_line_error(["train", "--resume", str(run), "--steps", "120"], capsys)
  assert (
    "--resume cannot extend a --shaping hurl run from --steps 80 to 120: HuRL's lambda anneals "
    "from --hurl-lambda0 to 1 over the run's --steps" in err
  )
  assert err.endswith("; train a new run with --steps 120")
  assert json.loads((run / "config.json").read_text())["steps"] == 80  # nothing recorded
