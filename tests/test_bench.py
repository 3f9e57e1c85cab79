"""`tapjax bench`: the FLOP count against the paper-size hand count, and a tiny smoke run."""

import json

import pytest

from tapjax.bench import main, update_flops
from tapjax.config import TrainConfig


def test_flop_count_at_humanoid_sizes():
  # 2.5 A + 9 C multiply-accumulates per row: A = 67*256 + 256*256 + 256*21 = 88064,
  # C = 88*256 + 256*256 + 256 = 88320; batch 256, 2 FLOPs each.
  base = update_flops(TrainConfig(shaping="base"), 67, 21)
  assert base == pytest.approx(2 * 256 * (2.5 * 88064 + 9 * 88320))
  assert base / 1e9 == pytest.approx(0.52, abs=0.005)
  tap_q1 = update_flops(TrainConfig(shaping="tap-self", tap_critic="q1"), 67, 21)
  assert tap_q1 / base == pytest.approx(1.26, abs=0.01)  # the ratio
  tap_min = update_flops(TrainConfig(shaping="tap-self"), 67, 21)
  assert tap_min == pytest.approx(base + 2 * 256 * (88064 + 4 * 88320))


def test_bench_smoke_writes_json_and_table(tmp_path):
  flags = ["--task", "cartpole_balance", "--seeds", "1", "--algos", "td3", "--shapings", "base"]
  small = ["--e2e", "td3:base:1", "--chunk-steps", "10", "--chunks", "1", "--buffer-size", "1000"]
  main([*flags, *small, "--updates", "4", "--physics-steps", "5", "--out", str(tmp_path)])
  result = json.loads((tmp_path / "cartpole_balance.json").read_text())
  assert result["gemm_gflops"] > 0
  assert result["updates"][0]["updates_per_s"] > 0
  e2e = result["end_to_end"][0]
  assert e2e["seed_steps_per_s"] > 0 and e2e["critic_loss_finite"]
  table = (tmp_path / "cartpole_balance.md").read_text()
  assert "| td3 base | 1 |" in table
  assert set(result["section_s"]) == {"gemm", "physics", "updates", "end_to_end"}
  assert "Benchmark wall time" in table
