"""The transfer check of issue 35: a metaworld_reach run's actors scored by tapjax's evaluation
and by Meta-World's own reach-v3 (its env, in the metaworld venv), over the same number of
episodes, per seed.

  .venv/bin/python experiments/metaworld_reach/transfer.py RUN_DIR [--step S] [--episodes 20]
      [--out transfer.csv]

The actor at ``--step`` (default: the newest saved; as ``tapjax eval`` chooses it) is exported to
an npz and played by metaworld_eval.py through ``.venv-metaworld/bin/python`` (``make
metaworld-venv``), deterministically, for the run's episode length. The two sides draw their
goals independently (tapjax from key seed + 100, Meta-World from ``np.random`` seeded with
seed + 100), so they agree per seed only in distribution. Writes ``--out`` (one row per seed:
mean return and success rate on each side) and prints it.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import tempfile
from pathlib import Path

import jax
import numpy as np

ROOT = Path(__file__).parents[2]
sys.path.insert(0, str(ROOT))

from tapjax import playback  # noqa: E402
from tapjax.errors import TapjaxError  # noqa: E402

METAWORLD_PYTHON = ROOT / ".venv-metaworld" / "bin" / "python"


def dense_layers(actor_params) -> list[tuple[np.ndarray, np.ndarray]]:
  """The actor's Dense layers in order (flax names ``Dense_0``, ``Dense_1``...), leaves
  [seeds, ...]."""
  flat = {
    tuple(getattr(k, "key", k) for k in path): np.asarray(v)
    for path, v in jax.tree_util.tree_flatten_with_path(actor_params)[0]
  }
  names = sorted({p[-2] for p in flat}, key=lambda n: int(n.rsplit("_", 1)[1]))
  by_name = {p[-2]: p[:-1] for p in flat}
  return [(flat[by_name[n] + ("kernel",)], flat[by_name[n] + ("bias",)]) for n in names]


def main() -> None:
  parser = argparse.ArgumentParser()
  parser.add_argument("run_dir", type=Path)
  parser.add_argument("--step", type=int)
  parser.add_argument("--episodes", type=int, default=20)
  parser.add_argument("--out", type=Path, default=Path(__file__).parent / "transfer.csv")
  args = parser.parse_args()
  config = playback.run_config(args.run_dir)
  if config.task != "metaworld_reach":
    raise TapjaxError(f"{args.run_dir} trained {config.task}, not metaworld_reach")
  if not METAWORLD_PYTHON.exists():
    raise TapjaxError(f"{METAWORLD_PYTHON} is missing: run `make metaworld-venv` first")
  step = playback.choose_step(args.run_dir, args.step)
  policy = playback.load_policy(args.run_dir, config, step)
  ours = playback.evaluate_episodes(config, policy.actor_params, args.episodes)
  seeds = np.arange(config.seed, config.seed + config.seeds)
  with tempfile.TemporaryDirectory() as tmp:
    params = {"seeds": seeds}
    for i, (kernel, bias) in enumerate(dense_layers(policy.actor_params)):
      params |= {f"kernel_{i}": kernel.astype(np.float32), f"bias_{i}": bias.astype(np.float32)}
    np.savez(Path(tmp) / "params.npz", **params)
    cmd = [str(METAWORLD_PYTHON), str(Path(__file__).parent / "metaworld_eval.py")]
    cmd += [f"{tmp}/params.npz", f"{tmp}/out.npz", "--episodes", str(args.episodes)]
    subprocess.run(cmd + ["--episode-length", str(config.episode_length)], check=True)
    theirs = dict(np.load(Path(tmp) / "out.npz"))
  rows = [
    {
      "seed": int(seed),
      "step": step,
      "episodes": args.episodes,
      "tapjax_return": round(float(ours["return"][i].mean()), 3),
      "tapjax_success": float(ours["success"][i].mean()),
      "metaworld_return": round(float(theirs["returns"][i].mean()), 3),
      "metaworld_success": float(theirs["success"][i].mean()),
    }
    for i, seed in enumerate(seeds)
  ]
  with args.out.open("w", newline="") as f:
    writer = csv.DictWriter(f, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
  for row in rows:
    print(row)
  print(f"-> {args.out}")


if __name__ == "__main__":
  main()
