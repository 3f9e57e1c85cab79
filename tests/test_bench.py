"""`tapjax bench`: the FLOP count of the trainer's own update step, the interleaved rounds' ratio
rule, which rows the default and --full time, and tiny smoke runs."""

import json

import numpy as np
import pytest

from tapjax.bench import (
  bench_prior,
  main,
  parse_args,
  physics_program,
  plan,
  ratio_cell,
  ratio_of_rounds,
  time_rounds,
  update_flops,
)
from tapjax.config import TrainConfig, resolve
from tapjax.errors import TapjaxError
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


def test_ratio_of_rounds_is_the_median_of_per_round_ratios_and_says_if_resolved():
  """Per-round rates in; the median and min-max of the per-round ratios out, "not resolved"
  where half that range is at least the distance from 1."""
  r = ratio_of_rounds([2.0, 2.2, 1.8], [1.0, 1.0, 1.0])
  assert (r["median"], r["min"], r["max"], r["rounds"], r["resolved"]) == (2.0, 1.8, 2.2, 3, True)
  assert ratio_cell(r) == "2.00 (1.80-2.20)"
  # A drift that slows both rows of a round alike cancels in the ratio (the rates alone: 60-100).
  r = ratio_of_rounds([100.0, 60.0, 80.0], [80.0, 48.0, 64.0])
  assert (r["median"], r["min"], r["max"], r["resolved"]) == (1.25, 1.25, 1.25, True)
  # Spread 0.075 is wider than the distance 0.02 from 1.
  r = ratio_of_rounds([1.10, 0.95, 1.02], [1.0, 1.0, 1.0])
  assert r["median"] == 1.02 and not r["resolved"]
  assert ratio_cell(r) == "not resolved: 1.02 (0.95-1.10)"
  assert not ratio_of_rounds([1.0, 1.5], [1.0, 1.0])["resolved"]  # spread 0.25 = distance 0.25
  assert ratio_of_rounds([1.0, 1.5], [1.25, 1.25])["resolved"] is False  # median 1.0
  assert not ratio_of_rounds([1.0, 1.0], [1.0, 1.0])["resolved"]  # exactly 1: never
  assert ratio_of_rounds([0.5, 0.6], [1.0, 1.0])["resolved"]  # both below 1
  with pytest.raises(ValueError):
    ratio_of_rounds([1.0], [1.0, 2.0])


def test_rounds_rotate_the_order_and_sample_between_rounds():
  order = []
  calls = {k: (lambda k=k: order.append(k)) for k in "ABC"}
  times = time_rounds(calls, 4, between=lambda: order.append("|"))
  assert "".join(order) == "|ABC|BCA|CAB|ABC|"
  assert {k: len(t) for k, t in times.items()} == {"A": 4, "B": 4, "C": 4}


def _keys(rows):
  return {(r["algo"], r["shaping"], r["seeds"], r["matmul_dtype"]) for r in rows}


def test_default_is_the_headline_rows_and_full_adds_the_rest():
  """`make bench`: physics 10 envs; TD3 Base and TAP-Self, float32 and bf16, update-only and
  end to end (2e5 buffers, one process); the memory row at 1e6; no scaling, D4PG, 1-seed or
  bare-step rows, which --full adds."""
  both = ("float32", "bfloat16")
  headline = {("td3", s, 10, dt) for s in ("base", "tap-self") for dt in both}
  rows = plan(parse_args(["--task", "cartpole_balance"]))
  assert rows["physics"] == [(10, False)]
  assert _keys(rows["updates"]) == headline and _keys(rows["end_to_end"]) == headline
  assert {r["config"].buffer_size for r in rows["end_to_end"]} == {200_000}
  m = rows["memory"]
  assert (m["algo"], m["shaping"], m["seeds"], m["matmul_dtype"]) == (
    "td3",
    "tap-self",
    10,
    both[0],
  )
  assert m["config"].buffer_size == 1_000_000
  assert rows["scaling"] == []
  full = plan(parse_args(["--task", "cartpole_balance", "--full"]))
  assert full["physics"] == [(1, False), (1, True), (10, False), (10, True)]
  assert {k[0] for k in _keys(full["updates"])} == {"td3", "d4pg"}
  assert {k[2] for k in _keys(full["updates"])} == {1, 10}
  assert ("td3", "base", 1, "float32") in _keys(full["end_to_end"])
  assert ("d4pg", "tap-self", 10, "bfloat16") in _keys(full["end_to_end"])
  assert [label for label, _ in full["scaling"]] == [
    "one config",
    "2x2 grid",
    "2x2 grid, sharded over 2 devices",
  ]
  assert plan(parse_args(["--task", "cartpole_balance", "--scaling-seeds", "2"]))["scaling"]


