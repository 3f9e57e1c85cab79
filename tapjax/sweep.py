"""Hyperparameter sweeps: a grid of configs x seeds trained as one batch of members.

A run's *members* are its grid points times its seeds, point-major: member ``g * seeds + i`` is
grid point ``g`` trained with seed ``seed + i``. The fields in ``SWEEPABLE`` change no shape and
no branch of the program, so every member reads them as traced scalars (``hparams``); a run
without ``--sweep`` passes them the same way (one grid point), so member (g, i) runs the same
program as point g's config trained alone with ``--seed seed+i``.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from tapjax.config import TrainConfig
from tapjax.errors import TapjaxError

SWEEPABLE = TrainConfig.traced_fields()
"""Config fields that may vary across the members of one run (``--sweep NAME=V1,V2``): those
``TrainConfig`` marks ``traced``."""

# hurl --hurl-heuristic mc fits its heuristic once, before training, with these fields.
_HURL_FIT_FIELDS = ("gamma", "critic_lr", "expl_noise")


class Point(NamedTuple):
  """One grid point: its swept values and the name of its run directory."""

  values: dict[str, float]
  name: str  # e.g. "critic_lr=0.001,shaping_scale=0"; "" for a run without --sweep


def _format(value: float) -> str:
  """Python's shortest round-trip form (distinct values, distinct names), "1" for 1.0."""
  text = repr(float(value))
  return text[:-2] if text.endswith(".0") else text


def parse(specs: tuple[str, ...]) -> list[tuple[str, tuple[float, ...]]]:
  """``("critic_lr=1e-3,3e-4", ...)`` -> ``[("critic_lr", (0.001, 0.0003)), ...]``, with a
  one-line error for a malformed spec, an unknown or static field, or a repeated field."""
  fields = {f.name for f in dataclasses.fields(TrainConfig)}
  axes, seen = [], set()
  for spec in specs:
    name, sep, values = spec.partition("=")
    name = name.strip().lstrip("-").replace("-", "_")
    if not sep or not name or not values.strip():
      raise TapjaxError(f"--sweep {spec!r} must be NAME=V1,V2,... (e.g. critic_lr=1e-3,3e-4)")
    if name not in SWEEPABLE:
      why = (
        "it changes the program's shapes or branches (task, algo, shaping, sizes, schedules "
        "stay one per run)"
        if name in fields
        else "no such config field"
      )
      raise TapjaxError(f"--sweep cannot vary {name!r}: {why}; sweepable: {', '.join(SWEEPABLE)}")
    if name in seen:
      raise TapjaxError(f"--sweep names {name!r} twice; give all its values in one NAME=V1,V2")
    seen.add(name)
    try:
      parsed = tuple(float(v) for v in values.split(","))
    except ValueError:
      raise TapjaxError(f"--sweep {spec!r}: values must be numbers separated by commas") from None
    if not all(math.isfinite(v) for v in parsed):
      raise TapjaxError(f"--sweep {spec!r}: values must be finite numbers")
    if len(set(parsed)) != len(parsed):
      raise TapjaxError(f"--sweep {spec!r} repeats a value")
    axes.append((name, parsed))
  return axes


def points(config: Any) -> list[Point]:
  """The grid of ``config.sweep`` (the product of its axes, in the order given); one point
  named "" without a sweep."""
  axes = parse(config.sweep)
  if not axes:
    return [Point({}, "")]
  names = [name for name, _ in axes]
  grid = itertools.product(*(values for _, values in axes))
  return [
    Point(
      dict(zip(names, vs, strict=True)),
      ",".join(f"{n}={_format(v)}" for n, v in zip(names, vs, strict=True)),
    )
    for vs in grid
  ]


def point_config(config: Any, point: Point, out: str | None = None) -> Any:
  """Grid point ``point`` of ``config`` as a run of its own (no sweep), in directory ``out``."""
  return dataclasses.replace(config, sweep=(), out=out, **point.values)


def validate(config: Any) -> None:
  """The sweep's own checks (``tapjax.validation.validate`` checks each grid point's config as
  a run of its own)."""
  axes = parse(config.sweep)
  swept = {name for name, _ in axes}
  if config.shaping == "hurl" and config.hurl_heuristic == "mc" and swept & set(_HURL_FIT_FIELDS):
    raise TapjaxError(
      f"--sweep {', '.join(sorted(swept & set(_HURL_FIT_FIELDS)))} with --shaping hurl "
      "--hurl-heuristic mc: the heuristic is fit once, before training, with --gamma, "
      "--critic-lr and --expl-noise; sweep them in separate runs"
    )


def hparams(config: Any, members: int | None = None) -> dict[str, np.ndarray]:
  """Every member's ``SWEEPABLE`` values, ``{name: float32 [members]}``: with a sweep, the
  grid point-major (each point's value repeated ``config.seeds`` times; ``members``, if given,
  must be that count); without, the config's values for ``members`` (default ``seeds``)."""
  grid = points(config)
  if not config.sweep:
    n = config.seeds if members is None else members
    return {name: np.full((n,), getattr(config, name), np.float32) for name in SWEEPABLE}
  rows = [
    {name: point.values.get(name, getattr(config, name)) for name in SWEEPABLE}
    for point in grid
    for _ in range(config.seeds)
  ]
  if members is not None and members != len(rows):
    raise ValueError(f"{members} members given for a grid of {len(rows)}")
  return {name: np.asarray([r[name] for r in rows], np.float32) for name in SWEEPABLE}


def hparams_of(config: Any) -> dict[str, np.ndarray]:
  """One member's ``hp`` for ``config`` alone, ``{name: float32 []}``: what ``Agent.update``
  and the shaping methods read (for calling them outside the trainer)."""
  return {name: np.float32(getattr(config, name)) for name in SWEEPABLE}


def member_seeds(config: Any) -> np.ndarray:
  """Every member's seed, point-major: [seed .. seed+seeds-1] once per grid point."""
  seeds = np.arange(config.seed, config.seed + config.seeds, dtype=np.int32)
  return np.tile(seeds, len(points(config)))


def per_member(tree: Any, config: Any) -> Any:
  """A per-seed pytree (leaves [seeds, ...], e.g. a frozen prior's params) repeated for each
  grid point, point-major like the members: leaves [points * seeds, ...]."""
  n = len(points(config))
  if tree is None or n == 1:
    return tree
  return jax.tree.map(lambda x: np.concatenate([np.asarray(x)] * n), tree)


def with_hparams(config: Any, hp: dict[str, Any]) -> Any:
  """``config`` with its sweepable fields replaced by one member's (traced) values; the
  agents and shaping methods built from it read them as arrays."""
  return dataclasses.replace(config, **{k: jnp.asarray(v, jnp.float32) for k, v in hp.items()})
