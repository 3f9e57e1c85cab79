"""tapjax's own MJX ports of DeepMind Control Suite tasks that MuJoCo Playground does not ship.

Each port is a Playground ``mjx_env.MjxEnv`` subclass (``reset``, ``step``, ``mj_model``,
``mjx_model``, ``render``...), so the trainer, evaluation and video rendering use it like any
Playground task; ``tapjax.envs`` joins these names to its task registry (``TaskSpec.source ==
"tapjax"``). A port is checked against DeepMind's own dm_control (native MuJoCo) in
tests/test_ports.py.

Adding a port is its module here plus one line in ``PORTS``. This module imports neither
MuJoCo nor JAX, so listing tasks stays cheap; ``load`` imports the port's module.
"""

from __future__ import annotations

import importlib
from typing import Any, NamedTuple


class PortSpec(NamedTuple):
  """Where a port lives and its sizes (recorded, checked against the env by tests)."""

  module: str  # tapjax.ports.<module>
  factory: str  # a function of that module: (config_overrides=None) -> MjxEnv
  obs_dim: int
  action_dim: int


PORTS: dict[str, PortSpec] = {
  "quadruped_walk": PortSpec("quadruped", "walk", 78, 12),
  "quadruped_run": PortSpec("quadruped", "run", 78, 12),
}


def load(name: str, config_overrides: dict[str, Any] | None = None) -> Any:
  """Builds the port registered as ``name`` (a ``KeyError`` for an unknown name)."""
  spec = PORTS[name]
  module = importlib.import_module(f"{__name__}.{spec.module}")
  return getattr(module, spec.factory)(config_overrides=config_overrides)
