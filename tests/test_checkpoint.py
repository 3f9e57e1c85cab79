"""Orbax checkpoint of the complete train state: a restored run continues bit-identically."""

import logging
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tapjax import checkpoint
from tapjax.errors import TapjaxError
from tapjax.train import advance

from .conftest import TINY, TINY_GROUP

pytestmark = [pytest.mark.slow, TINY_GROUP]


def _leaves_equal(a, b):
  return all(
    np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
  )


def test_resume_from_checkpoint_matches_uninterrupted(tiny_compiled, tmp_path):
  seeds = np.arange(4, dtype=np.int32)
  ref = tiny_compiled.init(seeds)
  for k in range(4):
    ref, _ = advance(tiny_compiled, TINY, ref, k * TINY.chunk_steps)

  states = tiny_compiled.init(seeds)
  for k in range(2):
    states, _ = advance(tiny_compiled, TINY, states, k * TINY.chunk_steps)
  checkpoint.save(tmp_path / "ckpt", 2 * TINY.chunk_steps, states)
  del states
  fresh = tiny_compiled.init(seeds)
  restored, step = checkpoint.restore_latest(tmp_path / "ckpt", fresh)
  assert step == 2 * TINY.chunk_steps
  # Placed as the fresh state it was restored into (uncommitted), so the jitted chunk reuses
  # the program it compiled for ``ref``: a committed argument would be another signature.
  assert not any(leaf.committed for leaf in jax.tree.leaves(restored))
  programs = tiny_compiled.train_chunk._cache_size()
  for k in range(2, 4):
    restored, _ = advance(tiny_compiled, TINY, restored, k * TINY.chunk_steps)
  assert _leaves_equal(restored, ref)
  assert tiny_compiled.train_chunk._cache_size() == programs


def test_missing_and_mismatched_checkpoints_are_clear_errors(tiny_compiled, tmp_path, monkeypatch):
  monkeypatch.chdir(tmp_path)  # relative paths, as users type them (orbax wants absolute ones)
  like = tiny_compiled.init(np.array([0], np.int32))
  with pytest.raises(TapjaxError, match="no checkpoint found in"):
    checkpoint.restore_latest(Path("nothing"), like)
  checkpoint.save(Path("ckpt"), 20, like)
  restored, step = checkpoint.restore_latest(Path("ckpt"), like)
  assert step == 20 and _leaves_equal(restored, like)
  other = tiny_compiled.init(np.arange(4, dtype=np.int32))  # 4 seeds: every shape differs
  with pytest.raises(TapjaxError, match="does not match this run"):
    checkpoint.restore(Path("ckpt"), 20, other)


def test_restores_place_leaves_as_like_and_log_nothing(tmp_path, caplog):
  """``restore`` and ``restore_part`` give device arrays placed as ``like``'s leaves, and print
  none of orbax's warnings (a resume, an evaluation and a prior's load each restore)."""
  tree = {"a": jnp.arange(8.0), "b": jnp.arange(4)}
  checkpoint.save(tmp_path, 1, tree)
  with warnings.catch_warnings(record=True) as caught, caplog.at_level(logging.WARNING):
    warnings.simplefilter("always")
    restored = checkpoint.restore(tmp_path, 1, tree)
    part = checkpoint.restore_part(tmp_path, 1, "['a']", tree["a"])
  assert [r.getMessage() for r in caplog.records] == []
  assert [str(w.message) for w in caught] == []
  for got, want in ((restored["a"], tree["a"]), (restored["b"], tree["b"]), (part, tree["a"])):
    assert isinstance(got, jax.Array) and not got.committed
    np.testing.assert_array_equal(got, want)


LEGACY = Path(__file__).parent / "fixtures" / "legacy_checkpoints"
# Fields renamed since the index-keyed checkpoints were written (their positions did not move).
RENAMED = {".prior": ".shaping", ".replay.g_tm1": ".replay.extras['g_tm1']"}


@pytest.mark.parametrize("shaping", ["tap-self", "dpbrs"])
def test_index_keyed_checkpoint_of_older_code_restores_every_leaf(shaping):
  """Checkpoints written before path keys (``make_fixture.py``, by the code of commit 857f5e3:
  2 chunks of a 1-seed tiny run) restore into today's train state, every leaf equal to the
  one saved beside it by its path of then."""
  import json

  from tapjax.config import TrainConfig, resolve
  from tapjax.train import compile_trainer, make_trainer

  run_dir = LEGACY / shaping
  config = resolve(TrainConfig.from_dict(json.loads((run_dir / "config.json").read_text())))
  like = compile_trainer(make_trainer(config)).init(np.array([0], np.int32))
  restored = checkpoint.restore(run_dir / "checkpoints", 40, like)
  saved = np.load(run_dir / "leaves.npz")
  paths = {}
  for path, leaf in jax.tree_util.tree_flatten_with_path(restored)[0]:
    paths[jax.tree_util.keystr(path)] = leaf
  old_names = set()
  for old in saved.files:
    new = next((old.replace(a, b, 1) for a, b in RENAMED.items() if old.startswith(a)), old)
    old_names.add(new)
    np.testing.assert_array_equal(np.asarray(paths[new]), saved[old], err_msg=new)
    assert np.asarray(paths[new]).dtype == saved[old].dtype, new
  assert old_names == set(paths)  # every leaf of today's state was in the old checkpoint
  assert int(restored.step[0]) == 40 and int(restored.replay.size[0]) == 40
  if shaping == "dpbrs":  # the running range and the return column came back by position
    assert np.isfinite(restored.shaping).all() and restored.replay.extras["g_tm1"].any()


def test_leaves_are_matched_by_name_not_position(tmp_path):
  """Fields reordered in the code restore into their own names; a missing, unexpected or
  re-typed leaf is refused, naming its path."""
  import jax.numpy as jnp
  from flax import struct

  @struct.dataclass
  class Then:
    seed: jax.Array
    step: jax.Array
    nan_resets: jax.Array

  @struct.dataclass
  class Now:  # the same fields in another order
    step: jax.Array
    nan_resets: jax.Array
    seed: jax.Array

  i32 = lambda v: jnp.asarray(v, jnp.int32)  # noqa: E731
  checkpoint.save(tmp_path / "c", 1, Then(seed=i32(7), step=i32(1000), nan_resets=i32(3)))
  got = checkpoint.restore(tmp_path / "c", 1, Now(step=i32(0), nan_resets=i32(0), seed=i32(0)))
  assert (int(got.seed), int(got.step), int(got.nan_resets)) == (7, 1000, 3)

  like = {"a": i32(0), "b": jnp.zeros(3)}
  checkpoint.save(tmp_path / "d", 1, like)
  with pytest.raises(TapjaxError, match=r"missing \['c'\]; unexpected \['b'\]"):
    checkpoint.restore(tmp_path / "d", 1, {"a": i32(0), "c": jnp.zeros(3)})
  with pytest.raises(TapjaxError, match=r"\['b'\] is \(3,\) float32, expected \(3,\) int32"):
    checkpoint.restore(tmp_path / "d", 1, {"a": i32(0), "b": jnp.zeros(3, jnp.int32)})
  with pytest.raises(TapjaxError, match=r"\['a'\] is \(\) int32, expected \(2,\) int32"):
    checkpoint.restore(tmp_path / "d", 1, {"a": jnp.zeros(2, jnp.int32), "b": jnp.zeros(3)})
