"""``tapjax`` command line: ``tapjax train ...``, ``tapjax tasks``.

The ``train`` flags are generated from ``TrainConfig`` by tyro, so every config field is a flag.
User errors print one line (``tapjax: error: ...``) and exit with status 2.
"""

from __future__ import annotations

import dataclasses
import datetime
import platform
import sys
from pathlib import Path

from tapjax import __version__

USAGE = """usage: tapjax {train,tasks,maze,bench,eval,report} ...   (tapjax --version: versions)

  tapjax train [--task T --algo A --shaping S --seeds N --steps K --out DIR ...]
                                  train (see `tapjax train --help` for every flag)
  tapjax train --sweep critic_lr=1e-3,3e-4 --sweep shaping_scale=0,1 --seeds 10 ...
                                  a grid x seeds in one process, sharded over --devices N
  tapjax train --resume RUN_DIR   continue a run from its last checkpoint (any device count)
       [--steps N]                 extend it to N steps (not HuRL: its schedule spans --steps)
       [--resume-without-buffers]  also from one saved with --no-checkpoint-buffers
  tapjax train ... --coordinator HOST:PORT --num-processes P --process-id I
                                  one of P processes (hosts), each training --seeds / P seeds
                                  into RUN_DIR/process-I (or JAX_COORDINATOR_ADDRESS,
                                  JAX_NUM_PROCESSES, JAX_PROCESS_ID; SLURM is detected)
  tapjax train --preset paper --task T   the paper's budget for T (steps, eval interval, seeds)
  tapjax tasks                    list tasks: sizes, the paper's budget, whose port
  tapjax maze --out DIR           the tabular maze study (paper Fig. 1), see --help
  tapjax bench --task T           throughput benchmark, writes runs/bench/T.{json,md}
  tapjax eval RUN_DIR [--step S] [--seed I] [--episodes N]
       [--video F.mp4 [--camera C] [--width W --height H]]
                                  a saved policy's returns per episode; --video renders one
  tapjax report RUN_DIR... [--out DIR] [--threshold T] [--baseline NAME]
                                  statistics of runs: curves, final / AUC / steps to T as mean
                                  and IQM with bootstrap CIs, tests against the baseline
"""

# Paragraphs without line breaks: the terminal wraps them (tyro keeps hard breaks as they are).
TRAIN_DESCRIPTION = "\n".join(
  (
    "Train TD3, D4PG or SAC on an MJX DeepMind Control task with a reward-shaping method: "
    "TAP-Self, TAP-Same or TAP-Cross (the TAP paper), the HuRL or DPBRS baselines, or none "
    "(base). All "
    "--seeds (and --sweep grid points) train together in one process, vmapped. Without --out "
    "the run goes to a new runs/TASK-ALGO-SHAPING-YYYYmmdd-HHMMSS (printed).",
    "--resume RUN_DIR: continue a run from its last checkpoint (only --progress, --tensorboard "
    "and --devices may change; a larger --steps extends the run, recorded in its config.json "
    "as steps and extended_from, except HuRL's, whose schedule spans --steps; a damaged latest "
    "checkpoint is set aside for the older one kept, saying so). --resume-without-buffers: "
    "with --resume, accept a checkpoint saved with --no-checkpoint-buffers (the replay buffers "
    "restart empty).",
    "--preset paper: the TAP paper's budget for the task (Appendix B: steps, evaluation "
    "interval), 10 seeds and a checkpoint every tenth of the run, except the flags given; "
    "prints the wall time expected from the task's benchmark.",
    "--coordinator HOST:PORT --num-processes P --process-id I: this is one of P processes "
    "(hosts), each training its share of the seeds into RUN_DIR/process-I (or set "
    "JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES, JAX_PROCESS_ID; SLURM is detected).",
  )
)


def _fail(message: str) -> None:
  print(f"tapjax: error: {message}", file=sys.stderr)
  raise SystemExit(2)


def cmd_tasks(argv: list[str]) -> None:
  from tapjax import presets
  from tapjax.envs import TASKS

  if argv in (["-h"], ["--help"]):
    print(TASKS_HELP)
    return
  if argv:
    _fail(f"`tapjax tasks` takes no arguments, got {' '.join(argv)}")

  def budget(task):
    b = presets.paper_budget(task)
    return "" if b is None else f"{b.steps:.0e} / {b.eval_every:.0e}".replace("e+0", "e")

  print(f"{'task':<36}{'obs':>5}{'act':>5}{'episode':>8}  {'paper budget':<13} source")
  for name, spec in sorted(TASKS.items(), key=lambda item: (item[1].source != "tapjax", item[0])):
    source = (
      f"MuJoCo Playground's {spec.playground_name}"
      if spec.source == "playground"
      else f"tapjax, {spec.origin}'s model and task"
    )
    print(
      f"{name:<36}{spec.obs_dim:>5}{spec.action_dim:>5}{spec.episode_length:>8}  "
      f"{budget(name):<13} {source}"
    )
  print("\nNot available (tasks of the paper's environments that MJX cannot simulate):")
  for name, reason in sorted(presets.UNAVAILABLE.items()):
    print(f"{name:<36}{reason}")


