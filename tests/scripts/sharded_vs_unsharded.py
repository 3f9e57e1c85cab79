"""Run by ``tests/test_parallel.py`` in a process with 2 forced CPU devices
(``--xla_force_host_platform_device_count=2``): trains 4 members (a 2-point sweep x 2 seeds)
sharded over 2 devices and on 1, checkpoints the sharded run, restores it on 1 device and
continues. Prints one JSON line of the largest differences; the test asserts on them."""

import json
import sys
import tempfile
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).parents[1]))
from conftest import tiny  # noqa: E402

from tapjax import checkpoint, parallel, sweep  # noqa: E402
from tapjax.train import advance, compile_trainer, make_trainer  # noqa: E402

assert len(jax.local_devices()) == 2, jax.local_devices()
config = tiny(sweep=("critic_lr=1e-3,3e-4",), seeds=2)
seeds, hp = sweep.member_seeds(config), sweep.hparams(config)
trainer = make_trainer(config)
one = compile_trainer(trainer)
two = compile_trainer(trainer, parallel.make_mesh(0, len(seeds)))


def train(compiled, states, first, last):
  for k in range(first, last):
    states, _ = advance(compiled, config, states, k * config.chunk_steps, 0, hp)
  return states


def max_diff(a, b):
  leaves = zip(jax.tree.leaves(jax.device_get(a)), jax.tree.leaves(jax.device_get(b)), strict=True)
  return max(
    float(np.max(np.abs(np.asarray(x, np.float64) - np.asarray(y, np.float64)))) if x.size else 0.0
    for x, y in leaves
  )


sharded = train(two, two.init(seeds), 0, 2)
devices = sorted({d.id for d in sharded.step.devices()})
with tempfile.TemporaryDirectory() as tmp:
  checkpoint.save(Path(tmp), 2 * config.chunk_steps, sharded)
  sharded = train(two, sharded, 2, 4)
  restored = checkpoint.restore(Path(tmp), 2 * config.chunk_steps, one.init(seeds))
resumed = train(one, restored, 2, 4)
unsharded = train(one, one.init(seeds), 0, 4)
print(
  json.dumps(
    {
      "devices": devices,
      "sharded_vs_unsharded": max_diff(sharded, unsharded),
      "resumed_on_1_vs_sharded": max_diff(resumed, sharded),
      "members_differ": max_diff(
        sharded.agent.actor_params, jax.tree.map(lambda x: x[::-1], sharded.agent.actor_params)
      ),
      "steps": [int(x) for x in jax.device_get(resumed.step)],
    }
  )
)
