"""One typed, frozen run configuration; the CLI is generated from it (tyro).

Plain data: the names it offers come from ``tapjax.choices`` and ``tapjax.tasks``, which import
no implementation, and ``check_fields`` checks its fields alone. The whole check of a run (task,
agent, shaping method, sweep) is ``tapjax.validation.validate``, beside what each part checks.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Annotated, Any

import tyro

from tapjax import rundir
from tapjax.choices import (
  ALGOS,
  DEFAULT_POLICY_FREQ,
  HURL_HEURISTICS,
  MATMUL_DTYPES,
  SHAPINGS,
  TAP_CRITICS,
)
from tapjax.errors import TapjaxError
from tapjax.tasks import PLAYGROUND_PREFIX, TASKS, task_spec

CONFIG_FORMAT = 2
"""config.json's ``format``: 2 from tapjax's own Control Suite on, where a bare task name means
its task; 1 (no ``format`` key) before it, when a bare name meant Playground's port, which
``TrainConfig.from_dict`` reads as ``playground/<task>`` so that a saved run keeps its task."""


def _choices(names) -> Any:
  """A tyro marker showing ``{a,b,...}`` as the flag's metavar. The value stays a plain ``str``
  checked by ``validate``, so that a bad value is tapjax's one-line error (and library users get
  the same check)."""
  return tyro.conf.arg(metavar="{" + ",".join(names) + "}")


def traced(default: float) -> Any:
  """A field that may differ between the members of one run (``--sweep``): every program reads
  it as one member's traced scalar (``hp``: agents in ``Agent.update`` and ``explore``, shaping
  methods in ``ShapingInput.hp``), never from the config. Every other field is static: it fixes
  the program's shapes or branches and is read from the config when the program is built."""
  return dataclasses.field(default=default, metadata={"traced": True})


