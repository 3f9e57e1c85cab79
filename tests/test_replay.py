import jax
import jax.numpy as jnp
import numpy as np

from tapjax import replay
from tapjax.envs import Transition


def _t(i):
  return Transition(
    jnp.full((2,), i, jnp.float32),
    jnp.full((1,), i, jnp.float32),
    jnp.float32(i),
    jnp.float32(1.0),
    jnp.full((2,), i + 0.5, jnp.float32),
  )


def test_fifo_wraparound_and_invalid_skips():
  buf = replay.init(3, 2, 1)
  for i in range(5):
    buf = replay.add(buf, _t(i), jnp.bool_(True))
  buf = replay.add(buf, _t(99), jnp.bool_(False))
  assert int(buf.size) == 3 and int(buf.pos) == 2
  np.testing.assert_array_equal(buf.r_t, [3.0, 4.0, 2.0])
  np.testing.assert_array_equal(buf.obs_t[:, 0], [3.5, 4.5, 2.5])


def test_sample_only_stored_rows():
  buf = replay.init(10, 2, 1)
  for i in range(4):
    buf = replay.add(buf, _t(i + 1), jnp.bool_(True))
  batch = replay.sample(buf, jax.random.PRNGKey(0), 256)
  assert batch.obs_tm1.shape == (256, 2)
  assert set(np.unique(batch.r_t)) == {1.0, 2.0, 3.0, 4.0}
  np.testing.assert_array_equal(batch.obs_t[:, 0], batch.r_t + 0.5)


def test_staged_sampling_and_commit_match_adding_step_by_step():
  # A buffer near wrap-around, then a chunk of 5 transitions, one of them invalid (a fault).
  buf = replay.init(7, 2, 1)
  for i in range(5):
    buf = replay.add(buf, _t(i), jnp.bool_(True))
  stage = replay.stage_init(5, 2, 1)
  stepwise = buf
  for i, valid in enumerate([True, True, False, True, True]):
    key = jax.random.PRNGKey(i)
    stepwise = replay.add(stepwise, _t(10 + i), jnp.bool_(valid))
    stage = replay.stage_add(stage, _t(10 + i), jnp.bool_(valid))
    want = replay.sample(stepwise, key, 64)
    got = replay.sample_staged(buf, stage, key, 64)
    jax.tree.map(np.testing.assert_array_equal, got, want)
  assert int(stage.count) == 4
  jax.tree.map(np.testing.assert_array_equal, replay.commit(buf, stage), stepwise)
  assert int(stepwise.pos) == 2 and int(stepwise.size) == 7  # it wrapped
