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
from tapjax.priors import save_potential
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


def _write_outputs(groups: list[_Group], evals: list, metrics_rows: list) -> None:
  """Each group's evals.csv and metrics.csv (``evals[g]``, ``metrics_rows[g]``: its rows)."""
  for group, e, m in zip(groups, evals, metrics_rows, strict=True):
    rundir.write_csv(group.out / rundir.EVALS, e)
    rundir.write_csv(group.out / rundir.METRICS, m)


def _interrupt(out, groups, step, states, evals, metrics_rows, config, signum) -> Interrupted:
  """Saves everything at ``step`` so ``--resume`` continues exactly, and says how."""
  from tapjax import checkpoint

  name = signal.Signals(signum).name
  if out is None:
    return Interrupted(f"stopped by {name} at step {step}; no --out, nothing saved", signum)
  _write_outputs(groups, evals, metrics_rows)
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


def _member_names(groups: list[_Group], seeds: np.ndarray) -> list[str]:
  """'3', or '3 of critic_lr=0.001' in a sweep: how errors name a member."""
  return [
    f"{seeds[m]}" + (f" of {g.point.name}" if g.point.name else "")
    for g in groups
    for m in range(g.members.start, g.members.stop)
  ]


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


def run(config: TrainConfig, resume: bool = False, without_buffers: bool = False) -> RunResult:
  """Trains every member of ``config`` (its ``--sweep`` grid points x ``seeds`` seeds) in one
  process, sharded over ``config.devices`` local devices; writes the run directory if
  ``config.out`` (a sweep's points in its subdirectories, the checkpoints of all members at
  its top).

  ``resume`` continues from the latest checkpoint, on any device count; ``without_buffers``
  accepts one saved with ``checkpoint_buffers=False``: the buffers restart empty and the next
  ``start_steps`` (at least one chunk) are collected with random actions, without updates, as
  at a run's start.
  """
  from tapjax import checkpoint, plotting

  config = resolve(config)
  validate(config)
  if resume:
    config = _resume(config)
  else:
    _check_out(config)
  plan = make_plan(config)
  prior, seeds, hp, prior_params = plan.prior, plan.seeds, plan.hp, plan.prior_params
  mesh = plan.mesh()
  out = Path(config.out) if resume else _prepare_out(config)  # after every check of the input
  if out is not None and not resume:
    print(f"tapjax: writing to {out}", file=sys.stderr, flush=True)
  groups = _groups(config, out)
  names = _member_names(groups, seeds)
  saved = checkpoint.steps(out / rundir.CHECKPOINTS) if resume else []
  collect = not saved or saved[-1] < config.start_steps or without_buffers
  t_start = time.perf_counter()
  print(
    f"tapjax: compiling {config.algo} {config.shaping} on {config.task} for {len(seeds)} "
    "member(s) (XLA; about 1-5 min on a 2-core CPU, less from a warm compilation cache)",
    file=sys.stderr,
    flush=True,
  )
  compiled = precompile(compile_trainer(plan.trainer, mesh), seeds, prior_params, collect, hp)
  print(f"tapjax: compiled in {time.perf_counter() - t_start:.1f} s", file=sys.stderr, flush=True)
  states = compiled.init(seeds, prior_params)
  evals: list[list[dict[str, Any]]] = [[] for _ in groups]  # per group
  metrics_rows: list[list[dict[str, Any]]] = [[] for _ in groups]
  wall_offset = 0.0
  step = 0
  refill_until = 0  # random-action collection (no updates) up to here, after a buffer-less resume
  if resume:
    states, step = checkpoint.restore_latest(out / rundir.CHECKPOINTS, states, without_buffers)
    if step and int(np.max(jax.device_get(states.replay.size))) == 0:  # buffers were left out
      refill_until = step + max(config.start_steps, config.chunk_steps)
    evals = [
      [r for r in rundir.read_csv(g.out / rundir.EVALS) if r["step"] <= step] for g in groups
    ]
    metrics_rows = [
      [r for r in rundir.read_csv(g.out / rundir.METRICS) if r["step"] <= step] for g in groups
    ]
    wall_offset = max([r["wall_time"] for e in evals for r in e], default=0.0)

  def wall():
    return wall_offset + time.perf_counter() - t_start

  board = None
  if out is not None and config.tensorboard:
    from tapjax.board import Board

    board = Board([(g.out, g.members) for g in groups], step if resume else None)

  def do_eval(states, step):
    scores = jax.device_get(compiled.evaluate(states))  # {"return": [members, episodes], ...}
    returns = np.asarray(scores["return"])
    success = scores.get("success")  # Meta-World's: the fraction of episodes that succeeded
    w = wall()
    if board is not None:
      board.evaluation(step, returns.mean(axis=1))
    for g, group in enumerate(groups):
      for m in range(group.members.start, group.members.stop):
        row = {"step": step, "seed": int(seeds[m]), "return": float(returns[m].mean())}
        if success is not None:
          row["success"] = float(np.asarray(success[m]).mean())
        evals[g].append(row | {"wall_time": round(w, 2)})
    return float(returns.mean())

  last_eval = do_eval(states, 0) if step == 0 else np.mean([e[-1]["return"] for e in evals if e])
  if out is not None:
    _write_outputs(groups, evals, metrics_rows)

  bar = None
  if config.progress:
    from tqdm.auto import tqdm

    bar = tqdm(total=config.steps, initial=step, unit="step", desc=config.task, dynamic_ncols=True)
    bar.set_postfix(_progress(last_eval, None))
  stop = _StopOnSignal()
  try:
    while step < config.steps:
      states, m = advance(compiled, config, states, step, refill_until, hp)
      step += config.chunk_steps
      m = jax.device_get(m)
      finite = np.asarray(m.pop("finite"))
      if board is not None:
        board.chunk(step, m)
      for g, group in enumerate(groups):
        for i in range(group.members.start, group.members.stop):
          row = {k: float(np.asarray(v)[i]) for k, v in m.items()}
          metrics_rows[g].append({"step": step, "seed": int(seeds[i]), **row})
      if not finite.all():
        if out is not None:
          _write_outputs(groups, evals, metrics_rows)
        raise _nonfinite_error(
          out, step, [n for n, ok in zip(names, finite, strict=True) if not ok]
        )
      overflow = np.asarray(jax.device_get(replay_lib.overflowed(states.replay)))
      if overflow.any():  # [members] (a scalar False for the two-array layout)
        lost = ", ".join(n for n, o in zip(names, overflow, strict=True) if o)
        raise TapjaxError(
          f"replay buffer of seed(s) {lost} "
          f"lost episode boundaries at step {step}: more than {replay_lib.FAULT_SLACK} physics "
          "faults within its window; rerun with --no-compact-replay"
        )
      if step % config.eval_every == 0 or step == config.steps:
        last_eval = do_eval(states, step)
        if bar is None:
          shown = _progress(last_eval, m)
          print(
            f"step {step}: eval mean {shown['eval']}, critic loss {shown['loss']}, "
            f"mean Q {shown['q']}, wall {wall():.0f}s",
            flush=True,
          )
        if out is not None:
          _write_outputs(groups, evals, metrics_rows)
      if out is not None and config.checkpoint_every and step % config.checkpoint_every == 0:
        _write_outputs(groups, evals, metrics_rows)
        checkpoint.save(
          out / rundir.CHECKPOINTS, step, states, config.keep_checkpoints, config.checkpoint_buffers
        )
      if out is not None and config.potential_every and step % config.potential_every == 0:
        _save_potentials(groups, step, states.agent.target_params)
      if bar is not None:
        bar.update(config.chunk_steps)
        bar.set_postfix(_progress(last_eval, m))
      if stop.signum is not None and step < config.steps:
        raise _interrupt(out, groups, step, states, evals, metrics_rows, config, stop.signum)
  finally:
    stop.restore()
    if bar is not None:
      bar.close()
    if board is not None:
      board.close()

  if out is not None:
    _write_outputs(groups, evals, metrics_rows)
    if step not in checkpoint.steps(out / rundir.CHECKPOINTS):
      checkpoint.save(
        out / rundir.CHECKPOINTS, step, states, config.keep_checkpoints, config.checkpoint_buffers
      )
    unsaved = [g for g in groups if step not in checkpoint.steps(g.out / rundir.POTENTIALS)]
    if unsaved:
      _save_potentials(unsaved, step, states.agent.target_params)
    finals = [float(np.mean([r["return"] for r in e if r["step"] == step])) for e in evals]
    curve_of = (config.algo, config.task, config.episode_length)
    for g, group in enumerate(groups):
      label = group.point.name or config.shaping
      plotting.run_plot({label: evals[g]}, group.out / rundir.CURVE, *curve_of)
      summary = {
        "steps": step,
        "seeds": config.seeds,
        "wall_time_s": round(wall(), 1),
        "final_eval_mean": finals[g],
      }
      if group.point.name:
        summary = {"sweep_point": group.point.values, **summary}
      if prior is not None:  # which prior stage and seeds shaped this run
        summary |= {"prior_step": prior.step, "prior_seeds": list(prior.prior_seeds)}
        if prior.fit_loss is not None:  # HuRL-MC: final regression MSE of h per seed
          summary["heuristic_fit_mse"] = [round(float(x), 6) for x in prior.fit_loss]
      (group.out / rundir.SUMMARY).write_text(json.dumps(summary, indent=2))
    if len(groups) > 1:  # the sweep's top level: every point on one plot, and an index
      plotting.run_plot(
        {g.point.name: e for g, e in zip(groups, evals, strict=True)},
        out / rundir.CURVE,
        *curve_of,
      )
      index = {
        "steps": step,
        "seeds": config.seeds,
        "wall_time_s": round(wall(), 1),
        "points": [
          {"dir": g.point.name, **g.point.values, "final_eval_mean": final}
          for g, final in zip(groups, finals, strict=True)
        ],
      }
      (out / rundir.SUMMARY).write_text(json.dumps(index, indent=2))
  rows = [r | g.point.values for g, e in zip(groups, evals, strict=True) for r in e]
  mrows = [r | g.point.values for g, e in zip(groups, metrics_rows, strict=True) for r in e]
  return RunResult(config, states, rows, mrows, out)
