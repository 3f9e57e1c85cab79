"""The tabular maze study of the TAP paper (Sec. 4 Remark 2, Fig. 1, Appendix B; Fig. 8).

Coordinates: a cell is ``(x, y) = (column, row)``; ``x`` grows to the right, ``y`` grows
downward, ``(0, 0)`` is the top-left cell. The paper's trap "at the bottom left corner (0, 3)"
is therefore column 0 of the bottom row. The tabular state index is ``s = y * width + x``.

The paper shows its maze only as a picture (Fig. 1a); this is the layout chosen here, consistent
with the text (trap at (0, 3); high-value cells (2, 2), (2, 3), (3, 3), (4, 3), (4, 2))::

          x=0  x=1  x=2  x=3  x=4
    y=0    S    .    .    #    #        S  start (blue in Fig. 1a)
    y=1    .    #    .    #    G        G  goal, terminal (red)
    y=2    .    #    .    #    .        #  wall (black)
    y=3    T    #    .    .    .        T  trap: the dead end of the left corridor

The shortest path is 9 moves: S, (1, 0), (2, 0), (2, 1), then the paper's high-value cells
(2, 2), (2, 3), (3, 3), (4, 3), (4, 2), then G = (4, 1). The left corridor (0, 1)-(0, 3) is a
dead end; the "trap" is an ordinary cell (reward -1 like every other non-goal step), low-valued
because it is far from the goal. Moving into a wall or off the grid leaves the agent in place.

Reward (Appendix B): 10 on reaching the goal, which is terminal; -1 on every other step.
Episodes are capped at ``max_episode_steps``: that is a truncation, so the last transition still
bootstraps (only reaching the goal zeroes the bootstrap and the next potential).

Learning is tabular Q-learning (Sutton & Barto 2018, Sec. 6.5) with epsilon-greedy exploration
and random tie-breaking. With TAP the update uses the shaped reward (Eqs. 6-7)::

    r'_t = r_t + gamma * (1 - terminal_t) * Phi(s_t) - Phi(s_tm1)
    Q(s_tm1, a_tm1) += alpha * (r'_t + gamma * (1 - terminal_t) * max_a Q(s_t, a) - Q(s_tm1, a_tm1))

with ``Phi(s) = Q_prior(s, greedy_prior(s)) = max_a Q_prior(s, a)`` (Eq. 5 for a table). Runs:

* ``Base``: no shaping, Q_0 = 0.
* ``TAP-<k>``: Phi from the Q-table of an independent Base run (same seed index, other key)
  after ``k`` steps; stages default to 10k, 50k, 100k, 150k, 200k, 250k (the paper saves a table
  "every 50k steps" and names the 10k and 250k stages).
* ``TAP-Self``: Phi from the agent's own target table, Polyak-averaged towards Q every step
  (rate ``tau``). In exact dynamic programming a hard copy that is refreshed only once the shaped
  problem is solved makes the potential oscillate between 0 and V*, while an averaged (damped)
  update converges to the fixed point Phi = V*/2 (``tapjax.theory``, tested there).
* Fig. 8 ("Random initialize Q table to 5") is one line with no text, so both readings are run:
  ``Base-rand5``, Base with Q_0(s, a) ~ U(0, 5) i.i.d. (an optimistic random start: V* is below 5
  except at the three cells nearest the goal), and ``TAP-rand5``, TAP whose prior
  is a random table with entries ~ U(0, 5) (an uninformative prior of the same scale).

Every variant is the same jitted function with different arrays (``RunSpec``), so one
``run_variants`` call trains all variants x all seeds (two ``vmap``s).
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
import json
import sys
import time
from pathlib import Path
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from tapjax import theory
from tapjax.errors import TapjaxError, check_out_dir

LAYOUT: tuple[str, ...] = (
  "S..##",
  ".#.#G",
  ".#.#.",
  "T#...",
)
"""Rows from top (y = 0) to bottom; see the module docstring."""

HIGH_VALUE_CELLS: tuple[tuple[int, int], ...] = ((2, 2), (2, 3), (3, 3), (4, 3), (4, 2))
"""The cells the paper names as high-value, (x, y)."""

ACTIONS: tuple[tuple[int, int], ...] = ((0, -1), (1, 0), (0, 1), (-1, 0))
"""(dx, dy) of the actions up, right, down, left."""
ACTION_NAMES: tuple[str, ...] = ("up", "right", "down", "left")

GOAL_REWARD = 10.0
STEP_REWARD = -1.0


@struct.dataclass
class Maze:
  """A deterministic grid maze as transition tables. S = width * height, A = 4."""

  next_state: chex.Array  # [S, A] int32; a move into a wall or off the grid stays put
  reward: chex.Array  # [S, A] float32; 10 into the goal, else -1
  terminal: chex.Array  # [S, A] bool; the move enters the goal
  is_open: chex.Array  # [S] bool; not a wall
  start: chex.Array  # [] int32
  goal: chex.Array  # [] int32
  trap: chex.Array  # [] int32
  width: int = struct.field(pytree_node=False)
  height: int = struct.field(pytree_node=False)

  @property
  def num_states(self) -> int:
    return self.width * self.height

  def index(self, x: int, y: int) -> int:
    return y * self.width + x

  def cell(self, s: int) -> tuple[int, int]:
    return s % self.width, s // self.width


def make_maze(layout: tuple[str, ...] = LAYOUT) -> Maze:
  """Builds the tables from rows of ``S`` start, ``G`` goal, ``T`` trap, ``#`` wall, ``.`` open.

  Python-side (not jittable): it reads strings.
  """
  height, width = len(layout), len(layout[0])
  if any(len(row) != width for row in layout):
    raise ValueError("maze rows must have equal length")
  grid = np.array([list(row) for row in layout])
  is_open = (grid != "#").reshape(-1)
  find = lambda c: int(np.flatnonzero(grid.reshape(-1) == c)[0])
  start, goal, trap = find("S"), find("G"), find("T")
  num_states = width * height
  next_state = np.zeros((num_states, len(ACTIONS)), np.int32)
  for s in range(num_states):
    x, y = s % width, s // width
    for a, (dx, dy) in enumerate(ACTIONS):
      nx, ny = x + dx, y + dy
      inside = 0 <= nx < width and 0 <= ny < height
      next_state[s, a] = ny * width + nx if inside and grid[ny, nx] != "#" else s
  terminal = next_state == goal
  reward = np.where(terminal, GOAL_REWARD, STEP_REWARD).astype(np.float32)
  return Maze(
    next_state=jnp.asarray(next_state),
    reward=jnp.asarray(reward),
    terminal=jnp.asarray(terminal),
    is_open=jnp.asarray(is_open),
    start=jnp.int32(start),
    goal=jnp.int32(goal),
    trap=jnp.int32(trap),
    width=width,
    height=height,
  )


def maze_mdp(maze: Maze) -> theory.FiniteMDP:
  """The maze as a finite MDP for exact value iteration; norms count open non-goal cells."""
  p = jax.nn.one_hot(maze.next_state, maze.num_states)
  terminal = jnp.zeros(maze.num_states, bool).at[maze.goal].set(True)
  return theory.FiniteMDP(p=p, r=maze.reward, terminal=terminal, mask=maze.is_open & ~terminal)


@dataclasses.dataclass(frozen=True)
class MazeConfig:
  """The maze study. Fields change shapes or loop lengths, so the whole config is static."""

  out: str = "runs/maze"
  """Directory for figures, CSVs and summary.json (the committed study is experiments/maze,
  written by experiments/maze/run.py)."""
  overwrite: bool = False
  """Allow replacing a study's outputs already in --out."""
  seeds: int = 10
  """Seeds per variant (the paper: 10)."""
  seed: int = 0
  """Base seed of the study's PRNG key."""
  steps: int = 300_000
  """Training steps per run in the comparison (Fig. 1b-e)."""
  eval_every: int = 1000
  """Evaluate the greedy policy every this many steps (and at step 0)."""
  eval_trials: int = 10
  """Greedy evaluation episodes per evaluation (the paper: 10); success = reaching the goal."""
  eval_max_steps: int = 20
  """Step cap of an evaluation episode (the shortest path is 9)."""
  max_episode_steps: int = 100
  """Step cap of a training episode: a truncation, which bootstraps."""
  stages: tuple[int, ...] = (10_000, 50_000, 100_000, 150_000, 200_000, 250_000)
  """Steps of the Base prior run at which its Q-table is taken as a TAP prior; multiples of
  eval_every."""
  alpha: float = 0.001
  """Q-learning step size. The paper gives none; 0.001 makes Base need ~10^5 steps, the scale of
  its prior stages (10k-250k). With a large step (0.1) Base converges within a few thousand steps
  and every stage's prior is already converged."""
  gamma: float = 0.9
  epsilon: float = 0.1
  """Epsilon-greedy exploration rate."""
  tau: float = 0.01
  """TAP-Self: Polyak rate of the target table, per step."""
  random_init_high: float = 5.0
  """Fig. 8 variants: tables drawn i.i.d. from U(0, random_init_high)."""

  @property
  def prior_steps(self) -> int:
    return max(self.stages)


