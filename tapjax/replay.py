"""A uniform FIFO replay buffer for one seed, as arrays; batch over seeds with ``vmap``.

Only environment data is stored. Shaped rewards are computed from the params of the moment a
batch is used (TAP paper Eqs. 6-7), so nothing derived from a network ever enters the buffer.

Two layouts hold the same transitions and return bit-identical samples:

* ``CompactReplayState`` (the default) stores each observation once. Row i holds ``obs_tm1``;
  its ``obs_t`` is row i+1's ``obs_tm1``, except where row i+1 starts a new segment (the env
  was reset in between: a time limit or a physics fault), when the true ``obs_t`` of row i is
  in a small ring ``side`` of segment ends, and for the newest row, whose ``obs_t`` is ``tail``.
  At humanoid sizes that is 365 bytes per transition instead of 628.
* ``ReplayState`` stores ``obs_tm1`` and ``obs_t`` per row; runs made before the compact layout
  existed hold it in their checkpoints (``TrainConfig.compact_replay=False``).

Both layouts stay: checkpoints of runs made before the compact layout hold the two-array one
(and resume with it), and the tests use it as the oracle of the compact one.

Either layout keeps the extra columns a shaping method declares (``tapjax.shaping.Column``,
float32 scalars per row, e.g. DPBRS's return so far ``g_tm1``) in ``extras``, a dict by name;
for the other methods it is empty, and the state has exactly the leaves it had before such
columns existed.

Discounts: rows store d (0 at a true terminal, else 1); a sampled batch's ``discount_t`` is
the bootstrap discount gamma^k d, gamma included as in rlax (``sample_n_staged``), which the
agents and shaping methods use as it is.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
from flax import struct

from tapjax.envs import Transition

FAULT_SLACK = 1024
"""Segment-end slots beyond one per episode: physics faults end a segment early."""


@struct.dataclass
class ReplayState:
  obs_tm1: chex.Array  # [capacity, obs_dim]
  a_tm1: chex.Array  # [capacity, action_dim]
  r_t: chex.Array  # [capacity]
  discount_t: chex.Array  # [capacity]
  obs_t: chex.Array  # [capacity, obs_dim]
  pos: chex.Array  # [] int32, next write index
  size: chex.Array  # [] int32, number of stored transitions
  extras: dict[str, chex.Array]  # {name: [capacity]} columns a shaping method asked for


@struct.dataclass
class CompactReplayState:
  obs_tm1: chex.Array  # [capacity, obs_dim]
  a_tm1: chex.Array  # [capacity, action_dim]
  r_t: chex.Array  # [capacity]
  discount_t: chex.Array  # [capacity]
  start: chex.Array  # [capacity] bool: the row before this one ends a segment
  link: chex.Array  # [capacity] int32: for a start row, the side slot of that segment end
  side: chex.Array  # [slots, obs_dim]: obs_t of segment-ending rows
  side_owner: chex.Array  # [slots] int32: the start row that links to each slot
  tail: chex.Array  # [obs_dim]: obs_t of the newest row
  side_pos: chex.Array  # [] int32, next side slot
  overflow: chex.Array  # [] bool: a live side slot was overwritten (too many faults)
  pos: chex.Array  # [] int32, next write index
  size: chex.Array  # [] int32, number of stored transitions
  extras: dict[str, chex.Array]  # {name: [capacity]} columns a shaping method asked for


def side_slots(capacity: int, episode_length: int) -> int:
  """Segment ends a compact buffer can hold: one per episode, plus ``FAULT_SLACK``."""
  return min(capacity + 1, capacity // episode_length + 2 + FAULT_SLACK)


def bytes_per_transition(
  obs_dim: int, action_dim: int, compact: bool = True, columns: int = 0
) -> int:
  """Bytes per stored transition (the compact layout's side ring not counted: it is per run)."""
  extra = 4 * columns  # float32 extra columns
  if compact:  # float32 obs_tm1, a_tm1, r_t, discount_t; bool start; int32 link
    return 4 * (obs_dim + action_dim + 2) + 1 + 4 + extra
  return 4 * (2 * obs_dim + action_dim + 2) + extra


def init(
  capacity: int,
  obs_dim: int,
  action_dim: int,
  compact: bool = False,
  episode_length: int = 1000,
  columns: tuple[str, ...] = (),
) -> ReplayState | CompactReplayState:
  """An empty buffer, with one float32 column per name in ``columns``."""
  z = lambda *shape: jnp.zeros(shape, jnp.float32)  # noqa: E731
  zi = lambda *shape: jnp.zeros(shape, jnp.int32)  # noqa: E731
  extras = {name: z(capacity) for name in columns}
  if compact:
    slots = side_slots(capacity, episode_length)
    return CompactReplayState(
      obs_tm1=z(capacity, obs_dim),
      a_tm1=z(capacity, action_dim),
      r_t=z(capacity),
      discount_t=z(capacity),
      start=jnp.zeros((capacity,), bool),
      link=zi(capacity),
      side=z(slots, obs_dim),
      side_owner=jnp.full((slots,), -1, jnp.int32),
      tail=z(obs_dim),
      side_pos=zi(),
      overflow=jnp.zeros((), bool),
      pos=zi(),
      size=zi(),
      extras=extras,
    )
  return ReplayState(
    obs_tm1=z(capacity, obs_dim),
    a_tm1=z(capacity, action_dim),
    r_t=z(capacity),
    discount_t=z(capacity),
    obs_t=z(capacity, obs_dim),
    pos=zi(),
    size=zi(),
    extras=extras,
  )


def _rows(state: ReplayState | CompactReplayState, idx: chex.Array) -> Transition:
  """The stored transitions at ``idx`` (committed rows only)."""
  if isinstance(state, ReplayState):
    obs_t = state.obs_t[idx]
  else:
    capacity = state.r_t.shape[0]
    nxt = (idx + 1) % capacity
    newest = idx == (state.pos - 1) % capacity
    ended = state.start[nxt][:, None]
    following = jnp.where(ended, state.side[state.link[nxt]], state.obs_tm1[nxt])
    obs_t = jnp.where(newest[:, None], state.tail, following)
  return Transition(
    obs_tm1=state.obs_tm1[idx],
    a_tm1=state.a_tm1[idx],
    r_t=state.r_t[idx],
    discount_t=state.discount_t[idx],
    obs_t=obs_t,
    extras={name: col[idx] for name, col in state.extras.items()},
  )


def sample(state: ReplayState | CompactReplayState, key: chex.Array, batch_size: int) -> Transition:
  """Uniform sample with replacement from the stored transitions (as the TD3 authors' code)."""
  idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(state.size, 1))
  return _rows(state, idx)


