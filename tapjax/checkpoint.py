"""Orbax checkpoints of the complete train state (atomic writes, keep the last K), keyed by name.

Every non-empty leaf is saved under its tree path (``jax.tree_util.keystr``, e.g.
``.agent.critic_params['params']['Dense_0']['kernel']``); MJX's ``Data`` holds zero-size
arrays, which orbax refuses to write and which carry nothing. A restore matches leaves by path
and checks each one's shape and dtype before any data is read, and names every path that is
missing, unexpected or different: positions change when code changes, names survive it.

Checkpoints written before this (keyed by leaf index, ``00000``, ``00001``, ...) still restore:
their index is the leaf's position in the state's flattened tree, which the fields renamed
since (``TrainState.prior`` -> ``shaping``, the replay column ``g_tm1`` -> ``extras``) kept,
and each leaf's shape and dtype are checked the same way.

A damaged checkpoint (a file truncated, emptied or missing, e.g. by a full disk or a copy cut
short) raises ``DamagedCheckpoint`` naming it and the file; ``check_intact`` finds one before
anything is restored, by reading every stored value once (``latest_intact``: the newest that
reads, for a resume).
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

from tapjax.errors import TapjaxError

BUFFERS = ".replay"  # path prefix of the replay buffer leaves in a TrainState
_INDEX_KEY = re.compile(r"\d{5}")  # the keys of index-keyed (older) checkpoints
_ITEM = "default"  # the item directory orbax writes in each checkpoint STEP/
_JSON_FILES = ("_METADATA", "_sharding", "array_metadatas")  # an item's JSON files (or folder)


class DamagedCheckpoint(TapjaxError):
  """A checkpoint whose files cannot be read (truncated, emptied or missing); ``step`` says
  which."""

  def __init__(self, directory: Path, step: int, reason: str):
    super().__init__(f"checkpoint {step} in {directory} is damaged ({reason})")
    self.step = step
    self.reason = reason


def _this_process_only() -> ocp.options.MultiprocessingOptions:
  """Every checkpoint belongs to one process (``tapjax.parallel``: process I writes its own
  RUN_DIR/process-I), so orbax must not wait for the other processes of a multi-process job."""
  me = jax.process_index()
  return ocp.options.MultiprocessingOptions(primary_host=me, active_processes={me})


def _manager(directory: Path, keep: int | None = None) -> ocp.CheckpointManager:
  options = ocp.CheckpointManagerOptions(
    max_to_keep=keep, create=True, multiprocessing_options=_this_process_only()
  )
  return ocp.CheckpointManager(Path(directory).absolute(), options=options)


def _named_leaves(state: Any) -> list[tuple[str, Any]]:
  """(path, leaf) for every leaf of ``state``, zero-size ones included, in tree order."""
  return [(jax.tree_util.keystr(p), x) for p, x in jax.tree_util.tree_flatten_with_path(state)[0]]


def _saved(name: str, leaf: Any, buffers: bool = True) -> bool:
  return math.prod(np.shape(leaf)) > 0 and (buffers or not name.startswith(BUFFERS))


def save(
  directory: Path, step: int, state: Any, keep: int | None = 2, buffers: bool = True
) -> None:
  """Saves ``state`` as checkpoint ``step`` (keeping the last ``keep``, None: all); orbax
  writes to a temp dir and renames it, so a crash mid-write leaves the last good one.
  ``buffers=False`` leaves out the replay buffers of a TrainState."""
  payload = {name: leaf for name, leaf in _named_leaves(state) if _saved(name, leaf, buffers)}
  if jax.process_count() > 1:  # orbax refuses process-local jax.Arrays in a multi-process job
    payload = jax.device_get(payload)
  mngr = _manager(directory, keep)
  try:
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


def _first_line(e: BaseException, bare: bool = False) -> str:
  """An exception's message up to its first line break (TensorStore's go on for pages),
  after its type unless ``bare``."""
  text = (str(e).splitlines() or [""])[0].split(" See full TensorStore details")[0]
  return text if bare else f"{type(e).__name__}: {text}"


def check_intact(directory: Path, step: int) -> None:
  """Reads every stored byte of checkpoint ``step`` once, undecoded: the item's JSON files and
  each value of its OCDBT store, one at a time (memory: one chunk). Raises
  ``DamagedCheckpoint`` naming the first file that does not read. Cheaper than a restore (no
  decoding, nothing placed on a device) and free of orbax's concurrent reads, whose failures
  print tracebacks from TensorStore's threads. Python-side, not jittable."""
  import tensorstore as ts

  item_dir = Path(directory) / str(step) / _ITEM
  if not item_dir.is_dir():
    raise DamagedCheckpoint(directory, step, f"no {item_dir}")
  for name in _JSON_FILES:  # those present: orbax's restore names one it needs and lacks
    where = item_dir / name
    for path in sorted(where.iterdir()) if where.is_dir() else [where] if where.exists() else []:
      try:
        json.loads(path.read_bytes())
      except (OSError, ValueError) as e:
        raise DamagedCheckpoint(directory, step, f"{path}: {_first_line(e)}") from e
  if not (item_dir / "manifest.ocdbt").exists():
    return  # not the OCDBT layout tapjax writes; orbax's restore reports what it cannot read
  spec = {"driver": "ocdbt", "base": f"file://{item_dir.absolute()}/"}
  try:  # TensorStore's errors are ValueErrors, naming the file that does not read
    store = ts.KvStore.open(spec, context=ts.Context()).result()  # no cache of earlier reads
    keys = store.list().result()
  except ValueError as e:
    raise DamagedCheckpoint(directory, step, _first_line(e, bare=True)) from e
  for key in keys:
    try:
      found = store.read(key).result().state == "value"
    except ValueError as e:
      found, why = False, _first_line(e, bare=True)
    else:
      why = "listed but missing"
    if not found:
      raise DamagedCheckpoint(directory, step, f"value {key.decode()} in {item_dir}: {why}")