QUICK = dataclasses.replace(
  MazeConfig(),
  seeds=3,
  alpha=0.01,
  steps=30_000,
  stages=(1_000, 5_000, 10_000, 15_000, 20_000, 25_000),
)
"""A seconds-long setting (notebook, smoke runs): step size x10, so every step count / 10."""


class RunSpec(NamedTuple):
  """What distinguishes one variant: arrays only, so variants can be vmapped.

  Phi(s) = phi[s] + self_weight * max_a q_target[s, a].
  """

  q_init: chex.Array  # [S, A] float32
  phi: chex.Array  # [S] float32; a fixed prior potential (zero for Base)
  self_weight: chex.Array  # [] float32; 1 for TAP-Self, else 0


@struct.dataclass
class QLearnState:
  """One run's state between steps."""

  q: chex.Array  # [S, A] float32
  q_target: chex.Array  # [S, A] float32; Polyak average of q (TAP-Self's potential)
  s: chex.Array  # [] int32; current cell
  t: chex.Array  # [] int32; steps into the current episode
  visits: chex.Array  # [S] int32; training-step visits per cell


class TrainOut(NamedTuple):
  success: chex.Array  # [num_evals] float32; at steps 0, eval_every, ..., steps
  visits: chex.Array  # [S] int32
  q_history: chex.Array  # [num_evals - 1, S, A] float32; q after each eval_every chunk


