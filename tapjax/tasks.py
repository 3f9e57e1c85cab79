"""The task table: every task's name, sizes and where it lives, and the paper's tasks MJX cannot
run. Data only: it imports neither MuJoCo nor JAX (``tapjax.config`` reads task names from it,
``tapjax.envs`` builds the environments).
"""

from __future__ import annotations

import re
from typing import Any, NamedTuple

from tapjax import ports
from tapjax.errors import TapjaxError

_NO_DOG = (
  "MJX's JAX backend cannot simulate DeepMind's dog: mjx.put_model refuses its ({}, box) "
  "collisions, and the model uses the noslip solver (noslip_iterations 4), which that backend "
  "lacks (experiments/suite_ports/dog_check.py); MJX's Warp backend (GPU) or native MuJoCo "
  "would simulate it"
)

UNAVAILABLE: dict[str, str] = {
  "dog_stand": _NO_DOG.format("ellipsoid"),
  "dog_walk": _NO_DOG.format("ellipsoid"),
  "dog_trot": _NO_DOG.format("ellipsoid"),
  "dog_run": _NO_DOG.format("ellipsoid"),
  "dog_fetch": _NO_DOG.format("ellipsoid and cylinder"),
}
"""Tasks of the paper's environments that MJX cannot simulate, with what MJX said when given
DeepMind's model (measured with mujoco-mjx 3.17: experiments/suite_ports/dog_check.py)."""


class TaskSpec(NamedTuple):
  """Static facts of one task; ``obs_dim``/``action_dim`` are checked against the env by tests."""

  playground_name: str  # Playground's env name; for a tapjax port, its name in tapjax.ports
  obs_dim: int
  action_dim: int
  source: str = "playground"  # "playground" (MuJoCo Playground's port) or "tapjax" (tapjax.ports)
  compiler_options: tuple[tuple[str, Any], ...] = ()  # ports.PortSpec.compiler_options
  episode_length: int = 1000  # the task's own time limit (TrainConfig's episode_length=0)
  max_reward: float = 1.0  # a step's reward lies in [0, max_reward]
  origin: str = "dm_control"  # a tapjax port: whose model and task code it reproduces


PLAYGROUND_PREFIX = "playground/"
"""How Playground's ports are spelled: ``playground/cartpole_balance``."""


def _snake(name: str) -> str:
  return re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()


# Adding a task is one line. Dimensions are recorded so that `tapjax tasks` and prior-shape
# checks need not compile 25 MuJoCo models (about 40 s); tests/test_envs.py verifies each one.
_PLAYGROUND_TASKS = {
  "AcrobotSwingup": (6, 1),
  "AcrobotSwingupSparse": (6, 1),
  "BallInCup": (8, 2),
  "CartpoleBalance": (5, 1),
  "CartpoleBalanceSparse": (5, 1),
  "CartpoleSwingup": (5, 1),
  "CartpoleSwingupSparse": (5, 1),
  "CheetahRun": (17, 6),
  "FingerSpin": (9, 2),
  "FingerTurnEasy": (12, 2),
  "FingerTurnHard": (12, 2),
  "FishSwim": (24, 5),
  "HopperHop": (15, 4),
  "HopperStand": (15, 4),
  "HumanoidStand": (67, 21),
  "HumanoidWalk": (67, 21),
  "HumanoidRun": (67, 21),
  "PendulumSwingup": (3, 1),
  "PointMass": (4, 2),
  "ReacherEasy": (6, 2),
  "ReacherHard": (6, 2),
  "SwimmerSwimmer6": (25, 5),
  "WalkerRun": (24, 6),
  "WalkerStand": (24, 6),
  "WalkerWalk": (24, 6),
}

TASKS: dict[str, TaskSpec] = {
  # tapjax's own suite, checked against dm_control (adding a task: tapjax/ports/__init__.py).
  name: TaskSpec(
    name,
    port.obs_dim,
    port.action_dim,
    "tapjax",
    port.compiler_options,
    port.episode_length,
    port.max_reward,
    port.origin,
  )
  for name, port in ports.PORTS.items()
} | {
  PLAYGROUND_PREFIX + _snake(name): TaskSpec(name, obs, act)
  for name, (obs, act) in _PLAYGROUND_TASKS.items()
}


def file_safe(task: str) -> str:
  """``task`` as one path component: ``playground/walker_walk`` -> ``playground-walker_walk``."""
  return task.replace("/", "-")


def task_spec(task: str) -> TaskSpec:
  """Looks up a task by its snake_case name, or raises a one-line error: what MJX said for a
  paper task it cannot simulate, else the valid names."""
  if task in UNAVAILABLE:
    raise TapjaxError(f"--task {task} is not available: {UNAVAILABLE[task]}")
  if task not in TASKS and task.startswith(ports.METAWORLD_PREFIX):
    ported = sorted(t for t in TASKS if t.startswith(ports.METAWORLD_PREFIX))
    raise TapjaxError(
      f"Meta-World task {task!r} is not ported; ported Meta-World tasks: {', '.join(ported)}"
    )
  if task not in TASKS:
    raise TapjaxError(f"unknown task {task!r}; valid tasks: {', '.join(sorted(TASKS))}")
  return TASKS[task]


def return_range(task: str, episode_length: int) -> tuple[float, float]:
  """The range an undiscounted ``episode_length``-step return of ``task`` lies in: [0, 1000] for
  a Control Suite task's 1000 steps, [0, 5000] for Meta-World's 500 (rewards up to 10)."""
  return 0.0, task_spec(task).max_reward * episode_length