# ---------------------------------------------------------------- chunk-local staging
#
# Inside a jitted chunk the replay buffer is read (sampled) and written (one transition) every
# step. With the buffer in the scan carry, XLA copies the whole buffer before each write: the
# sample's gather is fused into a consumer scheduled after the write, so the write cannot be in
# place (measured: humanoid, 1e6 transitions, 2 seeds, 128 -> 17.5 seed-steps/s). A chunk
# therefore leaves the big buffer untouched (read-only, outside the carry), writes its K new
# transitions to a small staging array, samples from the logical buffer "big buffer with the
# staged rows written at pos, pos+1, ...", and ``commit`` writes the staged rows once at the end.
# Samples are bit-identical to adding and sampling step by step: the same index draws the
# same row.


@struct.dataclass
class Staging:
  """Up to K transitions of the current chunk, not yet in the buffer (both obs per row)."""

  data: Transition  # leaves [K, ...]
  count: chex.Array  # [] int32, rows written


def stage_init(k: int, obs_dim: int, action_dim: int, columns: tuple[str, ...] = ()) -> Staging:
  z = lambda *shape: jnp.zeros(shape, jnp.float32)  # noqa: E731
  extras = {name: z(k) for name in columns}
  data = Transition(z(k, obs_dim), z(k, action_dim), z(k), z(k), z(k, obs_dim), extras)
  return Staging(data=data, count=jnp.zeros((), jnp.int32))


def stage_add(stage: Staging, transition: Transition, valid: chex.Array) -> Staging:
  """Appends ``transition`` if ``valid`` (as ``add`` would write it); of its ``extras``, the
  columns the staging has are kept."""
  transition = transition._replace(extras={n: transition.extras[n] for n in stage.data.extras})
  k = stage.data.r_t.shape[0]
  i = jnp.where(valid, stage.count, k)  # an invalid row goes out of bounds: dropped
  data = jax.tree.map(lambda buf, x: buf.at[i].set(x, mode="drop"), stage.data, transition)
  return Staging(data=data, count=stage.count + valid.astype(jnp.int32))


def sample_staged(
  state: ReplayState | CompactReplayState, stage: Staging, key: chex.Array, batch_size: int
) -> Transition:
  """``sample`` of the buffer as it would be after adding the staged rows; ``state`` is only
  read. Needs K <= capacity (``TrainConfig`` checks chunk_steps against the capacity)."""
  return _staged_rows(state, stage, _draw_staged(state, stage, key, batch_size))


