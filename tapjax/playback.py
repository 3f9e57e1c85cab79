"""``tapjax eval RUN_DIR``: a saved policy's evaluation returns, and a video of one episode.

The policy is the online actor of the run's checkpoint at the chosen step (the params its
evals.csv scored), else the target actor of the potential saved at that step (what committed
runs keep). Returns come from the run's own evaluation (``tapjax.evaluate.make_evaluate``: the
same initial states, from key seed+100), vmapped over all the run's seeds as in training, so a
checkpoint's mean over the run's ``--eval-episodes`` equals its evals.csv row.

``--video FILE.mp4`` renders the first episode with Playground's ``render`` (MuJoCo's renderer;
``tapjax/__init__.py`` selects headless EGL where no display is set) and encodes H.264 at the
control rate with imageio-ffmpeg's bundled ffmpeg. Every input, imageio-ffmpeg and a working GL
are checked before anything is restored or rolled out. Python-side driver, not jittable.
"""

from __future__ import annotations

import argparse
import functools
import os
import warnings
from pathlib import Path
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np

from tapjax import checkpoint, rundir, sweep
from tapjax.config import TrainConfig
from tapjax.errors import TapjaxError
from tapjax.shaping import priors

GL_PACKAGES = "apt-get install libegl1 libgl1-mesa-dri"
DEFAULT_SIZE = {"width": 320, "height": 240}  # video frames, as Playground's render


class Policy(NamedTuple):
  """The actor params of every seed of a run at one step, and where they came from."""

  actor_params: Any  # leaves [seeds, ...]
  step: int
  source: str  # e.g. "online actor of checkpoints/80"


class Video(NamedTuple):
  """What ``--video`` writes: an .mp4 path, the frame size and the camera."""

  path: Path
  width: int
  height: int
  camera: str | int  # a camera name, or an index (-1: the free camera)


def run_config(run_dir: Path) -> TrainConfig:
  """The resolved config of the run in ``run_dir`` (one run: a sweep's grid point, not its top)."""
  return priors.read_run_config(run_dir, str(run_dir))


def saved_steps(run_dir: Path) -> tuple[list[int], list[int]]:
  """The steps of the run's checkpoints and of its saved potentials."""
  return (
    checkpoint.steps(run_dir / rundir.CHECKPOINTS),
    checkpoint.steps(run_dir / rundir.POTENTIALS),
  )


def choose_step(run_dir: Path, step: int | None) -> int:
  """``step`` if a checkpoint or potential is kept there (None: the latest), else an error
  that lists the available steps."""
  available = sorted(set().union(*saved_steps(run_dir)))
  if step is None and available:
    return available[-1]
  if step not in available:
    listed = ", ".join(map(str, available)) or "none (no checkpoints/ or potentials/)"
    raise TapjaxError(
      f"{run_dir} keeps no checkpoint or potential at step {step}; available: {listed}"
    )
  return step


def load_policy(run_dir: Path, config: TrainConfig, step: int) -> Policy:
  """The actor of every seed at ``step``: the online actor of the checkpoint there (the full
  train state is restored, the frozen prior of tap-same/cross/hurl loaded as a resume does),
  else the target actor of the saved potential (``tapjax.shaping.priors.restore_targets``)."""
  in_checkpoints, _ = saved_steps(run_dir)
  if step not in in_checkpoints:
    targets, step = priors.restore_targets(run_dir, config, step)
    return Policy(targets.actor, step, f"target actor of {rundir.POTENTIALS}/{step}")
  check_intact(run_dir, step)
  states = restore_train_state(run_dir, config, step, without_buffers=True)
  return Policy(states.agent.actor_params, step, f"online actor of checkpoints/{step}")


def check_intact(run_dir: Path, step: int) -> None:
  """Refuses a damaged checkpoint ``step`` (``checkpoint.check_intact``) in one line that names
  it and the newest older one that reads, as the ``--step`` to give. Eval does not switch to
  it by itself: its returns, and the evals.csv row it compares them with, are those of the
  step asked for."""
  directory = run_dir / rundir.CHECKPOINTS
  try:
    checkpoint.check_intact(directory, step)
  except checkpoint.DamagedCheckpoint as e:
    try:
      older, _ = checkpoint.latest_intact(directory, before=step)
    except TapjaxError:
      raise TapjaxError(f"{e}; no older checkpoint is kept that reads") from e
    raise TapjaxError(
      f"{e}; the older kept checkpoint {older} reads: tapjax eval {run_dir} --step {older}"
    ) from e


def restore_train_state(
  run_dir: Path, config: TrainConfig, step: int, without_buffers: bool = False
) -> Any:
  """Every member's train state at ``checkpoints/step`` of ``run_dir`` (trained with the resolved
  ``config``): the state the trainer builds, its frozen prior (tap-same/cross/hurl) loaded as a
  resume does, restored leaf by path; the replay buffers left at their initial values if
  ``without_buffers``."""
  from tapjax.plan import make_plan

  like = make_plan(config).abstract_state()
  directory = run_dir / rundir.CHECKPOINTS
  return checkpoint.restore(directory, step, like, without_buffers=without_buffers)


