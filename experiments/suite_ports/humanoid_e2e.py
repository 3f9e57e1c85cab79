"""The cost of the faithful humanoid in training: TD3 Base end to end, 10 seeds, tapjax's own
humanoid_walk against Playground's port, in one process, interleaved (issue 32).

    .venv/bin/python experiments/suite_ports/humanoid_e2e.py     # -> humanoid_e2e.csv

Four compiled calls, each built once: per task, the trainer's ``train_chunk`` (TD3 Base, 10
seeds, start steps 0 so every step updates, ``CHUNK`` steps per call, replay buffers of
``BUFFER`` transitions per seed, not the paper's 1e6, so that both fit in memory beside a
running campaign) and the physics alone (``tapjax.bench._physics_call``: the same 10 envs and
``CHUNK`` steps of tapjax's env at a zero action). ``ROUNDS`` rounds of one call of each, the
order rotating every round; per round the ratios own / Playground's, and the part of the
end-to-end step that is not physics (end to end minus physics-only, per step), which should be
about equal on both tasks (same networks, same observation and action sizes). Reported: median
and range over rounds.
"""

from __future__ import annotations

import csv
import time
from pathlib import Path

import jax
import numpy as np

from tapjax import sweep
from tapjax.bench import _physics_call
from tapjax.config import TrainConfig, resolve
from tapjax.train import compile_trainer, make_trainer

OUT = Path(__file__).with_name("humanoid_e2e.csv")
TASKS = {"tapjax": "humanoid_walk", "playground": "playground/humanoid_walk"}
SEEDS, CHUNK, BUFFER, ROUNDS = 10, 20, 200_000, 5


def e2e_call(task: str):
  config = TrainConfig(
    task=task, shaping="base", seeds=SEEDS, steps=BUFFER, start_steps=0, chunk_steps=CHUNK,
    buffer_size=BUFFER, progress=False,
  )  # fmt: skip
  compiled = compile_trainer(make_trainer(resolve(config)))
  box = [compiled.init(np.arange(SEEDS, dtype=np.int32))]
  hp = sweep.hparams(config, SEEDS)

  def call():
    box[0], _ = compiled.train_chunk(box[0], hp)
    jax.block_until_ready(box[0])

  t0 = time.perf_counter()
  call()  # compiles
  return call, time.perf_counter() - t0


def main() -> None:
  calls, first_s = {}, {}
  for suite, task in TASKS.items():
    calls[f"e2e {suite}"], first_s[f"e2e {suite}"] = e2e_call(task)
    t0 = time.perf_counter()
    calls[f"physics {suite}"] = _physics_call(task, SEEDS, CHUNK)
    first_s[f"physics {suite}"] = time.perf_counter() - t0
    print(f"{suite}: compiled", {k: round(v, 1) for k, v in first_s.items()}, flush=True)
  names = list(calls)
  per_step = {n: [] for n in names}  # seconds per env step of the 10 seeds
  for r in range(ROUNDS):
    for n in names[r % len(names) :] + names[: r % len(names)]:
      t0 = time.perf_counter()
      calls[n]()
      per_step[n].append((time.perf_counter() - t0) / CHUNK)
    print(f"round {r}:", {n: round(SEEDS / v[-1], 1) for n, v in per_step.items()}, flush=True)
  x = {n: np.asarray(v) for n, v in per_step.items()}
  rest = {s: x[f"e2e {s}"] - x[f"physics {s}"] for s in TASKS}
  rows = [
    (f"{n}, seed-steps/s", SEEDS / x[n]) for n in names
  ] + [
    ("e2e own / Playground's, seed-steps/s", x["e2e playground"] / x["e2e tapjax"]),
    ("physics own / Playground's, env-steps/s", x["physics playground"] / x["physics tapjax"]),
    ("own: physics share of the e2e step", x["physics tapjax"] / x["e2e tapjax"]),
    ("Playground's: physics share of the e2e step", x["physics playground"] / x["e2e playground"]),
    ("own: e2e minus physics, ms per step of 10 seeds", 1e3 * rest["tapjax"]),
    ("Playground's: e2e minus physics, ms per step of 10 seeds", 1e3 * rest["playground"]),
  ]  # fmt: skip
  with OUT.open("w", newline="") as f:
    w = csv.writer(f)
    w.writerow(["row", "median", "min", "max", "rounds"])
    for label, v in rows:
      w.writerow([label, f"{np.median(v):.4g}", f"{v.min():.4g}", f"{v.max():.4g}", ROUNDS])
      print(f"{label}: {np.median(v):.4g} [{v.min():.4g}, {v.max():.4g}]")
  print("first calls (compile + one call), s:", {k: round(v, 1) for k, v in first_s.items()})
  print(f"wrote {OUT}")


if __name__ == "__main__":
  main()
