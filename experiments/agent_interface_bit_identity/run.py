"""The agent-interface redesign (issue 34) changes no number: tiny runs of every method, a
sweep and n-step returns, trained by the code of before (commit 6433252) and of after, compared
leaf by leaf (used again for later changes that must change no number: README.md).

    git archive 6433252 | tar -x -C /tmp/old    # the code of before (mkdir /tmp/old first)
    python -m venv /tmp/oldvenv                 # sees it, not the editable install of main:
    SP=/tmp/oldvenv/lib/python3.11/site-packages
    echo /tmp/old > $SP/00old.pth; echo $PWD/.venv/lib/python3.11/site-packages > $SP/01deps.pth
    E=experiments/agent_interface_bit_identity
    /tmp/oldvenv/bin/python $E/run.py train /tmp/before.npz
    .venv/bin/python $E/run.py train /tmp/after.npz
    .venv/bin/python $E/run.py compare /tmp/before.npz /tmp/after.npz

``train`` runs the cases below, 2 seeds (a sweep: 2 points x 2 seeds), 1 collect + 3 train
chunks of 20 steps, through ``tapjax.trainer``'s public functions, and saves every leaf of the
final train state and the last chunk's metrics by path. The prior of tap-same and hurl is a
tiny Base run trained once by whichever code runs first, and read by both.
"""

import dataclasses
import sys
from pathlib import Path

import jax
import numpy as np

PRIOR_DIR = Path("/tmp/agent_interface_prior_run")
CASES = [
  ("td3", "base", {}),
  ("td3", "tap-self", {}),
  ("td3", "tap-self", {"tap_critic": "q1"}),
  ("td3", "tap-self", {"n_step": 3}),
  ("td3", "tap-self", {"policy_freq": 1}),
  ("td3", "tap-self", {"sweep": ("critic_lr=1e-3,3e-4", "expl_noise=0.1,0.3")}),
  ("td3", "tap-same", {"prior": str(PRIOR_DIR)}),
  ("td3", "hurl", {"prior": str(PRIOR_DIR), "hurl_heuristic": "critic"}),
  ("td3", "hurl", {"prior": str(PRIOR_DIR)}),
  ("td3", "dpbrs", {}),
  ("d4pg", "base", {}),
  ("d4pg", "tap-self", {}),
  ("d4pg", "tap-self", {"n_step": 3, "sweep": ("tau=0.005,0.01",)}),
  ("d4pg", "tap-same", {"prior": str(PRIOR_DIR)}),
  ("d4pg", "dpbrs", {}),
  ("sac", "base", {}),  # SAC exists from 59be38c on: not in the 6433252 comparison
  ("sac", "tap-self", {}),
]


def train(out: str) -> None:
  import tapjax
  from tapjax import sweep
  from tapjax.config import TrainConfig, resolve
  from tapjax.shaping import load_prior
  from tapjax.train import run
  from tapjax.trainer import advance, compile_trainer, make_trainer

  tiny = TrainConfig(
    task="cartpole_balance", seeds=2, steps=80, start_steps=20, chunk_steps=20, eval_every=40,
    eval_episodes=2, episode_length=30, batch_size=16, buffer_size=1000, hidden=(16, 16),
    progress=False,
  )  # fmt: skip
  print("code of", Path(tapjax.__file__).parent, flush=True)
  if not (PRIOR_DIR / "summary.json").exists():
    run(dataclasses.replace(tiny, shaping="base", out=str(PRIOR_DIR), potential_every=40))
  arrays = {}
  from tapjax.agents import AGENTS

  for algo, shaping, extra in CASES:
    if algo not in AGENTS:
      print(algo, "is not in this code: skipped", flush=True)
      continue
    config = resolve(dataclasses.replace(tiny, algo=algo, shaping=shaping, **extra))
    prior = load_prior(config) if config.prior else None
    params = None if prior is None else sweep.per_member(prior.params, config)
    compiled = compile_trainer(make_trainer(config, prior))
    states = compiled.init(sweep.member_seeds(config), params)
    for k in range(4):
      states, metrics = advance(compiled, config, states, k * config.chunk_steps)
    name = ":".join([algo, shaping, *map(str, extra.values())]).replace(str(PRIOR_DIR), "prior")
    for path, leaf in jax.tree_util.tree_flatten_with_path(states)[0]:
      arrays[f"{name} {jax.tree_util.keystr(path)}"] = np.asarray(leaf)
    for key, value in metrics.items():
      arrays[f"{name} metric:{key}"] = np.asarray(value)
    print(name, "done", flush=True)
  np.savez(out, **arrays)


def compare(before: str, after: str) -> None:
  a, b = np.load(before), np.load(after)
  common = set(a.files) & set(b.files)
  print("| case | leaves and metrics | identical |\n|---|---:|---|")

  def case_of(key: str) -> str:  # "CASE PATH": a path has no space, a sweep's case may
    return key.rsplit(" ", 1)[0]

  for case in dict.fromkeys(map(case_of, a.files)):
    keys = [k for k in a.files if case_of(k) == case]
    if any(k not in common for k in keys):  # or the case is missing from ``after``
      print(f"| {case} | {len(keys)} | NO: leaves differ in name |")
      continue
    same = all(
      a[k].dtype == b[k].dtype and np.array_equal(a[k], b[k], equal_nan=True) for k in keys
    )
    print(f"| {case} | {len(keys)} | {'yes, bit for bit' if same else 'NO'} |")


if __name__ == "__main__":
  {"train": train, "compare": compare}[sys.argv[1]](*sys.argv[2:])
