import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tapjax import replay
from tapjax.envs import Transition

LAYOUTS = pytest.mark.parametrize("compact", [False, True], ids=["full", "compact"])


def _t(i):
  return Transition(
    jnp.full((2,), i, jnp.float32),
    jnp.full((1,), i, jnp.float32),
    jnp.float32(i),
    jnp.float32(1.0),
    jnp.full((2,), i + 0.5, jnp.float32),
  )


def _all_rows(buf):
  return replay._rows(buf, jnp.arange(buf.r_t.shape[0]))


@LAYOUTS
def test_fifo_wraparound_and_invalid_skips(compact):
  buf = replay.init(3, 2, 1, compact)
  for i in range(5):
    buf = replay.add(buf, _t(i), jnp.bool_(True))
  buf = replay.add(buf, _t(99), jnp.bool_(False))
  assert int(buf.size) == 3 and int(buf.pos) == 2
  rows = _all_rows(buf)
  np.testing.assert_array_equal(rows.r_t, [3.0, 4.0, 2.0])
  np.testing.assert_array_equal(rows.obs_t[:, 0], [3.5, 4.5, 2.5])


@LAYOUTS
def test_sample_only_stored_rows(compact):
  buf = replay.init(10, 2, 1, compact)
  for i in range(4):
    buf = replay.add(buf, _t(i + 1), jnp.bool_(True))
  batch = replay.sample(buf, jax.random.PRNGKey(0), 256)
  assert batch.obs_tm1.shape == (256, 2)
  assert set(np.unique(batch.r_t)) == {1.0, 2.0, 3.0, 4.0}
  np.testing.assert_array_equal(batch.obs_t[:, 0], batch.r_t + 0.5)


@LAYOUTS
def test_staged_sampling_and_commit_match_adding_step_by_step(compact):
  # A buffer near wrap-around, then a chunk of 5 transitions, one of them invalid (a fault).
  buf = replay.init(7, 2, 1, compact)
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


def _episodes(n, obs_dim=3, episode=6, fault_every=17, seed=0):
  """A stream of ``n`` env transitions as the env produces them: contiguous observations
  within an episode, a fresh random obs after each time limit (every ``episode`` steps) and
  after each fault (every ``fault_every`` steps; the faulty transition is marked invalid)."""
  rng = np.random.default_rng(seed)
  obs, t, out = rng.normal(size=obs_dim), 0, []
  for i in range(n):
    nxt = rng.normal(size=obs_dim)
    valid = (i + 1) % fault_every != 0
    tr = Transition(
      jnp.asarray(obs, jnp.float32),
      jnp.asarray(rng.uniform(-1, 1, size=1), jnp.float32),
      jnp.float32(rng.uniform()),
      jnp.float32(1.0),
      jnp.asarray(nxt if valid else np.full(obs_dim, np.nan), jnp.float32),
    )
    out.append((tr, valid))
    t += 1
    if not valid or t == episode:
      obs, t = rng.normal(size=obs_dim), 0
    else:
      obs = nxt
  return out


def test_compact_layout_returns_the_same_samples_as_storing_both_observations():
  # Episodes end (time limit) every 6 steps, faults drop a transition every 17; capacity 40
  # wraps 3 times; chunks of 7 are staged, sampled from and committed.
  capacity, k = 40, 7
  full = replay.init(capacity, 3, 1, compact=False)
  compact = replay.init(capacity, 3, 1, compact=True, episode_length=6)
  stream = _episodes(140)
  for c in range(0, len(stream), k):
    stage = replay.stage_init(k, 3, 1)
    for i, (tr, valid) in enumerate(stream[c : c + k]):
      stage = replay.stage_add(stage, tr, jnp.bool_(valid))
      key = jax.random.PRNGKey(c + i)
      want = replay.sample_staged(full, stage, key, 128)
      got = replay.sample_staged(compact, stage, key, 128)
      jax.tree.map(np.testing.assert_array_equal, got, want)
    full, compact = replay.commit(full, stage), replay.commit(compact, stage)
    jax.tree.map(np.testing.assert_array_equal, _all_rows(compact), _all_rows(full))
  assert int(compact.size) == capacity and not bool(compact.overflow)
  per_row = compact.obs_tm1.nbytes + compact.a_tm1.nbytes + compact.r_t.nbytes
  per_row += compact.discount_t.nbytes + compact.start.nbytes + compact.link.nbytes
  assert per_row == capacity * replay.bytes_per_transition(3, 1, compact=True)