def evaluate_episodes(config: TrainConfig, actor_params: Any, episodes: int) -> dict[str, Any]:
  """Every seed's actor (leaves [seeds, ...]) scored by the run's own evaluation, batched over
  seeds as the trainer batches it: ``{"return": [seeds, episodes]}``, with ``"success"`` for a
  task that has a success test (``tapjax.evaluate.make_evaluate``)."""
  from tapjax.envs import jit, make_env
  from tapjax.evaluate import make_evaluate

  env = make_env(config.task, config.episode_length)
  evaluate = make_evaluate(env, priors.prior_agent(config).act, episodes)
  scores = jit(config.task, jax.vmap(evaluate))(actor_params, sweep.member_seeds(config))
  return {k: np.asarray(v) for k, v in jax.device_get(scores).items()}


def evaluate_returns(config: TrainConfig, actor_params: Any, episodes: int) -> np.ndarray:
  """``evaluate_episodes``'s returns, [seeds, episodes]."""
  return evaluate_episodes(config, actor_params, episodes)["return"]


def rollout(env, act, actor_params: Any, key: chex.Array) -> tuple[Any, chex.Array, chex.Array]:
  """One deterministic episode from ``env.reset(key)``, as ``make_evaluate`` plays each: the
  Playground states before each step (leaves [T, ...]), the scored rewards [T] (0 from a
  physics fault on, where the episode stops scoring) and alive [T] (no fault before the step)."""

  def body(carry, _):
    state, alive = carry
    state_next, transition, info = env.step(state, act(actor_params, state.pipeline.obs))
    scored = alive & info.valid
    return (state_next, scored), (state.pipeline, jnp.where(scored, transition.r_t, 0.0), alive)

  init = (env.reset(key), jnp.ones((), bool))
  _, (pipelines, rewards, alive) = jax.lax.scan(body, init, None, length=env.episode_length)
  return pipelines, rewards, alive


def first_episode(config: TrainConfig, actor_params: Any, seed: int, episodes: int):
  """Episode 0 of ``make_evaluate``'s ``episodes`` for run seed ``seed`` (its initial state):
  the host-side list of Playground states while it scores, and its return."""
  from tapjax.envs import jit, make_env
  from tapjax.evaluate import eval_keys

  env = make_env(config.task, config.episode_length)
  key = eval_keys(seed, episodes)[0]
  act = priors.prior_agent(config).act
  episode = jit(config.task, functools.partial(rollout, env, act))(actor_params, key)
  pipelines, rewards, alive = jax.device_get(episode)
  trajectory = [jax.tree.map(lambda x, t=t: x[t], pipelines) for t in range(int(alive.sum()))]
  return trajectory, float(rewards.sum())


def parse_camera(camera: str | None, mj_model) -> str | int:
  """``--camera`` as a model camera name or index (-1: the free camera); None: the model's
  camera 0 (dm_control's default view), or the free camera if it has none."""
  if camera is None:
    return 0 if mj_model.ncam else -1
  names = [mj_model.camera(i).name for i in range(mj_model.ncam)]
  if camera in names:
    return camera
  if camera.lstrip("-").isdigit() and -1 <= int(camera) < mj_model.ncam:
    return int(camera)
  raise TapjaxError(
    f"unknown --camera {camera!r}; valid: {', '.join(names) or 'none named'}, an index "
    f"0..{mj_model.ncam - 1}, or -1 (the free camera)"
  )


def check_video(args: argparse.Namespace, mj_model) -> Video:
  """The ``--video`` options, checked against the task's model; then imageio-ffmpeg and a
  working GL context of that size (one-line errors naming what to install)."""
  path = Path(args.video)
  if path.suffix != ".mp4":
    raise TapjaxError(f"--video {path}: the file name must end in .mp4")
  if not path.parent.is_dir():
    raise TapjaxError(f"--video {path}: directory {path.parent} does not exist")
  given = {"width": args.width, "height": args.height}
  size = {name: DEFAULT_SIZE[name] if v is None else v for name, v in given.items()}
  limits = {"width": mj_model.vis.global_.offwidth, "height": mj_model.vis.global_.offheight}
  for name, value in size.items():
    if not (16 <= value <= limits[name] and value % 2 == 0):
      raise TapjaxError(
        f"--{name} {value}: must be an even number from 16 to {limits[name]} (the model's "
        "offscreen buffer; H.264 needs even sizes)"
      )
  camera = parse_camera(args.camera, mj_model)
  try:
    import imageio_ffmpeg  # noqa: F401
  except ImportError as e:
    raise TapjaxError("--video needs imageio-ffmpeg: pip install tapjax[video]") from e
  import mujoco

  try:
    mujoco.Renderer(mj_model, size["height"], size["width"]).close()
  except Exception as e:  # GL backends raise many types; the user needs one line
    first = str(e).splitlines()[0] if str(e) else type(e).__name__
    gl = os.environ.get("MUJOCO_GL", "")
    raise TapjaxError(
      f"--video needs a working OpenGL (MUJOCO_GL={gl!r}: {first}); {GL_PACKAGES}"
    ) from e
  return Video(path, size["width"], size["height"], camera)


