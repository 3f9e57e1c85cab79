"""`tapjax` CLI: a short run produces the complete run directory; bad input is one line."""

import csv
import json
import signal

import pytest

from tapjax.cli import main

from .conftest import PAIR_GROUP
from .helpers import eval_rows, tiny_flags

pytestmark = [pytest.mark.slow, PAIR_GROUP]

TINY_FLAGS = tiny_flags(seeds=2)


BAD = [
  (["--task", "nope"], "unknown task 'nope'; valid tasks:"),
  (["--algo", "ppo"], "unknown algo 'ppo'; valid: td3"),
  (["--shaping", "magic"], "unknown shaping 'magic'; valid: base, tap-self"),
  (["--steps", "0"], "--steps must be a positive integer, got 0"),
  (["--seeds", "-1"], "--seeds must be a positive integer, got -1"),
  (["--batch-size", "512", "--buffer-size", "256"], "--batch-size 512 is larger than"),
  (["--steps", "10001"], "--steps 10001 must be a multiple of --chunk-steps 1000"),
  (["--gamma", "2"], "--gamma must be in (0, 1], got 2"),
  (["--matmul-dtype", "float16"], "--matmul-dtype must be one of float32, bfloat16, got"),
  (["--shaping", "tap-same"], "--shaping tap-same needs --prior RUN_DIR"),
  (["--resume", "nowhere"], "--resume nowhere: no config.json there"),
  (["--sweep", "tau=0.1", "--sweep", "hidden=64"], "--sweep cannot vary 'hidden'"),
  (["--devices", "3"], "--devices 3: only 1 local device(s)"),
  (["--num-processes", "two"], "--num-processes must be an integer, got 'two'"),
  (["--steps", "8000"], "--steps 8000 must exceed --start-steps 8000: the first"),
  (["--tap-critic", "max"], "--tap-critic must be 'min' or 'q1', got 'max'"),
  (["--task", "dog_walk"], "--task dog_walk is not available: MJX's JAX backend cannot"),
]


@pytest.mark.parametrize("flags,message", BAD)
def test_bad_input_is_a_one_line_error(flags, message, capsys, tmp_path, monkeypatch):
  monkeypatch.chdir(tmp_path)  # where a run without --out would write
  with pytest.raises(SystemExit) as e:
    main(["train", *flags])
  assert e.value.code == 2
  err = capsys.readouterr().err.strip()
  assert err.startswith("tapjax: error: ") and message in err
  assert len(err.splitlines()) == 1
  assert not (tmp_path / "runs").exists()  # refused before any directory is made


def _scalars(run_dir, tag):
  """(step, value) of every event of ``tag`` in ``run_dir``'s TensorBoard log, as TensorBoard
  itself reads them (purged events left out)."""
  from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

  acc = EventAccumulator(str(run_dir / "tensorboard"))
  acc.Reload()
  return [(e.step, e.value) for e in acc.Scalars(tag)]


def _seed_mean(rows, column):
  """{step: mean over seeds of ``column``} from CSV rows, leaving out NaN (no update yet)."""
  import math

  by_step = {}
  for r in rows:
    if not math.isnan(float(r[column])):
      by_step.setdefault(int(r["step"]), []).append(float(r[column]))
  return {k: sum(v) / len(v) for k, v in by_step.items()}


def test_short_run_without_out_writes_a_complete_fresh_run_dir_and_tensorboard(
  tmp_path, monkeypatch, capsys
):
  monkeypatch.chdir(tmp_path)
  main(["train", *TINY_FLAGS])
  captured = capsys.readouterr()
  (run_dir,) = (tmp_path / "runs").iterdir()
  assert run_dir.name.startswith("cartpole_balance-td3-tap-self-")
  # The complete run directory.
  assert "final eval return: mean " in captured.out
  for name in ("config.json", "evals.csv", "metrics.csv", "learning_curve.png", "summary.json"):
    assert (run_dir / name).is_file(), name
  config = json.loads((run_dir / "config.json").read_text())
  assert config["seeds"] == 2 and config["shaping"] == "tap-self"
  assert config["out"] == f"runs/{run_dir.name}"
  with (run_dir / "evals.csv").open() as f:
    rows = list(csv.DictReader(f))
  assert [r["step"] for r in rows] == ["0", "0", "40", "40", "80", "80"]
  assert set(rows[0]) == {"step", "seed", "return", "wall_time"}
  assert (run_dir / "checkpoints" / "80").is_dir()
  assert f"tapjax: writing to runs/{run_dir.name}" in captured.err
  assert "tapjax: compiling td3 tap-self on cartpole_balance for 2 member(s)" in captured.err
  assert "tapjax: compiled in " in captured.err
  # Without the bar, each evaluation's line carries the loss and Q of the chunk before it.
  with (run_dir / "metrics.csv").open() as f:
    metrics = list(csv.DictReader(f))
  assert len(metrics) == 4 * 2
  assert {"critic_loss", "actor_loss", "q_mean", "shaping_mean", "nan_resets"} <= set(metrics[0])
  loss, q = _seed_mean(metrics, "critic_loss"), _seed_mean(metrics, "q_mean")
  assert "step 80: eval mean " in captured.out
  assert f"critic loss {loss[80]:.3g}, mean Q {q[80]:.3g}" in captured.out
  # TensorBoard: the mean over seeds of metrics.csv and evals.csv, one event per chunk/eval.
  assert [(s, round(v, 5)) for s, v in _scalars(run_dir, "train/critic_loss")] == [
    (k, round(v, 5)) for k, v in sorted(loss.items())
  ]
  with (run_dir / "evals.csv").open() as f:
    returns = _seed_mean(list(csv.DictReader(f)), "return")
  assert [(s, round(v, 3)) for s, v in _scalars(run_dir, "eval/return_mean")] == [
    (k, round(v, 3)) for k, v in sorted(returns.items())
  ]