def tie_break_argmax(values: chex.Array, noise: chex.Array) -> chex.Array:
  """argmax over the last axis; among tied maxima the one with the largest ``noise`` (uniform
  on [0, 1)) wins, so ties break uniformly at random. values, noise [A] -> [] int32."""
  chex.assert_rank(values, 1)
  chex.assert_equal_shape([values, noise])
  return jnp.argmax(jnp.where(values == values.max(), noise, -1.0)).astype(jnp.int32)


def random_argmax(key: chex.PRNGKey, values: chex.Array) -> chex.Array:
  """``tie_break_argmax`` with fresh noise. values [A] -> [] int32."""
  return tie_break_argmax(values, jax.random.uniform(key, values.shape))


def potential(spec: RunSpec, q_target: chex.Array) -> chex.Array:
  """TAP's Phi(s) = max_a Q_prior(s, a) (Eq. 5 for a table): the fixed prior plus, for
  TAP-Self, the agent's own target table. [S, A] -> [S]."""
  return spec.phi + spec.self_weight * q_target.max(axis=-1)


def tap_shaping(
  phi: chex.Array, s_tm1: chex.Array, s_t: chex.Array, discount_t: chex.Array
) -> chex.Array:
  """The TAP shaping term, Eq. (6): ``discount_t * Phi(s_t) - Phi(s_tm1)``.

  ``discount_t = gamma * (1 - terminal_t)``: zero only when s_t is the goal. phi [S] -> [].
  """
  chex.assert_rank([phi, s_tm1, s_t, discount_t], [1, 0, 0, 0])
  return discount_t * phi[s_t] - phi[s_tm1]


