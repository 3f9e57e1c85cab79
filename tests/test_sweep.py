"""``--sweep``: a grid x seeds in one jitted call; each member is its grid point trained alone."""

import csv
import json
import shutil

import numpy as np
import pytest

from tapjax import sweep
from tapjax.errors import TapjaxError

from .conftest import TINY, TINY_GROUP, tiny
from .helpers import eval_rows, max_abs_diff, member, tiny_flags

TINY_FLAGS = tiny_flags(seeds=2)

GRID = tiny(sweep=("critic_lr=1e-3,3e-4", "shaping_scale=0,1"), seed=3)


def _train(compiled, seeds, hp, chunks=3):
  from tapjax.train import advance

  states, metrics = compiled.init(np.asarray(seeds, np.int32)), []
  for k in range(chunks):
    states, m = advance(compiled, TINY, states, k * TINY.chunk_steps, 0, hp)
    metrics.append(m)
  return states, metrics


def test_grid_is_the_product_point_major():
  points = sweep.points(GRID)
  assert [p.name for p in points] == [
    "critic_lr=0.001,shaping_scale=0",
    "critic_lr=0.001,shaping_scale=1",
    "critic_lr=0.0003,shaping_scale=0",
    "critic_lr=0.0003,shaping_scale=1",
  ]
  two_seeds = tiny(sweep=GRID.sweep, seed=3, seeds=2)
  np.testing.assert_array_equal(sweep.member_seeds(two_seeds), [3, 4] * 4)
  hp = sweep.hparams(two_seeds)
  np.testing.assert_array_equal(hp["critic_lr"], np.float32([1e-3] * 4 + [3e-4] * 4))
  np.testing.assert_array_equal(hp["shaping_scale"], np.float32([0, 0, 1, 1] * 2))
  np.testing.assert_array_equal(hp["tau"], np.float32([TINY.tau] * 8))  # not swept: config's
  assert sweep.points(TINY) == [sweep.Point({}, "")]


@pytest.mark.slow
@TINY_GROUP
def test_each_member_matches_its_point_trained_alone(tiny_compiled):
  """Member g of a 2 x 2 grid (4 members, one jitted call) equals point g's config trained
  alone with the same seed: the sweepable fields are traced scalars in both, so both run one
  program. Tolerance as for seeds (``test_trainer``): XLA:CPU's batched kernels round by batch
  size (4 vs 2 seeds of one config differ by ulps in the env's rewards); observed <= 1.2e-7."""
  many, metrics = _train(tiny_compiled, sweep.member_seeds(GRID), sweep.hparams(GRID))
  for g, point in enumerate(sweep.points(GRID)):
    alone_config = sweep.point_config(GRID, point)
    alone, _ = _train(tiny_compiled, [3], sweep.hparams(alone_config, 1))
    np.testing.assert_array_equal(member(many, g).key, member(alone, 0).key)
    assert max_abs_diff(member(many, g), member(alone, 0)) <= 1e-5, point.name
  # The swept values act: eta = 0 shapes by exactly 0, eta = 1 does not; the learning rates
  # give different critics from the same seed.
  shaping = np.asarray(metrics[-1]["shaping_mean"])
  assert (shaping[[0, 2]] == 0).all() and (shaping[[1, 3]] != 0).all()
  critics = many.agent.critic_params
  assert max_abs_diff(member(critics, 0), member(critics, 2)) > 1e-4


@pytest.mark.slow
@TINY_GROUP  # 2 seeds x 2 points: tiny_compiled's 4-member programs
def test_sweep_run_writes_one_run_dir_per_point_and_resumes(tmp_path, capsys):
  from tapjax.cli import main

  out = tmp_path / "grid"
  flags = [*TINY_FLAGS, "--sweep", "shaping_scale=0,1", "--checkpoint-every", "40"]
  main(["train", *flags, "--keep-checkpoints", "3", "--out", str(out)])
  assert "final eval return" in capsys.readouterr().out
  top = json.loads((out / "summary.json").read_text())
  assert [p["dir"] for p in top["points"]] == ["shaping_scale=0", "shaping_scale=1"]
  assert (out / "checkpoints" / "80").is_dir() and (out / "learning_curve.png").is_file()
  for p in top["points"]:
    point = out / p["dir"]
    config = json.loads((point / "config.json").read_text())
    assert config["shaping_scale"] == p["shaping_scale"] and config["sweep"] == []
    assert config["out"] == str(point)
    for name in ("evals.csv", "metrics.csv", "summary.json", "learning_curve.png"):
      assert (point / name).is_file(), name
    assert (point / "potentials" / "80").is_dir()  # a prior for later runs
    with (point / "evals.csv").open() as f:
      assert [r["seed"] for r in csv.DictReader(f)] == ["0", "1"] * 3
  before = {p["dir"]: eval_rows(out / p["dir"]) for p in top["points"]}
  # Lose the last 40 steps, then resume the sweep from its step-40 checkpoint.
  shutil.rmtree(out / "checkpoints" / "80")
  main(["train", "--resume", str(out), "--no-progress"])
  for name, rows in before.items():
    assert eval_rows(out / name) == rows, name


BAD_SWEEPS = [
  (("hidden=64",), "--sweep cannot vary 'hidden': it changes the program's shapes"),
  (("nope=1",), "--sweep cannot vary 'nope': no such config field; sweepable: gamma, tau,"),
  (("critic_lr",), "--sweep 'critic_lr' must be NAME=V1,V2,..."),
  (("critic_lr=1e-3,x",), "values must be numbers separated by commas"),
  (("tau=0.1", "tau=0.2"), "--sweep names 'tau' twice"),
  (("gamma=0.9,1.5",), "--sweep point gamma=1.5: --gamma must be in (0, 1], got 1.5"),
]


@pytest.mark.parametrize("specs,message", BAD_SWEEPS)
def test_bad_sweep_is_a_one_line_error(specs, message):
  from tapjax.validation import validate

  with pytest.raises(TapjaxError) as e:
    validate(tiny(sweep=specs))
  assert message in str(e.value) and "\n" not in str(e.value)


def test_hurl_mc_refuses_sweeping_what_its_fit_uses():
  config = tiny(shaping="hurl", prior="somewhere", sweep=("critic_lr=1e-3,3e-4",))
  with pytest.raises(TapjaxError, match="the heuristic is fit once"):
    sweep.validate(config)


def test_a_sweep_is_not_a_prior(tmp_path):
  from tapjax.shaping.priors import prior_config

  (tmp_path / "config.json").write_text(tiny(sweep=("tau=0.1,0.2",)).to_json())
  with pytest.raises(TapjaxError, match=r"is a --sweep run; pass one of its grid points, e\.g\."):
    prior_config(tiny(shaping="tap-same", prior=str(tmp_path)))