def test_physics_rows_step_with_random_or_zero_actions():
  """The physics rows' actions: uniform random (the default), the same on every call, or zero;
  they reach the physics (the cart ends elsewhere); another name is a one-line error."""
  ends = {}
  for actions in ("random", "random", "zero"):
    program = physics_program("cartpole_balance", 2, 3, bare=True, actions=actions)
    call = program.setup([lower().compile() for lower in program.lowers])
    ends.setdefault(actions, []).append(np.asarray(call().pipeline_state.qpos))
  np.testing.assert_array_equal(*ends["random"])
  assert np.abs(ends["random"][0][:, 0] - ends["zero"][0][:, 0]).min() > 1e-4
  with pytest.raises(TapjaxError, match=r"^physics actions must be one of random, zero, got 'x'$"):
    physics_program("cartpole_balance", 2, 3, actions="x")


@pytest.mark.slow
def test_suites_time_each_port_beside_playgrounds_and_keep_their_files(tmp_path):
  """`tapjax bench --suites`: a row per task of tapjax's own suite, its rate beside Playground's
  port's (both timed in the same rounds) and their ratio; a task outside the suite, or outputs
  that exist without --overwrite, are one-line errors."""
  with pytest.raises(
    TapjaxError, match=r"^--suites nope: not a task of tapjax's own suite; valid: "
  ):
    main(["--suites", "nope", "--out", str(tmp_path)])
  main(["--suites", "cartpole_balance", "--physics-steps", "3", "--out", str(tmp_path)])
  [row] = json.loads((tmp_path / "suites.json").read_text())["rows"]
  assert (row["task"], row["envs"], row["steps"], row["reps"]) == ("cartpole_balance", 10, 3, 3)
  for key in ("tapjax", "playground", "ratio"):
    assert 0 < row[key]["min"] <= row[key]["median"] <= row[key]["max"], key
  table = (tmp_path / "suites.md").read_text()
  assert table.startswith("# tapjax bench --suites: physics env-steps/s, 10 envs")
  median = row["ratio"]["median"]
  assert f"| cartpole_balance | {row['tapjax']['median']:,.0f} (" in table
  assert f"| {median:.2f} ({row['ratio']['min']:.2f}-{row['ratio']['max']:.2f}) |" in table
  with pytest.raises(TapjaxError, match=r"suites\.md already exist; pass --overwrite"):
    main(["--suites", "cartpole_balance", "--out", str(tmp_path)])


@pytest.mark.slow
def test_bench_smoke_writes_json_and_table(tmp_path):
  flags = ["--task", "cartpole_balance", "--seeds", "1", "--shapings", "base", "--rounds", "2"]
  small = ["--e2e", "td3:base:1", "--chunk-steps", "10", "--buffer-size", "1000"]
  small += ["--e2e-rounds", "2", "--memory", "td3:base:1", "--memory-buffer-size", "2000"]
  small += ["--compile-threads", "2"]  # the threaded path; the other tests compile one by one
  main([*flags, *small, "--updates", "4", "--physics-steps", "5", "--out", str(tmp_path)])
  result = json.loads((tmp_path / "cartpole_balance.json").read_text())
  # GEMM samples per dtype before and after each of the 2 rounds of physics, update only and
  # (in its process) end to end; the median and the range over all of them.
  for dt in ("float32", "bfloat16"):
    samples = result["gemm_samples"][dt]
    assert len(samples) == 9 and result["gemm_gflops"][dt] == float(np.median(samples)) > 0
    assert result["gemm_range"][dt] == [min(samples), max(samples)]
  assert result["rounds"] == {"physics": 2, "updates": 2, "end_to_end": 2}
  assert [u["matmul_dtype"] for u in result["updates"]] == ["float32", "bfloat16"]
  for u in result["updates"]:
    assert u["updates_per_s"] == float(np.median(u["updates_per_s_rounds"])) > 0
    assert len(u["updates_per_s_rounds"]) == len(u["gemm_fraction_rounds"]) == 2
  assert [e["matmul_dtype"] for e in result["end_to_end"]] == ["float32", "bfloat16"]
  for e2e in result["end_to_end"]:
    assert e2e["seed_steps_per_s"] > 0 and e2e["critic_loss_finite"]
    assert len(e2e["seed_steps_per_s_rounds"]) == 2 and e2e["buffer_size"] == 1000
  m = result["memory"]
  assert m["buffer_size"] == 2000 and m["peak_rss_gib"] > 0 and m["critic_loss_finite"]
  assert 0 < m["warm_compile_s"] < m["compile_s"]  # the warm one reads the persistent cache
  # the bf16 rows' FLOPs are counted on the float32 twin: the same matmuls
  assert result["updates"][0]["gflop_per_update"] == result["updates"][1]["gflop_per_update"]
  assert [(r["section"], r["ratio"]) for r in result["ratios"]] == [
    ("updates", "td3 base, 1 seed: bfloat16 speed / float32's"),
    ("end_to_end", "td3 base, 1 seed: bfloat16 speed / float32's"),
  ]
  table = (tmp_path / "cartpole_balance.md").read_text()
  assert "| td3 base | float32 | 1 |" in table and "| td3 base | bfloat16 | 1 |" in table
  assert "Interleaved rounds (physics 2, updates 2, end to end 2)" in table
  assert result["physics_actions"] == "random" and "| physics only (random actions) |" in table
  lo, hi = result["gemm_range"]["float32"]
  assert f"float32 inputs {lo:.0f}-{hi:.0f} GFLOP/s" in table
  assert "| ratio, update only | median of per-round ratios (min-max) |" in table
  ratio = result["ratios"][0]
  assert f"| td3 base, 1 seed: bfloat16 speed / float32's | {ratio_cell(ratio)} |" in table
  assert set(result["section_s"]) == {"compile", "physics", "updates", "end_to_end", "memory"}
  assert "Benchmark wall time" in table


