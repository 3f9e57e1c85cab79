"""The work of the compiled train chunk, machine-noise free: XLA's cost analysis and the optimized
HLO's instructions (opcode and shape) of ``train_chunk``, for the code at a given root.

    cd /tmp/old && /tmp/oldvenv/bin/python /work/main/benchmarks/issue15_before_after/hlo_work.py /tmp/old before_hlo.json
    .venv/bin/python benchmarks/issue15_before_after/hlo_work.py . after_hlo.json

Humanoid_walk, 10 seeds, 1e6-transition buffers, 100-step chunks (the bench's end-to-end rows),
TD3 and D4PG x Base and TAP-Self. Only abstract shapes: nothing is allocated.
"""

import collections
import dataclasses
import json
import re
import sys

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
        TrainConfig(task="humanoid_walk", progress=False), algo=algo, shaping=shaping, seeds=10,
        steps=1_000_000, start_steps=0, chunk_steps=100, buffer_size=1_000_000,
      )  # fmt: skip
    )
    compiled = compile_trainer(make_trainer(config))
    seeds = np.arange(10, dtype=np.int32)
    exe = compiled.train_chunk.lower(jax.eval_shape(compiled.init, seeds)).compile()
    cost = exe.cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    ops = collections.Counter()
    for line in exe.as_text().splitlines():
      m = INSTR.match(line)
      if m:
        ops[f"{m.group(2)} {m.group(1)}"] += 1
    out[f"{algo} {shaping}"] = {
      "cost": {k: float(v) for k, v in sorted(cost.items()) if k in ("flops", "bytes accessed", "transcendentals")},
      "instructions": sum(ops.values()),
      "ops": dict(sorted(ops.items())),
    }
    print(algo, shaping, out[f"{algo} {shaping}"]["cost"], out[f"{algo} {shaping}"]["instructions"], flush=True)
json.dump(out, open(sys.argv[2], "w"), indent=1)