def q_learning_step(
  config: MazeConfig, maze: Maze, spec: RunSpec, state: QLearnState, key: chex.PRNGKey
) -> QLearnState:
  """One epsilon-greedy environment step and one Q-learning update with the shaped reward."""
  # One draw per step (exploration coin, random action, tie-break noise): each random call
  # inlines a threefry kernel, and fewer of them compile much faster.
  u = jax.random.uniform(key, (2 + len(ACTIONS),))
  s_tm1 = state.s
  a_random = jnp.minimum(u[1] * len(ACTIONS), len(ACTIONS) - 1).astype(jnp.int32)
  a_greedy = tie_break_argmax(state.q[s_tm1], u[2:])
  a_tm1 = jnp.where(u[0] < config.epsilon, a_random, a_greedy)
  s_t = maze.next_state[s_tm1, a_tm1]
  terminal_t = maze.terminal[s_tm1, a_tm1]
  discount_t = config.gamma * (1.0 - terminal_t.astype(jnp.float32))
  r_t = maze.reward[s_tm1, a_tm1] + tap_shaping(
    potential(spec, state.q_target), s_tm1, s_t, discount_t
  )  # Eq. (7)
  target = jax.lax.stop_gradient(r_t + discount_t * state.q[s_t].max())
  q = state.q.at[s_tm1, a_tm1].add(config.alpha * (target - state.q[s_tm1, a_tm1]))
  t = state.t + 1
  reset = terminal_t | (t >= config.max_episode_steps)  # truncation only resets the cell
  return state.replace(
    q=q,
    q_target=optax.incremental_update(q, state.q_target, config.tau),
    s=jnp.where(reset, maze.start, s_t),
    t=jnp.where(reset, 0, t),
    visits=state.visits.at[s_tm1].add(1),
  )


def evaluate(config: MazeConfig, maze: Maze, q: chex.Array, key: chex.PRNGKey) -> chex.Array:
  """Success rate of the greedy policy (random tie-breaks) over ``eval_trials`` episodes from
  the start, each capped at ``eval_max_steps``. q [S, A] -> [] float32."""
  chex.assert_rank(q, 2)

  def episode(key):
    def step(carry, k):
      s, done = carry
      s_next = maze.next_state[s, random_argmax(k, q[s])]
      return (jnp.where(done, s, s_next), done | (s_next == maze.goal)), None

    (_, done), _ = jax.lax.scan(
      step, (maze.start, jnp.bool_(False)), jax.random.split(key, config.eval_max_steps)
    )
    return done

  return jax.vmap(episode)(jax.random.split(key, config.eval_trials)).mean(dtype=jnp.float32)


def train(config: MazeConfig, maze: Maze, spec: RunSpec, key: chex.PRNGKey, steps: int) -> TrainOut:
  """Q-learning (with the variant's shaping) for ``steps`` steps; the greedy policy is evaluated
  at step 0 and after every ``eval_every`` steps, from the tables recorded then (one vmapped
  evaluation after the training loop). One run; vmap at the call site."""
  chex.assert_shape(spec.q_init, (maze.num_states, len(ACTIONS)))
  chex.assert_shape(spec.phi, (maze.num_states,))
  if steps % config.eval_every:
    raise ValueError(f"steps {steps} must be a multiple of eval_every {config.eval_every}")
  num_chunks = steps // config.eval_every
  k_train, k_eval = jax.random.split(key)
  state = QLearnState(
    q=spec.q_init,
    q_target=spec.q_init,
    s=maze.start,
    t=jnp.int32(0),
    visits=jnp.zeros(maze.num_states, jnp.int32),
  )

  def chunk(state, key):
    state, _ = jax.lax.scan(
      lambda st, k: (q_learning_step(config, maze, spec, st, k), None),
      state,
      jax.random.split(key, config.eval_every),
    )
    return state, state.q

  state, q_history = jax.lax.scan(chunk, state, jax.random.split(k_train, num_chunks))
  tables = jnp.concatenate([spec.q_init[None], q_history])
  keys = jax.random.split(k_eval, num_chunks + 1)
  success = jax.vmap(lambda q, k: evaluate(config, maze, q, k))(tables, keys)
  return TrainOut(success=success, visits=state.visits, q_history=q_history)


def run_variants(
  config: MazeConfig, maze: Maze, specs: RunSpec, keys: chex.PRNGKey, steps: int
) -> TrainOut:
  """All variants x all seeds in one call: specs fields and keys have leading [V, N]."""
  chex.assert_rank(keys, 3)
  one = lambda spec, key: train(config, maze, spec, key, steps)
  return jax.vmap(jax.vmap(one))(specs, keys)


run_variants_jit = jax.jit(run_variants, static_argnums=(0, 4))


def base_spec(maze: Maze, num: int) -> RunSpec:
  """[num] copies of the Base variant."""
  s, a = maze.num_states, len(ACTIONS)
  return RunSpec(jnp.zeros((num, s, a)), jnp.zeros((num, s)), jnp.zeros((num,)))