@dataclasses.dataclass(frozen=True)
class TrainConfig:
  """A tapjax training run. Defaults are the TAP paper's TD3 settings (Table 1)."""

  task: Annotated[
    str,
    tyro.conf.arg(
      metavar="TASK", help=f"Task name (`tapjax tasks` lists sizes): {', '.join(sorted(TASKS))}."
    ),
  ] = "cartpole_balance"
  algo: Annotated[str, _choices(ALGOS)] = "td3"
  """Base algorithm: td3 (paper Table 1), d4pg (Table 2: categorical critic) or sac (soft
  actor-critic with automatic temperature, not in the paper: tapjax.agents.sac)."""
  shaping: Annotated[str, _choices(SHAPINGS)] = "tap-self"
  """Shaping method: base (none), tap-self (live target networks as potential), tap-same or
  tap-cross (frozen target networks of the --prior run, same task / another task), hurl
  (the HuRL baseline, its heuristic from the --prior run: see --hurl-heuristic) or dpbrs (the
  DPBRS baseline: the episode's return so far, scaled by the range of completed returns)."""
  seeds: int = 1
  """Number of seeds trained together in one process (vmapped)."""
  seed: int = 0
  """First seed; the run trains seeds seed .. seed+seeds-1."""
  sweep: Annotated[tuple[str, ...], tyro.conf.UseAppendAction] = ()
  """NAME=V1,V2,...: train every value of a hyperparameter in this one process (repeat the
  flag for a grid: the product; each point trains all --seeds). Sweepable: actor_lr,
  critic_lr, gamma, tau, expl_noise, policy_noise, noise_clip, shaping_scale, hurl_lambda0.
  Point g's outputs go to RUN_DIR/NAME=V,... (a run directory of its own)."""
  devices: int = 0
  """Shard the members (grid points x seeds) over this many local devices; 0: all local
  devices, or the most of them that divides the member count. Resumes may change it; results
  change only by XLA:CPU's rounding at another batch size per device (README: Sweeps)."""
  steps: int = 100_000
  """Environment steps per seed."""
  eval_every: int = 10_000
  """Evaluate every this many environment steps (and at step 0)."""
  eval_episodes: int = 5
  """Deterministic-policy evaluation episodes, on environment seeds seed+100."""
  start_steps: int = 8000
  """Uniformly random actions (and no updates) for this many initial steps."""
  chunk_steps: int = 1000
  """Steps run per jitted call (lax.scan); must divide steps, start_steps and eval_every."""
  episode_length: int = 0
  """Time limit of an episode; reaching it is a truncation, not a terminal state. 0: the task's
  own (1000 for the Control Suite, Meta-World's 500)."""
  batch_size: int = 256
  buffer_size: int = 1_000_000
  """Replay capacity per seed (allocated: min(buffer_size, steps), which holds the same data)."""
  gamma: float = traced(0.99)
  tau: float = traced(0.005)
  """Polyak rate of the target networks."""
  actor_lr: float = traced(1e-3)
  critic_lr: float = traced(1e-3)
  hidden: tuple[int, ...] = (256, 256)
  """Hidden layer widths of actor and critic."""
  matmul_dtype: Annotated[str, _choices(MATMUL_DTYPES)] = "float32"
  """Input dtype of every network matmul: float32, or bfloat16 (inputs rounded to bfloat16,
  accumulated and returned in float32; params, optimiser, targets, losses and the replay stay
  float32). Fast on CPUs with AMX-BF16 or AVX512-BF16 and on GPUs/TPUs."""
  expl_noise: float = traced(0.1)
  """Std of the Gaussian exploration noise added to actions."""
  policy_noise: float = traced(0.2)
  """Std of the target policy smoothing noise."""
  noise_clip: float = traced(0.5)
  policy_freq: int = 0
  """Actor and target updates every this many critic updates; 0: the algo's own (TD3 2, D4PG 1)."""
  shaping_scale: float = traced(1.0)
  """PBRS methods (tap-self, tap-same, tap-cross, dpbrs): the shaping term times this scale eta
  (BSRS's eta; 1: the paper's TAP; 0: Base's targets); no effect on base, refused for hurl."""
  tap_critic: Annotated[str, _choices(TAP_CRITICS)] = "min"
  """Target critic in TAP's potential: min (of the twins, as TD3's own target) or q1."""
  v_min: float | None = None
  """D4PG: lowest atom of the return support; None: -v_max (shaped values Q - Phi reach
  -max|Q|)."""
  v_max: float | None = None
  """D4PG: highest atom of the return support; None: the task's largest value, its largest
  reward / (1 - gamma) (DMC 100, Meta-World 1000; times the episode length if gamma is 1)."""
  num_atoms: int = 51
  """D4PG: number of evenly spaced atoms of the categorical critic (paper Table 2: 51)."""
  n_step: int = 1
  """n-step returns (TD3, D4PG; paper: 1); a window ends early at a time limit or terminal."""
  prior: str | None = None
  """tap-same/tap-cross/hurl: run directory whose saved target networks are the frozen
  potential (hurl: the snapshots its heuristic is fit on, or that heuristic)."""
  prior_step: int = 0
  """Which saved step of the --prior run to use (0: its latest)."""
  prior_seed: int = -1
  """Prior seed index for every target seed; -1: target seed i uses prior seed (i+1) mod N."""
  hurl_lambda0: float = traced(0.7)
  """hurl: initial mixing coefficient lam0 (paper's 'regularization factor' 0.7); lam anneals
  to 1, where HuRL is the base algorithm."""
  hurl_ls_rate: float = 1.0
  """hurl: lam reaches 1 after this fraction of the training epochs (HuRL's ls_rate)."""
  hurl_heuristic: Annotated[str, _choices(HURL_HEURISTICS)] = "mc"
  """hurl: h is a value net fit to Monte-Carlo returns of the prior's saved snapshots (mc, the
  paper's HuRL-MC) or the prior's own critic value V_prior (critic)."""
  hurl_mc_episodes: int = 2
  """hurl mc: episodes rolled out on the target task by each saved snapshot of the prior."""
  hurl_mc_fit_steps: int = 2000
  """hurl mc: Adam steps (batch --batch-size, rate --critic-lr) of the value regression."""
  potential_every: int = 0
  """Save the target networks (a prior for later runs) every this many steps (0: only at the
  end); saves go to RUN_DIR/potentials/STEP and are all kept (about 1 MB per seed)."""
  out: str | None = None
  """Run directory for config, CSVs, checkpoints and plot. `tapjax train` without it writes a
  new runs/TASK-ALGO-SHAPING-YYYYmmdd-HHMMSS; the library (``tapjax.train.run``) writes
  nothing."""
  overwrite: bool = False
  """Allow writing into an existing --out directory (its contents are replaced)."""
  checkpoint_every: int = 0
  """Checkpoint the full train state every this many steps (0: only at the end)."""
  compact_replay: bool = True
  """Store each observation once in the replay buffer (365 instead of 628 bytes per transition
  at humanoid sizes; samples are bit-identical). Runs saved before this field existed hold the
  two-array layout and resume with it."""
  checkpoint_buffers: bool = True
  """Include the replay buffers in checkpoints (they dominate its size: 37 B per transition at
  cartpole sizes, 365 B at humanoid's, i.e. 0.34 GiB per seed at 1e6); without them a resume
  needs --resume-without-buffers and loses the stored transitions."""
  keep_checkpoints: int = 2
  """How many recent checkpoints to keep."""
  progress: bool = True
  """Show a progress bar (steps/s, last evaluation, critic loss and mean Q)."""
  tensorboard: bool = True
  """With --out: write TensorBoard event files to RUN_DIR/tensorboard (a sweep: one per point),
  the mean over seeds of every metrics.csv column and the evaluation return's mean, min and
  max; watch with `tensorboard --logdir RUN_DIR`. The CSVs stay the record."""
  extended_from: Annotated[tuple[int, ...], tyro.conf.Suppress] = ()
  """The --steps this run had before each `tapjax train --resume RUN_DIR --steps N` extended
  it, oldest first (empty: the budget it was started with). Written by tapjax, not a flag;
  ``steps`` is the run's budget now (``tapjax.train``: what an extension keeps)."""

  @classmethod
  def traced_fields(cls) -> tuple[str, ...]:
    """The fields marked ``traced`` (``tapjax.sweep.SWEEPABLE``), in definition order."""
    return tuple(f.name for f in dataclasses.fields(cls) if f.metadata.get("traced"))

  @property
  def capacity(self) -> int:
    return min(self.buffer_size, self.steps)

  def to_json(self) -> str:
    return json.dumps({"format": CONFIG_FORMAT, **dataclasses.asdict(self)}, indent=2)

  @classmethod
  def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
    data = read_saved(data)
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - fields
    if unknown:
      raise TapjaxError(f"unknown config fields {sorted(unknown)}; valid: {sorted(fields)}")
    if "compact_replay" not in data:  # saved before the compact layout: two-array buffers
      data = {**data, "compact_replay": False}
    for name in ("hidden", "sweep", "extended_from"):
      if name in data:
        data = {**data, name: tuple(data[name])}
    return cls(**data)


