"""The training driver: ``run`` trains a config's seeds in one process and writes its run
directory (config, CSVs, checkpoints, potentials, plot, summary), with signals and resume.

The pure functions it drives (``make_trainer``, ``compile_trainer``, ``advance``, ...) live in
``tapjax.trainer`` and are re-exported here.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np

from tapjax import replay as replay_lib
from tapjax import rundir, shaping, sweep
from tapjax.config import TrainConfig, read_config, resolve
from tapjax.errors import Interrupted, TapjaxError, check_out_dir
from tapjax.plan import make_plan
from tapjax.shaping.priors import save_potential
from tapjax.trainer import (
  CompiledTrainer,
  Trainer,
  TrainState,
  advance,
  all_finite,
  compile_trainer,
  make_trainer,
  precompile,
  release_freed_memory,
)
from tapjax.validation import validate

__all__ = [
  "CompiledTrainer",
  "Logger",
  "RunResult",
  "TrainState",
  "Trainer",
  "advance",
  "all_finite",
  "compile_trainer",
  "make_trainer",
  "precompile",
  "release_freed_memory",
  "run",
]


class RunResult(NamedTuple):
  config: TrainConfig
  states: TrainState  # every member's, point-major (``tapjax.sweep``)
  evals: list[dict[str, Any]]  # rows: step, seed, return, wall_time (a sweep: + its fields)
  metrics: list[dict[str, Any]]
  out: Path | None


class _Group(NamedTuple):
  """A grid point's members and where their outputs go (the run directory itself, or
  RUN_DIR/NAME=V,... for a point of a sweep)."""

  point: sweep.Point
  members: slice
  out: Path | None


def _groups(config: TrainConfig, out: Path | None) -> list[_Group]:
  n = config.seeds
  return [
    _Group(p, slice(g * n, (g + 1) * n), None if out is None else out / p.name if p.name else out)
    for g, p in enumerate(sweep.points(config))
  ]


def _check_out(config: TrainConfig) -> bool:
  """Refuses a ``--out`` that cannot hold this new run, before any work (a prior loaded, a
  HuRL-MC heuristic fit, a compile). Returns whether it holds files (to replace: --overwrite)."""
  if config.out is None:
    return False
  out = check_out_dir(config.out)
  occupied = out.exists() and any(out.iterdir())
  if occupied and not config.overwrite:
    raise TapjaxError(
      f"--out {out} already exists and is not empty; pass --overwrite to replace it, "
      "or --resume to continue it"
    )
  return occupied


def _write_configs(config: TrainConfig, out: Path) -> None:
  """The run's config.json, and each sweep point's in its directory (made if new)."""
  (out / rundir.CONFIG).write_text(config.to_json())
  for group in _groups(config, out):
    if group.out != out:  # a sweep's point: a run directory of its own (a prior for later runs)
      group.out.mkdir(exist_ok=True)
      point = sweep.point_config(config, group.point, str(group.out))
      (group.out / rundir.CONFIG).write_text(point.to_json())


def _prepare_out(config: TrainConfig) -> Path | None:
  if config.out is None:
    return None
  out = Path(config.out)
  if _check_out(config):  # with --overwrite
    shutil.rmtree(out)
  out.mkdir(parents=True, exist_ok=True)
  _write_configs(config, out)
  return out


def _extended(saved: TrainConfig, config: TrainConfig) -> tuple[TrainConfig, str]:
  """``config``, a resume of the run whose config is ``saved``, with a larger ``steps`` taken
  as an extension, and a line saying what it keeps (empty: the budget did not change).

  Besides where the loop stops, two things read the total budget: the shaping method, where
  its ``Entry.budget_bound`` says so (HuRL's schedule: refused), and the replay capacity
  min(buffer_size, steps), which keeps its size (``buffer_size`` set to it: the same
  allocation). The extended config thus trains the whole run as a run started with it would
  (tests/test_faults.py checks this); ``extended_from`` records the budgets before. A smaller
  ``steps`` is refused."""
  if config.steps == saved.steps:
    return config, ""
  if config.steps < saved.steps:
    raise TapjaxError(
      f"--steps {config.steps} is below the run's --steps {saved.steps}: --resume continues a "
      "run to its budget or extends it, never shortens it"
    )
  bound = shaping.get(config.shaping).budget_bound
  if bound:
    raise TapjaxError(
      f"--resume cannot extend a --shaping {config.shaping} run from --steps {saved.steps} to "
      f"{config.steps}: {bound}; train a new run with --steps {config.steps}"
    )
  history = (*saved.extended_from, saved.steps)
  config = dataclasses.replace(config, buffer_size=saved.capacity, extended_from=history)
  validate(config)
  note = (
    f"extending the run from --steps {saved.steps} to {config.steps} (config.json: steps "
    f"{config.steps}, extended_from {list(history)})"
  )
  if saved.buffer_size != saved.capacity:
    note += (
      f"; the replay buffer keeps its {saved.capacity} transitions per seed (buffer_size "
      f"{saved.capacity}, was {saved.buffer_size}), the oldest overwritten from then on"
    )
  return config, note


def _resume(config: TrainConfig) -> TrainConfig:
  """What a resume of ``config.out`` continues with, checked before any work: the run's saved
  config, extended if ``config.steps`` is larger (``_extended``, recorded in its config.json
  files), and its newest checkpoint that reads, newer damaged ones set aside (``STEP.damaged``)
  with a line saying so."""
  from tapjax import checkpoint

  out = Path(config.out)
  saved = resolve(read_config(out, f"--resume {out}"))
  config, note = _extended(saved, config)
  try:
    step, damaged = checkpoint.latest_intact(out / rundir.CHECKPOINTS)
  except checkpoint.DamagedCheckpoint as e:
    raise TapjaxError(
      f"{e}: --resume {out} has no checkpoint to continue from; train the run again with "
      "--overwrite"
    ) from e
  for e in damaged:
    moved = checkpoint.set_aside(out / rundir.CHECKPOINTS, e.step)
    print(
      f"tapjax: {e}; set aside as {moved}, resuming from the older kept checkpoint {step}",
      file=sys.stderr,
      flush=True,
    )
  if note:
    _write_configs(config, out)
    print(f"tapjax: {note}", file=sys.stderr, flush=True)
  return config


class _StopOnSignal:
  """Turns the first SIGINT/SIGTERM into a flag the loop reads at the next chunk boundary (a
  jitted chunk cannot be cut short); a second signal interrupts at once."""

  def __init__(self):
    self.signum: int | None = None
    self._old = {}
    if threading.current_thread() is threading.main_thread():
      for sig in (signal.SIGINT, signal.SIGTERM):
        self._old[sig] = signal.signal(sig, self._handle)

  def _handle(self, signum, frame):
    if self.signum is not None:
      self.restore()
      raise KeyboardInterrupt
    self.signum = signum

  def restore(self):
    for sig, handler in self._old.items():
      signal.signal(sig, handler)
    self._old = {}


class Logger:
  """What ``run`` tells whoever watches a run (``run(..., loggers=[...])``): override either.
  Arrays are per member ([members], point-major as ``tapjax.sweep``); ``tapjax.board.Board``
  (TensorBoard) is one."""

  def chunk(self, step: int, metrics: dict[str, np.ndarray]) -> None:
    """After each chunk, ending at ``step``: its metrics (``Trainer.metric_names``)."""

  def evaluation(self, step: int, returns: np.ndarray) -> None:
    """After each evaluation: every member's mean return."""


class _Record:
  """A run's rows per group (evals.csv, metrics.csv), its wall clock, and its loggers."""

  def __init__(self, groups: list[_Group], seeds: np.ndarray, loggers: list[Any], t_start: float):
    self.groups, self.seeds, self.loggers = groups, seeds, loggers
    self.evals: list[list[dict[str, Any]]] = [[] for _ in groups]
    self.metrics: list[list[dict[str, Any]]] = [[] for _ in groups]
    self.t_start, self.wall_offset = t_start, 0.0  # wall_time counts the compile
    self.names = [  # how errors name a member: '3', or '3 of critic_lr=0.001' in a sweep
      f"{seeds[m]}" + (f" of {g.point.name}" if g.point.name else "")
      for g in groups
      for m in range(g.members.start, g.members.stop)
    ]

  def wall(self) -> float:
    """Seconds since this process started on the run (its compile included), plus a resumed
    run's wall time before it."""
    return self.wall_offset + time.perf_counter() - self.t_start

  def read(self, step: int) -> None:
    """A resumed run's rows up to ``step``, and its wall clock from there."""
    self.evals, self.metrics = (
      [[r for r in rundir.read_csv(g.out / name) if r["step"] <= step] for g in self.groups]
      for name in (rundir.EVALS, rundir.METRICS)
    )
    self.wall_offset = max([r["wall_time"] for e in self.evals for r in e], default=0.0)

  def last_eval(self) -> float:
    return float(np.mean([e[-1]["return"] for e in self.evals if e]))

  def evaluation(self, step: int, scores: dict[str, Any]) -> float:
    """Rows of one evaluation (``{"return": [members, episodes], "success"?: ...}``); returns
    the mean over members."""
    returns, success = np.asarray(scores["return"]), scores.get("success")
    w = round(self.wall(), 2)
    for logger in self.loggers:
      logger.evaluation(step, returns.mean(axis=1))
    for g, group in enumerate(self.groups):
      for m in range(group.members.start, group.members.stop):
        row = {"step": step, "seed": int(self.seeds[m]), "return": float(returns[m].mean())}
        if success is not None:  # Meta-World's: the fraction of episodes that succeeded
          row["success"] = float(np.asarray(success[m]).mean())
        self.evals[g].append(row | {"wall_time": w})
    return float(returns.mean())

  def chunk(self, step: int, metrics: dict[str, np.ndarray]) -> None:
    for logger in self.loggers:
      logger.chunk(step, metrics)
    for g, group in enumerate(self.groups):
      for i in range(group.members.start, group.members.stop):
        row = {k: float(np.asarray(v)[i]) for k, v in metrics.items()}
        self.metrics[g].append({"step": step, "seed": int(self.seeds[i]), **row})

  def write(self) -> None:
    """Each group's evals.csv and metrics.csv."""
    for group, e, m in zip(self.groups, self.evals, self.metrics, strict=True):
      rundir.write_csv(group.out / rundir.EVALS, e)
      rundir.write_csv(group.out / rundir.METRICS, m)

  def rows(self) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """All rows, each with its sweep point's values (``RunResult.evals``, ``.metrics``)."""
    return tuple(
      [r | g.point.values for g, e in zip(self.groups, rows, strict=True) for r in e]
      for rows in (self.evals, self.metrics)
    )


def _interrupt(out, record: _Record, step, states, config, signum) -> Interrupted:
  """Saves everything at ``step`` so ``--resume`` continues exactly, and says how."""
  from tapjax import checkpoint

  name = signal.Signals(signum).name
  if out is None:
    return Interrupted(f"stopped by {name} at step {step}; no --out, nothing saved", signum)
  record.write()
  checkpoint.save(
    out / rundir.CHECKPOINTS, step, states, config.keep_checkpoints, config.checkpoint_buffers
  )
  return Interrupted(
    f"stopped by {name} at step {step}; checkpoint saved, continue with: "
    f"tapjax train --resume {out}",
    signum,
  )


def _nonfinite_error(out, step, bad_members) -> TapjaxError:
  from tapjax import checkpoint

  saved = checkpoint.steps(out / rundir.CHECKPOINTS) if out is not None else []
  last = f"step {saved[-1]} in {out / 'checkpoints'}" if saved else "none saved"
  return TapjaxError(
    f"non-finite loss or params (NaN/inf) at step {step} in seed(s) "
    f"{', '.join(bad_members)}; stopped without saving this state; last good "
    f"checkpoint: {last} (lower the learning rates, or --resume from it)"
  )


def _progress(last_eval: float, metrics: dict[str, np.ndarray] | None) -> dict[str, str]:
  """What the progress bar (or the per-evaluation line) shows: the last evaluation's mean
  return, and the last chunk's critic loss and mean Q over members ('-' before any update)."""

  def mean(name):
    v = np.asarray(metrics[name]) if metrics is not None and name in metrics else np.array([])
    v = v[np.isfinite(v)]
    return f"{v.mean():.3g}" if v.size else "-"

  return {"eval": f"{last_eval:.1f}", "loss": mean("critic_loss"), "q": mean("q_mean")}


def _save_potentials(groups: list[_Group], step: int, target_params: Any) -> None:
  """Each group's slice of the target networks, saved in its run directory (one transfer to
  the host for all groups)."""
  host = jax.device_get(target_params)
  for group in groups:
    save_potential(group.out, step, jax.tree.map(lambda x, m=group.members: x[m], host))


def _check_chunk(out, record: _Record, step: int, finite: np.ndarray, states) -> None:
  """Stops the run at a chunk whose losses or params went non-finite, or whose compact replay
  lost episode boundaries, saying which members."""
  if not finite.all():
    if out is not None:
      record.write()
    raise _nonfinite_error(
      out, step, [n for n, ok in zip(record.names, finite, strict=True) if not ok]
    )
  overflow = np.asarray(jax.device_get(replay_lib.overflowed(states.replay)))
  if overflow.any():  # [members] (a scalar False for the two-array layout)
    lost = ", ".join(n for n, o in zip(record.names, overflow, strict=True) if o)
    raise TapjaxError(
      f"replay buffer of seed(s) {lost} lost episode boundaries at step {step}: more than "
      f"{replay_lib.FAULT_SLACK} physics faults within its window; rerun with --no-compact-replay"
    )


def _compile(plan, mesh, collect: bool) -> CompiledTrainer:
  config, t_start = plan.config, time.perf_counter()
  print(
    f"tapjax: compiling {config.algo} {config.shaping} on {config.task} for {plan.members} "
    "member(s) (XLA; about 1-5 min on a 2-core CPU, less from a warm compilation cache)",
    file=sys.stderr,
    flush=True,
  )
  compiled = compile_trainer(plan.trainer, mesh)
  compiled = precompile(compiled, plan.seeds, plan.prior_params, collect, plan.hp)
  print(f"tapjax: compiled in {time.perf_counter() - t_start:.1f} s", file=sys.stderr, flush=True)
  return compiled


def _restore(config, out: Path, states, without_buffers: bool) -> tuple[Any, int, int]:
  """The latest checkpoint; its step; and up to which step random actions refill the buffers
  (after a checkpoint saved without them; else 0)."""
  from tapjax import checkpoint

  states, step = checkpoint.restore_latest(out / rundir.CHECKPOINTS, states, without_buffers)
  refill_until = 0
  if step and int(np.max(jax.device_get(states.replay.size))) == 0:  # buffers were left out
    refill_until = step + max(config.start_steps, config.chunk_steps)
  return states, step, refill_until


def _save_due(config, out: Path, record: _Record, step: int, states) -> None:
  """The checkpoint and the potentials that are due at ``step``."""
  from tapjax import checkpoint

  if config.checkpoint_every and step % config.checkpoint_every == 0:
    record.write()
    checkpoint.save(
      out / rundir.CHECKPOINTS, step, states, config.keep_checkpoints, config.checkpoint_buffers
    )
  if config.potential_every and step % config.potential_every == 0:
    _save_potentials(record.groups, step, states.agent.target_params)


def _finish(config, out: Path, record: _Record, step: int, states, prior) -> None:
  """The end of a run: CSVs, its checkpoint and potentials, and each group's plot and summary
  (a sweep's top level: every point on one plot, and an index)."""
  from tapjax import checkpoint, plotting

  record.write()
  if step not in checkpoint.steps(out / rundir.CHECKPOINTS):
    checkpoint.save(
      out / rundir.CHECKPOINTS, step, states, config.keep_checkpoints, config.checkpoint_buffers
    )
  groups, evals = record.groups, record.evals
  unsaved = [g for g in groups if step not in checkpoint.steps(g.out / rundir.POTENTIALS)]
  if unsaved:
    _save_potentials(unsaved, step, states.agent.target_params)
  finals = [float(np.mean([r["return"] for r in e if r["step"] == step])) for e in evals]
  curve_of = (config.algo, config.task, config.episode_length)
  wall = round(record.wall(), 1)
  for g, group in enumerate(groups):
    label = group.point.name or config.shaping
    plotting.run_plot({label: evals[g]}, group.out / rundir.CURVE, *curve_of)
    summary = {
      "steps": step,
      "seeds": config.seeds,
      "wall_time_s": wall,
      "final_eval_mean": finals[g],
    }
    if group.point.name:
      summary = {"sweep_point": group.point.values, **summary}
    if prior is not None:  # which prior stage and seeds shaped this run
      summary |= {"prior_step": prior.step, "prior_seeds": list(prior.prior_seeds)}
      if prior.fit_loss is not None:  # HuRL-MC: final regression MSE of h per seed
        summary["heuristic_fit_mse"] = [round(float(x), 6) for x in prior.fit_loss]
    (group.out / rundir.SUMMARY).write_text(json.dumps(summary, indent=2))
  if len(groups) > 1:
    points = {g.point.name: e for g, e in zip(groups, evals, strict=True)}
    plotting.run_plot(points, out / rundir.CURVE, *curve_of)
    index = {
      "steps": step,
      "seeds": config.seeds,
      "wall_time_s": wall,
      "points": [
        {"dir": g.point.name, **g.point.values, "final_eval_mean": final}
        for g, final in zip(groups, finals, strict=True)
      ],
    }
    (out / rundir.SUMMARY).write_text(json.dumps(index, indent=2))


def run(
  config: TrainConfig,
  resume: bool = False,
  without_buffers: bool = False,
  loggers: tuple[Logger, ...] = (),
) -> RunResult:
  """Trains every member of ``config`` (its ``--sweep`` grid points x ``seeds`` seeds) in one
  process, sharded over ``config.devices`` local devices; writes the run directory if
  ``config.out`` (a sweep's points in its subdirectories, the checkpoints of all members at
  its top), and tells each of ``loggers`` (``Logger``) every chunk and evaluation.

  ``resume`` continues from the latest checkpoint, on any device count; ``without_buffers``
  accepts one saved with ``checkpoint_buffers=False``: the buffers restart empty and the next
  ``start_steps`` (at least one chunk) are collected with random actions, without updates, as
  at a run's start.
  """
  from tapjax import checkpoint

  config = resolve(config)
  validate(config)
  config = _resume(config) if resume else config
  if not resume:
    _check_out(config)
  plan = make_plan(config)
  mesh = plan.mesh()  # a --devices this machine lacks is refused here, before any output
  out = Path(config.out) if resume else _prepare_out(config)  # after every check of the input
  if out is not None and not resume:
    print(f"tapjax: writing to {out}", file=sys.stderr, flush=True)
  groups = _groups(config, out)
  saved = checkpoint.steps(out / rundir.CHECKPOINTS) if resume else []
  t_start = time.perf_counter()
  compiled = _compile(plan, mesh, not saved or saved[-1] < config.start_steps or without_buffers)
  states = compiled.init(plan.seeds, plan.prior_params)
  step, refill_until = 0, 0  # refill: random actions up to there, after a buffer-less resume
  if resume:
    states, step, refill_until = _restore(config, out, states, without_buffers)
  board = None
  if out is not None and config.tensorboard:
    from tapjax.board import Board

    board = Board([(g.out, g.members) for g in groups], step if resume else None)
  record = _Record(groups, plan.seeds, [*loggers, *([board] if board else [])], t_start)
  if resume:
    record.read(step)

  def evaluate(states, step: int) -> float:
    return record.evaluation(step, jax.device_get(compiled.evaluate(states)))

  last_eval = evaluate(states, 0) if step == 0 else record.last_eval()
  if out is not None:
    record.write()
  bar = None
  if config.progress:
    from tqdm.auto import tqdm

    bar = tqdm(total=config.steps, initial=step, unit="step", desc=config.task, dynamic_ncols=True)
    bar.set_postfix(_progress(last_eval, None))
  stop = _StopOnSignal()
  try:
    while step < config.steps:
      states, m = advance(compiled, config, states, step, refill_until, plan.hp)
      step += config.chunk_steps
      m = jax.device_get(m)
      finite = np.asarray(m.pop("finite"))
      record.chunk(step, m)
      _check_chunk(out, record, step, finite, states)
      if step % config.eval_every == 0 or step == config.steps:
        last_eval = evaluate(states, step)
        if bar is None:
          shown = _progress(last_eval, m)
          print(
            f"step {step}: eval mean {shown['eval']}, critic loss {shown['loss']}, "
            f"mean Q {shown['q']}, wall {record.wall():.0f}s",
            flush=True,
          )
        if out is not None:
          record.write()
      if out is not None:
        _save_due(config, out, record, step, states)
      if bar is not None:
        bar.update(config.chunk_steps)
        bar.set_postfix(_progress(last_eval, m))
      if stop.signum is not None and step < config.steps:
        raise _interrupt(out, record, step, states, config, stop.signum)
  finally:
    stop.restore()
    if bar is not None:
      bar.close()
    if board is not None:
      board.close()
  if out is not None:
    _finish(config, out, record, step, states, plan.prior)
  return RunResult(config, states, *record.rows(), out)