def _stage(obs_tm1, obs_t):
  n = obs_tm1.shape[0]
  data = Transition(
    jnp.asarray(obs_tm1, jnp.float32)[:, None],
    jnp.zeros((n, 1)),
    jnp.zeros(n),
    jnp.ones(n),
    jnp.asarray(obs_t, jnp.float32)[:, None],
  )
  return replay.Staging(data=data, count=jnp.asarray(n, jnp.int32))


@pytest.mark.parametrize("episode,chunk", [(3, 100), (1, 100), (1, 3000)])
def test_compact_layout_flags_lost_segment_ends_and_only_those(episode, chunk):
  # capacity 3000 with 1000-step episodes: 3 + 2 + FAULT_SLACK side slots. Episodes of 3
  # steps (1000 live segment ends) fit; a reset after every step (3000) does not, whether the
  # ends arrive over many commits or in one.
  capacity = 3000
  buf = replay.init(capacity, 1, 1, compact=True, episode_length=1000)
  assert buf.side.shape[0] == 3 + 2 + replay.FAULT_SLACK
  t = np.arange(2 * capacity, dtype=np.float32)
  obs_t = t + 0.5
  obs_tm1 = np.where(t % episode == 0, -t, t - 0.5)  # a fresh obs at each episode start
  for c in range(0, len(t), chunk):
    buf = replay.commit(buf, _stage(obs_tm1[c : c + chunk], obs_t[c : c + chunk]))
  assert bool(buf.overflow) == (episode == 1)
  if episode == 3:
    rows = _all_rows(buf)
    np.testing.assert_array_equal(rows.obs_t[:, 0], obs_t[capacity:])


def _episode_stream(n, obs_dim=3, episode=6, fault_every=17, terminal_every=11, seed=1):
  """Like ``_episodes``, with true terminals (discount 0, then a reset) every
  ``terminal_every`` steps, and each transition's (episode, step) as ground truth."""
  rng = np.random.default_rng(seed)
  obs, e, t, out = rng.normal(size=obs_dim), 0, 0, []
  for i in range(n):
    nxt = rng.normal(size=obs_dim)
    valid = (i + 1) % fault_every != 0
    terminal = valid and (i + 1) % terminal_every == 0
    tr = Transition(
      jnp.asarray(obs, jnp.float32),
      jnp.asarray(rng.uniform(-1, 1, size=1), jnp.float32),
      jnp.float32(rng.uniform()),
      jnp.float32(0.0 if terminal else 1.0),
      jnp.asarray(nxt if valid else np.full(obs_dim, np.nan), jnp.float32),
    )
    out.append((tr, valid, (e, t)))
    t += 1
    if not valid or terminal or t == episode:
      obs, e, t = rng.normal(size=obs_dim), e + 1, 0
    else:
      obs = nxt
  return out


def _n_step_by_hand(ring, newest, idx, n, gamma):
  """The window at ring row ``idx`` from the stream's ground truth: it runs on while the next
  stored row is the next step of the same episode (and the data goes on)."""
  tr, (e, t) = ring[idx]
  g, k, rows = 0.0, 0, [tr]
  while True:
    g += gamma**k * float(rows[-1].r_t)
    k += 1
    row = (idx + k) % len(ring)
    if (
      k == n
      or (idx + k - 1) % len(ring) == newest
      or ring.get(row, (None, (-1, -1)))[1]
      != (
        e,
        t + k,
      )
    ):
      break
    rows.append(ring[row][0])
  last = rows[-1]
  return g, gamma ** (k - 1) * float(last.discount_t), np.asarray(last.obs_t)


