"""tapjax's own MJX Control Suite: DeepMind Control Suite tasks rebuilt from dm_control's models
and task code, one module per dm_control environment, each checked against dm_control itself.

The paper's task names (``humanoid_walk``, ...) mean these tasks; MuJoCo Playground's ports stay
available as ``playground/<task>`` (``tapjax.envs``). Each task is a ``base.DmControlEnv``, a
brax ``envs.Env`` on MJX (``reset``, ``step``, ``mj_model``, ``mjx_model``, ``render``...), so
the trainer, evaluation and video rendering use it as they use a Playground task. The checks
against dm_control (native MuJoCo) are in tests/test_port_<environment>.py.

Adding a task is its module here plus one line in ``PORTS``. This module imports neither
MuJoCo nor JAX, so listing tasks stays cheap; ``load`` imports the task's module.
"""

from __future__ import annotations

import importlib
from typing import Any, NamedTuple


class PortSpec(NamedTuple):
  """Where a task lives and its sizes (recorded, checked against the env by tests)."""

  module: str  # tapjax.ports.<module>, named after the dm_control environment
  factory: str  # a function of that module: () -> base.DmControlEnv
  obs_dim: int
  action_dim: int
  # XLA options for every program that runs this task (``tapjax.envs.jit``), as (name, value)
  # pairs: a model that XLA:CPU's defaults compile badly gets its fix here, per task.
  compiler_options: tuple[tuple[str, Any], ...] = ()
  episode_length: int = 1000  # the task's own time limit, in control steps (dm_control's 1000)
  max_reward: float = 1.0  # a step's reward lies in [0, max_reward] (dm_control's: [0, 1])
  origin: str = "dm_control"  # whose model and task code the port reproduces


# XLA:CPU's fusion emitters (the default of the jaxlib in requirements.lock) emit a deep
# elementwise fusion element by element and recompute the subexpressions its elements share.
# The Sawyer arm's kinematic chain is 13 bodies deep, and MJX's kinematics on it became fusions
# whose emitted code ran 415 ms per call (jit(mjx.kinematics), one env) against 0.81 ms with
# the legacy emitters (experiments/metaworld_reach/PORT_NOTES.md, section 7). The shallow DMC
# models do not need it: on humanoid_walk the legacy emitters cut compile by ~25% but train
# ~10% slower.
LEGACY_FUSION_EMITTERS = (("xla_cpu_use_fusion_emitters", False),)


PORTS: dict[str, PortSpec] = {
  "cartpole_balance": PortSpec("cartpole", "balance", 5, 1),
  "cartpole_balance_sparse": PortSpec("cartpole", "balance_sparse", 5, 1),
  "cartpole_swingup": PortSpec("cartpole", "swingup", 5, 1),
  "cartpole_swingup_sparse": PortSpec("cartpole", "swingup_sparse", 5, 1),
  "finger_spin": PortSpec("finger", "spin", 9, 2),
  "finger_turn_easy": PortSpec("finger", "turn_easy", 12, 2),
  "finger_turn_hard": PortSpec("finger", "turn_hard", 12, 2),
  "fish_upright": PortSpec("fish", "upright", 21, 5),
  "fish_swim": PortSpec("fish", "swim", 24, 5),
  "hopper_stand": PortSpec("hopper", "stand", 15, 4),
  "hopper_hop": PortSpec("hopper", "hop", 15, 4),
  # Meta-World's reach-v3 (tapjax/ports/metaworld_reach.py), not a Control Suite task.
  # Meta-World's episodes are max_path_length = 500 steps; its v2 reward is 10 * a tolerance.
  "metaworld_reach": PortSpec(
    "metaworld_reach", "reach", 39, 4, LEGACY_FUSION_EMITTERS, 500, 10.0, "Meta-World 3.1.1"
  ),
  "humanoid_stand": PortSpec("humanoid", "stand", 67, 21),
  "humanoid_walk": PortSpec("humanoid", "walk", 67, 21),
  "humanoid_run": PortSpec("humanoid", "run", 67, 21),
  "quadruped_walk": PortSpec("quadruped", "walk", 78, 12),
  "quadruped_run": PortSpec("quadruped", "run", 78, 12),
  "walker_stand": PortSpec("walker", "stand", 24, 6),
  "walker_walk": PortSpec("walker", "walk", 24, 6),
  "walker_run": PortSpec("walker", "run", 24, 6),
}


METAWORLD_PREFIX = "metaworld_"
"""tapjax's Meta-World tasks: ``metaworld_<task>`` is Meta-World's ``<task>-v3``."""


def load(name: str) -> Any:
  """Builds the task registered as ``name`` (a ``KeyError`` for an unknown name)."""
  spec = PORTS[name]
  module = importlib.import_module(f"{__name__}.{spec.module}")
  return getattr(module, spec.factory)()
