"""The work of the compiled train chunk, machine-noise free: XLA's cost analysis and the optimized
HLO's instructions (opcode and shape) of ``train_chunk``, for the code at a given root.

    H=$PWD/benchmarks/issue15_before_after/hlo_work.py
    (cd /tmp/old && /tmp/oldvenv/bin/python $H /tmp/old /tmp/before_hlo.json)
    .venv/bin/python $H . /tmp/after_hlo.json

    .venv/bin/python $H compare /tmp/before_hlo.json /tmp/after_hlo.json OUT.json

(the venv and the copy of commit 857f5e3 as in experiments/shaping_redesign_bit_identity);
``compare`` prints whether each config's cost and instructions are equal and writes a summary
(costs, counts, a hash of each instruction multiset; ``hlo_work_summary.json`` here).

Humanoid_walk, 10 seeds, 1e6-transition buffers, 100-step chunks (the bench's end-to-end rows),
TD3 and D4PG x Base and TAP-Self. Only abstract shapes: nothing is allocated.
"""

import collections
import dataclasses
import json
import re
import sys

if sys.argv[1] == "compare":
  import hashlib

  sides = {
    side: json.load(open(path))
    for side, path in zip(("before", "after"), sys.argv[2:4], strict=True)
  }
  summary = {}
  for side, runs in sides.items():
    summary[side] = {
      name: {
        "cost": run["cost"],
        "instructions": run["instructions"],
        "distinct opcode+shape": len(run["ops"]),
        "ops sha256": hashlib.sha256(json.dumps(run["ops"], sort_keys=True).encode()).hexdigest()[
          :16
        ],
      }
      for name, run in runs.items()
    }
  for name, before in sides["before"].items():
    after = sides["after"][name]
    same = before["cost"] == after["cost"] and before["ops"] == after["ops"]
    print(f"{name}: cost and instructions {'identical' if same else 'DIFFER'}", before["cost"])
  json.dump(summary, open(sys.argv[4], "w"), indent=1)
  sys.exit()

sys.path.insert(0, sys.argv[1])

import jax  # noqa: E402
import numpy as np  # noqa: E402

from tapjax.config import TrainConfig, resolve  # noqa: E402
from tapjax.train import compile_trainer, make_trainer  # noqa: E402

INSTR = re.compile(r"^\s*(?:ROOT )?\S+ = (\S+?(?:\[[^\]]*\])?(?:\{[^}]*\})?) (\w[\w-]*)\(")

out = {}
for algo in ("td3", "d4pg"):
  for shaping in ("base", "tap-self"):
    config = resolve(
      dataclasses.replace(
        TrainConfig(task="humanoid_walk", progress=False),
        algo=algo,
        shaping=shaping,
        seeds=10,
        steps=1_000_000,
        start_steps=0,
        chunk_steps=100,
        buffer_size=1_000_000,
      )  # fmt: skip
    )
    compiled = compile_trainer(make_trainer(config))
    seeds = np.arange(10, dtype=np.int32)
    args = [jax.eval_shape(compiled.init, seeds)]
    try:  # code since issue 17 passes the members' hyperparameters
      from tapjax import sweep

      args.append(sweep.hparams(config, len(seeds)))
    except ImportError:
      pass
    exe = compiled.train_chunk.lower(*args).compile()
    cost = exe.cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    ops = collections.Counter()
    for line in exe.as_text().splitlines():
      m = INSTR.match(line)
      if m:
        ops[f"{m.group(2)} {m.group(1)}"] += 1
    kept = ("flops", "bytes accessed", "transcendentals")
    row = out[f"{algo} {shaping}"] = {
      "cost": {k: float(v) for k, v in sorted(cost.items()) if k in kept},
      "instructions": sum(ops.values()),
      "ops": dict(sorted(ops.items())),
    }
    print(algo, shaping, row["cost"], row["instructions"], flush=True)
json.dump(out, open(sys.argv[2], "w"), indent=1)