@LAYOUTS
def test_n_step_windows_match_the_episodes(compact):
  # Time limits every 6 steps, faults every 17, terminals every 11; capacity 40 wraps 3
  # times; chunks of 7 are staged, and every stored row's 4-step window is read while the
  # chunk is staged and after it is committed.
  capacity, k, n, gamma = 40, 7, 4, 0.9
  buf = replay.init(capacity, 3, 1, compact=compact, episode_length=6)
  windows = jax.jit(replay._n_step_rows, static_argnums=(3, 4))
  ring, pos, seen_short = {}, 0, set()
  stream = _episode_stream(140)
  for c in range(0, len(stream), k):
    stage = replay.stage_init(k, 3, 1)
    for tr, valid, where in stream[c : c + k]:
      stage = replay.stage_add(stage, tr, jnp.bool_(valid))
      if valid:
        ring[pos], pos = (tr, where), (pos + 1) % capacity
    for committed in (False, True):
      if committed:
        buf, stage = replay.commit(buf, stage), replay.stage_init(k, 3, 1)
      got = windows(buf, stage, jnp.arange(len(ring)), n, gamma)
      for i in range(len(ring)):
        g, disc, obs_t = _n_step_by_hand(ring, (pos - 1) % capacity, i, n, gamma)
        np.testing.assert_allclose(got.r_t[i], g, rtol=1e-6)
        np.testing.assert_allclose(got.discount_t[i], disc, rtol=1e-6)
        np.testing.assert_array_equal(got.obs_t[i], obs_t)
        np.testing.assert_array_equal(got.obs_tm1[i], ring[i][0].obs_tm1)
        seen_short.add(round(disc / gamma ** (n - 1), 6) if disc else 0.0)
  assert {0.0, 1.0} < seen_short  # full windows, terminal windows and shorter ones all occur


def test_n_step_sample_draws_the_rows_of_the_1_step_sample():
  buf = replay.init(40, 3, 1, compact=True, episode_length=6)
  stage = replay.stage_init(30, 3, 1)
  for tr, valid, _ in _episode_stream(30):
    stage = replay.stage_add(stage, tr, jnp.bool_(valid))
  key = jax.random.PRNGKey(3)
  one = replay.sample_staged(buf, stage, key, 64)  # stored rows: discount d
  # The batch an update trains on carries the bootstrap discount gamma d (rlax's convention).
  jax.tree.map(
    np.testing.assert_array_equal,
    replay.sample_n_staged(buf, stage, key, 64, 1, 0.9),
    one._replace(discount_t=0.9 * one.discount_t),
  )
  three = replay.sample_n_staged(buf, stage, key, 64, 3, 0.9)
  np.testing.assert_array_equal(three.obs_tm1, one.obs_tm1)
  np.testing.assert_array_equal(three.a_tm1, one.a_tm1)
  assert (three.r_t >= one.r_t).all() and (three.r_t > one.r_t).any()  # rewards are >= 0


@LAYOUTS
def test_n_step_window_ends_at_the_newest_row(compact):
  # Constant observations: nothing but the end of the stored data can end these windows (the
  # empty rows after it would look like a continuation, with discount 0).
  buf = replay.init(10, 2, 1, compact=compact)
  tr = Transition(jnp.zeros(2), jnp.zeros(1), jnp.float32(1.0), jnp.float32(1.0), jnp.zeros(2))
  for _ in range(3):
    buf = replay.add(buf, tr, jnp.bool_(True))
  got = replay._n_step_rows(buf, replay.stage_init(1, 2, 1), jnp.arange(3), 4, 0.5)
  np.testing.assert_allclose(got.r_t, [1.75, 1.5, 1.0])
  np.testing.assert_allclose(got.discount_t, [0.25, 0.5, 1.0])
