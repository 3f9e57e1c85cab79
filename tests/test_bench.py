"""`tapjax bench`: the FLOP count of the trainer's own update step, and a tiny smoke run."""

import json

import numpy as np
import pytest

from tapjax.bench import bench_prior, main, update_flops
from tapjax.config import TrainConfig, resolve
from tapjax.trainer import make_trainer

H = 64  # widths (64, 64) at cartpole sizes (obs 5, action 1)


def _macs_per_row(**overrides) -> float:
  config = resolve(TrainConfig(task="cartpole_balance", seeds=1, hidden=(H, H), **overrides))
  prior, _ = bench_prior(config, None)  # a method that needs a prior gets a random one
  trainer = make_trainer(config, prior)
  return update_flops(trainer, None if prior is None else prior.params) / (2 * config.batch_size)


@pytest.mark.parametrize(
  "shaping,extra",
  [
    ("base", 0.0),
    ("tap-self", "A + 4C"),  # target actor at s, both twins at (s', pi'(s')) and (s, pi'(s))
    ("tap-same", "2A + 4C"),  # the prior's actor and twins at s and s'
    ("hurl", "A + 2C"),  # h = the (random) prior's V at s' only
    ("dpbrs", 0.0),  # a scalar formula of the return so far
  ],
)
def test_flop_count_is_the_matmuls_of_the_update_step(shaping, extra):
  """Counted in the jaxpr of the step the trainer runs: TD3's 2.5 A + 9 C multiply-accumulates
  per row (A actor, C one critic; actor step every 2nd update) less the first-layer input
  gradients JAX never computes, plus what the shaping adds."""
  a, c = 5 * H + H * H + H, 6 * H + H * H + H
  base = 2.5 * a + 9 * c - (2 * 6 * H + 5 * H / 2)
  add = {0.0: 0.0, "A + 4C": a + 4 * c, "2A + 4C": 2 * a + 4 * c, "A + 2C": a + 2 * c}[extra]
  assert _macs_per_row(shaping=shaping) == base + add
  if shaping == "tap-self":  # the fused pass evaluates both twins for Q1' too
    assert _macs_per_row(shaping=shaping, tap_critic="q1") == base + add


def test_bench_smoke_writes_json_and_table(tmp_path):
  flags = ["--task", "cartpole_balance", "--seeds", "1", "--algos", "td3", "--shapings", "base"]
  small = ["--e2e", "td3:base:1", "--chunk-steps", "10", "--chunks", "1", "--buffer-size", "1000"]
  small += ["--scaling-seeds", "0"]  # test_bench_scaling_rows
  main([*flags, *small, "--updates", "4", "--physics-steps", "5", "--out", str(tmp_path)])
  result = json.loads((tmp_path / "cartpole_balance.json").read_text())
  # One GEMM sample per dtype before each of the 3 sections and one at the end; the median.
  for dt in ("float32", "bfloat16"):
    samples = result["gemm_samples"][dt]
    assert len(samples) == 4 and result["gemm_gflops"][dt] == float(np.median(samples)) > 0
  assert [u["matmul_dtype"] for u in result["updates"]] == ["float32", "bfloat16"]
  assert all(u["updates_per_s"] > 0 for u in result["updates"])
  assert [e["matmul_dtype"] for e in result["end_to_end"]] == ["float32", "bfloat16"]
  for e2e in result["end_to_end"]:
    assert e2e["seed_steps_per_s"] > 0 and e2e["critic_loss_finite"]
  # the bf16 rows' FLOPs are counted on the float32 twin: the same matmuls
  assert result["updates"][0]["gflop_per_update"] == result["updates"][1]["gflop_per_update"]
  table = (tmp_path / "cartpole_balance.md").read_text()
  assert "| td3 base | float32 | 1 |" in table and "| td3 base | bfloat16 | 1 |" in table
  assert set(result["section_s"]) == {"gemm", "physics", "updates", "end_to_end"}
  assert "Benchmark wall time" in table


def test_bench_times_a_prior_method_with_a_random_prior_and_says_so(tmp_path):
  flags = ["--task", "cartpole_balance", "--seeds", "2", "--algos", "td3", "--shapings"]
  small = ["--e2e", "td3:tap-same:2", "--chunk-steps", "10", "--chunks", "1"]
  small += ["--matmul-dtypes", "float32", "--scaling-seeds", "0"]
  main([*flags, "tap-same", *small, "--buffer-size", "1000", "--updates", "4"]
       + ["--physics-steps", "5", "--out", str(tmp_path)])  # fmt: skip
  result = json.loads((tmp_path / "cartpole_balance.json").read_text())
  row = result["updates"][0]
  assert row["prior"] == "prior: random init" and row["updates_per_s"] > 0
  assert result["end_to_end"][0]["critic_loss_finite"]
  assert (
    "| td3 tap-same (prior: random init) | float32 | 2 |"
    in (tmp_path / "cartpole_balance.md").read_text()
  )


def test_bench_scaling_rows_grid_and_devices(tmp_path, monkeypatch):
  """The scaling section's runs (each a fresh process; here recorded, not run): one config,
  the 2x2 grid of it (4x the members), and that grid in a process with 2 forced host devices,
  on 1 and sharded over 2; the table's ratios are to the one-config row."""
  import tapjax.bench as bench

  calls = []

  def fake(config, chunks, prior_dir, cpu_devices=0):
    from tapjax import sweep

    calls.append((config, cpu_devices))
    members = len(sweep.member_seeds(config))
    timing = {"compile_s": 1.0, "init_s": 1.0, "peak_rss_gib": 1.0, "critic_loss_finite": True}
    rate = {"members": members, "devices": config.devices, "seed_steps_per_s": 10.0 * members}
    return rate | timing

  monkeypatch.setattr(bench, "_e2e_subprocess", fake)
  flags = ["--task", "cartpole_balance", "--seeds", "1", "--algos", "td3", "--shapings", "base"]
  flags += ["--e2e", "td3:base:1", "--matmul-dtypes", "float32", "--updates", "2"]
  main([*flags, "--physics-steps", "2", "--scaling-seeds", "3", "--out", str(tmp_path)])
  calls = calls[1:]  # after the end-to-end row
  assert [(c.sweep, c.devices, cpu) for c, cpu in calls] == [
    ((), 1, 0),
    (("critic_lr=1e-3,3e-4", "shaping_scale=0,1"), 1, 0),
    (("critic_lr=1e-3,3e-4", "shaping_scale=0,1"), 1, 2),
    (("critic_lr=1e-3,3e-4", "shaping_scale=0,1"), 2, 2),
  ]
  assert all(c.seeds == 3 and c.shaping == "tap-self" for c, _ in calls)
  table = (tmp_path / "cartpole_balance.md").read_text()
  assert "| 2x2 grid, sharded over 2 devices | 12 | 2 | 120.0 | 4.00 |" in table


def test_bench_refuses_to_overwrite_results_before_timing(tmp_path, capsys):
  from tapjax.cli import main as cli_main

  (tmp_path / "cartpole_balance.md").write_text("precious")
  with pytest.raises(SystemExit) as e:
    cli_main(["bench", "--task", "cartpole_balance", "--out", str(tmp_path)])
  assert e.value.code == 2
  err = capsys.readouterr().err.strip()
  assert err.startswith("tapjax: error: ") and "cartpole_balance.md already exist" in err
  assert "--overwrite" in err and len(err.splitlines()) == 1
  assert (tmp_path / "cartpole_balance.md").read_text() == "precious"
  assert not (tmp_path / "cartpole_balance.json").exists()