@pytest.mark.slow
def test_bench_times_a_prior_method_with_a_random_prior_and_says_so(tmp_path):
  flags = ["--task", "cartpole_balance", "--seeds", "2", "--algos", "td3", "--shapings"]
  small = ["--e2e", "td3:tap-same:2", "--chunk-steps", "10", "--rounds", "2", "--e2e-rounds"]
  small += ["2", "--matmul-dtypes", "float32", "--memory", "none"]
  main([*flags, "tap-same", *small, "--buffer-size", "1000", "--updates", "4"]
       + ["--physics-steps", "5", "--out", str(tmp_path)])  # fmt: skip
  result = json.loads((tmp_path / "cartpole_balance.json").read_text())
  row = result["updates"][0]
  assert row["prior"] == "prior: random init" and row["updates_per_s"] > 0
  assert result["end_to_end"][0]["critic_loss_finite"] and "memory" not in result
  assert (
    "| td3 tap-same (prior: random init) | float32 | 2 |"
    in (tmp_path / "cartpole_balance.md").read_text()
  )


@pytest.mark.slow
def test_bench_scaling_rows_grid_and_devices(tmp_path, monkeypatch):
  """The scaling rows (one process; here recorded, not run): one config, the 2x2 grid of it
  (4x the members) and that grid sharded over 2 devices, in a process with 2 forced host
  devices; the ratios are per round, to the one-config row and of sharded to unsharded."""
  import tapjax.bench as bench

  calls = []

  def fake(payload, cpu_devices=0):
    from tapjax import sweep

    calls.append((payload, cpu_devices))
    rows = {}
    for name, c in payload["configs"].items():
      config = TrainConfig.from_dict(c)
      members = len(sweep.member_seeds(config))
      rates = [10.0 * members, 11.0 * members]
      rows[name] = {"members": members, "devices": config.devices, "seed_steps_per_s": rates[0]}
      rows[name] |= {"seed_steps_per_s_rounds": rates, "compile_s": 1.0, "init_s": 1.0}
      rows[name] |= {"critic_loss_finite": True}
    gemm = {dt: [100.0] * (payload["rounds"] + 1) for dt in payload["gemm"]}
    return {"rows": rows, "gemm_samples": gemm, "gemm_s": 0.0, "compile_wall_s": 1.0} | {
      "peak_rss_gib": 1.0
    }

  monkeypatch.setattr(bench, "_e2e_subprocess", fake)
  flags = ["--task", "cartpole_balance", "--seeds", "1", "--algos", "td3", "--shapings", "base"]
  flags += ["--e2e", "td3:base:1", "--matmul-dtypes", "float32", "--updates", "2", "--rounds"]
  flags += ["2", "--e2e-rounds", "2", "--memory", "none", "--physics-steps", "2"]
  main([*flags, "--scaling-seeds", "3", "--out", str(tmp_path)])
  ((payload, cpu_devices),) = calls[1:]  # after the end-to-end process
  configs = [TrainConfig.from_dict(c) for c in payload["configs"].values()]
  grid = ("critic_lr=1e-3,3e-4", "shaping_scale=0,1")
  assert [(c.sweep, c.devices) for c in configs] == [((), 1), (grid, 1), (grid, 2)]
  assert cpu_devices == 2 and payload["rounds"] == 2
  assert all(c.seeds == 3 and c.shaping == "tap-self" for c in configs)
  table = (tmp_path / "cartpole_balance.md").read_text()
  assert "| 2x2 grid, sharded over 2 devices | 12 | 2 | 126.0 (120.0-132.0) | 1.0 |" in table
  assert "| 2x2 grid: seed-steps/s / one config's | 4.00 (4.00-4.00) |" in table
  assert "| sharded grid: seed-steps/s / the grid's on 1 device | not resolved: 1.00" in table


def test_bench_bad_flags_are_one_line_errors(capsys):
  from tapjax.cli import main as cli_main

  for flags, what in [
    (["--rounds", "1"], "--rounds 1: needs at least 2 rounds"),
    (["--e2e", "td3:base"], "--e2e td3:base: expected ALGO:SHAPING:SEEDS"),
    (["--memory", "td3:nope:10"], "--memory td3:nope:10: expected ALGO:SHAPING:SEEDS"),
    (["--compile-threads", "0"], "--compile-threads 0: must be at least 1"),
    (["--physics-actions", "still"], "--physics-actions still: must be one of random, zero"),
  ]:
    with pytest.raises(SystemExit) as e:
      cli_main(["bench", "--task", "cartpole_balance", *flags])
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2 and err.startswith(f"tapjax: error: {what}"), err
    assert len(err.splitlines()) == 1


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