def read_config(run_dir: Path, label: str) -> TrainConfig:
  """The config (unresolved) that ``run_dir``'s config.json holds, or a one-line
  ``TapjaxError`` beginning with ``label`` (``--resume D``, ``--prior D``, ``D``) that names
  the file and what it should be."""
  path = Path(run_dir) / rundir.CONFIG
  if not path.is_file():
    raise TapjaxError(f"{label}: no config.json there (not a tapjax run directory)")
  try:
    data = json.loads(path.read_text())
    if not isinstance(data, dict):
      raise TypeError(f"it holds a JSON {type(data).__name__}")
    return TrainConfig.from_dict(data)
  except (ValueError, TypeError) as e:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
    if isinstance(e, TapjaxError):  # unknown fields: already says what is valid
      raise TapjaxError(f"{label}: {path}: {e}") from e
    raise TapjaxError(
      f"{label}: {path} is unreadable ({e}); it should be the JSON object of TrainConfig's "
      "fields that tapjax train writes"
    ) from e


def read_saved(data: dict[str, Any]) -> dict[str, Any]:
  """A saved config.json's fields as this version means them: without its ``format`` key, and
  a task saved in format 1 under a bare name of a Playground port renamed ``playground/<task>``
  (``CONFIG_FORMAT``). Other fields unchanged."""
  data = dict(data)
  if data.pop("format", 1) < 2 and PLAYGROUND_PREFIX + str(data.get("task")) in TASKS:
    data["task"] = PLAYGROUND_PREFIX + data["task"]
  return data


def resolve(config: TrainConfig) -> TrainConfig:
  """Fills the fields whose default depends on the algorithm (``policy_freq=0``) or the task
  (``episode_length=0``, ``v_max=None`` and ``v_min=None``; an unknown task is a one-line error
  here). Called once, where a config enters (``run``, the CLI, ``bench``); ``make_trainer``
  takes the result."""
  fills = {}
  if config.policy_freq == 0 and config.algo in DEFAULT_POLICY_FREQ:
    fills["policy_freq"] = DEFAULT_POLICY_FREQ[config.algo]
  if config.episode_length == 0:
    fills["episode_length"] = task_spec(config.task).episode_length
  if config.v_max is None:
    fills["v_max"] = value_bound(
      config.task, config.gamma, fills.get("episode_length", config.episode_length)
    )
  if config.v_min is None:
    fills["v_min"] = -fills.get("v_max", config.v_max)
  return dataclasses.replace(config, **fills) if fills else config


def value_bound(task: str, gamma: float, episode_length: int | None = None) -> float:
  """The largest discounted value on ``task``: its largest reward / (1 - gamma), rounded to 6
  decimals (DMC's 1/(1 - 0.99) is 100.0, not 99.99999999999991); for gamma 1, the largest
  reward times ``episode_length`` (default: the task's). A time limit truncates, so values
  bootstrap past it and the infinite-horizon bound is the one a critic's targets obey."""
  spec = task_spec(task)
  if gamma < 1.0:
    return round(spec.max_reward / (1.0 - gamma), 6)
  return spec.max_reward * (episode_length or spec.episode_length)


