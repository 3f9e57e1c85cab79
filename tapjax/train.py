"""The training driver: ``run`` trains a config's seeds in one process and writes its run
directory (config, CSVs, checkpoints, potentials, plot, summary), with signals and resume.

The pure functions it drives (``make_trainer``, ``compile_trainer``, ``advance``, ...) live in
``tapjax.trainer`` and are re-exported here.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import threading
import time
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np

from tapjax import replay as replay_lib
from tapjax import shaping
from tapjax.config import TrainConfig, resolve, validate
from tapjax.errors import Interrupted, TapjaxError
from tapjax.priors import POTENTIALS_DIR, save_potential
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
  states: TrainState
  evals: list[dict[str, Any]]  # rows: step, seed, return, wall_time
  metrics: list[dict[str, Any]]
  out: Path | None


def _prepare_out(config: TrainConfig) -> Path | None:
  if config.out is None:
    return None
  out = Path(config.out)
  if out.exists() and any(out.iterdir()):
    if not config.overwrite:
      raise TapjaxError(
        f"--out {out} already exists and is not empty; pass --overwrite to replace it, "
        "or --resume to continue it"
      )
    shutil.rmtree(out)
  out.mkdir(parents=True, exist_ok=True)
  (out / "config.json").write_text(config.to_json())
  return out


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
  if not rows:
    return
  tmp = path.with_suffix(".tmp")
  with tmp.open("w", newline="") as f:
    writer = csv.DictWriter(f, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
  os.replace(tmp, path)


def _read_csv(path: Path) -> list[dict[str, Any]]:
  if not path.exists():
    return []
  with path.open() as f:
    rows = list(csv.DictReader(f))
  conv = lambda v: float(v) if v not in ("", "nan") else float("nan")  # noqa: E731
  return [{k: (int(v) if k in ("step", "seed") else conv(v)) for k, v in r.items()} for r in rows]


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


def _interrupt(out, step, states, evals, metrics_rows, config, signum) -> Interrupted:
  """Saves everything at ``step`` so ``--resume`` continues exactly, and says how."""
  from tapjax import checkpoint

  name = signal.Signals(signum).name
  if out is None:
    return Interrupted(f"stopped by {name} at step {step}; no --out, nothing saved", signum)
  _write_csv(out / "evals.csv", evals)
  _write_csv(out / "metrics.csv", metrics_rows)
  checkpoint.save(
    out / "checkpoints", step, states, config.keep_checkpoints, config.checkpoint_buffers
  )
  return Interrupted(
    f"stopped by {name} at step {step}; checkpoint saved, continue with: "
    f"tapjax train --resume {out}",
    signum,
  )


def _nonfinite_error(out, step, bad_seeds) -> TapjaxError:
  from tapjax import checkpoint

  saved = checkpoint.steps(out / "checkpoints") if out is not None else []
  last = f"step {saved[-1]} in {out / 'checkpoints'}" if saved else "none saved"
  return TapjaxError(
    f"non-finite loss or params (NaN/inf) at step {step} in seed(s) "
    f"{', '.join(map(str, bad_seeds.tolist()))}; stopped without saving this state; last good "
    f"checkpoint: {last} (lower the learning rates, or --resume from it)"
  )


def run(config: TrainConfig, resume: bool = False, without_buffers: bool = False) -> RunResult:
  """Trains ``config.seeds`` seeds in one process; writes the run directory if ``config.out``.

  ``resume`` continues from the latest checkpoint; ``without_buffers`` accepts one saved with
  ``checkpoint_buffers=False``: the buffers restart empty and the next ``start_steps`` (at
  least one chunk) are collected with random actions, without updates, as at a run's start.
  """
  from tapjax import checkpoint, plotting

  config = resolve(config)
  validate(config)
  prior = shaping.load_prior(config)
  out = Path(config.out) if resume else _prepare_out(config)
  seeds = np.arange(config.seed, config.seed + config.seeds, dtype=np.int32)
  trainer = make_trainer(config, prior)
  prior_params = None if prior is None else prior.params
  saved = checkpoint.steps(out / "checkpoints") if resume else []
  collect = not saved or saved[-1] < config.start_steps or without_buffers
  t_start = time.perf_counter()
  compiled = precompile(compile_trainer(trainer), seeds, prior_params, collect)
  states = compiled.init(seeds, prior_params)
  evals: list[dict[str, Any]] = []
  metrics_rows: list[dict[str, Any]] = []
  wall_offset = 0.0
  step = 0
  refill_until = 0  # random-action collection (no updates) up to here, after a buffer-less resume
  if resume:
    states, step = checkpoint.restore_latest(out / "checkpoints", states, without_buffers)
    if step and int(np.max(jax.device_get(states.replay.size))) == 0:  # buffers were left out
      refill_until = step + max(config.start_steps, config.chunk_steps)
    evals = [r for r in _read_csv(out / "evals.csv") if r["step"] <= step]
    metrics_rows = [r for r in _read_csv(out / "metrics.csv") if r["step"] <= step]
    wall_offset = max([r["wall_time"] for r in evals], default=0.0)

  def wall():
    return wall_offset + time.perf_counter() - t_start

  def do_eval(states, step):
    returns = np.asarray(jax.device_get(compiled.evaluate(states)))  # [seeds, episodes]
    w = wall()
    for s, r in zip(seeds, returns.mean(axis=1), strict=True):
      evals.append({"step": step, "seed": int(s), "return": float(r), "wall_time": round(w, 2)})
    return float(returns.mean())

  last_eval = do_eval(states, 0) if step == 0 else evals[-1]["return"] if evals else float("nan")
  if out is not None:
    _write_csv(out / "evals.csv", evals)

  bar = None
  if config.progress:
    from tqdm.auto import tqdm

    bar = tqdm(total=config.steps, initial=step, unit="step", desc=config.task, dynamic_ncols=True)
    bar.set_postfix(eval=f"{last_eval:.1f}")
  stop = _StopOnSignal()
  try:
    while step < config.steps:
      states, m = advance(compiled, config, states, step, refill_until)
      step += config.chunk_steps
      m = jax.device_get(m)
      finite = np.asarray(m.pop("finite"))
      for i, s in enumerate(seeds):
        metrics_rows.append(
          {"step": step, "seed": int(s), **{k: float(np.asarray(v)[i]) for k, v in m.items()}}
        )
      if not finite.all():
        if out is not None:
          _write_csv(out / "metrics.csv", metrics_rows)
        raise _nonfinite_error(out, step, seeds[~finite])
      overflow = np.asarray(jax.device_get(replay_lib.overflowed(states.replay)))
      if overflow.any():  # [seeds] (a scalar False for the two-array layout)
        raise TapjaxError(
          f"replay buffer of seed(s) {', '.join(map(str, seeds[overflow].tolist()))} lost "
          f"episode boundaries at step {step}: more than {replay_lib.FAULT_SLACK} physics "
          "faults within its window; rerun with --no-compact-replay"
        )
      if step % config.eval_every == 0 or step == config.steps:
        last_eval = do_eval(states, step)
        if bar is None:
          print(f"step {step}: eval mean {last_eval:.1f}, wall {wall():.0f}s", flush=True)
        if out is not None:
          _write_csv(out / "evals.csv", evals)
          _write_csv(out / "metrics.csv", metrics_rows)
      if out is not None and config.checkpoint_every and step % config.checkpoint_every == 0:
        _write_csv(out / "metrics.csv", metrics_rows)
        checkpoint.save(
          out / "checkpoints", step, states, config.keep_checkpoints, config.checkpoint_buffers
        )
      if out is not None and config.potential_every and step % config.potential_every == 0:
        save_potential(out, step, states.agent.target_params)
      if bar is not None:
        bar.update(config.chunk_steps)
        bar.set_postfix(eval=f"{last_eval:.1f}")
      if stop.signum is not None and step < config.steps:
        raise _interrupt(out, step, states, evals, metrics_rows, config, stop.signum)
  finally:
    stop.restore()
    if bar is not None:
      bar.close()

  if out is not None:
    _write_csv(out / "evals.csv", evals)
    _write_csv(out / "metrics.csv", metrics_rows)
    if step not in checkpoint.steps(out / "checkpoints"):
      checkpoint.save(
        out / "checkpoints", step, states, config.keep_checkpoints, config.checkpoint_buffers
      )
    if step not in checkpoint.steps(out / POTENTIALS_DIR):
      save_potential(out, step, states.agent.target_params)
    plotting.learning_curve(
      {config.shaping: evals},
      out / "learning_curve.png",
      title=f"{config.algo} {config.task}, {config.seeds} seeds",
    )
    summary = {
      "steps": step,
      "seeds": config.seeds,
      "wall_time_s": round(wall(), 1),
      "final_eval_mean": float(np.mean([r["return"] for r in evals if r["step"] == step])),
    }
    if prior is not None:  # which prior stage and seeds shaped this run
      summary |= {"prior_step": prior.step, "prior_seeds": list(prior.prior_seeds)}
      if prior.fit_loss is not None:  # HuRL-MC: final regression MSE of h per seed
        summary["heuristic_fit_mse"] = [round(float(x), 6) for x in prior.fit_loss]
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
  return RunResult(config, states, evals, metrics_rows, out)
