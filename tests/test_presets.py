"""The paper's budgets (Appendix B), `--preset paper`, its wall-time estimate and `tapjax tasks`."""

import json

import pytest

from tapjax import presets
from tapjax.cli import _given_fields, main
from tapjax.config import TrainConfig


@pytest.mark.parametrize(
  "task,steps,eval_every",
  [
    ("playground/humanoid_walk", 5_000_000, 50_000),
    ("hopper_hop", 5_000_000, 50_000),
    ("quadruped_run", 2_000_000, 20_000),
    ("fish_swim", 2_000_000, 20_000),
    ("walker_walk", 2_000_000, 20_000),
    ("cartpole_swingup", 1_000_000, 10_000),
    ("finger_turn_hard", 1_000_000, 10_000),
    ("metaworld_reach", 500_000, 10_000),
  ],
)
def test_paper_budget_by_environment(task, steps, eval_every):
  assert presets.paper_budget(task) == (steps, eval_every)
  config = presets.apply("paper", TrainConfig(task=task), given=set())
  assert (config.steps, config.eval_every, config.seeds) == (steps, eval_every, 10)
  assert config.checkpoint_every == steps // 10


def test_given_flags_win_over_the_preset():
  argv = ["--task", "cartpole_balance", "--steps=20000", "--eval-every", "5000", "--no-progress"]
  given = _given_fields(argv)
  assert {"task", "steps", "eval_every", "progress"} <= given
  config = presets.apply("paper", TrainConfig(steps=20_000, eval_every=5000), given)
  assert (config.steps, config.eval_every, config.seeds) == (20_000, 5000, 10)


def test_predicted_wall_uses_the_closest_benchmark_row(tmp_path, monkeypatch):
  monkeypatch.chdir(tmp_path)  # runs/bench/ is read from the working directory
  row = {"algo": "td3", "seeds": 10, "matmul_dtype": "float32"}
  rows = [
    {**row, "shaping": "base", "seed_steps_per_s": 250.0},
    {**row, "shaping": "tap-self", "seed_steps_per_s": 100.0},
  ]
  (tmp_path / "runs" / "bench").mkdir(parents=True)
  (tmp_path / "runs" / "bench" / "finger_spin.json").write_text(json.dumps({"end_to_end": rows}))
  config = presets.apply("paper", TrainConfig(task="finger_spin", shaping="base"), set())
  line = presets.predicted_wall(config)
  # 10 seeds x 1e6 steps at 250 seed-steps/s = 40000 s = 11.1 h
  assert line.startswith("expected wall time about 11.1 h for 10 seed(s) x 1e+06 steps")
  assert "td3 base float32, 10 seeds: 250 seed-steps/s" in line
  other = presets.predicted_wall(TrainConfig(task="playground/cheetah_run", seeds=1, steps=1000))
  assert other.startswith("no benchmark of playground/cheetah_run on record")


BAD = [
  (["--preset", "paper", "--task", "point_mass"], "--preset paper: the paper runs no 'point'"),
  (["--preset", "fast"], "unknown --preset 'fast'; valid: paper"),
  (["--preset", "paper", "--resume", "runs/x"], "--preset applies to a new run"),
]


@pytest.mark.parametrize("flags,message", BAD)
def test_bad_preset_is_a_one_line_error(flags, message, capsys):
  with pytest.raises(SystemExit) as e:
    main(["train", *flags])
  assert e.value.code == 2
  err = capsys.readouterr().err.strip()
  assert err.startswith("tapjax: error: ") and message in err and len(err.splitlines()) == 1


def test_tasks_marks_paper_budgets_ports_and_unavailable_tasks(capsys):
  main(["tasks"])
  lines = capsys.readouterr().out.splitlines()
  row = {line.split()[0]: line for line in lines if line and not line.startswith(" ")}
  ours = ["tapjax,", "dm_control's", "model", "and", "task"]
  assert row["hopper_hop"].split()[1:] == ["15", "4", "1000", "5e6", "/", "5e4", *ours]
  assert row["quadruped_walk"].split()[1:] == ["78", "12", "1000", "2e6", "/", "2e4", *ours]
  assert row["metaworld_reach"].split()[1:] == [
    *["39", "4", "500", "5e5", "/", "1e4"],
    *["tapjax,", "Meta-World", "3.1.1's", "model", "and", "task"],
  ]
  theirs = ["MuJoCo", "Playground's"]
  assert row["playground/humanoid_walk"].split()[1:] == [
    *["67", "21", "1000", "5e6", "/", "5e4"],
    *theirs,
    "HumanoidWalk",
  ]
  assert row["playground/cheetah_run"].split()[1:] == ["17", "6", "1000", *theirs, "CheetahRun"]
  for task, reason in presets.UNAVAILABLE.items():
    assert row[task] == f"{task:<36}{reason}"