def write_video(task: str, trajectory: list, video: Video) -> tuple[int, float]:
  """Renders ``trajectory`` (Playground states) with the task env's ``render`` and writes it as
  H.264 at the control rate (1 / ctrl_dt frames per second); returns (frames, fps)."""
  import imageio_ffmpeg

  from tapjax.envs import load_task

  env = load_task(task)
  frames = env.render(trajectory, height=video.height, width=video.width, camera=video.camera)
  fps = 1.0 / env.dt
  writer = imageio_ffmpeg.write_frames(
    str(video.path), (video.width, video.height), fps=fps, codec="libx264", macro_block_size=2
  )
  with warnings.catch_warnings():  # ffmpeg is exec'd right after the fork: JAX's threads are safe
    warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
    writer.send(None)
  try:
    for frame in frames:
      writer.send(np.ascontiguousarray(frame))
  finally:
    writer.close()
  return len(frames), fps


def logged_return(run_dir: Path, step: int, seed: int) -> float | None:
  """The evals.csv return of ``seed`` at ``step`` (None if not logged)."""
  rows = rundir.read_csv(run_dir / rundir.EVALS)  # [] if the run logged none
  rows = [r for r in rows if r["step"] == step and r["seed"] == seed]
  return rows[0]["return"] if rows else None


def parser() -> argparse.ArgumentParser:
  p = argparse.ArgumentParser(prog="tapjax eval", description=__doc__.split("\n\n")[0])
  p.add_argument("run_dir", metavar="RUN_DIR", type=Path)
  p.add_argument(
    "--step", type=int, default=None, help="a kept checkpoint or potential (default: the latest)"
  )
  p.add_argument("--seed", type=int, default=0, help="the run's seed index, 0..seeds-1")
  p.add_argument("--episodes", type=int, default=None, help="default: the run's --eval-episodes")
  p.add_argument("--video", default=None, metavar="FILE.mp4", help="render the first episode")
  p.add_argument(
    "--camera", default=None, help="camera name or index, -1: free (default: the model's camera 0)"
  )
  p.add_argument("--width", type=int, default=None, help="video frame width (default: 320)")
  p.add_argument("--height", type=int, default=None, help="video frame height (default: 240)")
  return p


def main(argv: list[str] | None = None) -> dict[str, Any]:
  """``tapjax eval``: prints one line per episode and the mean; returns what it printed."""
  args = parser().parse_args(argv)
  run_dir = args.run_dir
  config = run_config(run_dir)
  if not 0 <= args.seed < config.seeds:
    raise TapjaxError(
      f"--seed {args.seed} is out of range: the run has {config.seeds} seeds "
      f"(valid: 0..{config.seeds - 1})"
    )
  episodes = config.eval_episodes if args.episodes is None else args.episodes
  if episodes < 1:
    raise TapjaxError(f"--episodes must be a positive integer, got {episodes}")
  step = choose_step(run_dir, args.step)
  video = None
  if args.video is None and (args.camera, args.width, args.height) != (None, None, None):
    raise TapjaxError("--camera, --width and --height are only with --video FILE.mp4")
  if args.video is not None:
    from tapjax.envs import load_task

    video = check_video(args, load_task(config.task).mj_model)
  policy = load_policy(run_dir, config, step)
  seed = config.seed + args.seed
  scores = evaluate_episodes(config, policy.actor_params, episodes)
  returns = scores["return"][args.seed]
  success = scores["success"][args.seed] if "success" in scores else None
  mean = float(returns.mean())
  print(
    f"{run_dir}: {config.algo} {config.shaping} {config.task}, seed {seed}, step {step}, "
    f"{policy.source}"
  )
  for i, r in enumerate(returns):
    print(
      f"episode {i}: {float(r):.3f}" + ("" if success is None else f", success {int(success[i])}")
    )
  logged = logged_return(run_dir, step, seed)
  n = config.eval_episodes
  same = (
    "" if logged is None else f"; evals.csv (step {step}, seed {seed}, {n} episodes): {logged:.3f}"
  )
  print(f"mean over {episodes} episodes: {mean:.3f}{same}")
  result = {"step": step, "seed": seed, "source": policy.source, "returns": returns, "mean": mean}
  if success is not None:
    result["success_rate"] = float(success.mean())
    print(f"success rate: {int(success.sum())} of {episodes} episodes")
  if video is not None:
    params = jax.tree.map(lambda x: x[args.seed], policy.actor_params)
    trajectory, ret = first_episode(config, params, seed, episodes)
    frames, fps = write_video(config.task, trajectory, video)
    print(f"video: episode 0 (return {ret:.3f}), {frames} frames at {fps:g} fps -> {video.path}")
    result |= {"video_return": ret, "frames": frames, "fps": fps}
  return result
