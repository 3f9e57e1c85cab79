"""More hardware: the members sharded over local devices, and processes on several hosts.

Devices: ``make_mesh`` lays a 1-D mesh (axis ``MEMBERS``) over local devices;
``compile_trainer`` shards every array's member axis over it. A member count that the device
count does not divide is refused rather than padded: a padded member costs as much as a real one
and its outputs would be thrown away, and checkpoints would hold members that no run asked for.

Hosts: ``initialize`` starts JAX's distributed runtime (``jax.distributed.initialize``) from
flags or its standard environment (``JAX_COORDINATOR_ADDRESS`` with ``JAX_NUM_PROCESSES`` and
``JAX_PROCESS_ID``, or a SLURM/Open MPI job, which JAX detects). No member ever reads another's
state, so a process needs no collective: process p trains its own contiguous share of the
seeds on its local devices and owns its own run directory, ``RUN_DIR/process-p`` (config,
CSVs, checkpoints and potentials of its members, resumable on its own). The runtime supplies
the process's identity and device set.
"""

from __future__ import annotations

import os
from typing import Any, NamedTuple

import jax

from tapjax.errors import TapjaxError


def choose_devices(requested: int, members: int, available: int) -> int:
  """How many devices to shard ``members`` over: ``requested`` (0: all ``available``, or the
  most of them that divides ``members``), with a one-line error for an impossible request."""
  if requested < 0:
    raise TapjaxError(f"--devices must be >= 0 (0: all local devices), got {requested}")
  if requested > available:
    raise TapjaxError(
      f"--devices {requested}: only {available} local device(s) here "
      f"({jax.default_backend()}); pass --devices 0 for all of them"
    )
  if requested == 0:
    return max(d for d in range(1, available + 1) if members % d == 0)
  if members % requested:
    raise TapjaxError(
      f"--devices {requested} does not divide the {members} members (grid points x --seeds); "
      f"each device trains an equal share and padding would train throwaway members: pick a "
      f"divisor of {members}, or a member count divisible by {requested}"
    )
  return requested


MEMBERS = "members"
"""The device mesh axis that the members (grid points x seeds) are sharded over."""


def member_sharding(mesh: Any) -> Any:
  """Every array's leading (member) axis split over ``mesh``'s devices."""
  return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec(MEMBERS))


def make_mesh(requested: int, members: int) -> Any:
  """A 1-D mesh over the chosen local devices, or None for one device (plain ``jit``)."""
  local = jax.local_devices()
  n = choose_devices(requested, members, len(local))
  if n == 1:
    return None
  return jax.sharding.Mesh(local[:n], (MEMBERS,))


class Process(NamedTuple):
  index: int
  count: int


ENV_VARS = ("JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID")


def initialize(
  coordinator: str | None = None, num_processes: int | None = None, process_id: int | None = None
) -> Process:
  """Joins a multi-process job if one is described (flags, else ``ENV_VARS``, else a cluster
  JAX detects when ``JAX_COORDINATOR_ADDRESS`` is unset but ``SLURM_JOB_ID`` is set); a
  single process otherwise. Must run before any JAX computation."""
  env = os.environ
  coordinator = coordinator or env.get("JAX_COORDINATOR_ADDRESS")
  if num_processes is None and env.get("JAX_NUM_PROCESSES"):
    num_processes = int(env["JAX_NUM_PROCESSES"])
  if process_id is None and env.get("JAX_PROCESS_ID"):
    process_id = int(env["JAX_PROCESS_ID"])
  in_slurm = "SLURM_JOB_ID" in env and int(env.get("SLURM_NTASKS", "1")) > 1
  if coordinator is None and num_processes is None and process_id is None and not in_slurm:
    return Process(0, 1)
  if num_processes == 1:
    return Process(0, 1)
  try:
    jax.distributed.initialize(coordinator, num_processes, process_id)
  except (ValueError, TypeError, RuntimeError) as e:
    first = str(e).splitlines()[0] if str(e) else type(e).__name__
    raise TapjaxError(
      f"cannot join the multi-process job (coordinator {coordinator}, {num_processes} "
      f"processes, this one {process_id}): {first}"
    ) from e
  # Arrays made outside a jit (env constants, initial values) go to this process's devices.
  jax.config.update("jax_default_device", jax.local_devices()[0])
  return Process(jax.process_index(), jax.process_count())


def process_share(seed: int, seeds: int, process: Process) -> tuple[int, int]:
  """(first seed, seed count) that ``process`` trains of ``seeds`` seeds from ``seed``: equal
  contiguous shares, so process p's members are seeds seed + p * seeds / count onwards of every
  grid point."""
  if seeds % process.count:
    raise TapjaxError(
      f"--seeds {seeds} is not divisible by the {process.count} processes: each trains an "
      "equal share of the seeds"
    )
  share = seeds // process.count
  return seed + process.index * share, share