TASKS_HELP = """usage: tapjax tasks

Lists every task: observation and action sizes, its episode length (the task's own time limit,
what --episode-length 0, the default, means), the TAP paper's budget for the task's
environment (steps / evaluation interval, its Appendix B and Fig. 7; blank: the paper does not
run it; walker's, and Meta-World's interval, are tapjax's choice), and its source: a bare name
is tapjax's own port, built from dm_control's model and task code and checked against
dm_control (metaworld_reach: Meta-World's, checked against Meta-World);
playground/<task> is MuJoCo Playground's port (kept for comparison with Playground-based work:
its physics and resets differ from dm_control's). Then the tasks of the paper's environments
that MJX cannot simulate, with what MJX said."""


def cmd_train(argv: list[str]) -> None:
  import tyro

  from tapjax.config import TrainConfig
  from tapjax.errors import Interrupted, TapjaxError

  resume, without_buffers = None, False
  argv, dist = _take_options(argv, ("--coordinator", "--num-processes", "--process-id", "--preset"))
  if "--resume-without-buffers" in argv:
    argv = [a for a in argv if a != "--resume-without-buffers"]
    without_buffers = True
    if "--resume" not in argv:
      _fail("--resume-without-buffers needs --resume RUN_DIR")
  if "--resume" in argv:
    i = argv.index("--resume")
    if i + 1 >= len(argv):
      _fail("--resume needs a run directory")
    resume = argv[i + 1]
    argv = argv[:i] + argv[i + 2 :]
  try:
    from tapjax import parallel

    process = parallel.initialize(
      dist["--coordinator"], _int(dist, "--num-processes"), _int(dist, "--process-id")
    )
    if process.count > 1 and resume is not None:  # each process continues its own directory
      resume = str(Path(resume) / f"process-{process.index}")
    if resume is not None and dist["--preset"] is not None:
      _fail("--preset applies to a new run; --resume continues with the run's own config")
    if resume is not None:
      from tapjax.config import read_config

      saved = read_config(Path(resume), f"--resume {resume}")
      config = tyro.cli(TrainConfig, args=argv, default=saved, prog="tapjax train")
      changed = {
        f.name
        for f in dataclasses.fields(TrainConfig)
        if getattr(config, f.name) != getattr(saved, f.name)
      } - {"progress", "tensorboard", "devices", "steps"}  # steps: `train.run` checks it
      if changed:
        _fail(
          f"--resume cannot change {sorted(changed)}; only --progress, --tensorboard and "
          "--devices may differ, and --steps may grow"
        )
      config = dataclasses.replace(config, out=resume)
    else:
      config = tyro.cli(TrainConfig, args=argv, prog="tapjax train", description=TRAIN_DESCRIPTION)
      from tapjax.config import resolve
      from tapjax.validation import validate

      if dist["--preset"] is not None:
        from tapjax import presets

        config = presets.apply(dist["--preset"], config, _given_fields(argv))
      validate(resolve(config))  # bad flags are reported before any directory is named
      if dist["--preset"] is not None:
        print(
          f"tapjax: --preset {dist['--preset']}: {presets.predicted_wall(config)}", file=sys.stderr
        )
      if config.out is None:
        if process.count > 1:  # the processes' clocks would name different directories
          _fail("a multi-process job needs --out RUN_DIR (the same on every process)")
        config = dataclasses.replace(config, out=default_out(config))  # `run` prints it
    import jax

    if process.count > 1 and resume is None:  # this process's seeds, in RUN_DIR/process-I
      first, share = parallel.process_share(config.seed, config.seeds, process)
      sub = None if config.out is None else str(Path(config.out) / f"process-{process.index}")
      config = dataclasses.replace(config, seed=first, seeds=share, out=sub)

    from tapjax.train import run

    cache = Path.home() / ".cache" / "tapjax" / "jax"
    jax.config.update("jax_compilation_cache_dir", str(cache))
    result = run(config, resume=resume is not None, without_buffers=without_buffers)
  except TapjaxError as e:
    _fail(str(e))
  except Interrupted as e:
    print(f"tapjax: {e}", file=sys.stderr)
    raise SystemExit(128 + e.signum) from None
  final = [r["return"] for r in result.evals if r["step"] == max(x["step"] for x in result.evals)]
  print(
    f"final eval return: mean {sum(final) / len(final):.1f} over {len(final)} seeds"
    + (f"; outputs in {result.out}" if result.out else "")
  )


def default_out(config, now: datetime.datetime | None = None) -> str:
  """``runs/TASK-ALGO-SHAPING-YYYYmmdd-HHMMSS``: where a run without ``--out`` is written."""
  from tapjax.envs import file_safe

  stamp = (now or datetime.datetime.now()).strftime("%Y%m%d-%H%M%S")
  return f"runs/{file_safe(config.task)}-{config.algo}-{config.shaping}-{stamp}"