def _draw_staged(
  state: ReplayState | CompactReplayState, stage: Staging, key: chex.Array, batch_size: int
) -> chex.Array:
  """Uniform row indices of the buffer with the staged rows added (shared by both samplers,
  so one key draws the same rows whatever n is)."""
  size = jnp.minimum(state.size + stage.count, state.r_t.shape[0])
  return jax.random.randint(key, (batch_size,), 0, jnp.maximum(size, 1))


def _staged_rows(
  state: ReplayState | CompactReplayState, stage: Staging, idx: chex.Array
) -> Transition:
  """Rows ``idx`` of the buffer as it would be after adding the staged rows."""
  capacity = state.r_t.shape[0]
  offset = (idx - state.pos) % capacity  # rows pos, pos+1, ... (mod capacity) are staged
  staged = offset < stage.count
  j = jnp.where(staged, offset, 0)

  def pick(big, st):
    mask = staged.reshape((-1,) + (1,) * (big.ndim - 1))
    return jnp.where(mask, st[j], big)

  # A committed row's obs_t never reads a staged row: only the newest committed row is
  # followed by one, and its obs_t is kept apart (obs_t, or the compact layout's tail).
  return jax.tree.map(pick, _rows(state, idx), stage.data)


def _bits(x: chex.Array) -> chex.Array:
  return jax.lax.bitcast_convert_type(x, jnp.int32)


# ---------------------------------------------------------------- n-step returns
#
# An n-step sample is read from consecutive rows at sample time, so the buffer still stores
# 1-step transitions only (and nothing derived from a network). The window starting at row i
# runs over rows i, i+1, ... while each next row continues the same segment (its obs_tm1 is
# bit-for-bit the previous row's obs_t; a time limit or a fault reset the env in between
# otherwise), the previous row was not a true terminal, and the row exists (the newest row
# ends every window). So a window is shorter than n only at the end of a segment or of the
# stored data, and it never mixes two episodes.


def n_step_window(
  r_t: chex.Array, discount_t: chex.Array, included: chex.Array, gamma: float
) -> tuple[chex.Array, chex.Array, chex.Array]:
  """The n-step return of one window of consecutive rows and how it bootstraps.

  ``included`` marks the window's rows (a prefix: k of the n rows). Returns
  ``G = sum_{j<k} gamma^j r_j``, ``discount = gamma^(k-1) d_(k-1)`` and ``k``, so that
  ``gamma * discount`` is the bootstrap discount gamma^k d (0 after a true terminal), which
  ``sample_n_staged`` returns (k = 1: gamma d, as a 1-step row). Rows after a terminal are
  excluded by the caller, so d_j = 1 for j < k-1.
  With PBRS the shaping terms of the window telescope: the n-step return of the shaped
  rewards is G + gamma^k d Phi(s_k) - Phi(s_0), which is what the agents compute from the
  window's first and bootstrap observations.

  Shapes: r_t, discount_t, included [n] -> ([], [], [] int32).
  """
  chex.assert_rank([r_t, discount_t, included], 1)
  chex.assert_equal_shape([r_t, discount_t, included])
  n = r_t.shape[0]
  powers = gamma ** jnp.arange(n, dtype=r_t.dtype)
  k = jnp.sum(included.astype(jnp.int32))
  last = jnp.maximum(k - 1, 0)
  g = jnp.sum(jnp.where(included, powers * r_t, 0.0))
  return g, powers[last] * discount_t[last], k


def sample_n_staged(
  state: ReplayState | CompactReplayState,
  stage: Staging,
  key: chex.Array,
  batch_size: int,
  n: int,
  gamma: float,
) -> Transition:
  """The batch an update trains on: ``sample_staged`` with n-step returns, i.e. the sampled
  row's obs_tm1 and a_tm1, the window's return as ``r_t``, the bootstrap discount gamma^k d as
  ``discount_t`` (``n_step_window``; gamma included) and the observation the window
  bootstraps from as ``obs_t``; extra columns are the first row's. The same key draws the same
  rows as ``sample_staged``; ``n = 1`` gives its rows with ``discount_t`` = gamma d. Needs
  n <= capacity."""
  if n == 1:
    batch = sample_staged(state, stage, key, batch_size)
  else:
    batch = _n_step_rows(state, stage, _draw_staged(state, stage, key, batch_size), n, gamma)
  return batch._replace(discount_t=gamma * batch.discount_t)