def latest_intact(
  directory: Path, before: int | None = None
) -> tuple[int, list[DamagedCheckpoint]]:
  """The newest checkpoint in ``directory`` (older than ``before``, if given) that
  ``check_intact`` reads, and what is wrong with each newer one (newest first). Raises the
  newest's ``DamagedCheckpoint``, saying that no older one reads, if none does."""
  available = [s for s in steps(directory) if before is None or s < before]
  if not available:
    raise TapjaxError(f"no checkpoint found in {directory}")
  damaged: list[DamagedCheckpoint] = []
  for step in reversed(available):
    try:
      check_intact(directory, step)
      return step, damaged
    except DamagedCheckpoint as e:
      damaged.append(e)
  kept = ", ".join(map(str, available[:-1]))
  older = f"the older kept checkpoints ({kept}) are damaged too" if kept else "no older one is kept"
  raise DamagedCheckpoint(directory, available[-1], f"{damaged[0].reason}; {older}")


def set_aside(directory: Path, step: int) -> Path:
  """Renames checkpoint ``step`` to ``STEP.damaged`` (``STEP.damaged-2``, ... if taken), out
  of ``steps``' sight, so that a resume from an older one saves ``step`` anew; returns where it
  went. The files are kept for a look."""
  source = Path(directory) / str(step)
  target, n = source.with_name(f"{step}.damaged"), 1
  while target.exists():
    n += 1
    target = source.with_name(f"{step}.damaged-{n}")
  source.rename(target)
  return target


def _stored_layout(item_dir: Path, step: int) -> dict[str, Any]:
  """The stored leaves' metadata (shape, dtype) by key, read before any data."""
  directory = item_dir.parent.parent
  if not item_dir.exists():
    raise DamagedCheckpoint(directory, step, f"no {item_dir}")
  # The item's handler, not a Checkpointer: a Checkpointer also looks for step metadata in the
  # item's folder, which the manager writes one level up, and logs a warning on every restore.
  handler = ocp.StandardCheckpointHandler(multiprocessing_options=_this_process_only())
  try:
    meta = handler.metadata(item_dir.absolute())  # orbax needs absolute paths
  finally:
    handler.close()
  tree = getattr(meta, "item_metadata", meta)
  if tree is None:
    raise DamagedCheckpoint(directory, step, f"no readable metadata in {item_dir}")
  return dict(tree)


def _listed(names: list[str], limit: int = 4) -> str:
  more = f" and {len(names) - limit} more" if len(names) > limit else ""
  return ", ".join(names[:limit]) + more


def _describe(leaf: Any) -> str:
  return f"{tuple(leaf.shape)} {np.dtype(leaf.dtype).name}"


def _check_layout(
  where: str, step: int, stored: dict[str, Any], expected: dict[str, Any], without_buffers: bool
) -> list[str]:
  """Compares the stored leaves (by path) with the expected ones; returns the paths to read.
  A checkpoint without replay buffers restores only with ``without_buffers``."""
  missing = [n for n in expected if n not in stored]
  if missing and all(n.startswith(BUFFERS) for n in missing):
    if not without_buffers:
      raise TapjaxError(
        f"checkpoint {step} in {where} holds no replay buffers (saved with "
        "--no-checkpoint-buffers); pass --resume-without-buffers to continue with empty "
        "buffers: the stored transitions are lost, the run refills them with --start-steps "
        "steps of uniformly random actions (counted as steps) before it updates again, and it "
        "no longer matches an uninterrupted run"
      )
    missing = []
  unexpected = [n for n in stored if n not in expected]
  differ = [
    f"{n} is {_describe(stored[n])}, expected {_describe(expected[n])}"
    for n in expected
    if n in stored
    and (
      tuple(stored[n].shape) != tuple(expected[n].shape)
      or np.dtype(stored[n].dtype) != np.dtype(expected[n].dtype)
    )
  ]
  problems = []
  if missing:
    problems.append(f"missing {_listed(missing)}")
  if unexpected:
    problems.append(f"unexpected {_listed(unexpected)}")
  if differ:
    problems.append(_listed(differ, 2))
  if problems:
    raise TapjaxError(
      f"checkpoint {step} in {where} does not match this run: {'; '.join(problems)} "
      "(different config, seeds or task?)"
    )
  return [n for n in expected if n in stored]