def train_priors(config: MazeConfig, maze: Maze, key: chex.PRNGKey) -> tuple[chex.Array, Any]:
  """Base Q-learning for ``prior_steps``; returns its Q-tables at ``stages``, [N, K, S, A], and
  the run's TrainOut (leading [1, N])."""
  for k in config.stages:
    if k % config.eval_every:
      raise ValueError(f"stage {k} must be a multiple of eval_every {config.eval_every}")
  specs = jax.tree.map(lambda x: x[None], base_spec(maze, config.seeds))
  keys = jax.random.split(key, config.seeds)[None]
  out = run_variants_jit(config, maze, specs, keys, config.prior_steps)
  idx = np.array([k // config.eval_every - 1 for k in config.stages])
  return out.q_history[0][:, idx], out


def variant_names(config: MazeConfig) -> list[str]:
  stages = [f"TAP-{k // 1000}k" if k % 1000 == 0 else f"TAP-{k}" for k in config.stages]
  return ["Base", *stages, "TAP-Self", "Base-rand5", "TAP-rand5"]


def build_specs(config: MazeConfig, maze: Maze, priors: chex.Array, key: chex.PRNGKey) -> RunSpec:
  """The comparison's variants (``variant_names`` order) as RunSpec fields with [V, N]."""
  n, num_stages = config.seeds, len(config.stages)
  s, a = maze.num_states, len(ACTIONS)
  chex.assert_shape(priors, (n, num_stages, s, a))
  k_init, k_prior = jax.random.split(key)
  high = config.random_init_high
  zeros_q, zeros_phi = jnp.zeros((n, s, a)), jnp.zeros((n, s))
  rand_q = jax.random.uniform(k_init, (n, s, a), maxval=high)
  rand_prior_phi = jax.random.uniform(k_prior, (n, s, a), maxval=high).max(-1)
  stage_phi = priors.max(-1)  # [N, K, S]: Eq. (5), Phi(s) = max_a Q_prior(s, a)
  rows = [(zeros_q, zeros_phi, 0.0)]  # Base
  rows += [(zeros_q, stage_phi[:, k], 0.0) for k in range(num_stages)]  # TAP-<stage>
  rows += [(zeros_q, zeros_phi, 1.0)]  # TAP-Self
  rows += [(rand_q, zeros_phi, 0.0), (zeros_q, rand_prior_phi, 0.0)]  # Base-rand5, TAP-rand5
  q_init, phi, self_weight = zip(*rows, strict=True)
  return RunSpec(
    q_init=jnp.stack(q_init),
    phi=jnp.stack(phi),
    self_weight=jnp.stack([jnp.full((n,), w, jnp.float32) for w in self_weight]),
  )


class StudyResult(NamedTuple):
  config: MazeConfig
  maze: Maze
  names: list[str]
  eval_steps: np.ndarray  # [E]
  success: np.ndarray  # [V, N, E]
  visits: np.ndarray  # [V, N, S]
  priors: np.ndarray  # [N, K, S, A]
  prior_success: np.ndarray  # [N, E_prior]
  q_star: np.ndarray  # [S, A]; exact, by value iteration on the maze MDP
  wall_s: dict[str, float]


def run_study(config: MazeConfig, maze: Maze | None = None) -> StudyResult:
  """Trains the priors, then every variant; Python-side driver (not jittable)."""
  maze = make_maze() if maze is None else maze
  k_prior, k_specs, k_runs = jax.random.split(jax.random.PRNGKey(config.seed), 3)
  t0 = time.perf_counter()
  priors, prior_out = train_priors(config, maze, k_prior)
  priors = jax.block_until_ready(priors)
  t1 = time.perf_counter()
  specs = build_specs(config, maze, priors, k_specs)
  names = variant_names(config)
  keys = jax.random.split(k_runs, len(names) * config.seeds).reshape(len(names), config.seeds, -1)
  out = jax.block_until_ready(run_variants_jit(config, maze, specs, keys, config.steps))
  t2 = time.perf_counter()
  q_star = theory.solve_q_star(maze_mdp(maze), config.gamma)
  return StudyResult(
    config=config,
    maze=maze,
    names=names,
    eval_steps=np.arange(config.steps // config.eval_every + 1) * config.eval_every,
    success=np.asarray(out.success),
    visits=np.asarray(out.visits),
    priors=np.asarray(priors),
    prior_success=np.asarray(prior_out.success[0]),
    q_star=np.asarray(q_star),
    wall_s={"priors": t1 - t0, "variants": t2 - t1},
  )


# --------------------------------------------------------------------------- analysis, figures


def visit_percent(result: StudyResult, name: str) -> np.ndarray:
  """Percent of all training steps (pooled over seeds) spent in each cell, [height, width]."""
  maze = result.maze
  v = result.visits[result.names.index(name)].sum(0).astype(float)
  return (100.0 * v / v.sum()).reshape(maze.height, maze.width)


def steps_to_success(result: StudyResult, threshold: float = 1.0) -> dict[str, int | None]:
  """First evaluation step at which the seed-mean success rate reaches ``threshold``."""
  mean = result.success.mean(1)
  out = {}
  for name, m in zip(result.names, mean, strict=True):
    hit = np.flatnonzero(m >= threshold)
    out[name] = int(result.eval_steps[hit[0]]) if hit.size else None
  return out


def claims(result: StudyResult) -> dict[str, Any]:
  """The paper's qualitative maze claims, each with its numbers and whether it held here."""
  maze = result.maze
  c = result.config
  stage_names = result.names[1 : 1 + len(c.stages)]
  mean = result.success.mean(1)  # [V, E]
  # Step 0 is before any update: every zero-initialised table is then the same random walk.
  auc = {n: float(m[1:].mean()) for n, m in zip(result.names, mean, strict=True)}
  first_eval = {n: float(m[1]) for n, m in zip(result.names, mean, strict=True)}
  to_one = steps_to_success(result, 1.0)
  to_09 = steps_to_success(result, 0.9)
  stage_auc = [auc[n] for n in stage_names]
  pairs = list(itertools.pairwise(stage_auc))
  weakly_increasing = all(a <= b + 0.01 for a, b in pairs)
  never = c.steps + c.eval_every  # "never reached" sorts after every step
  reach = [never if to_09[n] is None else to_09[n] for n in stage_names]
  tx, ty = maze.cell(int(maze.trap))
  trap = {n: float(visit_percent(result, n)[ty, tx]) for n in result.names}
  visits = result.visits.astype(float)
  trap_seed = 100.0 * visits[..., int(maze.trap)] / visits.sum(-1)  # [V, N]
  per_seed = lambda n: trap_seed[result.names.index(n)]
  high = {
    n: float(sum(visit_percent(result, n)[y, x] for x, y in HIGH_VALUE_CELLS)) for n in result.names
  }
  v_star = result.q_star.max(-1)
  is_open = np.asarray(maze.is_open) & (np.arange(maze.num_states) != int(maze.goal))
  prior_err = {
    n: float(np.abs(result.priors[:, i].max(-1) - v_star)[:, is_open].max(1).mean())
    for i, n in enumerate(stage_names)
  }
  first, last = stage_names[0], stage_names[-1]
  return {
    "later_prior_learns_faster": {
      "held": bool(weakly_increasing and stage_auc[-1] > stage_auc[0]),
      "strictly_increasing": bool(all(a < b for a, b in pairs)),
      "steps_to_0.9_non_increasing": bool(all(a >= b for a, b in itertools.pairwise(reach))),
      "mean_success_over_run": auc,
      "steps_to_mean_success_0.9": to_09,
      "steps_to_mean_success_1": to_one,
      "prior_error_sup_norm_|Vprior-V*|": prior_err,
      "rule": "mean success over the run (evaluations after step 0) never decreases from one"
      " prior stage to the next (ties within 0.01 allowed, as when both priors are already"
      " converged) and the last stage's exceeds the first's",
    },
    "last_prior_success_1_at_once": {
      "held": bool(first_eval[last] == 1.0),
      "variant": last,
      "success_at_first_eval": first_eval[last],
      "first_eval_step": int(result.eval_steps[1]),
      "success_at_step_0": float(mean[result.names.index(last), 0]),
      "steps_to_mean_success_1": to_one[last],
      "rule": "seed-mean success is 1 at the first evaluation after training starts",
    },
    "better_prior_fewer_trap_visits": {
      "held": bool(trap["Base"] > trap[first] > trap[last]),
      "trap_visit_percent": trap,
      "high_value_cells_visit_percent": high,
      "high_value_more_visited": bool(high["Base"] < high[first] < high[last]),
      "trap_visit_percent_per_seed": {n: per_seed(n).round(3).tolist() for n in result.names},
      f"seeds_with_Base_gt_{first}": int((per_seed("Base") > per_seed(first)).sum()),
      f"seeds_with_{first}_gt_{last}": int((per_seed(first) > per_seed(last)).sum()),
      "rule": f"trap-cell visit percent (pooled over seeds): Base > {first} > {last}",
    },
  }


def prior_theorem2(result: StudyResult, eps: float = 0.1) -> dict[str, Any]:
  """Theorem 2 on the maze MDP with each stage's prior as Phi: exact value-iteration counts to
  reach ``eps`` and the bounds, as seed means (the theorem's 0 < Phi <= Q* does not hold here:
  maze values are negative far from the goal)."""
  maze = result.maze
  mdp = maze_mdp(maze)
  gamma = result.config.gamma
  q_star = jnp.asarray(result.q_star)
  count = jax.jit(jax.vmap(lambda phi: theory.iterations_to_eps(mdp, gamma, eps, q_star, phi)))
  norm = jax.vmap(lambda phi: theory.sup_norm(mdp, phi[:, None] - q_star))
  q_norm = float(theory.sup_norm(mdp, q_star))
  out = {
    "eps": eps,
    "Base": {
      "iterations": int(theory.iterations_to_eps(mdp, gamma, eps, q_star)),
      "bound": theory.theorem2_bound(eps, q_norm, gamma),
      "norm_|Q0-Q*|": q_norm,
    },
  }
  stage_names = result.names[1 : 1 + len(result.config.stages)]
  for i, name in enumerate(stage_names):
    phi = jnp.asarray(result.priors[:, i].max(-1))
    norms = np.asarray(norm(phi))
    out[name] = {
      "iterations": float(np.asarray(count(phi)).mean()),
      "bound": float(np.mean([theory.theorem2_bound(eps, float(x), gamma) for x in norms])),
      "norm_|Phi-Q*|": float(norms.mean()),
    }
  return out


def draw_maze(ax, maze: Maze, values: np.ndarray | None = None, title: str = "") -> None:
  """Fig. 1a (no values) or a heat map of ``values`` [height, width] over the open cells."""
  import matplotlib
  from matplotlib.colors import ListedColormap

  grid = np.asarray(maze.is_open).reshape(maze.height, maze.width)
  if values is None:
    codes = np.where(grid, 0, 1)
    codes.flat[int(maze.start)], codes.flat[int(maze.goal)] = 2, 3
    cmap = ListedColormap(["white", "black", "tab:blue", "tab:red"])
    ax.imshow(codes, cmap=cmap, vmin=0, vmax=3)
    tx, ty = maze.cell(int(maze.trap))
    ax.text(tx, ty, "trap", ha="center", va="center", fontsize=8)
    for x, y in HIGH_VALUE_CELLS:
      ax.text(x, y, "*", ha="center", va="center", color="tab:orange", fontsize=14)
  else:
    masked = np.ma.masked_where(~grid, values)
    cmap = matplotlib.colormaps["viridis"].with_extremes(bad="black")
    ax.imshow(masked, cmap=cmap, vmin=0.0, vmax=max(float(values.max()), 1e-9))
    for y in range(maze.height):
      for x in range(maze.width):
        if (x, y) == maze.cell(int(maze.goal)):
          ax.text(x, y, "G", ha="center", va="center", fontsize=9, color="white")
        elif grid[y, x]:
          v = float(values[y, x])
          colour = "black" if v > 0.6 * values.max() else "white"
          ax.text(x, y, f"{v:.1f}", ha="center", va="center", fontsize=8, color=colour)
  ax.set_xticks(range(maze.width))
  ax.set_yticks(range(maze.height))
  ax.set_xlabel("x")
  ax.set_ylabel("y")
  ax.set_title(title, fontsize=9)


OUTPUT_FILES = (
  "fig1_maze.png",
  "fig1b_success.png",
  "fig8_random_init.png",
  "success.csv",
  "visits.csv",
  "summary.json",
)
"""What ``write_outputs`` writes into the study's directory."""


def write_outputs(result: StudyResult, out: Path) -> dict[str, Any]:
  """Writes fig1_maze.png (a-e), fig1b_success.png, fig8_random_init.png, success.csv,
  visits.csv and summary.json into ``out``; returns the summary. The figures are bare
  ``matplotlib.figure.Figure``s, not pyplot's: the caller's backend and open figures (a notebook's
  inline plots) are left as they were."""
  from matplotlib.figure import Figure

  out.mkdir(parents=True, exist_ok=True)
  maze = result.maze
  c = result.config
  mean = result.success.mean(1)
  sem = result.success.std(1) / np.sqrt(max(c.seeds, 1))
  stage_names = result.names[: 1 + len(c.stages)]

  def curves(ax, names):
    for name in names:
      i = result.names.index(name)
      ax.plot(result.eval_steps, mean[i], label=name)
      ax.fill_between(result.eval_steps, mean[i] - sem[i], mean[i] + sem[i], alpha=0.2)
    ax.set_xlabel("training steps")
    ax.set_ylabel(f"success rate ({c.eval_trials} eval trials)")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)

  heat = ["Base", result.names[1], result.names[len(c.stages)]]
  fig = Figure(figsize=(20, 3.6))
  axes = fig.subplots(1, 5, gridspec_kw={"width_ratios": [1, 1.6, 1, 1, 1]})
  draw_maze(axes[0], maze, title="a) maze (blue start, red goal)")
  curves(axes[1], stage_names)
  axes[1].set_title(f"b) success, mean of {c.seeds} seeds (band: s.e.m.)", fontsize=9)
  for ax, name, letter in zip(axes[2:], heat, "cde", strict=True):
    draw_maze(ax, maze, visit_percent(result, name), title=f"{letter}) % visits: {name}")
  fig.tight_layout()
  fig.savefig(out / "fig1_maze.png", dpi=120)

  fig = Figure(figsize=(7, 4))
  ax = fig.subplots()
  curves(ax, stage_names)
  ax.set_title("Fig. 1b: Q-learning with TAP priors from stages of a Base run")
  fig.tight_layout()
  fig.savefig(out / "fig1b_success.png", dpi=120)

  fig = Figure(figsize=(7, 4))
  ax = fig.subplots()
  curves(ax, ["Base", "Base-rand5", "TAP-rand5", "TAP-Self", result.names[len(c.stages)]])
  ax.set_title("Fig. 8 readings: random U(0,5) tables; TAP-Self")
  fig.tight_layout()
  fig.savefig(out / "fig8_random_init.png", dpi=120)

  with open(out / "success.csv", "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(["variant", "step", "mean_success", *[f"seed{i}" for i in range(c.seeds)]])
    for i, name in enumerate(result.names):
      for j, step in enumerate(result.eval_steps):
        w.writerow([name, int(step), f"{mean[i, j]:.4f}", *result.success[i, :, j].tolist()])
  with open(out / "visits.csv", "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(["variant", "x", "y", "visit_percent"])
    for name in result.names:
      pct = visit_percent(result, name)
      for s in range(maze.num_states):
        x, y = maze.cell(s)
        if bool(maze.is_open[s]):
          w.writerow([name, x, y, f"{pct[y, x]:.3f}"])
  summary = {
    "config": dataclasses.asdict(c),
    "wall_s": result.wall_s,
    "claims": claims(result),
    "theorem2_on_maze": prior_theorem2(result),
  }
  (out / "summary.json").write_text(json.dumps(summary, indent=2))
  return summary


def maze_main(argv: list[str]) -> None:
  """``tapjax maze [--quick] [--out DIR] [--seeds N] [--steps N] ...``: runs the study and
  writes its figures, CSVs and summary.json. ``--quick`` starts from the QUICK preset; other
  flags override it."""
  import tyro

  quick = "--quick" in argv
  argv = [a for a in argv if a != "--quick"]
  config = tyro.cli(
    MazeConfig,
    args=argv,
    default=QUICK if quick else MazeConfig(),
    prog="tapjax maze",
    description="Tabular maze study of TAP (paper Fig. 1 and Fig. 8). --quick: small preset.",
  )
  existing = sorted(f for f in OUTPUT_FILES if (check_out_dir(config.out) / f).exists())
  if existing and not config.overwrite:
    raise TapjaxError(
      f"--out {config.out} already holds a maze study ({', '.join(existing)}); pass "
      "--overwrite to replace it, or another --out"
    )
  t0 = time.perf_counter()
  result = run_study(config)
  summary = write_outputs(result, Path(config.out))
  held = {k: v["held"] for k, v in summary["claims"].items()}
  print(
    f"maze study: {time.perf_counter() - t0:.1f} s; claims held: {held}; outputs in {config.out}"
  )


if __name__ == "__main__":
  maze_main(sys.argv[1:])