def test_progress_fields_before_and_after_updates():
  import numpy as np

  from tapjax.train import _progress

  nan = np.array([np.nan, np.nan])
  assert _progress(12.34, None) == {"eval": "12.3", "loss": "-", "q": "-"}
  assert _progress(1.0, {"critic_loss": nan, "q_mean": nan})["loss"] == "-"
  shown = _progress(1.0, {"critic_loss": np.array([1.0, 2.0]), "q_mean": np.array([3.0, np.nan])})
  assert shown == {"eval": "1.0", "loss": "1.5", "q": "3"}


def test_version_and_help_say_what_the_commands_do(capsys):
  main(["--version"])
  out = capsys.readouterr().out
  assert out.startswith("tapjax 0.1.0 (jax ") and "mujoco " in out and "Python 3." in out
  with pytest.raises(SystemExit) as e:
    main(["train", "--help"])
  assert e.value.code == 0
  text = capsys.readouterr().out
  for expected in (
    "Train TD3, D4PG or SAC",
    "--algo {td3,d4pg,sac}",
    "--shaping {base,tap-self,tap-same,tap-cross,hurl,dpbrs}",
    "--matmul-dtype {float32,bfloat16}",
    "--tap-critic {min,q1}",
    "--hurl-heuristic {mc,critic}",
    "humanoid_walk",
    "--resume RUN_DIR",
    "--resume-without-buffers",
    "--num-processes",
    "--tensorboard",
  ):
    assert expected in text, expected


def test_existing_out_needs_overwrite(tmp_path, capsys):
  (tmp_path / "keep.txt").write_text("precious")
  with pytest.raises(SystemExit):
    main(["train", "--out", str(tmp_path)])
  assert "already exists" in capsys.readouterr().err
  assert (tmp_path / "keep.txt").read_text() == "precious"


def test_resume_after_a_crash_matches_the_uninterrupted_run(tmp_path, capsys):
  import shutil

  full, cut = tmp_path / "full", tmp_path / "cut"
  flags = [*TINY_FLAGS, "--checkpoint-every", "40", "--keep-checkpoints", "3"]
  main(["train", *flags, "--out", str(full)])
  shutil.copytree(full, cut)
  # Simulate a crash after the step-40 checkpoint: the last checkpoint is lost, while the CSVs
  # still hold the later rows, which resume must drop and recompute identically.
  shutil.rmtree(cut / "checkpoints" / "80")
  main(["train", "--resume", str(cut), "--no-progress"])
  assert eval_rows(cut) == eval_rows(full)
  # TensorBoard drops what the crashed run logged after its checkpoint: no doubled steps.
  for tag in ("train/critic_loss", "eval/return_mean"):
    assert [s for s, _ in _scalars(cut, tag)] == [s for s, _ in _scalars(full, tag)], tag
  with pytest.raises(SystemExit):
    main(["train", "--resume", str(cut), "--steps", "60"])
  assert "--steps 60 is below the run's --steps 80" in capsys.readouterr().err


@pytest.mark.parametrize("signum", [signal.SIGTERM])
def test_sigterm_saves_a_checkpoint_and_resume_matches(tmp_path, capsys, monkeypatch, signum):
  import tapjax.train as train_lib

  full, cut = tmp_path / "full", tmp_path / "cut"
  main(["train", *TINY_FLAGS, "--out", str(full)])
  real_advance, calls = train_lib.advance, []

  def advance_then_signal(*args):
    calls.append(1)
    result = real_advance(*args)
    if len(calls) == 2:  # arrives while the second chunk runs
      signal.raise_signal(signum)
    return result

  monkeypatch.setattr(train_lib, "advance", advance_then_signal)
  with pytest.raises(SystemExit) as e:
    main(["train", *TINY_FLAGS, "--out", str(cut)])
  assert e.value.code == 128 + signum
  err = capsys.readouterr().err
  assert (
    f"stopped by SIGTERM at step 40; checkpoint saved, continue with: tapjax train --resume {cut}"
    in err
  )
  assert sorted(p.name for p in (cut / "checkpoints").iterdir() if p.name.isdigit()) == ["40"]
  assert signal.getsignal(signum) is signal.SIG_DFL  # handlers restored
  monkeypatch.setattr(train_lib, "advance", real_advance)
  main(["train", "--resume", str(cut), "--no-progress"])
  assert eval_rows(cut) == eval_rows(full)


def test_checkpoints_without_buffers_resume_only_with_the_flag(tmp_path, capsys):
  from tapjax import checkpoint

  out = tmp_path / "run"
  flags = [*TINY_FLAGS, "--checkpoint-every", "40", "--no-checkpoint-buffers"]
  main(["train", *flags, "--out", str(out)])
  assert (out / "checkpoints" / "40").is_dir()
  import shutil

  shutil.rmtree(out / "checkpoints" / "80")  # as if killed after the step-40 checkpoint
  with pytest.raises(SystemExit) as e:
    main(["train", "--resume", str(out), "--no-progress"])
  assert e.value.code == 2
  assert "holds no replay buffers (saved with --no-checkpoint-buffers)" in capsys.readouterr().err
  main(["train", "--resume", str(out), "--resume-without-buffers", "--no-progress"])
  assert checkpoint.steps(out / "checkpoints")[-1] == 80
  with (out / "metrics.csv").open() as f:
    rows = [r for r in csv.DictReader(f) if r["seed"] == "0"]
  # 40 -> 60 refills with random actions (no updates: no critic loss), 60 -> 80 trains again.
  assert [r["critic_loss"] == "nan" for r in rows] == [True, False, True, False]