def restore(directory: Path, step: int, like: Any, without_buffers: bool = False) -> Any:
  """Restores checkpoint ``step`` into the structure (shapes, dtypes) of ``like``, leaf by
  path. With ``without_buffers``, a checkpoint saved without replay buffers restores with
  ``like``'s. Index-keyed checkpoints (written before paths) restore by leaf position."""
  named = _named_leaves(like)
  item_dir = Path(directory) / str(step) / _ITEM
  mngr = _manager(directory)
  try:
    stored = _stored_layout(item_dir, step)
    legacy = bool(stored) and all(_INDEX_KEY.fullmatch(k) for k in stored)
    # The key each expected leaf is stored under: its path, or (legacy) its position.
    key_of = {
      name: f"{i:05d}" if legacy else name
      for i, (name, leaf) in enumerate(named)
      if _saved(name, leaf)
    }
    if legacy:  # stored positions by the path they hold today; unknown ones as such
      path_of = {key: name for name, key in key_of.items()}
      stored = {path_of.get(k, f"leaf {k}"): v for k, v in stored.items()}
    expected = {
      name: ocp.utils.to_shape_dtype_struct(leaf) for name, leaf in named if name in key_of
    }
    read = _check_layout(str(directory), step, stored, expected, without_buffers)
    # Read as numpy and placed as ``like``'s leaves below: a multi-process job's arrays are
    # process-local (see save), and an array is committed only where ``like``'s is.
    abstract = {key_of[n]: np.empty(expected[n].shape, expected[n].dtype) for n in read}
    restored = mngr.restore(step, args=ocp.args.StandardRestore(abstract))
  except TapjaxError:
    raise
  except Exception as e:  # orbax raises many types; the user needs one line
    raise DamagedCheckpoint(directory, step, f"cannot restore it: {_first_line(e)}") from e
  finally:
    mngr.close()
  leaves = [
    _placed_like(restored.pop(key_of[n]), x) if n in key_of and key_of[n] in restored else x
    for n, x in named
  ]
  return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(like), leaves)


def _placed_like(value: np.ndarray, leaf: Any) -> jax.Array:
  """``value`` placed as ``leaf`` is: on its sharding if it is committed, else uncommitted on
  the default device (as a fresh train state is), so that a jitted function called with a
  restored state reuses the program it compiled for fresh ones (a committed argument is
  another signature: one more compile). The restores drop each numpy leaf once it is placed (on
  CPU, ``device_put`` shares a 64-byte-aligned numpy array's memory and copies others)."""
  if isinstance(leaf, jax.Array) and leaf.committed:
    return jax.device_put(value, leaf.sharding)
  return jax.device_put(value)


def restore_part(directory: Path, step: int, prefix: str, like: Any) -> Any:
  """The part of checkpoint ``step`` under the tree path ``prefix`` (e.g.
  ``.agent.target_params``), restored into ``like``'s structure (its paths below ``prefix``),
  reading no other leaf: a run's target networks without building its train state or reading
  its replay buffers. Shapes and dtypes are checked first, and leaves placed, as ``restore``
  does."""
  named = [(prefix + name, leaf) for name, leaf in _named_leaves(like)]
  item_dir = Path(directory) / str(step) / _ITEM
  try:
    stored = _stored_layout(item_dir, step)
    if stored and all(_INDEX_KEY.fullmatch(k) for k in stored):
      raise TapjaxError(
        f"checkpoint {step} in {directory} is keyed by leaf index (written before tree paths): "
        "its parts cannot be read alone; restore the whole train state (tapjax.checkpoint.restore)"
      )
    stored = {k: v for k, v in stored.items() if k.startswith(prefix)}
    expected = {name: ocp.utils.to_shape_dtype_struct(leaf) for name, leaf in named}
    _check_layout(str(directory), step, stored, expected, without_buffers=False)
    target = {name: np.empty(leaf.shape, leaf.dtype) for name, leaf in expected.items()}
    as_numpy = {name: ocp.RestoreArgs(restore_type=np.ndarray) for name in target}
    restored = ocp.PyTreeCheckpointer().restore(
      item_dir.absolute(),
      args=ocp.args.PyTreeRestore(target, as_numpy, partial_restore=True),
    )
  except TapjaxError:
    raise
  except Exception as e:  # orbax raises many types; the user needs one line
    raise DamagedCheckpoint(directory, step, f"cannot restore it: {_first_line(e)}") from e
  leaves = [_placed_like(restored.pop(name), leaf) for name, leaf in named]
  return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(like), leaves)


def restore_latest(directory: Path, like: Any, without_buffers: bool = False) -> tuple[Any, int]:
  available = steps(directory)
  if not available:
    raise TapjaxError(f"no checkpoint found in {directory}")
  return restore(directory, available[-1], like, without_buffers), available[-1]
