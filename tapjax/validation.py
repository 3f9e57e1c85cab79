"""The whole check of a run's config, before any work: each part checks what is its own, and
this module only calls them in order (the config's fields, the task, the agent, the shaping
method, then the sweep and each of its grid points as a run of its own). Every failure is a
one-line ``TapjaxError`` naming the bad flag and what is valid.
"""

from __future__ import annotations

from tapjax import agents, shaping, sweep
from tapjax.config import TrainConfig, check_fields
from tapjax.errors import TapjaxError
from tapjax.tasks import task_spec


def validate(config: TrainConfig) -> None:
  """Raises a one-line ``TapjaxError`` for a config no run can train (``config`` resolved:
  ``tapjax.config.resolve``)."""
  _validate_one(config)
  if config.sweep:
    sweep.validate(config)
    for point in sweep.points(config):
      try:
        _validate_one(sweep.point_config(config, point))
      except TapjaxError as e:
        raise TapjaxError(f"--sweep point {point.name}: {e}") from None


def _validate_one(config: TrainConfig) -> None:
  task_spec(config.task)
  check_fields(config)
  agents.validate(config)
  shaping.validate(config)