def _n_step_rows(
  state: ReplayState | CompactReplayState, stage: Staging, idx: chex.Array, n: int, gamma: float
) -> Transition:
  """The n-step windows starting at rows ``idx`` of the staged buffer (see above)."""
  capacity = state.r_t.shape[0]
  rows = [_staged_rows(state, stage, (idx + j) % capacity) for j in range(n)]
  newest = (state.pos + stage.count - 1) % capacity
  ahead = (newest - idx) % capacity  # [B] rows stored after row idx
  included = [jnp.ones_like(idx, bool)]
  for j in range(1, n):
    same = jnp.all(_bits(rows[j].obs_tm1) == _bits(rows[j - 1].obs_t), axis=-1)
    included.append(included[-1] & (j <= ahead) & same & (rows[j - 1].discount_t > 0))
  stack = lambda xs: jnp.stack(xs, axis=-1)  # noqa: E731  [B, n]
  g, discount, k = jax.vmap(n_step_window, in_axes=(0, 0, 0, None))(
    stack([r.r_t for r in rows]), stack([r.discount_t for r in rows]), stack(included), gamma
  )
  obs_t = jnp.stack([r.obs_t for r in rows])[k - 1, jnp.arange(idx.shape[0])]
  return Transition(rows[0].obs_tm1, rows[0].a_tm1, g, discount, obs_t, rows[0].extras)


def overflowed(state: ReplayState | CompactReplayState) -> chex.Array:
  """bool (per seed for a vmapped state): a compact buffer lost an episode boundary (more than
  ``FAULT_SLACK`` physics faults within its window); never for the two-array layout."""
  return getattr(state, "overflow", jnp.zeros((), bool))


def commit(
  state: ReplayState | CompactReplayState, stage: Staging
) -> ReplayState | CompactReplayState:
  """Writes the staged rows at pos, pos+1, ... (mod capacity) in one scatter per array."""
  capacity = state.r_t.shape[0]
  k = stage.data.r_t.shape[0]
  j = jnp.arange(k)
  written = j < stage.count
  idx = jnp.where(written, (state.pos + j) % capacity, capacity)  # unused: dropped
  data = stage.data

  def put(buf, rows):
    return buf.at[idx].set(rows, mode="drop")

  common = dict(
    obs_tm1=put(state.obs_tm1, data.obs_tm1),
    a_tm1=put(state.a_tm1, data.a_tm1),
    r_t=put(state.r_t, data.r_t),
    discount_t=put(state.discount_t, data.discount_t),
    pos=(state.pos + stage.count) % capacity,
    size=jnp.minimum(state.size + stage.count, capacity),
    extras={name: put(col, data.extras[name]) for name, col in state.extras.items()},
  )
  if isinstance(state, ReplayState):
    return ReplayState(obs_t=put(state.obs_t, data.obs_t), **common)

  # Compact: a staged row starts a segment unless its obs_tm1 is bit-for-bit the obs_t of the
  # row before it (then reading that obs_t from this row is exact); a start row records the
  # previous row's obs_t in the next side slot.
  slots = state.side.shape[0]
  prev_obs_t = jnp.concatenate([state.tail[None], data.obs_t[:-1]])
  same = jnp.all(_bits(data.obs_tm1) == _bits(prev_obs_t), axis=-1)
  start = written & ~same
  n_before = jnp.cumsum(start) - start
  slot = (state.side_pos + n_before) % slots
  slot_idx = jnp.where(start, slot, slots)  # non-start rows write no slot
  link = put(state.link, jnp.where(start, slot, 0))
  start_arr = put(state.start, start)
  # A slot being reused must not still be linked from a live row (other than its new owner).
  old_owner = state.side_owner[slot]
  new_owner = (state.pos + j) % capacity
  live = (old_owner >= 0) & (old_owner != new_owner)
  owner_row = jnp.where(live, old_owner, 0)
  still_linked = live & start_arr[owner_row] & (link[owner_row] == slot)
  last = jnp.maximum(stage.count - 1, 0)
  return CompactReplayState(
    start=start_arr,
    link=link,
    side=state.side.at[slot_idx].set(prev_obs_t, mode="drop"),
    side_owner=state.side_owner.at[slot_idx].set(new_owner, mode="drop"),
    tail=jnp.where(stage.count > 0, data.obs_t[last], state.tail),
    side_pos=(state.side_pos + jnp.sum(start)) % slots,
    # More segment ends in one commit than slots would also reuse a slot: flag that too.
    overflow=state.overflow | jnp.any(start & still_linked) | (jnp.sum(start) > slots),
    **common,
  )


def add(
  state: ReplayState | CompactReplayState, transition: Transition, valid: chex.Array
) -> ReplayState | CompactReplayState:
  """Writes one transition at ``pos`` if ``valid``; an invalid one leaves the buffer unchanged."""
  obs_dim, action_dim = state.obs_tm1.shape[1], state.a_tm1.shape[1]
  stage = stage_init(1, obs_dim, action_dim, tuple(state.extras))
  return commit(state, stage_add(stage, transition, valid))