def _version() -> str:
  """tapjax's version and those of the libraries (and Python) its results depend on."""
  from importlib import metadata

  libs = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "playground", "flax", "optax")
  found = []
  for name in libs:
    try:
      found.append(f"{name} {metadata.version(name)}")
    except metadata.PackageNotFoundError:
      found.append(f"{name} (not installed)")
  return f"tapjax {__version__} ({', '.join(found)}; Python {platform.python_version()})"


def _take_options(argv: list[str], names: tuple[str, ...]) -> tuple[list[str], dict]:
  """Removes ``NAME VALUE`` (or ``NAME=VALUE``) for each of ``names`` from ``argv``."""
  found: dict[str, str | None] = dict.fromkeys(names)
  rest, i = [], 0
  while i < len(argv):
    name, eq, value = argv[i].partition("=")
    if name in names:
      if not eq:
        if i + 1 >= len(argv):
          _fail(f"{name} needs a value")
        value, i = argv[i + 1], i + 1
      found[name] = value
    else:
      rest.append(argv[i])
    i += 1
  return rest, found


def _given_fields(argv: list[str]) -> set[str]:
  """The config fields ``argv`` sets: ``--eval-every 5`` -> eval_every, ``--no-progress`` ->
  progress."""
  names = {a[2:].partition("=")[0].replace("-", "_") for a in argv if a.startswith("--")}
  return names | {n[3:] for n in names if n.startswith("no_")}


def _int(found: dict, name: str) -> int | None:
  """``found[name]`` as an integer (None if the option was not given)."""
  if found[name] is None:
    return None
  try:
    return int(found[name])
  except ValueError:
    _fail(f"{name} must be an integer, got {found[name]!r}")


def cmd_bench(argv: list[str]) -> None:
  from tapjax.bench import main as bench_main

  bench_main(argv)


def cmd_eval(argv: list[str]) -> None:
  from tapjax.playback import main as eval_main

  eval_main(argv)


def cmd_report(argv: list[str]) -> None:
  """``tapjax report RUN_DIR...`` (``tapjax.report``) or ``--ledger FILE`` (``tapjax.claims``)."""
  import argparse
  import shlex

  from tapjax import claims, report, stats
  from tapjax.errors import TapjaxError

  parser = argparse.ArgumentParser(
    prog="tapjax report", description=report.__doc__.split("\n\n")[0].split(": ", 1)[1]
  )
  parser.add_argument("runs", nargs="*", metavar="RUN_DIR")
  parser.add_argument(
    "--ledger", metavar="FILE", help="report the claims ledger FILE instead of RUN_DIRs"
  )
  parser.add_argument(
    "--out", help="default: runs/report; with --ledger, the Markdown file (RESULTS.md beside it)"
  )
  parser.add_argument("--threshold", type=float, default=800.0, help="for steps to threshold")
  parser.add_argument("--baseline", default="base", help="the variant compared against")
  parser.add_argument("--reps", type=int, default=stats.REPS, help="bootstrap resamples")
  parser.add_argument("--overwrite", action="store_true", help="replace an existing report")
  parser.add_argument(
    "--no-holm", action="store_true", help="leave p uncorrected (the ledger corrects its tests)"
  )
  args = parser.parse_args(argv)
  if args.reps < 100:
    raise TapjaxError(f"--reps {args.reps}: use at least 100 bootstrap resamples")
  if bool(args.ledger) == bool(args.runs):
    raise TapjaxError("give RUN_DIRs or --ledger FILE, not both or neither")
  command = shlex.join(["tapjax", "report", *argv])
  if args.ledger:
    claims.ledger_report(args.ledger, args.out, args.reps, args.overwrite, command)
    return
  report.report(
    args.runs, args.out or "runs/report", args.threshold, args.baseline, args.reps,
    args.overwrite, command, holm=not args.no_holm,
  )  # fmt: skip


def cmd_maze(argv: list[str]) -> None:
  from tapjax.maze import maze_main

  maze_main(argv)


def main(argv: list[str] | None = None) -> None:
  argv = sys.argv[1:] if argv is None else argv
  if not argv or argv[0] in ("-h", "--help"):
    print(USAGE)
    raise SystemExit(0 if argv else 2)
  if argv[0] in ("-V", "--version"):
    print(_version())
    return
  commands = {
    "train": cmd_train,
    "tasks": cmd_tasks,
    "maze": cmd_maze,
    "bench": cmd_bench,
    "eval": cmd_eval,
    "report": cmd_report,
  }
  if argv[0] not in commands:
    _fail(f"unknown command {argv[0]!r}; valid: {', '.join(commands)}")
  from tapjax.errors import TapjaxError

  try:
    commands[argv[0]](argv[1:])
  except TapjaxError as e:  # every command's bad input: one line, no traceback
    _fail(str(e))


if __name__ == "__main__":
  main()
