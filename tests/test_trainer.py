"""The jitted, vmapped training loop: seed independence, determinism, no recompilation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from .conftest import TINY, TINY_GROUP
from .helpers import max_abs_diff, member

pytestmark = TINY_GROUP


def _train(compiled, seeds, chunks=3):
  states = compiled.init(np.asarray(seeds, np.int32))
  step, metrics = 0, []
  from tapjax.train import advance

  for _ in range(chunks):
    states, m = advance(compiled, TINY, states, step)
    step += TINY.chunk_steps
    metrics.append(m)
  return states, metrics


@pytest.mark.slow
def test_seed_inside_vmapped_run_matches_seed_alone(tiny_compiled):
  """Seed 3 in a 4-seed run equals seed 3 trained alone (1 collect + 2 train chunks).

  Tolerance: 1e-5 absolute over every leaf of the train state (params, targets, Adam moments,
  replay buffer, env state, keys). Batched and unbatched XLA kernels may round differently;
  in practice on CPU the difference is exactly 0 or a few ulps.
  """
  many, _ = _train(tiny_compiled, [0, 1, 2, 3])
  alone, _ = _train(tiny_compiled, [3])
  a, b = member(many, 3), member(alone, 0)
  assert int(a.step) == int(b.step) == 3 * TINY.chunk_steps
  np.testing.assert_array_equal(a.key, b.key)
  assert max_abs_diff(a, b) <= 1e-5
  # ...and the seeds really are different runs.
  assert max_abs_diff(member(many, 0).agent.actor_params, a.agent.actor_params) > 1e-3


def test_same_seed_twice_is_identical(tiny_compiled):
  s1, m1 = _train(tiny_compiled, [5])
  s2, m2 = _train(tiny_compiled, [5])
  assert max_abs_diff(s1, s2) == 0.0
  np.testing.assert_array_equal(m1[-1]["critic_loss"], m2[-1]["critic_loss"])


@pytest.mark.slow
def test_second_chunk_does_not_recompile(tiny_compiled):
  from tapjax.train import advance

  states, _ = _train(tiny_compiled, [0, 1, 2, 3])  # compiles collect and train for 4 seeds
  sizes = (tiny_compiled.train_chunk._cache_size(), tiny_compiled.collect_chunk._cache_size())
  for k in range(3):
    states, _ = advance(tiny_compiled, TINY, states, TINY.start_steps + k * TINY.chunk_steps)
  assert (
    tiny_compiled.train_chunk._cache_size(),
    tiny_compiled.collect_chunk._cache_size(),
  ) == sizes


def test_learning_step_changes_params_and_fills_buffer(tiny_compiled):
  states, metrics = _train(tiny_compiled, [0])
  assert int(states.replay.size[0]) == 3 * TINY.chunk_steps
  assert int(states.agent.updates[0]) == 2 * TINY.chunk_steps  # no updates during start steps
  # TD3's delay: the actor (and targets) stepped on every second critic update only.
  counts = [int(x[0]) for x in jax.tree.leaves(states.agent.actor_opt) if x.dtype == jnp.int32]
  assert counts and all(c == TINY.chunk_steps for c in counts)  # 2 chunks x 20 steps / 2
  assert np.isnan(metrics[0]["critic_loss"]).all()  # collect chunk: no losses
  assert np.isfinite(metrics[-1]["critic_loss"]).all()
  assert np.isfinite(metrics[-1]["actor_loss"]).all()  # averaged over the actor steps only
  assert np.isfinite(metrics[-1]["shaping_mean"]).all()


@pytest.mark.slow
def test_compact_replay_trains_exactly_as_the_two_array_layout(tiny_compiled):
  """Storing each observation once changes memory, not training: 4 chunks (2 episode ends)
  give the same agent, env and transitions as the layout that stores obs_t per row."""
  import dataclasses

  from tapjax import replay
  from tapjax.train import compile_trainer, make_trainer

  assert TINY.compact_replay
  full = compile_trainer(make_trainer(dataclasses.replace(TINY, compact_replay=False)))
  a, _ = _train(tiny_compiled, [0, 1, 2, 3], chunks=4)
  b, _ = _train(full, [0, 1, 2, 3], chunks=4)
  assert isinstance(a.replay, replay.CompactReplayState)
  assert isinstance(b.replay, replay.ReplayState)
  assert max_abs_diff((a.agent, a.env, a.key), (b.agent, b.env, b.key)) == 0.0
  rows = jax.vmap(lambda r: replay._rows(r, jnp.arange(TINY.capacity)))
  assert max_abs_diff(rows(a.replay), rows(b.replay)) == 0.0