def check_resolved(config: TrainConfig) -> None:
  """Refuses a config that still holds a default to fill (``resolve`` was not called)."""
  unset = (
    ("policy_freq", 0, "the algo's default"),
    ("episode_length", 0, "the task's"),
    ("v_min", None, "-v_max"),
    ("v_max", None, "the task's value bound"),
  )
  for name, value, means in unset:
    if getattr(config, name) == value:
      raise TapjaxError(
        f"this config is not resolved ({name}={value} means {means}): pass "
        "tapjax.config.resolve(config)"
      )


def check_fields(config: TrainConfig) -> None:
  """Raises a one-line ``TapjaxError`` naming the bad field and what is valid, for the checks
  that need nothing but the config; ``tapjax.validation.validate`` adds the task's, the agent's,
  the shaping method's and the sweep's."""
  if config.algo not in ALGOS:
    raise TapjaxError(f"unknown algo {config.algo!r}; valid: {', '.join(ALGOS)}")
  if config.shaping not in SHAPINGS:
    raise TapjaxError(f"unknown shaping {config.shaping!r}; valid: {', '.join(SHAPINGS)}")
  check_resolved(config)
  if config.prior_seed < -1:
    raise TapjaxError(f"--prior-seed must be -1 or a seed index >= 0, got {config.prior_seed}")
  positive = (
    "seeds",
    "steps",
    "eval_every",
    "eval_episodes",
    "chunk_steps",
    "episode_length",
    "batch_size",
    "buffer_size",
    "policy_freq",
    "keep_checkpoints",
  )
  for name in positive:
    value = getattr(config, name)
    if not isinstance(value, int) or value <= 0:
      raise TapjaxError(f"--{name.replace('_', '-')} must be a positive integer, got {value!r}")
  for name in (
    "start_steps",
    "checkpoint_every",
    "seed",
    "prior_step",
    "potential_every",
    "devices",
  ):
    if getattr(config, name) < 0:
      raise TapjaxError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(config, name)}")
  if config.steps <= config.start_steps:
    raise TapjaxError(
      f"--steps {config.steps} must exceed --start-steps {config.start_steps}: the first "
      "--start-steps steps take random actions and make no update, so this run would learn "
      "nothing; lower --start-steps or raise --steps"
    )
  if config.batch_size > config.buffer_size:
    raise TapjaxError(
      f"--batch-size {config.batch_size} is larger than --buffer-size {config.buffer_size}; "
      "the batch must fit in the buffer"
    )
  if not 0.0 < config.gamma <= 1.0:
    raise TapjaxError(f"--gamma must be in (0, 1], got {config.gamma}")
  if not 0.0 < config.tau <= 1.0:
    raise TapjaxError(f"--tau must be in (0, 1], got {config.tau}")
  for name in ("actor_lr", "critic_lr"):
    if not getattr(config, name) > 0.0:
      raise TapjaxError(f"--{name.replace('_', '-')} must be > 0, got {getattr(config, name)}")
  for name in ("expl_noise", "policy_noise", "noise_clip"):
    if getattr(config, name) < 0.0:
      raise TapjaxError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(config, name)}")
  if not config.hidden or any(w <= 0 for w in config.hidden):
    raise TapjaxError(f"--hidden must be positive layer widths, got {config.hidden}")
  if config.matmul_dtype not in MATMUL_DTYPES:
    raise TapjaxError(
      f"--matmul-dtype must be one of {', '.join(MATMUL_DTYPES)}, got {config.matmul_dtype!r}"
    )
  if config.tap_critic not in TAP_CRITICS:
    raise TapjaxError(f"--tap-critic must be 'min' or 'q1', got {config.tap_critic!r}")
  if not isinstance(config.num_atoms, int) or config.num_atoms < 2:
    raise TapjaxError(f"--num-atoms must be an integer >= 2, got {config.num_atoms!r}")
  if not config.v_min < config.v_max:
    raise TapjaxError(f"--v-min {config.v_min} must be below --v-max {config.v_max}")
  if not isinstance(config.n_step, int) or config.n_step <= 0:
    raise TapjaxError(f"--n-step must be a positive integer, got {config.n_step!r}")
  if config.n_step > config.capacity:
    raise TapjaxError(
      f"--n-step {config.n_step} must not exceed the replay capacity min(--buffer-size, "
      f"--steps) = {config.capacity}"
    )
  k = config.chunk_steps
  if k > config.capacity:
    raise TapjaxError(
      f"--chunk-steps {k} must not exceed the replay capacity min(--buffer-size, --steps) = "
      f"{config.capacity}"
    )
  for name in ("steps", "start_steps", "eval_every", "checkpoint_every", "potential_every"):
    if getattr(config, name) % k:
      raise TapjaxError(
        f"--{name.replace('_', '-')} {getattr(config, name)} must be a multiple of "
        f"--chunk-steps {k}"
      )
