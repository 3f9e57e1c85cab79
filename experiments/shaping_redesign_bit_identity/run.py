"""The shaping-module redesign (issue 15) changes no number: tiny runs of every method, trained
by the code of before (commit 857f5e3) and of after, compared leaf by leaf.

    git archive 857f5e3 | tar -x -C /tmp/old    # the code of before
    python -m venv /tmp/oldvenv                 # sees it, not the editable install of main:
    SP=/tmp/oldvenv/lib/python3.11/site-packages
    echo /tmp/old > $SP/00old.pth; echo $PWD/.venv/lib/python3.11/site-packages > $SP/01deps.pth
    E=experiments/shaping_redesign_bit_identity
    /tmp/oldvenv/bin/python $E/run.py train /tmp/old /tmp/before.npz
    .venv/bin/python $E/run.py train . /tmp/after.npz
    .venv/bin/python $E/run.py compare /tmp/before.npz /tmp/after.npz

``train`` runs 12 cases (TD3/D4PG x base, tap-self (min, q1, 3-step), tap-same, hurl (critic,
mc), dpbrs), 2 seeds, 1 collect + 3 train chunks of 20 steps, and saves every leaf of the final
train state and the last chunk's metrics by path (with the fields renamed since mapped to
their new names). The prior run is trained once, by whichever code runs first, and read by both.
"""

import dataclasses
import sys
from pathlib import Path

import jax
import numpy as np

RENAMED = {".prior": ".shaping", ".replay.g_tm1": ".replay.extras['g_tm1']"}
PRIOR_DIR = Path("/tmp/shaping_redesign_prior_run")
CASES = [
  ("td3", "base", {}),
  ("td3", "tap-self", {}),
  ("td3", "tap-self", {"tap_critic": "q1"}),
  ("td3", "tap-self", {"n_step": 3}),
  ("td3", "tap-same", {"prior": str(PRIOR_DIR)}),
  ("td3", "hurl", {"prior": str(PRIOR_DIR), "hurl_heuristic": "critic"}),
  ("td3", "hurl", {"prior": str(PRIOR_DIR)}),
  ("td3", "dpbrs", {}),
  ("d4pg", "base", {}),
  ("d4pg", "tap-self", {}),
  ("d4pg", "tap-same", {"prior": str(PRIOR_DIR)}),
  ("d4pg", "dpbrs", {}),
]


def train(code: str, out: str) -> None:
  sys.path.insert(0, code)
  from tapjax.config import TrainConfig, resolve
  from tapjax.train import advance, compile_trainer, make_trainer, run

  try:
    from tapjax.shaping import load_prior
  except ImportError:  # the code of before
    from tapjax.priors import load_prior

  tiny = TrainConfig(
    task="cartpole_balance", seeds=2, steps=80, start_steps=20, chunk_steps=20, eval_every=40,
    eval_episodes=2, episode_length=30, batch_size=16, buffer_size=1000, hidden=(16, 16),
    progress=False,
  )  # fmt: skip
  if not (PRIOR_DIR / "config.json").exists():
    run(dataclasses.replace(tiny, shaping="base", out=str(PRIOR_DIR), potential_every=40))
  arrays = {}
  for algo, shaping, extra in CASES:
    config = resolve(dataclasses.replace(tiny, algo=algo, shaping=shaping, **extra))
    prior = load_prior(config) if config.prior else None
    params = None if prior is None else prior.params
    compiled = compile_trainer(make_trainer(config, prior))
    states = compiled.init(np.array([0, 1], np.int32), params)
    for k in range(4):
      states, metrics = advance(compiled, config, states, k * config.chunk_steps)
    name = ":".join([algo, shaping, *map(str, extra.values())]).replace(str(PRIOR_DIR), "prior")
    for path, leaf in jax.tree_util.tree_flatten_with_path(states)[0]:
      key = jax.tree_util.keystr(path)
      for old, new in RENAMED.items():
        key = new + key[len(old) :] if key.startswith(old) else key
      arrays[f"{name} {key}"] = np.asarray(leaf)
    for key, value in metrics.items():
      arrays[f"{name} metric:{key}"] = np.asarray(value)
    print(name, "done", flush=True)
  np.savez(out, **arrays)


def compare(before: str, after: str) -> None:
  a, b = np.load(before), np.load(after)
  assert set(a.files) == set(b.files), sorted(set(a.files) ^ set(b.files))[:5]
  print("| case | leaves and metrics | identical |\n|---|---:|---|")
  for case in dict.fromkeys(k.split(" ")[0] for k in a.files):
    keys = [k for k in a.files if k.split(" ")[0] == case]
    same = all(
      a[k].dtype == b[k].dtype and np.array_equal(a[k], b[k], equal_nan=True) for k in keys
    )
    print(f"| {case} | {len(keys)} | {'yes, bit for bit' if same else 'NO'} |")


if __name__ == "__main__":
  {"train": train, "compare": compare}[sys.argv[1]](*sys.argv[2:])
