"""Orbax checkpoints of the complete train state (atomic writes, keep the last K).

The train state is saved as a flat ``{index: array}`` dict of its non-empty leaves: MJX's
``Data`` holds zero-size arrays, which orbax refuses to write, and a flat layout lets a
restore compare every leaf's shape with the expected state and say which one differs.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

from tapjax.errors import TapjaxError


def _manager(directory: Path, keep: int | None = None) -> ocp.CheckpointManager:
  options = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True)
  return ocp.CheckpointManager(Path(directory).absolute(), options=options)


def _flat(state: Any) -> tuple[list[Any], list[str]]:
  leaves_with_paths = jax.tree_util.tree_flatten_with_path(state)[0]
  return [leaf for _, leaf in leaves_with_paths], [
    jax.tree_util.keystr(p) for p, _ in leaves_with_paths
  ]


BUFFERS = ".replay"  # path prefix of the replay buffer leaves in a TrainState


def _payload(leaves: list[Any], paths: list[str] | None = None, skip: str | None = None):
  return {
    f"{i:05d}": leaf
    for i, leaf in enumerate(leaves)
    if math.prod(np.shape(leaf)) > 0 and not (skip and paths[i].startswith(skip))
  }


def save(
  directory: Path, step: int, state: Any, keep: int | None = 2, buffers: bool = True
) -> None:
  """Saves ``state`` as checkpoint ``step`` (keeping the last ``keep``, None: all); orbax
  writes to a temp dir and renames it, so a crash mid-write leaves the last good one.
  ``buffers=False`` leaves out the replay buffers of a TrainState."""
  leaves, paths = _flat(state)
  mngr = _manager(directory, keep)
  try:
    payload = _payload(leaves, paths, None if buffers else BUFFERS)
    mngr.save(step, args=ocp.args.StandardSave(payload))
    mngr.wait_until_finished()
  except OSError as e:
    raise TapjaxError(f"cannot write checkpoint {step} to {directory}: {e}") from e
  finally:
    mngr.close()


def steps(directory: Path) -> list[int]:
  if not Path(directory).exists():
    return []
  mngr = _manager(directory)
  try:
    return sorted(mngr.all_steps())
  finally:
    mngr.close()


def _check_layout(
  item_dir: Path, step: int, abstract: dict, paths: list[str], without_buffers: bool
) -> set[str]:
  """Compares stored leaf shapes with the expected ones before orbax reads any data; returns
  the names of the stored leaves."""
  if not item_dir.exists():
    raise TapjaxError(f"checkpoint {step} is missing or incomplete: no {item_dir}")
  meta = ocp.StandardCheckpointer().metadata(item_dir.absolute())  # orbax needs absolute paths
  tree = getattr(meta, "item_metadata", meta)
  if tree is None:
    raise TapjaxError(f"checkpoint {step} in {item_dir.parent.parent} has no readable metadata")
  stored = dict(tree)
  missing = [n for n in abstract if n not in stored]
  if missing and all(paths[int(n)].startswith(BUFFERS) for n in missing):
    if not without_buffers:
      raise TapjaxError(
        f"checkpoint {step} in {item_dir.parent.parent} holds no replay buffers (saved with "
        "--no-checkpoint-buffers); pass --resume-without-buffers to continue with empty "
        "buffers: the stored transitions are lost, the run refills them with --start-steps "
        "steps of uniformly random actions (counted as steps) before it updates again, and it "
        "no longer matches an uninterrupted run"
      )
    abstract = {n: v for n, v in abstract.items() if n in stored}
  for name in sorted(set(stored) | set(abstract)):
    have = tuple(stored[name].shape) if name in stored else None
    want = tuple(abstract[name].shape) if name in abstract else None
    if have != want:
      where = paths[int(name)] if int(name) < len(paths) else f"leaf {name}"
      raise TapjaxError(
        f"checkpoint {step} in {item_dir.parent.parent} does not match this run: {where} has "
        f"shape {have}, expected {want} (different config, seeds or task?)"
      )
  return set(stored)


def restore(directory: Path, step: int, like: Any, without_buffers: bool = False) -> Any:
  """Restores checkpoint ``step`` into the structure (and shapes) of ``like``. With
  ``without_buffers``, a checkpoint saved without replay buffers restores with ``like``'s."""
  leaves, paths = _flat(like)
  abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, _payload(leaves))
  mngr = _manager(directory)
  try:
    item_dir = Path(directory) / str(step) / "default"
    stored = _check_layout(item_dir, step, abstract, paths, without_buffers)
    abstract = {n: v for n, v in abstract.items() if n in stored}
    restored = mngr.restore(step, args=ocp.args.StandardRestore(abstract))
  except TapjaxError:
    raise
  except Exception as e:  # orbax raises many types; the user needs one line
    first = str(e).splitlines()[0] if str(e) else ""
    raise TapjaxError(
      f"cannot restore checkpoint {step} from {directory}: {type(e).__name__}: {first}"
    ) from e
  finally:
    mngr.close()
  new_leaves = [restored.get(f"{i:05d}", leaf) for i, leaf in enumerate(leaves)]
  return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(like), new_leaves)


def restore_latest(directory: Path, like: Any, without_buffers: bool = False) -> tuple[Any, int]:
  available = steps(directory)
  if not available:
    raise TapjaxError(f"no checkpoint found in {directory}")
  return restore(directory, available[-1], like, without_buffers), available[-1]
