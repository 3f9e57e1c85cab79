"""ms per env step (all members) of the collection and the training chunk, for whichever tapjax
is first on PYTHONPATH: the code of before (separate ``collect_chunk`` / ``train_chunk``) or a
tree with ``one_chunk_program.patch`` applied (one ``chunk(states, hp, collecting)``).

    cd /tmp && for t in /tmp/old /tmp/new /tmp/old /tmp/new; do
      PYTHONPATH=$t /work/main/.venv/bin/python \\
        /work/main/experiments/agent_interface_bit_identity/one_chunk_program/speed_probe.py \\
        cartpole_balance; done

TD3 TAP-Self, 10 seeds, chunks of 200 steps; 12 collection chunks fill the buffer, then three
rounds of (3 collection chunks, 3 training chunks). Prints one JSON line per process.
"""

import json
import sys
import time

import jax
import numpy as np

from tapjax.config import TrainConfig, resolve
from tapjax.plan import make_plan
from tapjax.trainer import compile_trainer, precompile

config = resolve(
  TrainConfig(
    task=sys.argv[1],
    algo="td3",
    shaping="tap-self",
    seeds=10,
    steps=400_000,
    start_steps=200_000,
    chunk_steps=200,
    eval_every=400_000,
    buffer_size=20_000,
    progress=False,
  )
)
plan = make_plan(config, prior=None)
compiled = compile_trainer(plan.trainer)
one = hasattr(compiled, "chunk")
compiled = precompile(compiled, plan.seeds, plan.prior_params, hp=plan.hp)
states = compiled.init(plan.seeds, plan.prior_params)


def collect(s):
  return compiled.chunk(s, plan.hp, np.bool_(True)) if one else compiled.collect_chunk(s)


def train(s):
  return compiled.chunk(s, plan.hp, np.bool_(False)) if one else compiled.train_chunk(s, plan.hp)


for _ in range(12):
  states, _ = collect(states)
jax.block_until_ready(states)
out = {}
for name, f in (("collect", collect), ("train", train)) * 3:
  t = time.perf_counter()
  for _ in range(3):
    states, _ = f(states)
  jax.block_until_ready(states)
  out.setdefault(name, []).append(round((time.perf_counter() - t) / (3 * 200) * 1e3, 3))
print(json.dumps({"one_chunk_program": one, **out}))
